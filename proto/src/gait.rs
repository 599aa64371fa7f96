//! Gaits: what a fish's tail is told to do (the `cmd` contract, the radio's
//! gait message, a mission's program), the hardware's limits, and the
//! waveform each gait defines. Every side of the link must agree on these: the
//! firmware (C, firmware/), the simulated fish, the twin and the missions. The
//! generator that turns a waveform into servo frames, with eq. (4) and the
//! blend between gaits, is the model's (shoal-twin's `gait`).
//!
//! A gait is described in the active-body bending angle Phi (the paper's
//! "flapping amplitude"), mapped through eq. (4) to the servo angle:
//! - swim: Phi(t) = A sin(2 pi f t) + bias (Section III);
//! - turn: repeated cycles of a fast *beat* (bend to the beat angle) and a slow
//!   *restore* (return to straight), as in Fig. 15;
//! - stop: straight; servo: hold a raw servo angle (tests, manual control).
//!
//! Servo angles are quantised to [`SERVO_RESOLUTION_DEG`], the resolution of
//! the servo angle on the radio.
//!
//! Sign convention: positive Phi bends the active body so that the tail moves to
//! the fish's left (port). A left turn beats to positive Phi.

use serde::{Deserialize, Serialize};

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

/// Which way to turn, seen from above with the fish's head forward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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

    /// The other way round.
    pub fn opposite(self) -> TurnDirection {
        match self {
            TurnDirection::Left => TurnDirection::Right,
            TurnDirection::Right => TurnDirection::Left,
        }
    }

    /// "left" or "right", as the JSON says it.
    pub fn word(self) -> &'static str {
        match self {
            TurnDirection::Left => "left",
            TurnDirection::Right => "right",
        }
    }
}

/// What the tail should do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Gait {
    /// Tail straight.
    Stop,
    /// Phi(t) = amplitude sin(2 pi frequency t) + bias. A bias steers while swimming.
    Swim {
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 3.5))]
        frequency_hz: f64,
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 80.0))]
        amplitude_deg: f64,
        /// |bias_deg| + amplitude_deg <= 80.
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = -80.0, maximum = 80.0))]
        bias_deg: f64,
    },
    /// Beat to `beat_angle_deg` in `beat_s`, restore to straight in `restore_s`, repeat.
    /// Fields left out of JSON default to [`Gait::paper_turn`]'s.
    Turn {
        direction: TurnDirection,
        #[serde(default = "paper_beat_angle_deg")]
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 80.0))]
        beat_angle_deg: f64,
        #[serde(default = "paper_beat_s")]
        #[cfg_attr(feature = "openapi", schema(minimum = 0.04, maximum = 2.0))]
        beat_s: f64,
        #[serde(default = "paper_restore_s")]
        #[cfg_attr(feature = "openapi", schema(minimum = 0.04, maximum = 5.0))]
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
    /// `max_servo_deg`: the servo angle that bends the body by [`MAX_PHI_DEG`]
    /// (eq. 4 of the fish's geometry: shoal-twin's `gait::max_servo_deg`),
    /// the limit of a raw servo hold.
    pub fn validate(&self, max_servo_deg: f64) -> Result<(), GaitError> {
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
                // Round the limit to the radio's resolution so the limit itself is sendable.
                let max = (max_servo_deg * SERVO_STEPS_PER_DEG).floor() / SERVO_STEPS_PER_DEG;
                check("servo_deg", servo_deg, -max, max, "deg")
            }
        }
    }

    /// Phi (deg) at `t_s` seconds into this gait, or None for a raw servo hold.
    pub fn phi_deg_at(&self, t_s: f64) -> Option<f64> {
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
}

/// 0 -> 1 with zero slope at both ends.
fn half_cosine(x: f64) -> f64 {
    0.5 - 0.5 * (std::f64::consts::PI * x.clamp(0.0, 1.0)).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field_and_the_limit() {
        // A servo that reaches 39.97 deg at Phi = 80 deg (the default fish's: 39.87).
        let max_servo = 39.97;
        let e = Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 120.0,
            bias_deg: 0.0,
        }
        .validate(max_servo)
        .unwrap_err();
        assert_eq!(e.field, "amplitude_deg");
        assert!(e.to_string().contains("amplitude_deg = 120"), "{e}");
        assert!(e.to_string().contains("0..=80"), "{e}");
        let e = Gait::Swim {
            frequency_hz: f64::NAN,
            amplitude_deg: 10.0,
            bias_deg: 0.0,
        }
        .validate(max_servo)
        .unwrap_err();
        assert_eq!(e.field, "frequency_hz");
        assert!(Gait::Servo { servo_deg: 39.9 }.validate(max_servo).is_ok());
        let e = Gait::Servo { servo_deg: 40.0 }
            .validate(max_servo)
            .unwrap_err();
        assert!(
            e.to_string().contains("39.9"),
            "the limit is rounded to a sendable value: {e}"
        );
    }

    #[test]
    fn a_turn_beats_to_its_side_and_restores_to_straight() {
        let g = Gait::paper_turn(TurnDirection::Left);
        assert_eq!(g.phi_deg_at(0.0), Some(0.0));
        assert_eq!(g.phi_deg_at(0.167), Some(80.0));
        assert!(g.phi_deg_at(0.708).unwrap().abs() < 1e-9);
        let r = Gait::paper_turn(TurnDirection::Right);
        assert_eq!(r.phi_deg_at(0.167), Some(-80.0));
        assert_eq!(Gait::Servo { servo_deg: 3.0 }.phi_deg_at(1.0), None);
    }
}
