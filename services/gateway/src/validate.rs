//! Request checks done in the gateway, before anything reaches Zenoh, so that a
//! bad request gets an answer that names the field and the value even when the
//! missions service is down. The ranges are the missions service's own checks
//! (`shoal_proto::mission`): the hardware limits of shoal-twin (amplitude 0-80
//! deg, frequency 0-3.5 Hz), turns up to 360 deg, gotos inside the tank's
//! geofence; never clamped. This module adds the structural checks (kind, field
//! names and types) that give a REST client a precise answer; the kinds, their
//! fields and types are read from the OpenAPI document's `MissionRequest`, the
//! same derive of the same type the document serves.

use std::sync::OnceLock;

use serde_json::{Map, Value};
use shoal_proto::messages::MissionRequest;
use shoal_proto::FishId;
use shoal_proto::Tank;

use crate::problem::Problem;

/// What a field of a mission takes.
#[derive(Debug, Clone, PartialEq)]
enum Ty {
    Number,
    /// One of these strings (an enum such as the turn's direction).
    OneOf(Vec<String>),
    /// A shape this check does not know: left to serde's word.
    Any,
}

#[derive(Debug, Clone, PartialEq)]
struct Field {
    name: String,
    ty: Ty,
}

/// One mission kind: its fields (in the document's order) and those it needs
/// (in the type's order).
#[derive(Debug, Clone, PartialEq)]
struct Kind {
    name: String,
    fields: Vec<Field>,
    required: Vec<String>,
}

/// The mission kinds and their fields, read once from the OpenAPI document
/// the gateway serves (utoipa's derive of shoal-proto's `MissionRequest`), so
/// these checks and the document cannot drift apart from the type.
fn kinds() -> &'static [Kind] {
    static KINDS: OnceLock<Vec<Kind>> = OnceLock::new();
    KINDS.get_or_init(|| kinds_of(&crate::openapi::document()))
}

/// The kinds of the document's `MissionRequest` (`oneOf` objects tagged by
/// `kind`), with `$ref`s to string enums resolved.
fn kinds_of(doc: &Value) -> Vec<Kind> {
    let schemas = &doc["components"]["schemas"];
    let strings = |v: &Value| -> Vec<String> {
        v.as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|s| s.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    };
    let ty_of = |prop: &Value| -> Ty {
        let prop = match prop["$ref"].as_str() {
            Some(r) => &schemas[r.trim_start_matches("#/components/schemas/")],
            None => prop,
        };
        let types = match &prop["type"] {
            Value::String(t) => vec![t.clone()],
            other => strings(other),
        };
        if !prop["enum"].is_null() && types.iter().any(|t| t == "string") {
            Ty::OneOf(strings(&prop["enum"]))
        } else if types.iter().any(|t| t == "number") {
            Ty::Number
        } else {
            Ty::Any
        }
    };
    let variants = schemas["MissionRequest"]["oneOf"].as_array();
    variants
        .into_iter()
        .flatten()
        .filter_map(|v| {
            let props = v["properties"].as_object()?;
            let name = props.get("kind")?["enum"][0].as_str()?.to_string();
            let fields = props
                .iter()
                .filter(|(n, _)| *n != "kind")
                .map(|(n, p)| Field {
                    name: n.clone(),
                    ty: ty_of(p),
                })
                .collect();
            let required = strings(&v["required"])
                .into_iter()
                .filter(|n| n != "kind")
                .collect();
            Some(Kind {
                name,
                fields,
                required,
            })
        })
        .collect()
}

fn kind_names() -> String {
    kinds()
        .iter()
        .map(|k| k.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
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
            "{} must be a JSON object with a \"kind\" ({})",
            if at.is_empty() {
                "the body"
            } else {
                at.trim_end_matches('.')
            },
            kind_names()
        ))
        .field(at.trim_end_matches('.').to_string())
    })?;
    let kind_field = format!("{at}kind");
    let kind = match obj.get("kind") {
        None => {
            return Err(Problem::bad_request(format!(
                "{kind_field} is missing: it must be one of {}",
                kind_names()
            ))
            .field(kind_field))
        }
        Some(Value::String(k)) => k.as_str(),
        Some(other) => {
            return Err(Problem::bad_request(format!(
                "{kind_field} = {other} is not a mission kind: it must be one of {}",
                kind_names()
            ))
            .field(kind_field)
            .value(other.clone()))
        }
    };
    let Some(spec) = kinds().iter().find(|k| k.name == kind) else {
        return Err(Problem::bad_request(format!(
            "{kind_field} = \"{kind}\" is not a mission kind: it must be one of {}",
            kind_names()
        ))
        .field(kind_field)
        .value(kind));
    };
    for (name, value) in obj {
        if name == "kind" {
            continue;
        }
        let Some(field) = spec.fields.iter().find(|f| &f.name == name) else {
            let known: Vec<&str> = spec.fields.iter().map(|f| f.name.as_str()).collect();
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
        let want = match &field.ty {
            Ty::Number if !value.is_number() => Some("a number".to_string()),
            Ty::OneOf(names) if !value.as_str().is_some_and(|v| names.iter().any(|n| n == v)) => {
                let quoted: Vec<String> = names.iter().map(|n| format!("\"{n}\"")).collect();
                Some(format!("one of {}", quoted.join(", ")))
            }
            _ => None,
        };
        if let Some(want) = want {
            return Err(Problem::bad_request(format!(
                "{at}{name} = {value} is not valid: it must be {want}"
            ))
            .field(format!("{at}{name}"))
            .value(value.clone()));
        }
    }
    if let Some(name) = spec.required.iter().find(|n| !obj.contains_key(*n)) {
        return Err(Problem::bad_request(format!(
            "{at}{name} is missing: a {kind} mission needs it"
        ))
        .field(format!("{at}{name}")));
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
    fn the_kinds_are_the_types_as_the_document_has_them() {
        let names: Vec<&str> = kinds().iter().map(|k| k.name.as_str()).collect();
        assert_eq!(names, ["swim", "turn", "goto", "stop", "drive"]);
        let turn = &kinds()[1];
        assert_eq!(turn.required, ["direction", "angle_deg"]);
        let direction = turn.fields.iter().find(|f| f.name == "direction").unwrap();
        assert_eq!(direction.ty, Ty::OneOf(vec!["left".into(), "right".into()]));
        // Every field of every kind is one this check knows how to judge.
        for k in kinds() {
            for f in &k.fields {
                assert_ne!(f.ty, Ty::Any, "{}.{}", k.name, f.name);
            }
        }
        let swim = &kinds()[0];
        let mut fields: Vec<&str> = swim.fields.iter().map(|f| f.name.as_str()).collect();
        fields.sort();
        assert_eq!(
            fields,
            [
                "amplitude_deg",
                "bias_deg",
                "distance_m",
                "duration_s",
                "frequency_hz"
            ]
        );
        assert_eq!(swim.required, ["frequency_hz", "amplitude_deg"]);
        assert!(kinds()[3].fields.is_empty(), "a stop takes no fields");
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
        assert!(
            e.detail.contains(r#"it must be one of "left", "right""#),
            "{}",
            e.detail
        );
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
