//! Zenoh key expressions (DESIGN §2, a contract). Services build every key through
//! [`Keys`], so the layout lives in one place and a second fleet can share a Zenoh
//! network under another root.

use crate::ids::FishId;

/// The per-fish leaves under `{root}/fish/{id}/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Gait commands, missions -> bridge (JSON [`crate::Gait`]).
    Cmd,
    /// Servo angles the fish commanded, bridge -> twin ([`crate::messages::ServoBatch`]).
    Servo,
    /// Fish telemetry ([`crate::messages::Telemetry`]).
    Telemetry,
    /// Radio link state ([`crate::messages::LinkStatus`]).
    Link,
    /// Twin state.
    Twin,
    /// Observed pose from a tank tracker.
    Observed,
    /// Mission status changes.
    Mission,
    /// `foxglove.SceneUpdate` for Foxglove's 3D panel.
    Scene,
    /// Raw radio frames received from the fish (bytes).
    RadioRx,
    /// Raw radio frames sent to the fish (bytes).
    RadioTx,
    /// Liveliness token, held while a bridge hears the fish.
    Alive,
}

impl Topic {
    pub const ALL: [Topic; 11] = [
        Topic::Cmd,
        Topic::Servo,
        Topic::Telemetry,
        Topic::Link,
        Topic::Twin,
        Topic::Observed,
        Topic::Mission,
        Topic::Scene,
        Topic::RadioRx,
        Topic::RadioTx,
        Topic::Alive,
    ];

    /// The key suffix after `{root}/fish/{id}/`.
    pub fn leaf(self) -> &'static str {
        match self {
            Topic::Cmd => "cmd",
            Topic::Servo => "servo",
            Topic::Telemetry => "telemetry",
            Topic::Link => "link",
            Topic::Twin => "twin",
            Topic::Observed => "observed",
            Topic::Mission => "mission",
            Topic::Scene => "scene",
            Topic::RadioRx => "radio/rx",
            Topic::RadioTx => "radio/tx",
            Topic::Alive => "alive",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("key root {0:?} is not usable: it must be non-empty chunks of letters, digits, '_' or '-' separated by '/'")]
pub struct KeyRootError(pub String);

/// Builds the key expressions of one fleet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    /// The first chunks of every key, `shoal` by default.
    root: String,
}

impl Default for Keys {
    fn default() -> Self {
        Self {
            root: "shoal".into(),
        }
    }
}

impl Keys {
    pub fn new(root: &str) -> Result<Self, KeyRootError> {
        let ok_chunk = |c: &str| {
            !c.is_empty()
                && c.chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
        };
        if root.split('/').all(ok_chunk) {
            Ok(Self {
                root: root.to_string(),
            })
        } else {
            Err(KeyRootError(root.to_string()))
        }
    }

    pub fn root(&self) -> &str {
        &self.root
    }

    /// `{root}/fish/{id}/{leaf}`
    pub fn fish(&self, id: FishId, topic: Topic) -> String {
        format!("{}/fish/{}/{}", self.root, id, topic.leaf())
    }

    /// `{root}/fish/*/{leaf}`: one topic of every fish.
    pub fn every_fish(&self, topic: Topic) -> String {
        format!("{}/fish/*/{}", self.root, topic.leaf())
    }

    /// `{root}/fleet/estop`
    pub fn estop(&self) -> String {
        format!("{}/fleet/estop", self.root)
    }

    /// `{root}/config/tank`: the configured tank and geofence margin
    /// ([`crate::Tank`]), latched by the missions service (a put at start and a
    /// queryable answering it), so the gateway, the dashboard and the simulated
    /// world share one tank.
    pub fn config_tank(&self) -> String {
        format!("{}/config/tank", self.root)
    }

    /// `{root}/missions/estop`: the e-stop latch ([`crate::messages::EstopLatch`]),
    /// put by the missions service on every change and answered to queries.
    pub fn missions_estop(&self) -> String {
        format!("{}/missions/estop", self.root)
    }

    /// `{root}/missions/estop/reset`: queryable; resets the latch (a command:
    /// the router's access control lets only the commanders ask it).
    pub fn missions_estop_reset(&self) -> String {
        format!("{}/missions/estop/reset", self.root)
    }

    /// `{root}/missions/new`: queryable of the missions service; the query's
    /// payload is a [`crate::messages::MissionSubmit`], the replies the missions.
    pub fn missions_new(&self) -> String {
        format!("{}/missions/new", self.root)
    }

    /// `{root}/missions/list`: queryable answering every known mission (JSON array);
    /// the selector parameters `fish=` and `state=` filter.
    pub fn missions_list(&self) -> String {
        format!("{}/missions/list", self.root)
    }

    /// `{root}/missions/abort`: queryable; payload `{"id": "..."}`, reply the mission.
    pub fn missions_abort(&self) -> String {
        format!("{}/missions/abort", self.root)
    }

    /// `{root}/missions/traffic`: queryable of the missions service answering
    /// where the fish are to be (a JSON array of
    /// [`crate::messages::Reservation`]: each fish's running plan, coast,
    /// glide or rest); the selector parameter `except=1,2` leaves fish out.
    /// What the predict route plans clear of, as a submission would be.
    pub fn missions_traffic(&self) -> String {
        format!("{}/missions/traffic", self.root)
    }

    /// `{root}/fish/{id}/cmd/outcome`: what became of every command the bridge
    /// took for this fish, as a put or as a query (`CmdOutcome`). Queries are not
    /// recorded; this is how a log holds the missions' commands.
    pub fn cmd_outcome(&self, id: FishId) -> String {
        format!("{}/fish/{}/cmd/outcome", self.root, id)
    }

    /// The fish of a `cmd/outcome` key.
    pub fn parse_cmd_outcome(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.cmd_outcome(id) == key).then_some(id)
    }

    /// `{root}/fish/{id}/twin/placed`: where the twin service placed a new twin
    /// from a tracker's observation (`TwinPlacement`).
    pub fn twin_placed(&self, id: FishId) -> String {
        format!("{}/fish/{}/twin/placed", self.root, id)
    }

    /// The fish of a `twin/placed` key.
    pub fn parse_twin_placed(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.twin_placed(id) == key).then_some(id)
    }

    /// `{root}/tracker/status`: which fish `shoal track` sees, once a second.
    pub fn tracker_status(&self) -> String {
        format!("{}/tracker/status", self.root)
    }

    /// `{root}/tracker/still`: a queryable answering the camera's latest frame
    /// as a BMP (`image/bmp`), to click calibration points on.
    pub fn tracker_still(&self) -> String {
        format!("{}/tracker/still", self.root)
    }

    /// `{root}/fish/{id}/sim/truth`: a simulated fish's true pose, without the
    /// camera's noise (`SimTruth`), to score the twin against; a real tank has none.
    pub fn sim_truth(&self, id: FishId) -> String {
        format!("{}/fish/{}/sim/truth", self.root, id)
    }

    /// `{root}/fish/*/sim/truth`: the true poses of every simulated fish.
    pub fn every_sim_truth(&self) -> String {
        format!("{}/fish/*/sim/truth", self.root)
    }

    /// The fish of a `sim/truth` key.
    pub fn parse_sim_truth(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.sim_truth(id) == key).then_some(id)
    }

    /// `{root}/fish/{id}/twin/residual`: twin minus observed pose.
    pub fn twin_residual(&self, id: FishId) -> String {
        format!("{}/fish/{}/twin/residual", self.root, id)
    }

    /// `{root}/fish/{id}/twin/confirmed`: the twin's state at every servo
    /// sample the fish reported (a [`crate::messages::TwinSnapshot`] at its
    /// `tick`, no `moment`): what a replay reproduces bit for bit. `twin`
    /// carries the state now.
    pub fn twin_confirmed(&self, id: FishId) -> String {
        format!("{}/fish/{}/twin/confirmed", self.root, id)
    }

    /// Every fish's `twin/confirmed`.
    pub fn every_twin_confirmed(&self) -> String {
        format!("{}/fish/*/twin/confirmed", self.root)
    }

    /// The fish of a `twin/confirmed` key.
    pub fn parse_twin_confirmed(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.twin_confirmed(id) == key).then_some(id)
    }

    /// Every fish's `twin/residual`.
    pub fn every_twin_residual(&self) -> String {
        format!("{}/fish/*/twin/residual", self.root)
    }

    /// The fish of a `twin/residual` key.
    pub fn parse_twin_residual(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.twin_residual(id) == key).then_some(id)
    }

    /// `{root}/fish/{id}/twin/assimilated`: an observation the twin's estimator
    /// took (a recorded input of the twin).
    pub fn twin_assimilated(&self, id: FishId) -> String {
        format!("{}/fish/{}/twin/assimilated", self.root, id)
    }

    /// The fish of a `twin/assimilated` key.
    pub fn parse_twin_assimilated(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.twin_assimilated(id) == key).then_some(id)
    }

    /// `{root}/fish/{id}/twin/params`: the twin's effective parameters
    /// (`shoal_twin::FishParams` JSON), latched: put when a twin starts and
    /// answered to queries.
    pub fn twin_params(&self, id: FishId) -> String {
        format!("{}/fish/{}/twin/params", self.root, id)
    }

    /// `{root}/fish/*/twin/params`.
    pub fn every_twin_params(&self) -> String {
        format!("{}/fish/*/twin/params", self.root)
    }

    /// The fish of a `twin/params` key.
    pub fn parse_twin_params(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.twin_params(id) == key).then_some(id)
    }

    /// `{root}/fish/{id}/twin/predict`: queryable of the twin service, a mission
    /// flown ahead on the fish's live twin (`PredictRequest` -> `Prediction`).
    pub fn twin_predict(&self, id: FishId) -> String {
        format!("{}/fish/{}/twin/predict", self.root, id)
    }

    /// `{root}/fish/*/twin/predict`: the twin service's predict queryable.
    pub fn every_twin_predict(&self) -> String {
        format!("{}/fish/*/twin/predict", self.root)
    }

    /// The fish of a `twin/predict` key.
    pub fn parse_twin_predict(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.twin_predict(id) == key).then_some(id)
    }

    /// `{root}/fish/{id}/twin/checkpoint`: the twin service's full state of one
    /// fish (JSON), ~1 Hz, so a restarted service resumes from a Zenoh storage.
    pub fn twin_checkpoint(&self, id: FishId) -> String {
        format!("{}/fish/{}/twin/checkpoint", self.root, id)
    }

    /// The fish of a `twin/checkpoint` key.
    pub fn parse_twin_checkpoint(&self, key: &str) -> Option<FishId> {
        let id = self.fish_id_of(key)?;
        (self.twin_checkpoint(id) == key).then_some(id)
    }

    /// `{root}/fish/*/twin/checkpoint`: the checkpoints of every fish.
    pub fn every_twin_checkpoint(&self) -> String {
        format!("{}/fish/*/twin/checkpoint", self.root)
    }

    /// The fish id of any key under `{root}/fish/{id}/`, whatever follows.
    pub fn fish_id_of(&self, key: &str) -> Option<FishId> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix("/fish/")?;
        let (id, _) = rest.split_once('/')?;
        id.parse().ok()
    }

    /// `{root}/recorder/status`: the recorder's state, counters and last error
    /// (JSON), published on every change and every few seconds.
    pub fn recorder_status(&self) -> String {
        format!("{}/recorder/status", self.root)
    }

    /// Queryable: the recorder's log files (`[LogFile]`).
    pub fn recorder_logs(&self) -> String {
        format!("{}/recorder/logs", self.root)
    }

    /// Queryable: bytes of one log (payload `{"name", "offset", "len"}`; the
    /// reply is the file's bytes from `offset`, at most `len`, fewer at its end).
    pub fn recorder_log_bytes(&self) -> String {
        format!("{}/recorder/log", self.root)
    }

    /// Queryable: one log on a timeline (payload `{"name": "<file>.mcap"}`).
    pub fn recorder_timeline(&self) -> String {
        format!("{}/recorder/timeline", self.root)
    }

    /// `{root}/**`: everything the fleet says (what the recorder records).
    pub fn everything(&self) -> String {
        format!("{}/**", self.root)
    }

    /// The fish and topic of a concrete per-fish key, or None for any other key.
    pub fn parse_fish_key(&self, key: &str) -> Option<(FishId, Topic)> {
        let rest = key.strip_prefix(&self.root)?.strip_prefix("/fish/")?;
        let (id, leaf) = rest.split_once('/')?;
        let id: FishId = id.parse().ok()?;
        let topic = Topic::ALL.into_iter().find(|t| t.leaf() == leaf)?;
        Some((id, topic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_match_the_design_table() {
        let k = Keys::default();
        let id = FishId::new(3).unwrap();
        assert_eq!(k.fish(id, Topic::Cmd), "shoal/fish/3/cmd");
        assert_eq!(k.fish(id, Topic::RadioRx), "shoal/fish/3/radio/rx");
        assert_eq!(k.fish(id, Topic::Alive), "shoal/fish/3/alive");
        assert_eq!(k.every_fish(Topic::Telemetry), "shoal/fish/*/telemetry");
        assert_eq!(k.estop(), "shoal/fleet/estop");
        assert_eq!(k.everything(), "shoal/**");
        assert_eq!(k.sim_truth(id), "shoal/fish/3/sim/truth");
        assert_eq!(k.every_sim_truth(), "shoal/fish/*/sim/truth");
        assert_eq!(k.parse_sim_truth("shoal/fish/3/sim/truth"), Some(id));
        assert_eq!(k.parse_sim_truth("shoal/fish/3/sim/truthy"), None);
        assert_eq!(k.parse_fish_key("shoal/fish/3/sim/truth"), None);
    }

    #[test]
    fn parse_inverts_build() {
        let k = Keys::new("tank2/shoal").unwrap();
        for t in Topic::ALL {
            let id = FishId::new(250).unwrap();
            assert_eq!(k.parse_fish_key(&k.fish(id, t)), Some((id, t)));
        }
        assert_eq!(k.parse_fish_key("tank2/shoal/fish/0/cmd"), None);
        assert_eq!(k.parse_fish_key("other/fish/1/cmd"), None);
    }

    #[test]
    fn wildcards_are_not_a_root() {
        assert!(Keys::new("shoal/*").is_err());
        assert!(Keys::new("").is_err());
        assert!(Keys::new("a//b").is_err());
    }
}
