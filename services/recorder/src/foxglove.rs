//! The `foxglove.SceneUpdate` JSON Schema, written into MCAP files for the
//! `scene` channels. Foxglove picks its 3D panel by the schema *name*; the
//! document itself follows Foxglove's published schema for JSON messages
//! (times as `{sec, nsec}`), trimmed to the structure: entity primitives are
//! objects whose fields are not spelled out here.

use serde_json::{json, Value};

/// The schema document.
pub fn scene_update_schema() -> Value {
    let time = json!({
        "type": "object",
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
        "required": ["sec", "nsec"],
    });
    let primitives = json!({"type": "array", "items": {"type": "object"}});
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": time,
                        "type": {"type": "integer", "enum": [0, 1]},
                        "id": {"type": "string"},
                    },
                },
            },
            "entities": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": time,
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": time,
                        "frame_locked": {"type": "boolean"},
                        "metadata": {
                            "type": "array",
                            "items": {
                                "type": "object",
                                "properties": {"key": {"type": "string"}, "value": {"type": "string"}},
                            },
                        },
                        "arrows": primitives,
                        "cubes": primitives,
                        "spheres": primitives,
                        "cylinders": primitives,
                        "lines": primitives,
                        "triangles": primitives,
                        "texts": primitives,
                        "models": primitives,
                    },
                },
            },
        },
    })
}
