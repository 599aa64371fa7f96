//! The paper's figures as functions, for `shoal model` and the validation tests.
//! Every result is a serde struct whose field names are the CLI's JSON contract.

use serde::{Deserialize, Serialize};

use crate::cycle::{self, CycleSample};
use crate::gait::{Gait, GaitGenerator, TurnDirection, SERVO_RATE_HZ};
use crate::params::{FishParams, Mode, StiffnessModel};
use crate::prbm::{self, PointLoad, SU_2009_GAMMA};
use crate::spline;
use crate::twin::Twin;

/// Load on the straight uniform cantilever of [`beam`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeamLoad {
    /// Fixed-direction force P at the tip, perpendicular to the unloaded beam; value PL^2/EI.
    TipForce,
    /// Moment M at the tip; value ML/EI.
    TipMoment,
    /// Fixed-direction uniform load q per unit length; value qL^3/EI.
    Uniform,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BeamResult {
    pub tip_x_over_l: f64,
    pub tip_y_over_l: f64,
    pub tip_angle_deg: f64,
}

/// A straight uniform cantilever (x along the unloaded beam, y along the load)
/// under a non-dimensional load, solved with the 3R PRBM (gamma of Su 2009).
pub fn beam(load: BeamLoad, value: f64, stiffness: StiffnessModel) -> BeamResult {
    let g = SU_2009_GAMMA;
    let k = prbm::spring_constants(stiffness, &g, [1.0; 3], 1.0);
    let loads: Vec<PointLoad> = match load {
        BeamLoad::TipForce => vec![PointLoad {
            link: 3,
            offset: g[3],
            force: [0.0, value],
            follower: false,
            moment: 0.0,
        }],
        BeamLoad::TipMoment => vec![PointLoad {
            link: 3,
            offset: g[3],
            force: [0.0, 0.0],
            follower: false,
            moment: value,
        }],
        BeamLoad::Uniform => {
            // q ds at the centres of 40 pieces per link (link 0 is clamped).
            let per = 40;
            let mut v = Vec::new();
            for (link, &gl) in g.iter().enumerate().skip(1) {
                let ds = gl / per as f64;
                for i in 0..per {
                    v.push(PointLoad {
                        link,
                        offset: (i as f64 + 0.5) * ds,
                        force: [0.0, value * ds],
                        follower: false,
                        moment: 0.0,
                    });
                }
            }
            v
        }
    };
    let th = prbm::solve_static(&g, 1.0, k, &loads);
    let p = prbm::forward(&g, 1.0, th);
    BeamResult {
        tip_x_over_l: p[3][0],
        tip_y_over_l: p[3][1],
        tip_angle_deg: (th[0] + th[1] + th[2]).to_degrees(),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SwimResult {
    pub speed_bl_s: f64,
    pub speed_m_s: f64,
    /// f A / U with A half the peak-to-peak excursion (the paper's convention).
    pub strouhal: f64,
    /// f A_pp / U (the wake-width convention): twice `strouhal`.
    pub strouhal_peak_to_peak: f64,
    pub reynolds: f64,
    /// Lighthill's small-amplitude elongated-body estimate (1 + U/V) / 2, with V
    /// the body wave speed measured on the twin (the paper's 0.86).
    pub froude_efficiency: f64,
    /// Thrust power / (thrust power + wake energy flux) at the trailing edge,
    /// from the large-amplitude reactive forces the twin swims with.
    pub froude_efficiency_wake: f64,
    /// Phase speed of the body wave from the tail base to the trailing edge.
    pub body_wave_speed_m_s: f64,
    pub tail_amplitude_pp_m: f64,
}

/// Steady swimming at `frequency_hz`, `amplitude_deg` (Phi), driven through the
/// gait generator at the firmware's 50 Hz for `seconds`; averages over the last
/// half (whole flapping cycles). Out-of-range gaits are run as asked (the CLI
/// validates them first).
pub fn swim(
    params: &FishParams,
    frequency_hz: f64,
    amplitude_deg: f64,
    seconds: f64,
    mode: Mode,
) -> SwimResult {
    let mut p = params.clone();
    p.model.mode = mode;
    let bl = p.body.body_length_m;
    let nu = p.fluid.kinematic_viscosity_m2_s;
    let mut twin = match Twin::new(p.clone()) {
        Ok(t) => t,
        Err(_) => return SwimResult::nan(),
    };
    let mut g = GaitGenerator::new(p.active_body);
    g.set_with_blend(
        Gait::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg: 0.0,
        },
        0.0,
    );
    let dt = 1.0 / f64::from(SERVO_RATE_HZ);
    let total = (seconds / dt).round() as usize;
    let cycles = if frequency_hz > 0.0 {
        ((seconds * frequency_hz) / 2.0).floor().max(1.0)
    } else {
        1.0
    };
    let window = if frequency_hz > 0.0 {
        ((cycles / frequency_hz) / dt).round() as usize
    } else {
        total / 2
    };
    let window = window.min(total).max(1);
    let start = total - window;
    // The midline over the window (whole cycles), for the per-cycle figures.
    let base_index = p.active_body.vertebrae as usize + 1;
    let sample = |st: &crate::TwinState| CycleSample {
        t_s: st.t_s,
        head_m: [st.x_m, st.y_m],
        base_m: st.midline_m[base_index],
        trailing_edge_m: *st.midline_m.last().unwrap(),
    };
    let mut samples: Vec<CycleSample> = Vec::with_capacity(window + 1);
    let mut s0 = twin.state().clone();
    for i in 0..total {
        if i == start {
            s0 = twin.state().clone();
            samples.push(sample(&s0));
        }
        let st = twin.step(g.next_servo_deg(), dt);
        if i >= start {
            samples.push(sample(st));
        }
    }
    let s1 = twin.state();
    let t = s1.t_s - s0.t_s;
    // Speed and wave speed over the whole window; the excursion per cycle (each
    // on its own mean path, as the live twin measures it), averaged.
    let fig = cycle::figures(&samples, cycles as u32).unwrap_or_default();
    let u = fig.speed_m_s;
    let n = cycles as usize;
    let last = samples.len().saturating_sub(1);
    let per_cycle: Vec<f64> = (0..n)
        .filter_map(|k| {
            let (a, b) = ((k * last) / n, ((k + 1) * last) / n);
            cycle::figures(&samples[a..=b], 1).map(|f| f.tail_amplitude_pp_m)
        })
        .collect();
    let pp = if per_cycle.is_empty() {
        fig.tail_amplitude_pp_m
    } else {
        per_cycle.iter().sum::<f64>() / per_cycle.len() as f64
    };
    let thrust = (s1.thrust_impulse_n_s - s0.thrust_impulse_n_s) / t;
    let wake = (s1.wake_energy_j - s0.wake_energy_j) / t;
    let useful = thrust * u;
    let st_pp = if u > 1e-6 { frequency_hz * pp / u } else { 0.0 };
    SwimResult {
        speed_bl_s: u / bl,
        speed_m_s: u,
        strouhal: 0.5 * st_pp,
        strouhal_peak_to_peak: st_pp,
        reynolds: u * bl / nu,
        froude_efficiency: cycle::elongated_body_efficiency(u, fig.body_wave_speed_m_s),
        froude_efficiency_wake: if useful > 0.0 {
            useful / (useful + wake)
        } else {
            0.0
        },
        body_wave_speed_m_s: fig.body_wave_speed_m_s,
        tail_amplitude_pp_m: pp,
    }
}

impl SwimResult {
    fn nan() -> Self {
        SwimResult {
            speed_bl_s: f64::NAN,
            speed_m_s: f64::NAN,
            strouhal: f64::NAN,
            strouhal_peak_to_peak: f64::NAN,
            reynolds: f64::NAN,
            froude_efficiency: f64::NAN,
            froude_efficiency_wake: f64::NAN,
            body_wave_speed_m_s: f64::NAN,
            tail_amplitude_pp_m: f64::NAN,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TurnResult {
    /// Heading change at the end of the first beat (paper: 45 deg).
    pub beat_heading_change_deg: f64,
    /// Length of the beat phase (paper: ~167 ms).
    pub beat_duration_s: f64,
    /// beat_heading_change_deg / beat_duration_s (paper: 269 deg/s).
    pub beat_yaw_rate_deg_s: f64,
    /// Mean heading change per whole beat + restore cycle (paper: 38 deg).
    pub cycle_heading_change_deg: f64,
    /// cycle_heading_change_deg / cycle duration (paper: 54 deg/s over 708 ms).
    pub mean_yaw_rate_deg_s: f64,
    /// Largest instantaneous yaw rate (towards the turn).
    pub peak_yaw_rate_deg_s: f64,
    /// Total heading change over all cycles.
    pub heading_change_deg: f64,
}

/// Turn from rest with [`Gait::paper_turn`] for `cycles` cycles. Angles are
/// signed counter-clockwise (a left turn is positive). The servo is sampled at
/// 1 kHz here (not 50 Hz) so the beat's end falls on a sample; the waveform is
/// the gait generator's.
pub fn turn(params: &FishParams, direction: TurnDirection, cycles: u32) -> TurnResult {
    let gait = Gait::paper_turn(direction);
    let Gait::Turn {
        beat_s, restore_s, ..
    } = gait
    else {
        unreachable!()
    };
    let mut twin = match Twin::new(params.clone()) {
        Ok(t) => t,
        Err(_) => {
            return TurnResult {
                beat_heading_change_deg: f64::NAN,
                beat_duration_s: beat_s,
                beat_yaw_rate_deg_s: f64::NAN,
                cycle_heading_change_deg: f64::NAN,
                mean_yaw_rate_deg_s: f64::NAN,
                peak_yaw_rate_deg_s: f64::NAN,
                heading_change_deg: f64::NAN,
            }
        }
    };
    let dt = 0.001;
    let mut g = GaitGenerator::with_period(params.active_body, dt);
    g.set_with_blend(gait, 0.0);
    let cycle = beat_s + restore_s;
    let beat_ticks = (beat_s / dt).round() as usize;
    let total = ((cycle * f64::from(cycles.max(1))) / dt).round() as usize;
    let mut beat_heading = 0.0;
    let mut peak = 0.0f64;
    let sign = direction.sign();
    for i in 0..total {
        let st = twin.step(g.next_servo_deg(), dt);
        if i + 1 == beat_ticks {
            beat_heading = st.heading_unwrapped_deg;
        }
        if st.yaw_rate_deg_s * sign > peak * sign {
            peak = st.yaw_rate_deg_s;
        }
    }
    let total_deg = twin.state().heading_unwrapped_deg;
    let per_cycle = total_deg / f64::from(cycles.max(1));
    TurnResult {
        beat_heading_change_deg: beat_heading,
        beat_duration_s: beat_s,
        beat_yaw_rate_deg_s: beat_heading / beat_s,
        cycle_heading_change_deg: per_cycle,
        mean_yaw_rate_deg_s: per_cycle / cycle,
        peak_yaw_rate_deg_s: peak,
        heading_change_deg: total_deg,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SweepRow {
    pub frequency_hz: f64,
    pub amplitude_deg: f64,
    pub speed_bl_s: f64,
    pub speed_m_s: f64,
}

/// Frequencies and amplitudes of Fig. 14.
pub const SWEEP_FREQUENCIES_HZ: [f64; 7] = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5];
pub const SWEEP_AMPLITUDES_DEG: [f64; 8] = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0];

/// Fig. 14: steady speed over 0.5-3.5 Hz x 10-80 deg (12 s runs in the params' mode).
pub fn sweep(params: &FishParams) -> Vec<SweepRow> {
    let mut rows = Vec::new();
    for &a in &SWEEP_AMPLITUDES_DEG {
        for &f in &SWEEP_FREQUENCIES_HZ {
            let r = swim(params, f, a, 12.0, params.model.mode);
            rows.push(SweepRow {
                frequency_hz: f,
                amplitude_deg: a,
                speed_bl_s: r.speed_bl_s,
                speed_m_s: r.speed_m_s,
            });
        }
    }
    rows
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MidlinePhase {
    /// Fraction of the flapping cycle (0 = Phi crossing zero upwards).
    pub phase: f64,
    /// Midline in the paper's frame X'O'Y' (head fixed, X' towards the tail):
    /// O', the N active-body joints, then the PRBM points P_0..P_3.
    pub points_m: Vec<[f64; 2]>,
    /// Fig. 9(b): the tail as a smooth curve instead of four rigid links, the
    /// spline through the tail base O and P_0..P_3 (`spline.rs`), 8 points a link.
    pub tail_spline_m: Vec<[f64; 2]>,
}

/// Fig. 9 / Fig. 11: midlines with the head held still (as in the paper's
/// kinematics tests), at `phases` equal fractions of a cycle after 4 cycles.
pub fn midline(
    params: &FishParams,
    frequency_hz: f64,
    amplitude_deg: f64,
    phases: u32,
) -> Vec<MidlinePhase> {
    let phases = phases.max(1);
    let mut p = params.clone();
    p.model.head_fixed = true;
    let Ok(mut twin) = Twin::new(p.clone()) else {
        return Vec::new();
    };
    if frequency_hz <= 0.0 {
        return Vec::new();
    }
    // Sample period: a whole number of samples per phase, at most 5 ms.
    let per_phase = ((1.0 / frequency_hz / f64::from(phases)) / 0.005)
        .ceil()
        .max(1.0);
    let dt = 1.0 / frequency_hz / f64::from(phases) / per_phase;
    let mut g = GaitGenerator::with_period(p.active_body, dt);
    g.set_with_blend(
        Gait::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg: 0.0,
        },
        0.0,
    );
    let per_cycle = (per_phase as usize) * phases as usize;
    for _ in 0..4 * per_cycle {
        twin.step(g.next_servo_deg(), dt);
    }
    let mut out = Vec::new();
    for k in 0..phases {
        let st = twin.state();
        let points_m: Vec<[f64; 2]> = st.midline_m[1..].iter().map(|q| [-q[0], q[1]]).collect();
        // The tail: its base O (joint N) and the four PRBM points after it.
        let tail = &points_m[points_m.len() - 5..];
        let base_dir = [tail[1][0] - tail[0][0], tail[1][1] - tail[0][1]];
        out.push(MidlinePhase {
            phase: f64::from(k) / f64::from(phases),
            tail_spline_m: spline::tail_midline(tail, base_dir, 8),
            points_m,
        });
        for _ in 0..per_phase as usize {
            twin.step(g.next_servo_deg(), dt);
        }
    }
    out
}
