//! The gait generator: the one implementation of the tail waveforms, run by the
//! fish firmware (the simulated fish) to command its servo at the servo frame rate,
//! and by the twin to predict what a fish does while its telemetry is missing.
//!
//! A gait is described in the active-body bending angle Phi (the paper's
//! "flapping amplitude"), mapped through eq. (4) to the servo angle:
//! - swim: Phi(t) = A sin(2 pi f t) + bias (Section III);
//! - turn: repeated cycles of a fast *beat* (bend to the beat angle) and a slow
//!   *restore* (return to straight), as in Fig. 15;
//! - stop: straight; servo: hold a raw servo angle (tests, manual control).
//!
//! Changing gait never makes the servo jump: the old waveform keeps running and is
//! cross-faded into the new one with a smoothstep over a blend time, so position
//! and velocity stay continuous. The failsafe is "stop, with a blend".
//!
//! Outputs are quantised to [`SERVO_RESOLUTION_DEG`], the resolution of the servo
//! angle on the radio, so the firmware and the twin's prediction produce the very
//! same numbers.
//!
//! Sign convention: positive Phi bends the active body so that the tail moves to
//! the fish's left (port). A left turn beats to positive Phi.

use serde::{Deserialize, Serialize};

use crate::params::ActiveBodyParams;
use crate::reel;

/// Servo frame rate of the firmware: one commanded servo angle every 20 ms.
pub const SERVO_RATE_HZ: u32 = 50;
/// Resolution of a commanded servo angle (the radio carries tenths of a degree).
pub const SERVO_RESOLUTION_DEG: f64 = 0.1;
/// Servo steps per degree: the radio's integer servo unit is 1 / this.
pub const SERVO_STEPS_PER_DEG: f64 = 10.0;
/// Largest bend of the active body, |Phi|, the hardware allows (amplitudes tested
/// in the paper: 10-80 deg).
pub const MAX_PHI_DEG: f64 = 80.0;
/// Fastest flapping the hardware is specified for.
pub const MAX_FREQUENCY_HZ: f64 = 3.5;
/// Cross-fade time used by [`GaitGenerator::set`].
pub const DEFAULT_BLEND_S: f64 = 0.3;

/// Which way to turn, seen from above with the fish's head forward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum TurnDirection {
    Left,
    Right,
}

impl TurnDirection {
    /// Sign of Phi during the beat.
    pub fn sign(self) -> f64 {
        match self {
            TurnDirection::Left => 1.0,
            TurnDirection::Right => -1.0,
        }
    }
}

/// What the tail should do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Gait {
    /// Tail straight.
    Stop,
    /// Phi(t) = amplitude sin(2 pi frequency t) + bias. A bias steers while swimming.
    Swim {
        frequency_hz: f64,
        amplitude_deg: f64,
        #[serde(default)]
        bias_deg: f64,
    },
    /// Beat to `beat_angle_deg` in `beat_s`, restore to straight in `restore_s`, repeat.
    /// Fields left out of JSON default to [`Gait::paper_turn`]'s.
    Turn {
        direction: TurnDirection,
        #[serde(default = "paper_beat_angle_deg")]
        beat_angle_deg: f64,
        #[serde(default = "paper_beat_s")]
        beat_s: f64,
        #[serde(default = "paper_restore_s")]
        restore_s: f64,
    },
    /// Hold one servo angle.
    Servo { servo_deg: f64 },
}

// The paper's turn (Fig. 15), the default of a turn's unspecified fields.
fn paper_beat_angle_deg() -> f64 {
    // Retuned by the twin (was 60): the calibrated twin turns closest to the
    // paper's 45 deg per beat / 38 deg per cycle with the full 80 deg bend.
    80.0
}
fn paper_beat_s() -> f64 {
    0.167
}
fn paper_restore_s() -> f64 {
    0.541
}

/// A gait parameter outside what the hardware can do. Never clamped silently.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value} is out of range: it must be within {min}..={max} {unit}")]
pub struct GaitError {
    pub field: &'static str,
    pub value: f64,
    pub min: f64,
    pub max: f64,
    pub unit: &'static str,
}

fn check(
    field: &'static str,
    value: f64,
    min: f64,
    max: f64,
    unit: &'static str,
) -> Result<(), GaitError> {
    // `contains` is false for NaN, so NaN is refused too.
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(GaitError {
            field,
            value,
            min,
            max,
            unit,
        })
    }
}

impl Gait {
    /// The turn of the paper's best result (Fig. 15): 45 deg in a ~167 ms beat,
    /// ~708 ms a cycle.
    pub fn paper_turn(direction: TurnDirection) -> Gait {
        Gait::Turn {
            direction,
            beat_angle_deg: paper_beat_angle_deg(),
            beat_s: paper_beat_s(),
            restore_s: paper_restore_s(),
        }
    }

    /// Refuse anything the hardware cannot do, naming the field and the limit.
    pub fn validate(&self, body: &ActiveBodyParams) -> Result<(), GaitError> {
        match *self {
            Gait::Stop => Ok(()),
            Gait::Swim {
                frequency_hz,
                amplitude_deg,
                bias_deg,
            } => {
                check("frequency_hz", frequency_hz, 0.0, MAX_FREQUENCY_HZ, "Hz")?;
                check("amplitude_deg", amplitude_deg, 0.0, MAX_PHI_DEG, "deg")?;
                let room = MAX_PHI_DEG - amplitude_deg;
                check(
                    "bias_deg",
                    bias_deg,
                    -room,
                    room,
                    "deg (|bias| + amplitude <= 80)",
                )
            }
            Gait::Turn {
                beat_angle_deg,
                beat_s,
                restore_s,
                ..
            } => {
                check("beat_angle_deg", beat_angle_deg, 0.0, MAX_PHI_DEG, "deg")?;
                check("beat_s", beat_s, 0.04, 2.0, "s")?;
                check("restore_s", restore_s, 0.04, 5.0, "s")
            }
            Gait::Servo { servo_deg } => {
                let max = reel::servo_deg_from_phi_deg(body, MAX_PHI_DEG);
                // Round the limit to the radio's resolution so the limit itself is sendable.
                let max = (max * SERVO_STEPS_PER_DEG).floor() / SERVO_STEPS_PER_DEG;
                check("servo_deg", servo_deg, -max, max, "deg")
            }
        }
    }

    /// Phi (deg) at `t_s` seconds into this gait, or None for a raw servo hold.
    fn phi_deg_at(&self, t_s: f64) -> Option<f64> {
        match *self {
            Gait::Stop => Some(0.0),
            Gait::Swim {
                frequency_hz,
                amplitude_deg,
                bias_deg,
            } => {
                Some(amplitude_deg * (std::f64::consts::TAU * frequency_hz * t_s).sin() + bias_deg)
            }
            Gait::Turn {
                direction,
                beat_angle_deg,
                beat_s,
                restore_s,
            } => {
                let cycle = beat_s + restore_s;
                let c = t_s.rem_euclid(cycle);
                let bend = if c < beat_s {
                    half_cosine(c / beat_s)
                } else {
                    1.0 - half_cosine((c - beat_s) / restore_s)
                };
                Some(direction.sign() * beat_angle_deg * bend)
            }
            Gait::Servo { .. } => None,
        }
    }

    fn servo_deg_at(&self, body: &ActiveBodyParams, t_s: f64) -> f64 {
        match (self, self.phi_deg_at(t_s)) {
            (Gait::Servo { servo_deg }, _) => *servo_deg,
            (_, Some(phi)) => reel::servo_deg_from_phi_deg(body, phi),
            (_, None) => 0.0,
        }
    }
}

/// 0 -> 1 with zero slope at both ends.
fn half_cosine(x: f64) -> f64 {
    0.5 - 0.5 * (std::f64::consts::PI * x.clamp(0.0, 1.0)).cos()
}

/// A gait and the servo tick it started on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
struct Segment {
    gait: Gait,
    start_tick: u64,
}

/// Produces one quantised servo angle per servo frame. Deterministic: it counts
/// ticks, it never reads a clock. Serialisable, so a twin can carry it in its state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct GaitGenerator {
    /// Geometry for eq. (4).
    body: ActiveBodyParams,
    /// Seconds between servo frames.
    period_s: f64,
    /// Index of the next sample to produce.
    tick: u64,
    /// The gait being faded in (or running alone once the blend is over).
    current: Segment,
    /// The gait being faded out, while a blend lasts.
    previous: Option<Segment>,
    /// Length of the running blend, in ticks.
    blend_ticks: u64,
    /// Last output before quantisation, the start point if a blend is interrupted.
    last_servo_deg: f64,
}

impl GaitGenerator {
    /// A generator at rest (tail straight) at tick 0, at [`SERVO_RATE_HZ`].
    pub fn new(body: ActiveBodyParams) -> Self {
        Self::with_period(body, 1.0 / f64::from(SERVO_RATE_HZ))
    }

    pub fn with_period(body: ActiveBodyParams, period_s: f64) -> Self {
        Self {
            body,
            period_s,
            tick: 0,
            current: Segment {
                gait: Gait::Stop,
                start_tick: 0,
            },
            previous: None,
            blend_ticks: 0,
            last_servo_deg: 0.0,
        }
    }

    /// Switch gait from the next sample on, cross-fading over [`DEFAULT_BLEND_S`].
    /// The caller validates the gait first ([`Gait::validate`]).
    pub fn set(&mut self, gait: Gait) {
        self.set_with_blend(gait, DEFAULT_BLEND_S);
    }

    /// Switch gait, cross-fading over `blend_s` seconds (0 switches at once).
    pub fn set_with_blend(&mut self, gait: Gait, blend_s: f64) {
        let blend_ticks = (blend_s.max(0.0) / self.period_s).round() as u64;
        // If a blend is still running, fade out from where the output is now
        // rather than nesting blends.
        let outgoing = if self.is_blending() {
            Segment {
                gait: Gait::Servo {
                    servo_deg: self.last_servo_deg,
                },
                start_tick: self.tick,
            }
        } else {
            self.current
        };
        self.previous = Some(outgoing);
        self.current = Segment {
            gait,
            start_tick: self.tick,
        };
        self.blend_ticks = blend_ticks;
    }

    /// The servo angle (deg, quantised) for the next tick, and advance.
    pub fn next_servo_deg(&mut self) -> f64 {
        let raw = self.servo_deg_at_tick(self.tick);
        if !self.is_blending() {
            self.previous = None;
        }
        self.last_servo_deg = raw;
        self.tick += 1;
        quantize_servo_deg(raw)
    }

    fn servo_deg_at_tick(&self, tick: u64) -> f64 {
        let eval = |seg: &Segment| {
            let t_s = (tick - seg.start_tick) as f64 * self.period_s;
            seg.gait.servo_deg_at(&self.body, t_s)
        };
        let new = eval(&self.current);
        match &self.previous {
            Some(old) if self.is_blending() => {
                let x = (tick - self.current.start_tick) as f64 / self.blend_ticks as f64;
                let s = x * x * (3.0 - 2.0 * x);
                (1.0 - s) * eval(old) + s * new
            }
            _ => new,
        }
    }

    /// True while the previous gait is still being faded out.
    pub fn is_blending(&self) -> bool {
        self.previous.is_some() && self.tick - self.current.start_tick < self.blend_ticks
    }

    /// The gait being run (or faded in).
    pub fn gait(&self) -> Gait {
        self.current.gait
    }

    /// Index of the next sample.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Seconds between samples.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Active-body bend (deg) of the last sample produced.
    pub fn phi_deg(&self) -> f64 {
        reel::phi_deg_from_servo_deg(&self.body, quantize_servo_deg(self.last_servo_deg))
    }
}

/// Round a servo angle to the resolution the radio carries.
/// Written as steps / 10 (not steps * 0.1) so it gives the very same f64 as a
/// receiver that divides the integer on the radio by 10.
pub fn quantize_servo_deg(servo_deg: f64) -> f64 {
    (servo_deg * SERVO_STEPS_PER_DEG).round() / SERVO_STEPS_PER_DEG
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(g: &mut GaitGenerator, n: usize) -> Vec<f64> {
        (0..n).map(|_| g.next_servo_deg()).collect()
    }

    #[test]
    fn swim_reaches_the_eq4_servo_amplitude() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::new(body);
        g.set(Gait::Swim {
            frequency_hz: 1.0,
            amplitude_deg: 30.0,
            bias_deg: 0.0,
        });
        let s = run(&mut g, 200);
        let max = s[50..].iter().cloned().fold(f64::MIN, f64::max);
        // alpha(30 deg) = 14.99 deg; a sample lands on the crest (t = 0.25 s + k).
        assert!((max - 15.0).abs() < 0.051, "max {max}");
    }

    #[test]
    fn changing_gait_never_jumps() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::new(body);
        g.set(Gait::Swim {
            frequency_hz: 1.0,
            amplitude_deg: 80.0,
            bias_deg: 0.0,
        });
        let mut prev = 0.0;
        for i in 0..500 {
            if i == 37 {
                g.set_with_blend(Gait::Stop, 0.5);
            }
            if i == 45 {
                // interrupt the blend
                g.set(Gait::paper_turn(TurnDirection::Right));
            }
            if i == 300 {
                g.set(Gait::Servo { servo_deg: -20.0 });
            }
            let s = g.next_servo_deg();
            // The swim itself moves the servo by at most 2 pi * 1 Hz * 40 deg * 20 ms
            // = 5.0 deg a sample, the turn's 80 deg beat (40 deg of servo in a
            // 167 ms half cosine) by pi/2 * 40 * 20/167 = 7.5 deg: a switch that
            // jumped would exceed that.
            assert!((s - prev).abs() < 8.0, "jump at {i}: {prev} -> {s}");
            prev = s;
        }
        assert_eq!(prev, -20.0);
    }

    #[test]
    fn stop_blend_reaches_straight_within_the_blend() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::new(body);
        g.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 60.0,
            bias_deg: 0.0,
        });
        run(&mut g, 113);
        g.set_with_blend(Gait::Stop, 0.5);
        let s = run(&mut g, 26);
        assert_eq!(*s.last().unwrap(), 0.0);
        assert!(!g.is_blending());
    }

    #[test]
    fn turn_beats_fast_and_restores_slowly() {
        let body = ActiveBodyParams::default();
        let mut g = GaitGenerator::with_period(body, 0.001);
        g.set_with_blend(Gait::paper_turn(TurnDirection::Left), 0.0);
        let s = run(&mut g, 708);
        let peak = s.iter().cloned().fold(f64::MIN, f64::max);
        // Quantisation flattens the crest; take the middle of the flat top.
        let first = s.iter().position(|&x| x == peak).unwrap();
        let last = s.iter().rposition(|&x| x == peak).unwrap();
        let peak_at = (first + last) / 2;
        assert!((160..=174).contains(&peak_at), "peak at {peak_at} ms");
        assert!(s[peak_at] > 29.0, "left beats to positive servo angles");
        assert!(s[707].abs() < 0.05);
    }

    #[test]
    fn validation_names_the_field_and_the_limit() {
        let body = ActiveBodyParams::default();
        let e = Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 120.0,
            bias_deg: 0.0,
        }
        .validate(&body)
        .unwrap_err();
        assert_eq!(e.field, "amplitude_deg");
        assert!(e.to_string().contains("amplitude_deg = 120"), "{e}");
        assert!(e.to_string().contains("0..=80"), "{e}");
        let e = Gait::Swim {
            frequency_hz: f64::NAN,
            amplitude_deg: 10.0,
            bias_deg: 0.0,
        }
        .validate(&body)
        .unwrap_err();
        assert_eq!(e.field, "frequency_hz");
        assert!(Gait::Servo { servo_deg: 39.8 }.validate(&body).is_ok());
        assert!(Gait::Servo { servo_deg: 45.0 }.validate(&body).is_err());
    }

    #[test]
    fn same_commands_same_samples() {
        let body = ActiveBodyParams::default();
        let go = || {
            let mut g = GaitGenerator::new(body);
            g.set(Gait::Swim {
                frequency_hz: 2.5,
                amplitude_deg: 50.0,
                bias_deg: 5.0,
            });
            let mut v = run(&mut g, 77);
            g.set(Gait::paper_turn(TurnDirection::Left));
            v.extend(run(&mut g, 100));
            v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(go(), go());
    }
}
