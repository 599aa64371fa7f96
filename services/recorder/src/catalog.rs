//! Which MCAP channel a Zenoh key goes to: its schema (generated from the
//! shoal-proto types), and its message encoding.
//!
//! - Known JSON keys (`cmd`, `servo`, `telemetry`, `link`, `twin`, `observed`,
//!   `mission`, `twin/residual`, `twin/placed`, `twin/assimilated`, `twin/params`,
//!   `cmd/outcome`, `sim/truth`,
//!   `fleet/estop`, `recorder/status`): message
//!   encoding `json`, a `jsonschema` schema named `shoal.<Type>`.
//! - `scene`: message encoding `json`, schema `foxglove.SceneUpdate` (encoding
//!   `jsonschema`), which is the name Foxglove's 3D panel looks for.
//! - `radio/rx`, `radio/tx`: the frame's bytes exactly as the bridge published
//!   them, schema-less, message encoding = the sample's Zenoh encoding
//!   (`application/octet-stream`). Raw rather than a base64-in-JSON wrapper:
//!   forensics wants the exact bytes (a frame with a bad CRC is the interesting
//!   one), replay republishes them byte for byte, and they stay a third smaller
//!   before compression. The cost: Foxglove lists these channels but cannot
//!   decode them; `shoal log`, the mcap CLI and the mcap crate read them fine.
//! - Any other key: `json` without a schema when its Zenoh encoding says JSON,
//!   raw otherwise.
//!
//! A payload on a JSON key that is not valid JSON (an e-stop with an empty
//! payload, a typo from a script) is still recorded, on a second, raw channel
//! with the same topic: never dropped, and never a broken message on a JSON
//! channel that would trip a viewer.

use std::sync::Arc;

use schemars::Schema;
use shoal_proto::messages::{
    CmdOutcome, Estop, LinkStatus, Mission, ObservedPose, ServoBatch, SimTruth, Telemetry,
    TwinAssimilation, TwinPlacement, TwinResidual, TwinSnapshot,
};
use shoal_proto::schemas;
use shoal_proto::{Keys, Topic};

use crate::status::RecorderStatus;

/// MCAP message encoding of JSON channels (the well-known name).
pub const JSON: &str = "json";
/// MCAP schema encoding of the schemas (the well-known name).
pub const JSONSCHEMA: &str = "jsonschema";
/// Encoding of raw channels whose samples carry no Zenoh encoding.
pub const OCTET_STREAM: &str = "application/octet-stream";

/// One schema as written into MCAP files.
#[derive(Debug, Clone)]
pub struct SchemaSpec {
    /// `shoal.ServoBatch`, `foxglove.SceneUpdate`, ...
    pub name: &'static str,
    /// The JSON Schema document, serialised once at start.
    pub data: Arc<Vec<u8>>,
}

/// What a key's samples are, once classified (cached per key by the writer).
#[derive(Debug, Clone)]
pub enum KeyClass {
    /// JSON with a schema.
    Json(SchemaSpec),
    /// JSON without a schema: an unknown key whose Zenoh encoding says JSON.
    JsonUntyped,
    /// Bytes: radio frames and any other non-JSON key.
    Raw,
}

/// Every schema the recorder knows, generated once.
#[derive(Debug, Clone)]
pub struct Catalog {
    keys: Keys,
    gait: SchemaSpec,
    servo: SchemaSpec,
    telemetry: SchemaSpec,
    link: SchemaSpec,
    twin: SchemaSpec,
    observed: SchemaSpec,
    mission: SchemaSpec,
    scene: SchemaSpec,
    residual: SchemaSpec,
    placement: SchemaSpec,
    assimilation: SchemaSpec,
    params: SchemaSpec,
    truth: SchemaSpec,
    outcome: SchemaSpec,
    estop: SchemaSpec,
    status: SchemaSpec,
    checkpoint: SchemaSpec,
    tracker: SchemaSpec,
    status_key: String,
    estop_key: String,
    tracker_key: String,
}

fn spec(name: &'static str, schema: &Schema) -> SchemaSpec {
    SchemaSpec {
        name,
        // A generated schema always serialises; fall back to an empty
        // (match-anything) schema rather than panic if it ever did not.
        data: Arc::new(serde_json::to_vec(schema).unwrap_or_else(|_| b"{}".to_vec())),
    }
}

impl Catalog {
    pub fn new(keys: &Keys) -> Self {
        Self {
            keys: keys.clone(),
            gait: spec("shoal.Gait", &schemas::gait_root()),
            servo: spec("shoal.ServoBatch", &schemas::root::<ServoBatch>()),
            telemetry: spec("shoal.Telemetry", &schemas::root::<Telemetry>()),
            link: spec("shoal.LinkStatus", &schemas::root::<LinkStatus>()),
            twin: spec("shoal.TwinSnapshot", &schemas::root::<TwinSnapshot>()),
            observed: spec("shoal.ObservedPose", &schemas::root::<ObservedPose>()),
            mission: spec("shoal.Mission", &schemas::root::<Mission>()),
            scene: SchemaSpec {
                name: "foxglove.SceneUpdate",
                data: Arc::new(
                    crate::foxglove::scene_update_schema()
                        .to_string()
                        .into_bytes(),
                ),
            },
            residual: spec("shoal.TwinResidual", &schemas::root::<TwinResidual>()),
            placement: spec("shoal.TwinPlacement", &schemas::root::<TwinPlacement>()),
            assimilation: spec(
                "shoal.TwinAssimilation",
                &schemas::root::<TwinAssimilation>(),
            ),
            params: spec(
                "shoal.FishParams",
                &schemas::root::<shoal_twin::FishParams>(),
            ),
            truth: spec("shoal.SimTruth", &schemas::root::<SimTruth>()),
            outcome: spec("shoal.CmdOutcome", &schemas::root::<CmdOutcome>()),
            estop: spec("shoal.Estop", &schemas::root::<Estop>()),
            status: spec("shoal.RecorderStatus", &schemas::root::<RecorderStatus>()),
            // The twin service's whole state of one fish (its lockstep, the
            // twin's parameters and state): `replay --twin` seeds from it.
            checkpoint: spec(
                "shoal.TwinCheckpoint",
                &schemas::root::<shoal_twin::lockstep::ServiceCheckpoint>(),
            ),
            tracker: spec(
                "shoal.TrackerStatus",
                &schemas::root::<shoal_proto::messages::TrackerStatus>(),
            ),
            status_key: keys.recorder_status(),
            estop_key: keys.estop(),
            tracker_key: keys.tracker_status(),
        }
    }

    /// The class of `key`, whose first sample had Zenoh encoding `encoding`.
    pub fn classify(&self, key: &str, encoding: &str) -> KeyClass {
        if let Some((_, topic)) = self.keys.parse_fish_key(key) {
            let s = match topic {
                Topic::Cmd => &self.gait,
                Topic::Servo => &self.servo,
                Topic::Telemetry => &self.telemetry,
                Topic::Link => &self.link,
                Topic::Twin => &self.twin,
                Topic::Observed => &self.observed,
                Topic::Mission => &self.mission,
                Topic::Scene => &self.scene,
                Topic::RadioRx | Topic::RadioTx => return KeyClass::Raw,
                Topic::Alive => return untyped(encoding),
            };
            return KeyClass::Json(s.clone());
        }
        if key == self.status_key {
            return KeyClass::Json(self.status.clone());
        }
        if key == self.estop_key {
            return KeyClass::Json(self.estop.clone());
        }
        if key == self.tracker_key {
            return KeyClass::Json(self.tracker.clone());
        }
        if self.is_residual(key) {
            return KeyClass::Json(self.residual.clone());
        }
        if self.keys.parse_sim_truth(key).is_some() {
            return KeyClass::Json(self.truth.clone());
        }
        if self.keys.parse_twin_placed(key).is_some() {
            return KeyClass::Json(self.placement.clone());
        }
        if self.keys.parse_twin_params(key).is_some() {
            return KeyClass::Json(self.params.clone());
        }
        if self.keys.parse_twin_assimilated(key).is_some() {
            return KeyClass::Json(self.assimilation.clone());
        }
        if self.keys.parse_cmd_outcome(key).is_some() {
            return KeyClass::Json(self.outcome.clone());
        }
        if self.keys.parse_twin_checkpoint(key).is_some() {
            return KeyClass::Json(self.checkpoint.clone());
        }
        untyped(encoding)
    }

    /// `{root}/fish/{id}/twin/residual`
    fn is_residual(&self, key: &str) -> bool {
        key.strip_suffix("/twin/residual")
            .map(|fish| self.keys.parse_fish_key(&format!("{fish}/twin")).is_some())
            .unwrap_or(false)
    }

    /// Every schema, for tests and `shoal log`.
    pub fn all(&self) -> Vec<&SchemaSpec> {
        vec![
            &self.gait,
            &self.servo,
            &self.telemetry,
            &self.link,
            &self.twin,
            &self.observed,
            &self.mission,
            &self.scene,
            &self.residual,
            &self.placement,
            &self.assimilation,
            &self.params,
            &self.truth,
            &self.outcome,
            &self.estop,
            &self.status,
            &self.checkpoint,
            &self.tracker,
        ]
    }
}

fn untyped(encoding: &str) -> KeyClass {
    if is_json_encoding(encoding) {
        KeyClass::JsonUntyped
    } else {
        KeyClass::Raw
    }
}

/// Whether a Zenoh encoding string names JSON (`application/json`, `text/json`,
/// `application/json;charset=utf-8`, ...).
pub fn is_json_encoding(encoding: &str) -> bool {
    let base = encoding.split(';').next().unwrap_or("");
    base.ends_with("/json") || base.ends_with("+json")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_go_to_the_channels_of_the_design() {
        let keys = Keys::default();
        let c = Catalog::new(&keys);
        let name = |k: &str, enc: &str| match c.classify(k, enc) {
            KeyClass::Json(s) => s.name.to_string(),
            KeyClass::JsonUntyped => "json".into(),
            KeyClass::Raw => "raw".into(),
        };
        assert_eq!(
            name("shoal/fish/3/servo", "application/json"),
            "shoal.ServoBatch"
        );
        assert_eq!(name("shoal/fish/3/cmd", "zenoh/bytes"), "shoal.Gait");
        assert_eq!(
            name("shoal/fish/3/scene", "application/json"),
            "foxglove.SceneUpdate"
        );
        assert_eq!(
            name("shoal/fish/3/radio/rx", "application/octet-stream"),
            "raw"
        );
        assert_eq!(
            name("shoal/fish/3/sim/truth", "application/json"),
            "shoal.SimTruth"
        );
        assert_eq!(
            name("shoal/fish/3/twin/residual", "application/json"),
            "shoal.TwinResidual"
        );
        assert_eq!(name("shoal/fleet/estop", ""), "shoal.Estop");
        assert_eq!(
            name("shoal/fish/2/twin/checkpoint", "application/json"),
            "shoal.TwinCheckpoint"
        );
        assert_eq!(name("shoal/recorder/status", ""), "shoal.RecorderStatus");
        assert_eq!(name("shoal/other/thing", "application/json"), "json");
        assert_eq!(name("shoal/other/thing", "text/plain"), "raw");
        assert_eq!(name("shoal/fish/0/twin/residual", "text/plain"), "raw");
    }
}
