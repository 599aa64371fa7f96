//! The fit: which parameters, how a set of them is scored against a
//! recording, the search, and what the recording can and cannot tell.
//!
//! # The score
//! The twin is flown open loop through the recorded servo samples (walls
//! resolved every step, as the twin service does), and compared with every
//! tracker pose at its time (x, y, and heading weighted 2 mm per degree, the
//! camera's noise ratio). Open loop over a whole session would score mostly
//! how a heading error made early grows with distance, so the flight is cut
//! into segments (4 s by default): at each segment's end the twin's pose is
//! moved by the mean innovation of the last 0.5 s of observations (its
//! velocities and shape are kept: they are the model's). What is scored is
//! then how far the model drifts from the fish in a few seconds, from the
//! fish's own recent pose: what a prediction is used for.
//!
//! # The search
//! Nelder-Mead (argmin) over the logarithm of each factor (a factor is the
//! fitted value over the session's own), bounded to 0.5-2x, and over a time
//! offset between the fish's ticks and the tracker's clock (+-0.2 s: the
//! arrival times only bound it). A derivative-free method, because the score
//! is a simulation with walls and rate limits, piecewise smooth at best.
//!
//! # What the recording can tell
//! At the optimum, the Jacobian of the residuals (central differences, 2%)
//! gives the Gauss-Newton covariance of the log factors, inflated by the
//! residuals' autocorrelation (a tracker's errors and a model's misfit are
//! not white, and treating 30 poses a second as independent would claim far
//! too much), and scaled by 2.5 for the model's own error (measured: the
//! fits on the sim's perturbed fish were off by 2-3x the raw figure). A factor whose
//! standard deviation is above 2.5% (so not known
//! to 5% at 2 sigma) is not identifiable from this recording, and the report
//! says why (it trades off against another factor, or it barely changes the
//! fit) and what kind of swimming would show it; it keeps its fitted value
//! (its best estimate: holding a factor the fish really has off its prior
//! would bias the others, which then fit its effect). Only a degenerate
//! factor (worse than 20 %: the recording barely sees it) is put back to the
//! session's value and the rest fitted again, one at a time, the least known
//! first, so of a correlated pair one stays.

use std::cell::{Cell, RefCell};

use argmin::core::{CostFunction, Error as ArgminError, Executor, State};
use argmin::solver::neldermead::NelderMead;
use nalgebra::DMatrix;
use serde::Serialize;
use shoal_twin::params::ParamsError;
use shoal_twin::{FishParams, Twin, Walls};

use super::recording::Recording;

/// A parameter calibration may scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Factor {
    SurgeDrag,
    CrossflowDrag,
    YawDamping,
    ServoRateLimit,
    TailStiffness,
    AddedMass,
}

impl Factor {
    pub const ALL: [Factor; 6] = [
        Factor::SurgeDrag,
        Factor::CrossflowDrag,
        Factor::YawDamping,
        Factor::ServoRateLimit,
        Factor::TailStiffness,
        Factor::AddedMass,
    ];

    /// The `FishParams` field it scales (the TOML key `shoal twin --params` reads).
    pub fn field(self) -> &'static str {
        match self {
            Factor::SurgeDrag => "hydro.surge_drag_coefficient",
            Factor::CrossflowDrag => "hydro.crossflow_drag_coefficient",
            Factor::YawDamping => "hydro.yaw_damping_n_m_s",
            Factor::ServoRateLimit => "servo.rate_limit_deg_s",
            Factor::TailStiffness => "tail.youngs_modulus_pa",
            Factor::AddedMass => "hydro.added_mass_tau",
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Factor::SurgeDrag => "surge drag",
            Factor::CrossflowDrag => "cross-flow drag",
            Factor::YawDamping => "yaw damping",
            Factor::ServoRateLimit => "servo rate limit",
            Factor::TailStiffness => "tail stiffness",
            Factor::AddedMass => "added mass",
        }
    }

    /// What swimming shows this factor (said when a recording did not).
    pub fn seen_in(self) -> &'static str {
        match self {
            Factor::SurgeDrag => "glides after swims (their deceleration) and steady swims",
            Factor::CrossflowDrag => {
                "turns and swims (the sideways drag on the tail and body, which damps sway and yaw)"
            }
            Factor::YawDamping => "turns (how far the heading coasts after each beat)",
            Factor::ServoRateLimit => {
                "fast wide beats (above ~2 Hz at 60 deg, where the servo cannot keep up)"
            }
            Factor::TailStiffness | Factor::AddedMass => {
                "swims at several frequencies and amplitudes (the tail's thrust at each)"
            }
        }
    }

    fn value_mut(self, p: &mut FishParams) -> &mut f64 {
        match self {
            Factor::SurgeDrag => &mut p.hydro.surge_drag_coefficient,
            Factor::CrossflowDrag => &mut p.hydro.crossflow_drag_coefficient,
            Factor::YawDamping => &mut p.hydro.yaw_damping_n_m_s,
            Factor::ServoRateLimit => &mut p.servo.rate_limit_deg_s,
            Factor::TailStiffness => &mut p.tail.youngs_modulus_pa,
            Factor::AddedMass => &mut p.hydro.added_mass_tau,
        }
    }

    pub fn value(self, p: &FishParams) -> f64 {
        *self.value_mut(&mut p.clone())
    }
}

/// How to fit.
#[derive(Debug, Clone)]
pub struct FitOptions {
    pub factors: Vec<Factor>,
    /// Length of an open-loop segment, seconds.
    pub segment_s: f64,
    /// The observations at a segment's end that re-seat the twin's pose.
    pub reset_window_s: f64,
    /// The tank's walls (None: open water).
    pub walls: Option<Walls>,
    /// Fit the offset between the fish's ticks and the tracker's clock.
    pub fit_time_offset: bool,
    /// Score evaluations allowed per search.
    pub max_evaluations: u64,
    /// A factor known worse than this (relative standard deviation) is not
    /// identifiable: it stays fitted (its best estimate), and is flagged.
    pub identifiable_sd: f64,
    /// A factor known worse than this is degenerate: the recording barely
    /// sees it, so it is put back to the session's value and the rest refitted.
    pub degenerate_sd: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            factors: Factor::ALL.to_vec(),
            segment_s: 4.0,
            reset_window_s: 0.5,
            walls: Some(Walls::default()),
            fit_time_offset: true,
            max_evaluations: 600,
            identifiable_sd: 0.025,
            degenerate_sd: 0.2,
        }
    }
}

impl FitOptions {
    pub fn validate(&self) -> Result<(), String> {
        if self.factors.is_empty() {
            return Err("no parameters to fit: name at least one factor".into());
        }
        if !(self.segment_s.is_finite() && (0.5..=60.0).contains(&self.segment_s)) {
            return Err(format!(
                "segment {} s is out of range: 0.5-60 s",
                self.segment_s
            ));
        }
        if !(self.reset_window_s > 0.0 && self.reset_window_s < self.segment_s) {
            return Err(format!(
                "reset window {} s must be positive and shorter than a segment",
                self.reset_window_s
            ));
        }
        if self.max_evaluations < 10 {
            return Err(format!("{} evaluations are too few", self.max_evaluations));
        }
        Ok(())
    }
}

/// Heading residuals count this many metres per degree (the camera's 2 mm
/// and 1 deg noise).
const HEADING_WEIGHT_M_PER_DEG: f64 = 0.002;
/// The time offset searched, seconds either way; observations this near the
/// recording's ends are not scored, so every offset scores the same poses.
const MAX_OFFSET_S: f64 = 0.2;
const END_MARGIN_S: f64 = 0.25;
/// Factors are searched within 1/2..2 of the session's value.
const MAX_LOG_FACTOR: f64 = std::f64::consts::LN_2;

/// How well a set of parameters predicts a recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    pub rms_position_mm: f64,
    pub rms_heading_deg: f64,
    pub observations: usize,
    #[serde(skip)]
    residuals: Vec<f64>,
}

impl Score {
    /// Mean squared residual (m^2): what the search minimises.
    fn cost(&self) -> f64 {
        if self.observations == 0 {
            return f64::INFINITY;
        }
        self.residuals.iter().map(|r| r * r).sum::<f64>() / self.observations as f64
    }
}

use shoal_proto::angle::wrap_deg;

/// Fly the twin with `params` through the recording (see the module docs)
/// and score it against the observations.
pub fn score(
    rec: &Recording,
    params: &FishParams,
    time_offset_s: f64,
    options: &FitOptions,
) -> Result<Score, ParamsError> {
    let mut twin = Twin::new(params.clone())?;
    let dt = rec.period_s;
    // Wall time of the state after stepping sample k: t0 + k dt.
    let t0 = rec.start_wall_s + time_offset_s.clamp(-MAX_OFFSET_S, MAX_OFFSET_S);
    let scored_from = rec.start_wall_s + END_MARGIN_S;
    let scored_to = rec.start_wall_s + rec.duration_s() - END_MARGIN_S;
    let obs = &rec.observations;
    let mut i = obs.partition_point(|o| o.t_s < t0);
    let mut residuals = Vec::with_capacity(3 * obs.len());
    let (mut sum_p, mut sum_h, mut n) = (0.0, 0.0, 0usize);
    if let Some(first) = obs.get(i) {
        twin.set_pose(first.x_m, first.y_m, first.heading_deg);
    }
    let pose = |t: &Twin| {
        let s = t.state();
        [s.x_m, s.y_m, s.heading_unwrapped_deg]
    };
    let mut prev = (t0 - dt, pose(&twin));
    let mut next_reset = t0 + options.segment_s;
    let (mut window, mut in_window) = ([0.0f64; 3], 0usize);
    for (k, &servo) in rec.servo_deg.iter().enumerate() {
        twin.step(servo, dt);
        if let Some(w) = &options.walls {
            w.resolve(&mut twin);
        }
        let now = (t0 + k as f64 * dt, pose(&twin));
        while let Some(o) = obs.get(i) {
            if o.t_s > now.0 {
                break;
            }
            i += 1;
            let f = ((o.t_s - prev.0) / dt).clamp(0.0, 1.0);
            let at = |j: usize| prev.1[j] + f * (now.1[j] - prev.1[j]);
            let d = [
                o.x_m - at(0),
                o.y_m - at(1),
                wrap_deg(o.heading_deg - at(2)),
            ];
            if o.t_s >= next_reset - options.reset_window_s {
                for j in 0..3 {
                    window[j] += d[j];
                }
                in_window += 1;
            }
            if (scored_from..=scored_to).contains(&o.t_s) {
                residuals.extend([d[0], d[1], d[2] * HEADING_WEIGHT_M_PER_DEG]);
                sum_p += d[0] * d[0] + d[1] * d[1];
                sum_h += d[2] * d[2];
                n += 1;
            }
        }
        let mut seen = now.1;
        if now.0 >= next_reset {
            if in_window > 0 {
                let m = in_window as f64;
                twin.nudge(window[0] / m, window[1] / m, window[2] / m);
                seen = pose(&twin);
            }
            (window, in_window) = ([0.0; 3], 0);
            next_reset += options.segment_s;
        }
        prev = (now.0, seen);
    }
    let nf = n.max(1) as f64;
    Ok(Score {
        rms_position_mm: (sum_p / nf).sqrt() * 1e3,
        rms_heading_deg: (sum_h / nf).sqrt(),
        observations: n,
        residuals,
    })
}

/// One fitted factor.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FactorFit {
    pub factor: Factor,
    pub field: &'static str,
    /// The session's value (its `twin/params`, or the defaults).
    pub prior: f64,
    /// The calibrated value (the prior when not fitted).
    pub value: f64,
    /// value / prior.
    pub scale: f64,
    /// Relative standard deviation (1 sigma) from the fit's covariance.
    pub sd: f64,
    /// Known to within 5 % at 2 sigma.
    pub identifiable: bool,
    /// Fitted (false: degenerate, held at the session's value).
    pub fitted: bool,
    /// Why not, and what would show it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub why_not: Option<String>,
}

/// The outcome of a calibration.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub fish: shoal_proto::FishId,
    pub duration_s: f64,
    pub held_ticks: u64,
    pub params_from: &'static str,
    /// The fitted offset of the tracker's clock against the ticks' arrival
    /// estimate, seconds.
    pub time_offset_s: f64,
    /// The session's parameters and the calibrated ones, scored the same way.
    pub before: Score,
    pub after: Score,
    pub factors: Vec<FactorFit>,
    pub evaluations: u64,
    #[serde(skip)]
    pub params: FishParams,
}

/// Where a calibration is, for a progress bar.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Searches done and (at most) to do: one for all factors, one more for
    /// each factor found not identifiable.
    pub search: usize,
    pub searches_at_most: usize,
    pub evaluations: u64,
    pub max_evaluations: u64,
    pub best_rms_mm: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("{0}")]
    Options(String),
    #[error("the session's parameters are not valid: {0}")]
    Params(#[from] ParamsError),
    #[error("no observation falls inside the recording's samples")]
    NothingToScore,
    #[error("the search failed: {0}")]
    Search(String),
}

/// The search's problem: the score of a point (log factors, then the time
/// offset if fitted), counted for the progress bar.
struct Problem<'a> {
    rec: &'a Recording,
    prior: &'a FishParams,
    factors: &'a [Factor],
    options: &'a FitOptions,
    evaluations: Cell<u64>,
    best: Cell<f64>,
    progress: RefCell<&'a mut dyn FnMut(u64, f64)>,
}

impl Problem<'_> {
    fn params_at(&self, z: &[f64]) -> FishParams {
        let mut p = self.prior.clone();
        for (f, z) in self.factors.iter().zip(z) {
            *f.value_mut(&mut p) *= z.exp();
        }
        p
    }

    fn offset_at(&self, z: &[f64]) -> f64 {
        z.get(self.factors.len()).copied().unwrap_or(0.0)
    }

    fn score_at(&self, z: &[f64]) -> Option<Score> {
        let out_of_bounds = z[..self.factors.len()]
            .iter()
            .any(|v| v.abs() > MAX_LOG_FACTOR)
            || self.offset_at(z).abs() > MAX_OFFSET_S;
        if out_of_bounds {
            return None;
        }
        score(
            self.rec,
            &self.params_at(z),
            self.offset_at(z),
            self.options,
        )
        .ok()
    }
}

// By reference: argmin's executor takes the problem by value, and the
// caller still needs it (its counters, the covariance after the search).
impl CostFunction for &Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, z: &Vec<f64>) -> Result<f64, ArgminError> {
        let cost = self.score_at(z).map_or(f64::INFINITY, |s| s.cost());
        let n = self.evaluations.get() + 1;
        self.evaluations.set(n);
        if cost < self.best.get() {
            self.best.set(cost);
        }
        (self.progress.borrow_mut())(n, self.best.get());
        // Nelder-Mead needs an order, not a value: an impossible point is
        // just the worst.
        Ok(if cost.is_finite() { cost } else { 1e9 })
    }
}

/// Nelder-Mead from `start` (argmin; half the budget), then Levenberg-
/// Marquardt from its best point: the best point and the evaluations it took.
///
/// Why two: Nelder-Mead needs no derivatives and finds the valley from far
/// away, but a simplex collapses in the long curved valleys of correlated
/// factors and stops short of the minimum (on a twin-flown recording it
/// stopped at 2.8 mm rms where the truth scores 0.2 mm). Levenberg-Marquardt
/// uses the residuals' Jacobian and walks down such valleys. argmin 0.11 has
/// no Levenberg-Marquardt, and the `levenberg-marquardt` crate pins nalgebra
/// 0.34 (a second nalgebra in the build), so it is the 40 lines of
/// [`levenberg_marquardt`] on the workspace's nalgebra.
fn search(problem: &Problem, start: Vec<f64>) -> Result<(Vec<f64>, u64), FitError> {
    let nf = problem.factors.len();
    let before = problem.evaluations.get();
    let mut simplex = vec![start.clone()];
    for j in 0..start.len() {
        let mut v = start.clone();
        v[j] += if j < nf { 0.1 } else { 0.02 };
        simplex.push(v);
    }
    let start_cost = problem.score_at(&start).map_or(1.0, |s| s.cost());
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(start_cost.clamp(1e-12, 1.0) * 1e-4)
        .map_err(|e| FitError::Search(e.to_string()))?;
    // An iteration costs one to (n + 2) evaluations: at most half the budget
    // for the coarse search, the rest for Levenberg-Marquardt.
    let iterations = problem.options.max_evaluations / (2 * (start.len() as u64 + 2));
    let result = Executor::new(problem, solver)
        .configure(|s| s.max_iters(iterations.max(10)))
        .run()
        .map_err(|e| FitError::Search(e.to_string()))?;
    let coarse = result.state().get_best_param().cloned().unwrap_or(start);
    let fine = levenberg_marquardt(problem, coarse, before + problem.options.max_evaluations);
    Ok((fine, problem.evaluations.get() - before))
}

/// Levenberg-Marquardt (Marquardt's diagonal scaling) from `z`, until the
/// cost stops falling or the evaluation count reaches `until`.
fn levenberg_marquardt(problem: &Problem, mut z: Vec<f64>, until: u64) -> Vec<f64> {
    let Some(mut at) = problem.score_at(&z) else {
        return z;
    };
    let mut cost = at.cost();
    let mut lambda = 1e-3;
    while problem.evaluations.get() + 2 * z.len() as u64 + 1 < until {
        let Some(jac) = jacobian(problem, &z, &at) else {
            break;
        };
        let r = nalgebra::DVector::from_column_slice(&at.residuals);
        let a = jac.transpose() * &jac;
        let g = jac.transpose() * r;
        let mut improved = false;
        for _ in 0..8 {
            let mut damped = a.clone();
            for j in 0..z.len() {
                damped[(j, j)] += lambda * a[(j, j)].max(1e-12);
            }
            let Some(step) = damped.lu().solve(&(-&g)) else {
                lambda *= 4.0;
                continue;
            };
            let trial: Vec<f64> = z.iter().zip(step.iter()).map(|(v, d)| v + d).collect();
            match problem.score_at(&trial) {
                Some(s) if s.cost() < cost => {
                    let gain = (cost - s.cost()) / cost;
                    (z, cost, at) = (trial, s.cost(), s);
                    lambda = (lambda / 3.0).max(1e-9);
                    improved = gain > 1e-6;
                    break;
                }
                _ => lambda *= 4.0,
            }
        }
        if !improved {
            break;
        }
    }
    z
}

/// The residuals' Jacobian at `z` by central differences (2% in a log
/// factor, 5 ms in the offset). None where a step leaves the bounds or
/// changes which poses are scored.
fn jacobian(problem: &Problem, z: &[f64], at: &Score) -> Option<DMatrix<f64>> {
    let m = at.residuals.len();
    let mut jac = DMatrix::<f64>::zeros(m, z.len());
    for j in 0..z.len() {
        let h = if j < problem.factors.len() {
            0.02
        } else {
            0.005
        };
        let mut up = z.to_vec();
        let mut down = z.to_vec();
        up[j] += h;
        down[j] -= h;
        let (a, b) = (problem.score_at(&up)?, problem.score_at(&down)?);
        if a.residuals.len() != m || b.residuals.len() != m {
            return None;
        }
        for i in 0..m {
            jac[(i, j)] = (a.residuals[i] - b.residuals[i]) / (2.0 * h);
        }
    }
    Some(jac)
}

/// Relative standard deviations of the factors and their covariance, from
/// the residuals' Jacobian at `z` (infinite where it cannot be had).
fn covariance(problem: &Problem, z: &[f64], at: &Score) -> (Vec<f64>, DMatrix<f64>) {
    let p = z.len();
    let unknown = || {
        (
            vec![f64::INFINITY; p],
            DMatrix::from_element(p, p, f64::INFINITY),
        )
    };
    let Some(jac) = jacobian(problem, z, at) else {
        return unknown();
    };
    let m = at.residuals.len();
    let dof = m.saturating_sub(p).max(1) as f64;
    let sigma2 = at.residuals.iter().map(|r| r * r).sum::<f64>() / dof;
    let inflation = autocorrelation_time(&at.residuals);
    // A tiny ridge: a factor the recording does not see at all (a zero
    // column) gets a huge variance instead of making the inverse fail for
    // every factor.
    let mut info = jac.transpose() * &jac;
    let ridge = 1e-12 * (0..p).map(|j| info[(j, j)]).fold(0.0, f64::max).max(1e-300);
    for j in 0..p {
        info[(j, j)] += ridge;
    }
    let Some(inv) = info.try_inverse() else {
        return unknown();
    };
    let cov = inv * (sigma2 * inflation * MODEL_ERROR_INFLATION * MODEL_ERROR_INFLATION);
    let sd = (0..p)
        .map(|j| {
            let v = cov[(j, j)];
            if v.is_finite() && v >= 0.0 {
                v.sqrt()
            } else {
                f64::INFINITY
            }
        })
        .collect();
    (sd, cov)
}

/// The covariance's standard deviations are scaled by 2.5: on recordings of
/// the sim's perturbed fish (its servo errors and, on a loaded machine, its
/// camera's timing, which no factor models) the fitted factors were off by
/// 2-3 times the raw standard deviation, across runs on loaded and idle
/// machines.
const MODEL_ERROR_INFLATION: f64 = 2.5;

/// 1 + 2 sum of the autocorrelations of the x residuals (every third entry)
/// up to where they first reach 0: how many observations make one
/// independent one. (Cut at 0.05 instead, the long tail of a model's misfit
/// was lost and the standard deviations came out 2-3x smaller than the
/// errors seen on the perturbed sim fish.)
fn autocorrelation_time(residuals: &[f64]) -> f64 {
    let x: Vec<f64> = residuals.iter().step_by(3).copied().collect();
    let n = x.len();
    if n < 4 {
        return 1.0;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
    if var <= 0.0 {
        return 1.0;
    }
    let mut tau = 1.0;
    for lag in 1..n / 2 {
        let c: f64 = (0..n - lag)
            .map(|i| (x[i] - mean) * (x[i + lag] - mean))
            .sum::<f64>()
            / var;
        if c <= 0.0 {
            break;
        }
        tau += 2.0 * c;
    }
    tau
}

/// Calibrate: fit the factors of `options`, drop what the recording cannot
/// identify, and score before and after.
pub fn calibrate(
    rec: &Recording,
    options: &FitOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Calibration, FitError> {
    options.validate().map_err(FitError::Options)?;
    rec.params.validate()?;
    let before = score(rec, &rec.params, 0.0, options)?;
    if before.observations == 0 {
        return Err(FitError::NothingToScore);
    }
    // Each factor once, in the order given.
    let mut asked: Vec<Factor> = Vec::new();
    for f in &options.factors {
        if !asked.contains(f) {
            asked.push(*f);
        }
    }
    let mut free = asked.clone();
    let searches_at_most = free.len() + 1;
    let mut dropped: Vec<(Factor, String, f64)> = Vec::new();
    let mut weak: Vec<(Factor, String)> = Vec::new();
    let mut scales: Vec<(Factor, f64)> = Vec::new();
    let mut offset = 0.0;
    let mut evaluations = 0u64;
    let mut sds: Vec<(Factor, f64)> = Vec::new();
    for round in 0..searches_at_most {
        let done = evaluations;
        let mut report = |n: u64, best: f64| {
            progress(&Progress {
                search: round,
                searches_at_most,
                evaluations: done + n,
                max_evaluations: options.max_evaluations * searches_at_most as u64,
                best_rms_mm: best.sqrt() * 1e3,
            })
        };
        let problem = Problem {
            rec,
            prior: &rec.params,
            factors: &free,
            options,
            evaluations: Cell::new(0),
            best: Cell::new(f64::INFINITY),
            progress: RefCell::new(&mut report),
        };
        // Warm start from the last round's values.
        let mut start: Vec<f64> = free
            .iter()
            .map(|f| {
                scales
                    .iter()
                    .find(|(g, _)| g == f)
                    .map_or(0.0, |(_, s)| s.ln())
            })
            .collect();
        if options.fit_time_offset {
            start.push(offset);
        }
        let (z, used) = search(&problem, start)?;
        evaluations += used;
        let at = problem.score_at(&z).ok_or(FitError::NothingToScore)?;
        let (sd, cov) = covariance(&problem, &z, &at);
        evaluations += problem.evaluations.get() - used;
        scales = free.iter().zip(&z).map(|(f, v)| (*f, v.exp())).collect();
        offset = problem.offset_at(&z);
        sds = free.iter().copied().zip(sd.iter().copied()).collect();
        weak = (0..free.len())
            .filter(|&j| sd[j].is_nan() || sd[j] > options.identifiable_sd)
            .map(|j| (free[j], why_not(&free, j, &sd, &cov)))
            .collect();
        // The least known degenerate factor, if any, goes back to its prior
        // (a weakly known one stays: holding it at a wrong prior would bias
        // the others, which then fit its effect).
        let worst = (0..free.len())
            .filter(|&j| sd[j].is_nan() || sd[j] > options.degenerate_sd)
            .max_by(|&a, &b| sd[a].total_cmp(&sd[b]));
        let Some(j) = worst else { break };
        let why = why_not(&free, j, &sd, &cov);
        dropped.push((free[j], why, sd[j]));
        free.remove(j);
        if free.is_empty() {
            scales.clear();
            break;
        }
    }
    let mut params = rec.params.clone();
    let mut factors = Vec::new();
    for &f in &asked {
        let prior = f.value(&rec.params);
        let scale = scales.iter().find(|(g, _)| *g == f).map(|s| s.1);
        let held = dropped.iter().find(|(g, ..)| *g == f);
        let why = held
            .map(|d| d.1.clone())
            .or_else(|| weak.iter().find(|(g, _)| *g == f).map(|w| w.1.clone()));
        if let Some(s) = scale {
            *f.value_mut(&mut params) = prior * s;
        }
        // A held factor's sd is the one it was dropped with.
        let sd = sds
            .iter()
            .find(|(g, _)| *g == f)
            .map(|s| s.1)
            .or(held.map(|d| d.2))
            .unwrap_or(f64::INFINITY);
        factors.push(FactorFit {
            factor: f,
            field: f.field(),
            prior,
            value: f.value(&params),
            scale: scale.unwrap_or(1.0),
            sd,
            identifiable: scale.is_some() && why.is_none(),
            fitted: scale.is_some(),
            why_not: why,
        });
    }
    let after = score(rec, &params, offset, options)?;
    Ok(Calibration {
        fish: rec.fish,
        duration_s: rec.duration_s(),
        held_ticks: rec.held_ticks,
        params_from: rec.params_from,
        time_offset_s: offset,
        before,
        after,
        factors,
        evaluations,
        params,
    })
}

/// Why factor `j` is not identifiable: the factor it trades off against, or
/// that it barely moves the fit.
fn why_not(free: &[Factor], j: usize, sd: &[f64], cov: &DMatrix<f64>) -> String {
    let f = free[j];
    let partner = (0..free.len())
        .filter(|&k| k != j && sd[k].is_finite() && sd[j].is_finite())
        .map(|k| (k, cov[(j, k)] / (sd[j] * sd[k])))
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
    let known = if sd[j] < 10.0 {
        format!("known only to +-{:.0}% at 1 sigma", sd[j] * 100.0)
    } else {
        "no better than a guess".to_string()
    };
    match partner {
        Some((k, c)) if c.abs() > 0.9 => format!(
            "{known}: it trades off against {} (correlation {c:+.2}), the recording shows their combined effect; telling them apart needs more {}",
            free[k].name(),
            f.seen_in()
        ),
        _ => format!("{known}: the recording has too little of {}", f.seen_in()),
    }
}

#[cfg(test)]
mod tests {
    use super::super::recording::Observation;
    use super::*;
    use shoal_proto::FishId;

    /// A recording made by flying the twin itself (with `truth`) through a
    /// swim, a glide and a turn, observed without noise at 30 Hz.
    fn swim(frequency_hz: f64, amplitude_deg: f64) -> shoal_twin::Gait {
        shoal_twin::Gait::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg: 0.0,
        }
    }

    /// A swim, a glide, a turn, a fast wide swim, a glide.
    fn recording_of(truth: &FishParams, session: FishParams) -> Recording {
        use shoal_twin::{Gait, TurnDirection};
        let gaits = [
            (swim(2.5, 50.0), 4.0),
            (Gait::Stop, 3.0),
            (Gait::paper_turn(TurnDirection::Left), 3.0),
            (swim(3.5, 60.0), 3.0),
            (Gait::Stop, 4.0),
        ];
        flown(truth, session, &gaits, 0.0)
    }

    /// The twin with `truth` flown through `gaits`, seen at 30 Hz with a
    /// camera's noise (`noise` x (2 mm, 1 deg) standard deviations).
    fn flown(
        truth: &FishParams,
        session: FishParams,
        gaits: &[(shoal_twin::Gait, f64)],
        noise: f64,
    ) -> Recording {
        let dt = 0.02;
        // Box-Muller on a xorshift: deterministic, no dependency.
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut gauss = move || {
            let (u, v) = (uniform().max(1e-300), uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let mut generator = shoal_twin::gait::GaitGenerator::with_period(truth.active_body, dt);
        let mut twin = Twin::new(truth.clone()).unwrap();
        twin.set_pose(1.0, 1.0, 0.0);
        let mut servo = Vec::new();
        let mut observations = Vec::new();
        let start = 1000.0;
        let mut next_obs = start;
        for &(gait, seconds) in gaits {
            generator.set(gait);
            for _ in 0..(seconds / dt) as usize {
                let s = generator.next_servo_deg();
                servo.push(s);
                twin.step(s, dt);
                let t = start + (servo.len() - 1) as f64 * dt;
                while next_obs <= t {
                    let st = twin.state();
                    observations.push(Observation {
                        t_s: t,
                        x_m: st.x_m + noise * 0.002 * gauss(),
                        y_m: st.y_m + noise * 0.002 * gauss(),
                        heading_deg: st.heading_deg + noise * gauss(),
                    });
                    next_obs += 1.0 / 30.0;
                }
            }
        }
        Recording {
            fish: FishId::new(1).unwrap(),
            period_s: dt,
            servo_deg: servo,
            held_ticks: 0,
            start_wall_s: start,
            observations,
            params: session,
            params_from: "test",
            tank: None,
        }
    }

    #[test]
    fn the_session_s_own_parameters_score_near_zero() {
        let p = FishParams::default();
        let rec = recording_of(&p, p.clone());
        let options = FitOptions {
            walls: None,
            ..FitOptions::default()
        };
        let s = score(&rec, &p, 0.0, &options).unwrap();
        assert!(s.observations > 400, "{}", s.observations);
        // Observed at the sample's own time: only the interpolation differs.
        assert!(s.rms_position_mm < 0.5, "{s:?}");
        let mut off = p.clone();
        off.hydro.surge_drag_coefficient *= 1.2;
        let worse = score(&rec, &off, 0.0, &options).unwrap();
        assert!(
            worse.rms_position_mm > 5.0 * s.rms_position_mm.max(0.1),
            "{worse:?}"
        );
    }

    #[test]
    fn calibration_recovers_known_factors_and_the_clock_offset() {
        let session = FishParams::default();
        let mut truth = session.clone();
        let known = [
            (Factor::SurgeDrag, 1.15),
            (Factor::YawDamping, 0.8),
            (Factor::ServoRateLimit, 0.85),
        ];
        for (f, k) in known {
            *f.value_mut(&mut truth) *= k;
        }
        let mut rec = recording_of(&truth, session);
        // The tracker's clock 60 ms behind the ticks' arrival estimate.
        for o in &mut rec.observations {
            o.t_s += 0.06;
        }
        let options = FitOptions {
            factors: known.iter().map(|k| k.0).collect(),
            walls: None,
            ..FitOptions::default()
        };
        let mut calls = 0u64;
        let c = calibrate(&rec, &options, &mut |_| calls += 1).unwrap();
        assert!(
            calls > 20 && c.evaluations > 20,
            "{calls} {}",
            c.evaluations
        );
        for ((f, k), fit) in known.iter().zip(&c.factors) {
            assert_eq!(fit.factor, *f);
            assert!(fit.identifiable, "{fit:?}");
            assert!((fit.scale / k - 1.0).abs() < 0.05, "{f:?}: {fit:?}");
        }
        assert!((c.time_offset_s - 0.06).abs() < 0.01, "{}", c.time_offset_s);
        assert!(
            c.after.rms_position_mm < 0.3 * c.before.rms_position_mm,
            "{:?} -> {:?}",
            c.before,
            c.after
        );
    }

    /// All six at once, from the twin's own model: exact (the search walks
    /// down the valleys of correlated factors).
    #[test]
    fn every_factor_is_recovered_from_a_twin_flown_recording() {
        let session = FishParams::default();
        let mut truth = session.clone();
        let known = [
            (Factor::SurgeDrag, 1.15),
            (Factor::CrossflowDrag, 1.04),
            (Factor::YawDamping, 0.8),
            (Factor::ServoRateLimit, 0.85),
            (Factor::TailStiffness, 1.1),
            (Factor::AddedMass, 1.0),
        ];
        for (f, k) in known {
            *f.value_mut(&mut truth) *= k;
        }
        let rec = recording_of(&truth, session);
        let options = FitOptions {
            walls: None,
            ..FitOptions::default()
        };
        let c = calibrate(&rec, &options, &mut |_| {}).unwrap();
        for ((f, k), fit) in known.iter().zip(&c.factors) {
            assert!(fit.identifiable, "{fit:?}");
            assert!((fit.scale / k - 1.0).abs() < 0.01, "{f:?}: {fit:?}");
        }
        assert!(c.after.rms_position_mm < 0.1, "{:?}", c.after);
    }

    /// Slow swims only: the servo never reaches its rate limit, and the
    /// report says so (and why) instead of guessing, and keeps the session's
    /// value.
    #[test]
    fn a_factor_the_recording_does_not_show_is_kept_and_explained() {
        let session = FishParams::default();
        let mut truth = session.clone();
        truth.hydro.surge_drag_coefficient *= 1.1;
        truth.servo.rate_limit_deg_s *= 0.85;
        let gaits = [
            (swim(1.5, 30.0), 5.0),
            (shoal_twin::Gait::Stop, 4.0),
            (swim(1.0, 40.0), 5.0),
            (shoal_twin::Gait::Stop, 4.0),
        ];
        let rec = flown(&truth, session.clone(), &gaits, 1.0);
        let options = FitOptions {
            factors: vec![Factor::SurgeDrag, Factor::ServoRateLimit],
            walls: None,
            ..FitOptions::default()
        };
        let c = calibrate(&rec, &options, &mut |_| {}).unwrap();
        let [drag, rate] = &c.factors[..] else {
            panic!("{:?}", c.factors)
        };
        assert!(
            drag.identifiable && (drag.scale / 1.1 - 1.0).abs() < 0.01,
            "{drag:?}"
        );
        assert!(!rate.identifiable && !rate.fitted, "{rate:?}");
        assert_eq!(rate.value, session.servo.rate_limit_deg_s);
        let why = rate.why_not.as_deref().unwrap();
        assert!(why.contains("too little of fast wide beats"), "{why}");
    }
}
