//! Request checks done in the gateway, before anything reaches Zenoh, so that a
//! bad request gets an answer that names the field and the value even when the
//! missions service is down. The ranges are the missions service's own checks
//! (`shoal_proto::mission`): the hardware limits of shoal-twin (amplitude 0-80
//! deg, frequency 0-3.5 Hz), turns up to 360 deg, gotos inside the tank's
//! geofence; never clamped. This module adds the structural checks (kind, field
//! names and types) that give a REST client a precise answer.

use serde_json::{Map, Value};
use shoal_proto::messages::MissionRequest;
use shoal_proto::FishId;
use shoal_proto::Tank;

use crate::problem::Problem;

const KINDS: &str = "swim, turn, goto, stop, drive";

#[derive(Clone, Copy, PartialEq)]
enum Ty {
    Number,
    Direction,
}

/// The fields of each kind: (name, type, required).
fn fields(kind: &str) -> Option<&'static [(&'static str, Ty, bool)]> {
    Some(match kind {
        "swim" => &[
            ("frequency_hz", Ty::Number, true),
            ("amplitude_deg", Ty::Number, true),
            ("bias_deg", Ty::Number, false),
            ("duration_s", Ty::Number, false),
            ("distance_m", Ty::Number, false),
        ],
        "turn" => &[
            ("direction", Ty::Direction, true),
            ("angle_deg", Ty::Number, true),
        ],
        "goto" => &[("x_m", Ty::Number, true), ("y_m", Ty::Number, true)],
        "stop" => &[],
        "drive" => &[
            ("frequency_hz", Ty::Number, true),
            ("amplitude_deg", Ty::Number, true),
            ("bias_deg", Ty::Number, false),
        ],
        _ => return None,
    })
}

/// Parse a JSON body, or a 400 that says why.
pub fn json_body(body: &[u8]) -> Result<Value, Problem> {
    if body.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(Problem::bad_request(
            "the request body is empty: it must be a JSON object",
        ));
    }
    serde_json::from_slice(body)
        .map_err(|e| Problem::bad_request(format!("the request body is not valid JSON: {e}")))
}

/// A mission request object (the body of `POST /api/fish/{id}/missions`, the
/// `mission` of a fleet mission). `at` prefixes field names ("mission.").
pub fn mission(v: &Value, at: &str, tank: &Tank) -> Result<MissionRequest, Problem> {
    let obj: &Map<String, Value> = v.as_object().ok_or_else(|| {
        Problem::bad_request(format!(
            "{} must be a JSON object with a \"kind\" ({KINDS})",
            if at.is_empty() {
                "the body"
            } else {
                at.trim_end_matches('.')
            }
        ))
        .field(at.trim_end_matches('.').to_string())
    })?;
    let kind_field = format!("{at}kind");
    let kind = match obj.get("kind") {
        None => {
            return Err(Problem::bad_request(format!(
                "{kind_field} is missing: it must be one of {KINDS}"
            ))
            .field(kind_field))
        }
        Some(Value::String(k)) => k.as_str(),
        Some(other) => {
            return Err(Problem::bad_request(format!(
                "{kind_field} = {other} is not a mission kind: it must be one of {KINDS}"
            ))
            .field(kind_field)
            .value(other.clone()))
        }
    };
    let Some(spec) = fields(kind) else {
        return Err(Problem::bad_request(format!(
            "{kind_field} = \"{kind}\" is not a mission kind: it must be one of {KINDS}"
        ))
        .field(kind_field)
        .value(kind));
    };
    for (name, value) in obj {
        if name == "kind" {
            continue;
        }
        let Some((_, ty, _)) = spec.iter().find(|(n, _, _)| n == name) else {
            let known: Vec<&str> = spec.iter().map(|(n, _, _)| *n).collect();
            return Err(Problem::bad_request(format!(
                "{at}{name} is not a field of a {kind} mission{}",
                if known.is_empty() {
                    " (it takes no fields)".to_string()
                } else {
                    format!(": its fields are {}", known.join(", "))
                }
            ))
            .field(format!("{at}{name}"))
            .value(value.clone()));
        };
        let ok = match ty {
            Ty::Number => value.is_number(),
            Ty::Direction => matches!(value.as_str(), Some("left" | "right")),
        };
        if !ok {
            let want = match ty {
                Ty::Number => "a number",
                Ty::Direction => "\"left\" or \"right\"",
            };
            return Err(Problem::bad_request(format!(
                "{at}{name} = {value} is not valid: it must be {want}"
            ))
            .field(format!("{at}{name}"))
            .value(value.clone()));
        }
    }
    for (name, _, required) in spec {
        if *required && !obj.contains_key(*name) {
            return Err(Problem::bad_request(format!(
                "{at}{name} is missing: a {kind} mission needs it"
            ))
            .field(format!("{at}{name}")));
        }
    }
    let req: MissionRequest = serde_json::from_value(v.clone())
        .map_err(|e| Problem::bad_request(format!("the {kind} mission is not valid: {e}")))?;
    check_ranges(&req, at, tank)?;
    Ok(req)
}

/// The ranges are the missions service's own checks (one source of truth): the
/// hardware limits of shoal-twin, and the tank the missions service published
/// (`{root}/config/tank`) with its geofence margin.
fn check_ranges(req: &MissionRequest, at: &str, tank: &Tank) -> Result<(), Problem> {
    shoal_proto::mission::validate(req, tank).map_err(|e| {
        let problem = Problem::bad_request(format!("{at}{}", e.error));
        match e.field {
            Some(f) => problem.field(format!("{at}{f}")),
            None => problem,
        }
    })
}

/// A fish id from a path segment or a query parameter.
pub fn fish_id(s: &str, field: &str) -> Result<FishId, Problem> {
    s.parse::<FishId>().map_err(|_| {
        Problem::bad_request(format!(
            "{field} = \"{}\" is not a fish id: it must be a whole number within 1..=250",
            s.chars().take(40).collect::<String>()
        ))
        .field(field.to_string())
        .value(s.chars().take(40).collect::<String>())
    })
}

/// A mission id from a path segment: what the missions service hands out
/// (letters, digits, `-`, `_`, `.`, up to 128).
pub fn mission_id(s: &str) -> Result<&str, Problem> {
    if !s.is_empty()
        && s.len() <= 128
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
    {
        Ok(s)
    } else {
        Err(Problem::bad_request(format!(
            "mission_id = \"{}\" is not a mission id: letters, digits, '-', '_' and '.', up to 128",
            s.chars().take(40).collect::<String>()
        ))
        .field("mission_id"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn limits_name_field_and_value() {
        let e = mission(
            &json!({"kind":"swim","frequency_hz":2,"amplitude_deg":120}),
            "",
            &Tank::default(),
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("amplitude_deg"));
        assert!(
            e.detail.contains("120") && e.detail.contains("80"),
            "{}",
            e.detail
        );
        let e = mission(
            &json!({"kind":"swim","frequency_hz":5,"amplitude_deg":20}),
            "mission.",
            &Tank::default(),
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("mission.frequency_hz"));
        assert!(e.detail.contains("3.5"), "{}", e.detail);
    }

    #[test]
    fn kinds_and_shapes() {
        let e = mission(&json!({"kind":"dance"}), "", &Tank::default()).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("kind"));
        assert!(e.detail.contains("dance"));
        assert!(mission(&json!({"kind":"stop"}), "", &Tank::default()).is_ok());
        assert!(mission(
            &json!({"kind":"turn","direction":"left","angle_deg":90}),
            "",
            &Tank::default()
        )
        .is_ok());
        let e = mission(
            &json!({"kind":"turn","direction":"up","angle_deg":90}),
            "",
            &Tank::default(),
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("direction"));
        let e = mission(
            &json!({"kind":"goto","x_m":2.5,"y_m":0.5}),
            "",
            &Tank::default(),
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("x_m"));
        let e = mission(
            &json!({"kind":"swim","amplitude_deg":20}),
            "",
            &Tank::default(),
        )
        .unwrap_err();
        assert_eq!(e.field.as_deref(), Some("frequency_hz"));
        let e = mission(&json!({"kind":"stop","speed":1}), "", &Tank::default()).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("speed"));
    }
}
