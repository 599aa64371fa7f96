//! [`Lockstep`]: one fish's twin, advanced by exactly the servo samples the fish
//! reported. Pure: no Zenoh, no clock, no I/O. The same stream of
//! [`ServoBatch`]es and [`Telemetry`] reports, fed in the same order to a fresh
//! `Lockstep` with the same parameters and start pose, gives the very same
//! snapshots, bit for bit. That is what `shoal replay --twin` relies on.
//!
//! # The sample stream
//! - Every real sample is one `Twin::step(servo_deg, period_s)`.
//! - A *gap* (ticks the fish commanded but whose telemetry never arrived: the
//!   batch's first tick is beyond the tick expected next) is filled with the gait
//!   generator before the batch is applied, so twin time always equals fish time.
//!   See [`Lockstep::on_servo`] for how the filler chooses its waveform.
//! - A snapshot (`source: confirmed`) is emitted after every
//!   [`LockstepOptions::emit_every`]-th sample stepped (filled samples count, but
//!   only real samples emit): 25 Hz of fish time by default.
//!
//! # Prediction
//! [`Lockstep::predictor`] clones the lockstep and runs the same gap filler on the
//! clone, so a prediction never alters the confirmed lineage. When samples
//! resume, the confirmed lineage bridges the gap with the same filler from the
//! last confirmed state: the confirmed trajectory itself never jumps (each step is
//! one servo period of the model's own physics), and it differs from what was
//! predicted only by what the resumed samples reveal (e.g. that the fish entered
//! its failsafe).

use serde::{Deserialize, Serialize};
use shoal_proto::messages::{
    ObservedPose, ServoBatch, Telemetry, TwinAssimilation, TwinEstimate, TwinPlacement,
    TwinSnapshot, TwinSource,
};

use crate::estimator::{Estimator, EstimatorOptions, Update};
use crate::gait::{GaitGenerator, DEFAULT_BLEND_S};
use crate::{FishParams, Gait, Twin, Walls};
use shoal_proto::angle::wrap_deg;
use shoal_proto::FishId;

/// Format of [`Checkpoint`]; bumped when a checkpoint of the previous format can
/// no longer be read. Fields added with serde defaults (as `at_start` and
/// `placed` were) keep the format: older checkpoints still load.
pub const CHECKPOINT_FORMAT: u32 = 1;

/// Where a fish starts when no checkpoint says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
}

impl Default for Pose {
    /// Tank centre-left: x = 0.3 m, y = 0.5 m in the 2 m x 1 m tank, heading +x.
    fn default() -> Self {
        Self {
            x_m: 0.3,
            y_m: 0.5,
            heading_deg: 0.0,
        }
    }
}

/// Tunables of the lockstep. Part of the checkpoint, so a replay uses the same.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct LockstepOptions {
    /// Emit a snapshot after every n-th sample (2: 25 Hz at the 50 Hz servo rate).
    pub emit_every: u64,
    /// The fish's failsafe: silence after which it straightens its tail (firmware
    /// default 1000 ms) and how long the straightening takes (0.5 s).
    pub failsafe_s: f64,
    pub failsafe_ramp_s: f64,
    /// Longest gap filled sample by sample (5 min at 50 Hz); the rest of a
    /// longer gap is skipped (the twin's time then lags the fish's).
    pub max_fill_ticks: u64,
    /// A batch that starts at most this many ticks before the tick expected is a
    /// duplicate or stale (its old samples are dropped); further back, the fish
    /// restarted its count (a reboot) and the stream continues from it unfilled.
    pub stale_window_ticks: u64,
    /// Place the twin where the tracker first sees the fish, if the fish has
    /// not swum yet (its twin is still at the configured start pose).
    pub start_from_observed: bool,
    /// The tank's walls, resolved after every step (`crate::walls`, the
    /// model the simulated world uses): a fish pressed against the glass is
    /// held there in its twin too. None: open water (and checkpoints written
    /// before walls existed, so that they replay as they ran).
    pub walls: Option<Walls>,
    /// Correct the twin with the tracker's observations once it swims
    /// ([`crate::estimator`]). None: open loop, pure lockstep.
    pub estimator: Option<EstimatorOptions>,
}

impl Default for LockstepOptions {
    fn default() -> Self {
        Self {
            emit_every: 2,
            failsafe_s: 1.0,
            failsafe_ramp_s: 0.5,
            max_fill_ticks: 15_000,
            stale_window_ticks: 250,
            start_from_observed: true,
            walls: None,
            estimator: None,
        }
    }
}

impl LockstepOptions {
    /// What the twin service runs with (and `shoal replay --twin` re-runs a
    /// log with): the paper's tank's walls and the estimator on. (A bare
    /// `LockstepOptions::default()` is open loop in open water, as
    /// checkpoints from before both were.)
    pub fn in_the_tank() -> Self {
        Self {
            walls: Some(Walls::default()),
            estimator: Some(EstimatorOptions::default()),
            ..Self::default()
        }
    }
}

/// The payload of `twin/checkpoint` and of `fish-{id}.json`: a lockstep and
/// when it was saved (the newest of disk and Zenoh wins when the twin service
/// starts; `shoal replay --twin` resumes from one).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct ServiceCheckpoint {
    /// UNIX seconds.
    pub saved_s: f64,
    pub checkpoint: Checkpoint,
}

#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    #[error("twin parameters refused: {0}")]
    Params(String),
    #[error("servo batch for fish {got} given to the twin of fish {expected}")]
    WrongFish { expected: FishId, got: FishId },
    #[error(
        "servo batch of fish {fish}: period_s = {value} is not a servo period (0 < period_s <= 1)"
    )]
    Period { fish: FishId, value: f64 },
    #[error("servo batch of fish {fish}: servo_deg[{index}] = {value} is not an angle within -180..=180")]
    Angle {
        fish: FishId,
        index: usize,
        value: f64,
    },
    #[error("checkpoint is not readable: {0}")]
    Checkpoint(String),
    #[error("checkpoint format {found} is not the supported {CHECKPOINT_FORMAT}")]
    CheckpointFormat { found: u32 },
}

/// The serialised form of a [`Lockstep`] (JSON via serde; serde_json must have
/// `float_roundtrip`, which the workspace enables).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Checkpoint {
    pub format: u32,
    pub lockstep: Lockstep,
}

/// One fish's twin in lockstep with its servo stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Lockstep {
    id: FishId,
    options: LockstepOptions,
    twin: Twin,
    /// Servo tick expected next (after the last sample stepped), once any arrived.
    next_tick: Option<u64>,
    /// Tick of the first sample ever stepped: where a replay must start.
    origin_tick: Option<u64>,
    /// Samples stepped (real and filled): sets the emission points.
    samples: u64,
    /// Of those, filled by the gait generator.
    filled: u64,
    /// The last two servo angles stepped (older, newer): the gap filler locks
    /// onto their phase.
    recent_servo_deg: [Option<f64>; 2],
    /// Seconds between samples, from the last batch (50 Hz until one arrives).
    period_s: f64,
    /// The acked gait of the latest telemetry (by tick), and that tick.
    gait: Option<Gait>,
    gait_tick: Option<u64>,
    /// Every servo angle stepped so far was exactly 0: the twin is at rest at
    /// its start pose, so moving it there changes nothing else about it.
    #[serde(default)]
    at_start: bool,
    /// The last placement from an observation, if any.
    #[serde(default)]
    placed: Option<TwinPlacement>,
    /// The estimator's covariance, from the first observation assimilated.
    #[serde(default)]
    estimator: Option<Estimator>,
}

/// An observation this far (or this many degrees of heading) from where a twin
/// was placed means the fish was moved by hand before it swam: place it again.
/// Closer, it is the tracker's noise (millimetres, a degree).
const REPLACE_BEYOND_M: f64 = 0.05;
const REPLACE_BEYOND_DEG: f64 = 10.0;

impl Lockstep {
    /// A twin of fish `id` at rest at `start`, with default options.
    pub fn new(id: FishId, params: FishParams, start: Pose) -> Result<Self, LockstepError> {
        Self::with_options(id, params, start, LockstepOptions::default())
    }

    pub fn with_options(
        id: FishId,
        params: FishParams,
        start: Pose,
        options: LockstepOptions,
    ) -> Result<Self, LockstepError> {
        let mut twin = Twin::new(params).map_err(|e| LockstepError::Params(e.to_string()))?;
        twin.set_pose(start.x_m, start.y_m, start.heading_deg);
        Ok(Self {
            id,
            options: LockstepOptions {
                emit_every: options.emit_every.max(1),
                ..options
            },
            twin,
            next_tick: None,
            origin_tick: None,
            samples: 0,
            filled: 0,
            recent_servo_deg: [None, None],
            period_s: 1.0 / f64::from(crate::gait::SERVO_RATE_HZ),
            gait: None,
            gait_tick: None,
            at_start: true,
            placed: None,
            estimator: None,
        })
    }

    pub fn id(&self) -> FishId {
        self.id
    }

    pub fn twin(&self) -> &Twin {
        &self.twin
    }

    /// The tick expected next, once a sample arrived.
    pub fn next_tick(&self) -> Option<u64> {
        self.next_tick
    }

    /// The first tick this lineage stepped (a replay starts at the batch holding it).
    pub fn origin_tick(&self) -> Option<u64> {
        self.origin_tick
    }

    /// Samples stepped so far, and how many of them the gap filler made up.
    pub fn samples(&self) -> (u64, u64) {
        (self.samples, self.filled)
    }

    /// The gait the filler would use now.
    pub fn gait(&self) -> Option<Gait> {
        self.gait
    }

    /// Take the fish's acked gait from a telemetry report. Only a report at or
    /// after the latest one seen (by tick) counts, so a late duplicate is
    /// harmless. Telemetry of another fish is ignored.
    pub fn on_telemetry(&mut self, t: &Telemetry) {
        if t.fish != self.id {
            return;
        }
        if let Some(g) = t.acked_gait {
            if self.gait_tick.is_none_or(|k| t.tick >= k) || self.gait.is_none() {
                self.gait = Some(g);
                self.gait_tick = Some(t.tick);
            }
        }
    }

    /// The tracker saw the fish. If the twin has not moved from its start pose
    /// yet (every servo angle so far 0, so it is exactly at rest there), put it
    /// where the fish is: the first time, and again if the fish was moved (an
    /// observation `REPLACE_BEYOND_M` or `REPLACE_BEYOND_DEG` from the last
    /// placement). Returns the placement made, for the record: a replay must
    /// apply it ([`Lockstep::apply_placement`]) rather than re-derive it, since
    /// another subscriber may see observations and servo batches interleaved
    /// differently.
    pub fn on_observed(&mut self, o: &ObservedPose) -> Option<TwinPlacement> {
        let finite = o.x_m.is_finite() && o.y_m.is_finite() && o.heading_deg.is_finite();
        if o.fish != self.id || !self.options.start_from_observed || !self.at_start || !finite {
            return None;
        }
        if let Some(p) = &self.placed {
            let q = &p.observed;
            let moved = (o.x_m - q.x_m).hypot(o.y_m - q.y_m) > REPLACE_BEYOND_M;
            let turned = (o.heading_deg - q.heading_deg + 540.0).rem_euclid(360.0) - 180.0;
            if !moved && turned.abs() <= REPLACE_BEYOND_DEG {
                return None;
            }
        }
        let placement = TwinPlacement {
            fish: self.id,
            before_tick: self.next_tick,
            observed: o.clone(),
        };
        self.apply_placement(&placement);
        Some(placement)
    }

    /// Apply a recorded placement (a replay): move the twin to its pose, as the
    /// service did before stepping `before_tick`. Refused for another fish or a
    /// non-finite pose.
    pub fn apply_placement(&mut self, p: &TwinPlacement) -> bool {
        let o = &p.observed;
        if p.fish != self.id
            || !(o.x_m.is_finite() && o.y_m.is_finite() && o.heading_deg.is_finite())
        {
            return false;
        }
        self.twin.set_pose(o.x_m, o.y_m, o.heading_deg);
        self.placed = Some(p.clone());
        true
    }

    /// Replay: apply, from the front of `placements` (the service's, recorded in
    /// order), those it made before stepping `batch`: taken before any sample,
    /// or before a tick the batch steps. Call before [`Lockstep::on_servo`].
    pub fn apply_placements_before(
        &mut self,
        placements: &mut std::collections::VecDeque<TwinPlacement>,
        batch: &ServoBatch,
    ) {
        for p in take_before(placements, batch, |p| p.before_tick) {
            self.apply_placement(&p);
        }
    }

    /// Correct the twin by an observation: `innovation` is observed minus twin
    /// at the observation's time `t_s` (x, y in m, heading in deg). Only once
    /// the fish swims (before, observations place the twin) and with the
    /// estimator on. Returns the record a replay applies
    /// ([`Lockstep::apply_assimilation`]).
    pub fn assimilate(&mut self, innovation: [f64; 3], t_s: f64) -> Option<TwinAssimilation> {
        let options = self.options.estimator?;
        if self.at_start || !innovation.iter().all(|v| v.is_finite()) {
            return None;
        }
        let before_tick = self.next_tick;
        let seq = self.observations_taken();
        let est = self
            .estimator
            .get_or_insert_with(|| Estimator::new(options));
        let (accepted, chi2) = match est.update(&mut self.twin, innovation) {
            Update::Accepted { chi2, .. } => (true, chi2),
            Update::Rejected { chi2 } => (false, chi2),
        };
        Some(TwinAssimilation {
            fish: self.id,
            seq,
            before_tick,
            t_s,
            innovation,
            accepted,
            chi2,
        })
    }

    /// Observations the estimator has taken so far (accepted or gated).
    pub fn observations_taken(&self) -> u64 {
        self.estimator
            .as_ref()
            .map_or(0, |e| e.accepted + e.rejected)
    }

    /// Apply a recorded assimilation (a replay). Refused for another fish, and
    /// skipped if the twin has it already (a replay seeded from a checkpoint
    /// saved after it).
    pub fn apply_assimilation(&mut self, a: &TwinAssimilation) -> bool {
        a.fish == self.id
            && a.seq >= self.observations_taken()
            && self.assimilate(a.innovation, a.t_s).is_some()
    }

    /// Replay: apply, from the front of `recorded`, the assimilations the
    /// service made before stepping `batch` (as
    /// [`Lockstep::apply_placements_before`] does for placements).
    pub fn apply_assimilations_before(
        &mut self,
        recorded: &mut std::collections::VecDeque<TwinAssimilation>,
        batch: &ServoBatch,
    ) {
        for a in take_before(recorded, batch, |a| a.before_tick) {
            self.apply_assimilation(&a);
        }
    }

    /// Turn the estimator on or off (a resumed twin takes the service's
    /// setting, as it takes its walls).
    pub fn set_estimator(&mut self, options: Option<EstimatorOptions>) {
        self.options.estimator = options;
        if options.is_none() {
            self.estimator = None;
        }
    }

    /// Whether the twin is still at rest at its start pose (every servo
    /// angle so far 0): only then may an observation place it.
    pub fn at_start(&self) -> bool {
        self.at_start
    }

    /// The last placement from an observation, if any.
    pub fn placed(&self) -> Option<&TwinPlacement> {
        self.placed.as_ref()
    }

    /// Turn placement from observations on or off (a resumed twin keeps the
    /// option of its checkpoint unless the service says otherwise).
    pub fn set_start_from_observed(&mut self, on: bool) {
        self.options.start_from_observed = on;
    }

    /// The walls the twin is held in (a resumed twin takes the service's tank:
    /// the tank is configuration, not state).
    pub fn set_walls(&mut self, walls: Option<Walls>) {
        self.options.walls = walls;
    }

    pub fn options(&self) -> &LockstepOptions {
        &self.options
    }

    /// Step the twin by a batch of servo samples, first filling any gap before it.
    /// Returns the confirmed snapshots emitted by the batch's samples.
    ///
    /// Gap: the ticks between the tick expected next and the batch's first tick
    /// (compared on the 16 bits the radio carries, so a bridge that lost count
    /// after a Hello still gives the right gap). The filler runs the last acked
    /// gait from telemetry, phase-locked onto the last two samples stepped (if
    /// they fit the gait's waveform within 1 deg; otherwise it cross-fades from
    /// the last sample into the gait, as the fish does on a new command). When the
    /// gap is longer than the failsafe time, it also tries "the fish's failsafe
    /// fired": the gait for `failsafe_s`, then a ramp to straight; it keeps the
    /// candidate whose continuation is closer to the batch's samples.
    pub fn on_servo(&mut self, batch: &ServoBatch) -> Result<Vec<TwinSnapshot>, LockstepError> {
        if batch.fish != self.id {
            return Err(LockstepError::WrongFish {
                expected: self.id,
                got: batch.fish,
            });
        }
        if !(batch.period_s > 0.0 && batch.period_s <= 1.0) {
            return Err(LockstepError::Period {
                fish: self.id,
                value: batch.period_s,
            });
        }
        if let Some((index, &value)) = batch
            .servo_deg
            .iter()
            .enumerate()
            .find(|(_, v)| !(-180.0..=180.0).contains(*v))
        {
            return Err(LockstepError::Angle {
                fish: self.id,
                index,
                value,
            });
        }
        self.period_s = batch.period_s;
        let mut skip = 0usize;
        let mut gap = 0u64;
        if let Some(expected) = self.next_tick {
            let ahead = u64::from((batch.first_tick as u16).wrapping_sub(expected as u16));
            if batch.first_tick >= expected && batch.first_tick - expected < 1 << 15 {
                gap = batch.first_tick - expected;
            } else if batch.first_tick < expected
                && expected - batch.first_tick <= self.options.stale_window_ticks
            {
                skip = (expected - batch.first_tick) as usize;
            } else if ahead < 1 << 15 {
                gap = ahead;
            }
            // Otherwise: a restarted count (reboot); continue from it, unfilled.
        }
        if skip >= batch.servo_deg.len() {
            return Ok(Vec::new());
        }
        if gap > 0 {
            self.fill_gap(gap, &batch.servo_deg[skip..]);
        }
        let first_tick = batch.first_tick + skip as u64;
        if self.origin_tick.is_none() {
            self.origin_tick = Some(first_tick);
        }
        let mut out = Vec::new();
        for (i, &s) in batch.servo_deg[skip..].iter().enumerate() {
            self.step(s);
            let tick = first_tick + i as u64;
            self.next_tick = Some(tick + 1);
            if self.samples % self.options.emit_every == 0 {
                out.push(self.snapshot(tick, TwinSource::Confirmed));
            }
        }
        Ok(out)
    }

    fn step(&mut self, servo_deg: f64) {
        if servo_deg != 0.0 {
            self.at_start = false;
        }
        self.twin.step(servo_deg, self.period_s);
        if let Some(walls) = &self.options.walls {
            walls.resolve(&mut self.twin);
        }
        if let Some(e) = self.estimator.as_mut() {
            e.propagate(&self.twin, self.period_s);
        }
        self.samples += 1;
        self.recent_servo_deg = [self.recent_servo_deg[1], Some(servo_deg)];
    }

    /// Fill `gap` ticks with the gait generator; `next` are the real samples
    /// after the gap (they pick between "swimming on" and "failsafe").
    fn fill_gap(&mut self, gap: u64, next: &[f64]) {
        let n = gap.min(self.options.max_fill_ticks);
        let failsafe_ticks = (self.options.failsafe_s / self.period_s).round() as u64;
        let mut filler = self.filler(false);
        if n >= failsafe_ticks && !next.is_empty() {
            let mut on = filler.clone();
            let mut fs = self.filler(true);
            for _ in 0..n {
                on.next();
                fs.next();
            }
            // Distance of each candidate's continuation from the real samples.
            let (mut d_on, mut d_fs) = (0.0, 0.0);
            for &real in next {
                d_on += (on.next() - real).abs();
                d_fs += (fs.next() - real).abs();
            }
            if d_fs < d_on {
                filler = self.filler(true);
            }
        }
        for _ in 0..n {
            let s = filler.next();
            self.step(s);
            self.filled += 1;
        }
        if let Some(t) = self.next_tick.as_mut() {
            *t += gap;
        }
    }

    /// The gap filler from the current state: the last acked gait (straight if
    /// none is known), phase-locked to the last samples, optionally with the
    /// fish's failsafe.
    fn filler(&self, failsafe: bool) -> Filler {
        let body = self.twin.params().active_body;
        let gait = self.gait.unwrap_or(Gait::Stop);
        let fresh = || {
            let mut g = GaitGenerator::with_period(body, self.period_s);
            g.set_with_blend(gait, 0.0);
            g
        };
        let mut generator = None;
        if let [Some(prev), Some(last)] = self.recent_servo_deg {
            if matches!(gait, Gait::Swim { .. } | Gait::Turn { .. }) {
                // The fish's phase is unknown: find the tick of the gait's own
                // waveform that matches the last two samples best (first best
                // wins, so the choice is deterministic).
                let mut g = fresh();
                let mut before = g.next_servo_deg();
                let mut best: Option<(u64, f64)> = None;
                for k in 1..=PHASE_SEARCH_TICKS {
                    let now = g.next_servo_deg();
                    let err = (now - last).abs() + (before - prev).abs();
                    if best.is_none_or(|(_, e)| err < e) {
                        best = Some((k, err));
                    }
                    before = now;
                }
                if let Some((k, _)) = best.filter(|&(_, e)| e <= PHASE_MATCH_DEG) {
                    let mut g = fresh();
                    for _ in 0..=k {
                        g.next_servo_deg();
                    }
                    generator = Some(g);
                }
            }
        }
        let generator = generator.unwrap_or_else(|| {
            // No phase to lock onto: cross-fade from where the servo is, as the
            // fish does on a new command.
            let mut g = GaitGenerator::with_period(body, self.period_s);
            let last = self.recent_servo_deg[1].unwrap_or(0.0);
            g.set_with_blend(Gait::Servo { servo_deg: last }, 0.0);
            g.set_with_blend(gait, DEFAULT_BLEND_S);
            g
        });
        Filler {
            generator,
            emitted: 0,
            failsafe_at: failsafe.then(|| (self.options.failsafe_s / self.period_s).round() as u64),
            failsafe_ramp_s: self.options.failsafe_ramp_s,
        }
    }

    /// The current state as a snapshot.
    pub fn snapshot(&self, tick: u64, source: TwinSource) -> TwinSnapshot {
        let mut s = snapshot(self.id, &self.twin, tick, source);
        s.estimate = self.estimator.as_ref().map(|e| {
            let [sd_x_m, sd_y_m, sd_heading_deg] = e.sd();
            TwinEstimate {
                accepted: e.accepted,
                rejected: e.rejected,
                sd_x_m,
                sd_y_m,
                sd_heading_deg,
            }
        });
        s
    }

    /// The last confirmed state (the tick of the last sample stepped).
    pub fn latest(&self) -> TwinSnapshot {
        let tick = self.next_tick.map_or(0, |t| t.saturating_sub(1));
        self.snapshot(tick, TwinSource::Confirmed)
    }

    /// A forward projection `elapsed_s` past the last sample, from a clone (the
    /// confirmed lineage is untouched). For repeated projections use
    /// [`Lockstep::predictor`], which advances incrementally.
    pub fn predict(&self, elapsed_s: f64) -> TwinSnapshot {
        let mut p = self.predictor();
        p.advance_to(elapsed_s)
    }

    /// A predictor starting from the current state. Before the failsafe time it
    /// runs the last gait; after it, the fish's failsafe (a link silent for that
    /// long is usually silent both ways, and then the fish stops its tail).
    pub fn predictor(&self) -> Predictor {
        Predictor {
            filler: self.filler(true),
            lockstep: self.clone(),
            elapsed_ticks: 0,
            reached: Vec::new(),
        }
    }

    /// The fish as its twin knows it, to fly a new mission from: a clone of
    /// the twin at the last confirmed sample, and a gait generator running the
    /// fish's acked gait in the phase of its last samples (so a new gait
    /// cross-fades from where the tail is, as the fish's own generator does).
    pub fn flight_start(&self) -> (Twin, GaitGenerator) {
        (self.twin.clone(), self.filler(false).generator)
    }

    /// Serialise (see [`Checkpoint`]).
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            format: CHECKPOINT_FORMAT,
            lockstep: self.clone(),
        }
    }

    /// JSON of [`Lockstep::checkpoint`].
    pub fn checkpoint_json(&self) -> Vec<u8> {
        // Serialising plain data with finite-or-not floats cannot fail in
        // serde_json except for non-string map keys, which this has none of.
        serde_json::to_vec(&self.checkpoint()).unwrap_or_default()
    }

    /// The lockstep a checkpoint holds; it steps bit for bit like the original.
    pub fn restore(checkpoint: Checkpoint) -> Result<Self, LockstepError> {
        if checkpoint.format != CHECKPOINT_FORMAT {
            return Err(LockstepError::CheckpointFormat {
                found: checkpoint.format,
            });
        }
        Ok(checkpoint.lockstep)
    }

    /// [`Lockstep::restore`] from JSON.
    pub fn restore_json(json: &[u8]) -> Result<Self, LockstepError> {
        let c: Checkpoint =
            serde_json::from_slice(json).map_err(|e| LockstepError::Checkpoint(e.to_string()))?;
        Self::restore(c)
    }
}

/// The recorded inputs at the front of `queue` that the service applied
/// before stepping `batch`: taken before any sample (no tick), or before a
/// tick the batch steps. Removed from the queue, in order.
fn take_before<T>(
    queue: &mut std::collections::VecDeque<T>,
    batch: &ServoBatch,
    before_tick: impl Fn(&T) -> Option<u64>,
) -> Vec<T> {
    let end = batch.first_tick + batch.servo_deg.len() as u64;
    let n = queue
        .iter()
        .take_while(|x| before_tick(x).is_none_or(|t| t < end))
        .count();
    queue.drain(..n).collect()
}

/// Ticks of a gait's waveform searched for the phase of the last samples (10 s:
/// a full cycle of any gait at 0.1 Hz and above).
const PHASE_SEARCH_TICKS: u64 = 500;
/// Sum of the two samples' errors under which the phase counts as found.
const PHASE_MATCH_DEG: f64 = 1.0;

/// The gap filler's waveform: a gait generator, optionally with the failsafe.
#[derive(Debug, Clone)]
struct Filler {
    generator: GaitGenerator,
    emitted: u64,
    failsafe_at: Option<u64>,
    failsafe_ramp_s: f64,
}

impl Filler {
    fn next(&mut self) -> f64 {
        if self.failsafe_at == Some(self.emitted) {
            self.generator
                .set_with_blend(Gait::Stop, self.failsafe_ramp_s);
        }
        self.emitted += 1;
        self.generator.next_servo_deg()
    }
}

/// Projects a [`Lockstep`] forward while its samples are missing.
#[derive(Debug, Clone)]
pub struct Predictor {
    lockstep: Lockstep,
    filler: Filler,
    elapsed_ticks: u64,
    /// The states at the last two ticks reached (ticks after the last
    /// confirmed sample), for [`Predictor::state_at`] to interpolate between.
    reached: Vec<(u64, TwinSnapshot)>,
}

impl Predictor {
    /// The state `elapsed_s` after the last confirmed sample, between servo
    /// ticks too: interpolated between the two ticks around it (position,
    /// heading, speeds and midline; the tail's angles from the nearer one).
    /// Never backwards: a moment before the latest tick reached is answered
    /// with that tick's state.
    pub fn state_at(&mut self, elapsed_s: f64) -> TwinSnapshot {
        let period = self.lockstep.period_s;
        let max = self.lockstep.options.max_fill_ticks;
        let ticks = if elapsed_s.is_finite() && elapsed_s > 0.0 {
            (elapsed_s / period).min(max as f64)
        } else {
            0.0
        };
        let before = ticks.floor() as u64;
        let f = ticks - before as f64;
        let a = self.reach(before);
        if f <= 0.0 || before >= max {
            return a;
        }
        let b = self.reach(before + 1);
        interpolate(&a, &b, f)
    }

    /// The state `k` ticks after the last confirmed sample (or the latest
    /// reached, if that is later).
    fn reach(&mut self, k: u64) -> TwinSnapshot {
        if let Some((_, s)) = self.reached.iter().find(|(t, _)| *t == k) {
            return s.clone();
        }
        let s = self.advance_ticks(k);
        self.reached.push((self.elapsed_ticks, s.clone()));
        if self.reached.len() > 2 {
            self.reached.remove(0);
        }
        s
    }

    fn advance_ticks(&mut self, target: u64) -> TwinSnapshot {
        while self.elapsed_ticks < target {
            let s = self.filler.next();
            self.lockstep.step(s);
            self.elapsed_ticks += 1;
        }
        let tick = self.lockstep.next_tick.map_or(0, |t| t.saturating_sub(1)) + self.elapsed_ticks;
        self.lockstep.snapshot(tick, TwinSource::Predicted)
    }

    /// Advance to `elapsed_s` after the last confirmed sample (never backwards) and
    /// return the predicted state.
    pub fn advance_to(&mut self, elapsed_s: f64) -> TwinSnapshot {
        let period = self.lockstep.period_s;
        let target = if elapsed_s.is_finite() && elapsed_s > 0.0 {
            ((elapsed_s / period).floor() as u64).min(self.lockstep.options.max_fill_ticks)
        } else {
            0
        };
        self.advance_ticks(target)
    }

    /// The projected lockstep (to fly a mission from where the fish is now).
    pub fn lockstep(&self) -> &Lockstep {
        &self.lockstep
    }

    /// Seconds of fish time projected so far.
    pub fn elapsed_s(&self) -> f64 {
        self.elapsed_ticks as f64 * self.lockstep.period_s
    }
}

/// `f` of the way from `a` to `b` (two states one tick apart).
fn interpolate(a: &TwinSnapshot, b: &TwinSnapshot, f: f64) -> TwinSnapshot {
    let mix = |x: f64, y: f64| x + f * (y - x);
    let near = if f < 0.5 { a } else { b };
    let mut s = near.clone();
    s.t_s = mix(a.t_s, b.t_s);
    s.x_m = mix(a.x_m, b.x_m);
    s.y_m = mix(a.y_m, b.y_m);
    s.heading_deg = wrap_deg(a.heading_deg + f * wrap_deg(b.heading_deg - a.heading_deg));
    s.speed_m_s = mix(a.speed_m_s, b.speed_m_s);
    s.speed_bl_s = mix(a.speed_bl_s, b.speed_bl_s);
    s.yaw_rate_deg_s = mix(a.yaw_rate_deg_s, b.yaw_rate_deg_s);
    if a.midline_m.len() == b.midline_m.len() {
        s.midline_m = a
            .midline_m
            .iter()
            .zip(&b.midline_m)
            .map(|(p, q)| [mix(p[0], q[0]), mix(p[1], q[1])])
            .collect();
    }
    s
}

/// A twin's state as the contract's [`TwinSnapshot`].
pub fn snapshot(id: FishId, twin: &Twin, tick: u64, source: TwinSource) -> TwinSnapshot {
    let s = twin.state();
    TwinSnapshot {
        fish: id,
        t_s: s.t_s,
        tick,
        x_m: s.x_m,
        y_m: s.y_m,
        heading_deg: s.heading_deg,
        speed_m_s: s.speed_m_s,
        speed_bl_s: s.speed_bl_s,
        yaw_rate_deg_s: s.yaw_rate_deg_s,
        servo_deg: s.servo_cmd_deg,
        phi_deg: s.phi_deg,
        theta_deg: s.theta_deg,
        midline_m: s.midline_m.clone(),
        strouhal: s.strouhal,
        reynolds: s.reynolds,
        froude_efficiency: s.froude_efficiency,
        tail_amplitude_pp_m: s.tail_amplitude_pp_m,
        source,
        estimate: None,
        moment: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_proto::wire::GaitKind;

    fn id() -> FishId {
        FishId::new(1).unwrap()
    }

    fn swim() -> Gait {
        Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        }
    }

    /// A fish's stream: `n` batches of 5 from a generator running `gait`.
    fn stream(gait: Gait, n: usize) -> Vec<ServoBatch> {
        let mut g = GaitGenerator::new(crate::ActiveBodyParams::default());
        g.set(gait);
        (0..n)
            .map(|b| ServoBatch {
                fish: id(),
                first_tick: b as u64 * 5,
                period_s: 0.02,
                servo_deg: (0..5).map(|_| g.next_servo_deg()).collect(),
                gap_ticks: 0,
            })
            .collect()
    }

    fn telemetry(tick: u64, gait: Gait) -> Telemetry {
        Telemetry {
            fish: id(),
            received_s: 0.0,
            tick,
            gait: GaitKind::of(&gait),
            acked_gait: Some(gait),
            failsafe: false,
            battery_v: 8.0,
            fish_crc_errors: 0,
            fish_mac_rejects: 0,
            fish_replay_rejects: 0,
            servo_deg: vec![],
        }
    }

    fn run(l: &mut Lockstep, batches: &[ServoBatch]) -> Vec<TwinSnapshot> {
        let mut out = Vec::new();
        for b in batches {
            l.on_telemetry(&telemetry(b.first_tick, swim()));
            out.extend(l.on_servo(b).unwrap());
        }
        out
    }

    #[test]
    fn emits_every_second_sample_and_replays_bit_for_bit() {
        let batches = stream(swim(), 50);
        let mut a = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        let out = run(&mut a, &batches);
        assert_eq!(out.len(), 125);
        assert!(out[124].x_m > 0.35, "it swam: {}", out[124].x_m);
        let mut b = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        assert_eq!(run(&mut b, &batches), out);
    }

    fn seen(x_m: f64, y_m: f64, heading_deg: f64) -> ObservedPose {
        ObservedPose {
            fish: id(),
            t_s: 0.0,
            x_m,
            y_m,
            heading_deg,
            source: "camera".into(),
            quality: None,
        }
    }

    #[test]
    fn a_twin_at_rest_is_placed_where_the_fish_is_seen() {
        let idle = stream(Gait::Stop, 10);
        let batches = stream(swim(), 50);
        // Placed before any sample, or after idle batches: the same states.
        let mut a = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        let p = a.on_observed(&seen(1.2, 0.4, 90.0)).expect("placed");
        assert_eq!(p.before_tick, None);
        assert_eq!(a.latest().x_m, 1.2);
        // Tracker noise does not move it again; a fish moved by hand does.
        assert!(a.on_observed(&seen(1.203, 0.401, 91.0)).is_none());
        let mut b = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        let rest = run(&mut b, &idle);
        assert!(rest.iter().all(|s| s.x_m == 0.3 && s.y_m == 0.5));
        assert!(b.on_observed(&seen(0.9, 0.7, 0.0)).is_some());
        let moved = b.on_observed(&seen(1.2, 0.4, 90.0)).expect("moved by hand");
        assert_eq!(moved.before_tick, Some(50));
        let mut a_out = run(&mut a, &idle);
        a_out.extend(run(&mut a, &batches[10..]));
        let b_out = run(&mut b, &batches[10..]);
        assert_eq!(&a_out[a_out.len() - b_out.len()..], &b_out[..]);
        assert!(
            b_out.last().unwrap().y_m > 0.45,
            "it swam from there, heading 90"
        );
        // A replay applying the recorded placement gets the same states.
        let mut r = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        run(&mut r, &idle);
        assert!(r.apply_placement(&moved));
        assert_eq!(run(&mut r, &batches[10..]), b_out);
        // A twin that has swum stays where its model put it.
        let mut c = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        run(&mut c, &batches[..10]);
        assert!(c.on_observed(&seen(1.2, 0.4, 90.0)).is_none());
        // Off, another fish's pose, or a non-finite pose: never.
        let mut d = Lockstep::with_options(
            id(),
            FishParams::default(),
            Pose::default(),
            LockstepOptions {
                start_from_observed: false,
                ..LockstepOptions::default()
            },
        )
        .unwrap();
        assert!(d.on_observed(&seen(1.2, 0.4, 90.0)).is_none());
        let mut e = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        assert!(e
            .on_observed(&ObservedPose {
                fish: FishId::new(9).unwrap(),
                ..seen(1.2, 0.4, 90.0)
            })
            .is_none());
        assert!(e.on_observed(&seen(f64::NAN, 0.4, 90.0)).is_none());
        assert_eq!(e.latest().x_m, 0.3);
    }

    #[test]
    fn a_checkpoint_resumes_bit_for_bit() {
        let batches = stream(swim(), 40);
        let mut a = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        run(&mut a, &batches[..20]);
        let json = a.checkpoint_json();
        let mut b = Lockstep::restore_json(&json).unwrap();
        assert_eq!(b, a);
        assert_eq!(run(&mut b, &batches[20..]), run(&mut a, &batches[20..]));
    }

    #[test]
    fn a_gap_is_filled_in_phase_and_lands_near_the_unbroken_run() {
        let batches = stream(swim(), 60);
        let mut full = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        let all = run(&mut full, &batches);
        let mut gappy = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        // lose batches 30..36 (0.6 s)
        let mut kept: Vec<ServoBatch> = batches[..30].to_vec();
        let mut b = batches[36].clone();
        b.gap_ticks = 30;
        kept.push(b);
        kept.extend_from_slice(&batches[37..]);
        let out = run(&mut gappy, &kept);
        assert_eq!(gappy.samples(), (300, 30));
        let (a, g) = (all.last().unwrap(), out.last().unwrap());
        assert_eq!(a.tick, g.tick);
        // In phase, the filler reproduces the lost samples exactly.
        assert_eq!(a.x_m, g.x_m);
    }

    #[test]
    fn a_long_gap_in_which_the_fish_failsafed_is_filled_with_the_failsafe() {
        // The fish swims 3 s, loses the link at tick 150, and its failsafe
        // straightens the tail 1 s later; reports resume at tick 300.
        let body = crate::ActiveBodyParams::default();
        let mut g = GaitGenerator::new(body);
        g.set(swim());
        let samples: Vec<f64> = (0..400)
            .map(|k| {
                if k == 200 {
                    g.set_with_blend(Gait::Stop, 0.5);
                }
                g.next_servo_deg()
            })
            .collect();
        let batch = |b: usize| ServoBatch {
            fish: id(),
            first_tick: b as u64 * 5,
            period_s: 0.02,
            servo_deg: samples[b * 5..b * 5 + 5].to_vec(),
            gap_ticks: 0,
        };
        let mut full = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        let mut gappy = full.clone();
        let all = run(&mut full, &(0..80).map(batch).collect::<Vec<_>>());
        let kept: Vec<_> = (0..30).chain(60..80).map(batch).collect();
        let out = run(&mut gappy, &kept);
        assert_eq!(gappy.samples(), (400, 150));
        assert_eq!(all.last(), out.last());
    }

    #[test]
    fn prediction_does_not_touch_the_confirmed_lineage() {
        let batches = stream(swim(), 30);
        let mut a = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        run(&mut a, &batches);
        let before = a.clone();
        let p = a.predict(0.5);
        assert_eq!(p.source, TwinSource::Predicted);
        assert!(p.t_s > a.latest().t_s + 0.49);
        assert!(p.x_m > a.latest().x_m);
        assert_eq!(a, before);
    }

    #[test]
    fn bad_input_is_refused_naming_the_value() {
        let mut a = Lockstep::new(id(), FishParams::default(), Pose::default()).unwrap();
        let mut b = stream(swim(), 1).remove(0);
        b.servo_deg[2] = f64::NAN;
        let e = a.on_servo(&b).unwrap_err().to_string();
        assert!(e.contains("servo_deg[2] = NaN"), "{e}");
        b.servo_deg[2] = 0.0;
        b.period_s = 0.0;
        assert!(a
            .on_servo(&b)
            .unwrap_err()
            .to_string()
            .contains("period_s = 0"));
        assert_eq!(a.samples(), (0, 0));
    }
}
