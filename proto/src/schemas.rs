//! JSON Schemas (draft 2020-12) of the Zenoh payloads, generated with schemars
//! from the message types themselves, so a schema cannot drift from the type it
//! describes. The recorder writes them into MCAP files (`jsonschema` schema
//! encoding), where Foxglove and `mcap` tools use them to decode the messages.
//!
//! Most types derive `schemars::JsonSchema` behind this crate's `schemas` feature.
//! The gait types' schemas are written here by hand, field for field from
//! their serde attributes (from when the types lived in shoal-twin); a test
//! checks them against real payloads. Now that `gait.rs` is this crate's, they
//! could be derived like the rest.

use std::borrow::Cow;

use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};

use crate::ids::FishId;

impl JsonSchema for FishId {
    fn schema_name() -> Cow<'static, str> {
        "FishId".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({
            "description": "A fish's address on the radio and in Zenoh keys.",
            "type": "integer",
            "minimum": FishId::MIN,
            "maximum": FishId::MAX,
        })
    }
}

/// [`crate::TurnDirection`]: `"left"` or `"right"`.
pub fn turn_direction(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "description": "Which way to turn, seen from above with the head forward.",
        "type": "string",
        "enum": ["left", "right"],
    })
}

/// [`crate::Gait`], internally tagged by `kind`, unknown fields refused.
pub fn gait(_: &mut SchemaGenerator) -> Schema {
    let num = || json_schema!({"type": "number"});
    json_schema!({
        "description": "A gait: what the tail should do (angles in degrees, times in seconds).",
        "oneOf": [
            {
                "type": "object",
                "properties": {"kind": {"const": "stop"}},
                "required": ["kind"],
                "additionalProperties": false,
            },
            {
                "type": "object",
                "properties": {
                    "kind": {"const": "swim"},
                    "frequency_hz": num(),
                    "amplitude_deg": num(),
                    "bias_deg": num(),
                },
                "required": ["kind", "frequency_hz", "amplitude_deg"],
                "additionalProperties": false,
            },
            {
                "type": "object",
                "properties": {
                    "kind": {"const": "turn"},
                    "direction": {"type": "string", "enum": ["left", "right"]},
                    "beat_angle_deg": num(),
                    "beat_s": num(),
                    "restore_s": num(),
                },
                "required": ["kind", "direction"],
                "additionalProperties": false,
            },
            {
                "type": "object",
                "properties": {"kind": {"const": "servo"}, "servo_deg": num()},
                "required": ["kind", "servo_deg"],
                "additionalProperties": false,
            },
        ],
    })
}

/// `Option<Gait>`: a gait or `null`.
pub fn gait_or_null(generator: &mut SchemaGenerator) -> Schema {
    let g = gait(generator);
    json_schema!({"anyOf": [g, {"type": "null"}]})
}

/// A root schema for a `cmd` payload (a [`crate::Gait`]).
pub fn gait_root() -> Schema {
    let mut generator = SchemaGenerator::default();
    let mut s = gait(&mut generator);
    s.insert(
        "$schema".into(),
        "https://json-schema.org/draft/2020-12/schema".into(),
    );
    s.insert("title".into(), "Gait".into());
    s
}

/// The root schema of a type that derives `JsonSchema`.
pub fn root<T: JsonSchema>() -> Schema {
    schemars::schema_for!(T)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{Telemetry, TwinSnapshot};

    #[test]
    fn schemas_are_generated_and_name_their_fields() {
        let t = serde_json::to_value(root::<Telemetry>()).unwrap();
        assert!(t["properties"]["battery_v"].is_object(), "{t}");
        assert_eq!(t["properties"]["fish"]["$ref"], "#/$defs/FishId", "{t}");
        let s = serde_json::to_value(root::<TwinSnapshot>()).unwrap();
        assert!(s["required"]
            .as_array()
            .unwrap()
            .contains(&"heading_deg".into()));
        let t = serde_json::to_value(root::<crate::messages::SimTruth>()).unwrap();
        for field in ["fish", "t_s", "x_m", "y_m", "heading_deg", "speed_m_s"] {
            assert!(
                t["required"].as_array().unwrap().contains(&field.into()),
                "{field}: {t}"
            );
        }
        let g = serde_json::to_value(gait_root()).unwrap();
        assert_eq!(g["oneOf"].as_array().unwrap().len(), 4);
    }
}
