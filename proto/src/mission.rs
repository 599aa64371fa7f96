//! Refusing what a fish cannot do, with an error a person can act on: it names
//! the field, the value and the limit. Nothing is clamped silently.
//!
//! Both sides of the missions service's query protocol use it: the gateway
//! checks a request before it asks (a 400 without a round trip), the missions
//! service checks it again (a Zenoh client may ask directly) and answers with
//! a [`MissionError`], which the gateway turns into a problem+json.

use serde::{Deserialize, Serialize};

use crate::messages::MissionRequest;
pub use crate::Tank;

/// A mission's gaits are swims: the limit of a raw servo hold never applies.
const NO_SERVO_HOLD: f64 = f64::INFINITY;

/// A refused request: what the REST API turns into a problem+json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("{error}")]
pub struct MissionError {
    pub error: String,
    /// The offending field, when one is to blame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// The HTTP status it maps to: 400 bad value, 404 unknown fish or mission,
    /// 409 the fish's situation forbids it (the twin predicts a wall), 503 not
    /// available (the service stopping).
    pub status: u16,
    /// A mission that fits from where the fish is, to submit as it is (the
    /// fence's advice, on a 409). Boxed: an error is passed by value through
    /// every check, and most have none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instead: Option<Box<MissionRequest>>,
    /// Submit `instead` this many seconds from now, not at once: nothing
    /// fits while the fish coasts on, and the twin predicts `instead` fits
    /// then.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instead_after_s: Option<f64>,
}

impl MissionError {
    /// Say what to do instead, and when (seconds from now; None: at once).
    pub fn instead_after(mut self, mission: Option<MissionRequest>, after_s: Option<f64>) -> Self {
        self.instead = mission.map(Box::new);
        self.instead_after_s = mission.and(after_s);
        self
    }

    pub fn bad(field: &str, error: String) -> Self {
        Self {
            error,
            field: Some(field.to_string()),
            status: 400,
            instead: None,
            instead_after_s: None,
        }
    }
    pub fn not_found(field: &str, error: String) -> Self {
        Self {
            error,
            field: Some(field.to_string()),
            status: 404,
            instead: None,
            instead_after_s: None,
        }
    }
    pub fn conflict(field: &str, error: String) -> Self {
        Self {
            error,
            field: Some(field.to_string()),
            status: 409,
            instead: None,
            instead_after_s: None,
        }
    }
}

fn range(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), MissionError> {
    if v > lo && v <= hi {
        Ok(())
    } else {
        Err(MissionError::bad(
            field,
            format!("{field} = {v} is out of range: it must be above {lo} and at most {hi} {unit}"),
        ))
    }
}

/// Check a request against the hardware limits and the tank.
pub fn validate(req: &MissionRequest, tank: &Tank) -> Result<(), MissionError> {
    if let Some(gait) = req.swim_gait() {
        gait.validate(NO_SERVO_HOLD)
            .map_err(|e| MissionError::bad(e.field, e.to_string()))?;
    }
    match *req {
        MissionRequest::Swim {
            duration_s,
            distance_m,
            ..
        } => {
            if duration_s.is_some() && distance_m.is_some() {
                return Err(MissionError::bad(
                    "distance_m",
                    "give duration_s or distance_m, not both".to_string(),
                ));
            }
            if let Some(d) = duration_s {
                range("duration_s", d, 0.0, 3600.0, "s")?;
            }
            if let Some(d) = distance_m {
                range("distance_m", d, 0.0, 100.0, "m")?;
            }
            Ok(())
        }
        MissionRequest::Turn { angle_deg, .. } => range("angle_deg", angle_deg, 0.0, 360.0, "deg"),
        MissionRequest::Goto { x_m, y_m } => {
            let m = tank.margin_m;
            for (field, v, max) in [
                ("x_m", x_m, tank.length_m - m),
                ("y_m", y_m, tank.width_m - m),
            ] {
                if !(m..=max).contains(&v) {
                    return Err(MissionError::bad(
                        field,
                        format!(
                            "{field} = {v} is outside the tank: it must be within {m}..={max} m"
                        ),
                    ));
                }
            }
            Ok(())
        }
        MissionRequest::Stop | MissionRequest::Drive { .. } => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TurnDirection;

    #[test]
    fn errors_name_the_field_and_the_limit() {
        let t = Tank::default();
        let swim = |a: f64, f: f64| MissionRequest::Swim {
            frequency_hz: f,
            amplitude_deg: a,
            bias_deg: 0.0,
            duration_s: Some(5.0),
            distance_m: None,
        };
        let e = validate(&swim(120.0, 2.0), &t).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("amplitude_deg"));
        assert!(e.error.contains("120") && e.error.contains("80"), "{e}");
        let e = validate(&swim(40.0, 4.0), &t).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("frequency_hz"));
        assert!(e.error.contains("3.5"), "{e}");
        let e = validate(&MissionRequest::Goto { x_m: 2.5, y_m: 0.5 }, &t).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("x_m"));
        let e = validate(
            &MissionRequest::Turn {
                direction: TurnDirection::Left,
                angle_deg: -5.0,
            },
            &t,
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("angle_deg"));
        assert!(validate(&swim(40.0, 2.0), &t).is_ok());
        assert_eq!(e.status, 400);
    }
}
