//! JSON Schemas (draft 2020-12) of the Zenoh payloads, generated with schemars
//! from the message types themselves, so a schema cannot drift from the type it
//! describes. The recorder writes them into MCAP files (`jsonschema` schema
//! encoding), where Foxglove and `mcap` tools use them to decode the messages.
//!
//! Every type derives `schemars::JsonSchema` behind this crate's `schemas`
//! feature (the gaits too, now that they live here: their schemas were once
//! written by hand); only [`FishId`]'s is written here, for its range.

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

/// A root schema for a `cmd` payload (a [`crate::Gait`]).
pub fn gait_root() -> Schema {
    root::<crate::Gait>()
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
        let variants = g["oneOf"].as_array().unwrap();
        assert_eq!(variants.len(), 4, "{g}");
        // Internally tagged by `kind`, unknown fields refused, defaults optional.
        let swim = variants
            .iter()
            .find(|v| v["properties"]["kind"]["const"] == "swim")
            .expect("a swim variant");
        assert_eq!(swim["additionalProperties"], false, "{swim}");
        let required = swim["required"].as_array().unwrap();
        assert!(required.contains(&"frequency_hz".into()), "{swim}");
        assert!(!required.contains(&"bias_deg".into()), "{swim}");
    }
}
