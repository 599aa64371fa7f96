//! `foxglove.SceneUpdate` in JSON, for Foxglove's 3D panel: the twin's midline as
//! a line strip and the head as an arrow along the heading plus a small cube.
//! Field names follow Foxglove's schema (`foxglove.SceneUpdate`,
//! `SceneEntity`, `LinePrimitive`, `ArrowPrimitive`, `CubePrimitive`).

use serde::Serialize;
use shoal_proto::messages::{TwinSnapshot, TwinSource};

/// The frame the tank coordinates are in.
pub const FRAME_ID: &str = "tank";

#[derive(Debug, Clone, Serialize)]
pub struct SceneUpdate {
    pub deletions: Vec<serde_json::Value>,
    pub entities: Vec<SceneEntity>,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn from_s(t_s: f64) -> Self {
        let t = t_s.max(0.0);
        let sec = t.floor();
        Self {
            sec: sec as u32,
            nsec: ((t - sec) * 1e9).min(999_999_999.0) as u32,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    fn identity() -> Self {
        Self::planar(0.0, 0.0, 0.0)
    }

    fn planar(x: f64, y: f64, heading_deg: f64) -> Self {
        let h = heading_deg.to_radians() * 0.5;
        Self {
            position: Vector3 { x, y, z: 0.0 },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: h.sin(),
                w: h.cos(),
            },
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct LinePrimitive {
    /// 0 = LINE_STRIP.
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ArrowPrimitive {
    pub pose: Pose,
    pub shaft_length: f64,
    pub shaft_diameter: f64,
    pub head_length: f64,
    pub head_diameter: f64,
    pub color: Color,
}

#[derive(Debug, Clone, Serialize)]
pub struct CubePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

#[derive(Debug, Clone, Serialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    /// Zero: the entity stays until replaced by the next update with this id.
    pub lifetime: Time,
    pub frame_locked: bool,
    pub metadata: Vec<serde_json::Value>,
    pub arrows: Vec<ArrowPrimitive>,
    pub cubes: Vec<CubePrimitive>,
    pub spheres: Vec<serde_json::Value>,
    pub cylinders: Vec<serde_json::Value>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<serde_json::Value>,
    pub texts: Vec<serde_json::Value>,
    pub models: Vec<serde_json::Value>,
}

/// The scene of one twin state, stamped `wall_s` (UNIX seconds).
pub fn scene_update(s: &TwinSnapshot, wall_s: f64) -> SceneUpdate {
    // Confirmed states are drawn blue, predicted ones orange.
    let color = match s.source {
        TwinSource::Confirmed => Color {
            r: 0.2,
            g: 0.5,
            b: 1.0,
            a: 1.0,
        },
        TwinSource::Predicted => Color {
            r: 1.0,
            g: 0.6,
            b: 0.1,
            a: 1.0,
        },
    };
    let head = Pose::planar(s.x_m, s.y_m, s.heading_deg);
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Time::from_s(wall_s),
            frame_id: FRAME_ID.into(),
            id: format!("fish-{}", s.fish),
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: Vec::new(),
            arrows: vec![ArrowPrimitive {
                pose: head,
                shaft_length: 0.06,
                shaft_diameter: 0.006,
                head_length: 0.03,
                head_diameter: 0.016,
                color,
            }],
            cubes: vec![CubePrimitive {
                pose: head,
                size: Vector3 {
                    x: 0.02,
                    y: 0.02,
                    z: 0.02,
                },
                color,
            }],
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: vec![LinePrimitive {
                kind: 0,
                pose: Pose::identity(),
                thickness: 0.008,
                scale_invariant: false,
                points: s
                    .midline_m
                    .iter()
                    .map(|&[x, y]| Vector3 { x, y, z: 0.0 })
                    .collect(),
                color,
                colors: Vec::new(),
                indices: Vec::new(),
            }],
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }],
    }
}
