//! The stage a scenario is played on: what the player needs of a fleet,
//! whichever engine runs it. The virtual fleet ([`Fleet`], here) computes
//! the time between two actions; the real stack (`shoal test --real-time`,
//! in the `shoal` binary) waits for it on the wall clock, with the services
//! as processes see them: on Zenoh, the fish behind PTYs.

use std::collections::BTreeMap;
use std::time::Duration;

use shoal_missions::MissionError;
use shoal_proto::messages::{Mission, MissionRequest};
use shoal_proto::FishId;

use crate::expect::Ended;
use crate::file::{Fault, FaultKind};
use crate::fleet::{Asked, Fleet, Happening, Measurements, Record, START_WALL_S};

/// A fleet a scenario can be played on.
pub trait Stage {
    /// Time since the scenario's t = 0.
    fn t(&self) -> Duration;
    /// Let the fleet run until `t` (since t = 0).
    fn run_until(&mut self, t: Duration);
    /// Submit a mission for `fish`, as the REST API does; the answer comes
    /// later ([`Stage::answer`]).
    fn ask(&mut self, fish: Vec<FishId>, mission: MissionRequest) -> Asked;
    /// The missions service's answer to `asked`, once it has come.
    fn answer(&self, asked: Asked) -> Option<Result<Vec<Mission>, MissionError>>;
    /// A mission's latest state.
    fn mission(&self, id: &str) -> Option<Mission>;
    /// The fleet's wall clock at t = 0 (missions are stamped on it).
    fn start_wall_s(&self) -> f64;
    /// `POST /api/fleet/estop` with this reason.
    fn estop(&mut self, reason: &str);
    /// `POST /api/fleet/estop/reset`.
    fn release(&mut self);
    /// `DELETE /api/missions/{id}` (refused if the mission has ended: the
    /// expectations say what a test makes of it).
    fn abort(&mut self, mission: &str);
    /// A fault of the world starts (`start`) or ends.
    fn fault(&mut self, fault: &Fault, start: bool);
    /// The run is over: stop measuring (a real stack stops its services).
    fn finish(&mut self);
    /// What there is to judge, once finished.
    fn ended(&self) -> Ended<'_>;
    /// Answers, missions' states, e-stops, as they happened.
    fn happenings(&self) -> &[(Duration, Happening)];
    /// The measurements and the log (for an MCAP file), taken away.
    fn take_results(&mut self) -> (Measurements, Vec<Record>);
}

impl Stage for Fleet {
    fn t(&self) -> Duration {
        Fleet::t(self)
    }

    fn run_until(&mut self, t: Duration) {
        Fleet::run_until(self, t);
    }

    fn ask(&mut self, fish: Vec<FishId>, mission: MissionRequest) -> Asked {
        Fleet::ask(self, fish, mission)
    }

    fn answer(&self, asked: Asked) -> Option<Result<Vec<Mission>, MissionError>> {
        self.answers.get(&asked).cloned()
    }

    fn mission(&self, id: &str) -> Option<Mission> {
        self.mission_states.get(id).cloned()
    }

    fn start_wall_s(&self) -> f64 {
        START_WALL_S
    }

    fn estop(&mut self, reason: &str) {
        Fleet::estop(self, reason);
    }

    fn release(&mut self) {
        Fleet::release(self);
    }

    fn abort(&mut self, mission: &str) {
        let _ = Fleet::abort(self, mission);
    }

    fn fault(&mut self, f: &Fault, start: bool) {
        let ids: Vec<FishId> = match f.fish {
            Some(id) => vec![id],
            None => self.fish_ids(),
        };
        match f.kind {
            FaultKind::RadioOutage => {
                for id in ids {
                    if let Some(s) = self.sim_mut(id) {
                        s.silenced = start;
                    }
                }
            }
            FaultKind::RadioLoss(loss) => {
                let mut c = self.setup().channel;
                if start {
                    c.loss = loss;
                }
                for id in ids {
                    if let Some(s) = self.sim_mut(id) {
                        s.set_channel(c);
                    }
                }
            }
            FaultKind::CameraDropout => {
                for id in ids {
                    if let Some(s) = self.sim_mut(id) {
                        s.unseen = start;
                    }
                }
            }
            FaultKind::Reboot => {
                if start {
                    for id in ids {
                        self.reboot(id);
                    }
                }
            }
            FaultKind::Restart(service) => {
                if start {
                    self.restart(service);
                }
            }
        }
    }

    fn finish(&mut self) {}

    fn ended(&self) -> Ended<'_> {
        let fish = self.fish_ids();
        let air_busy: BTreeMap<FishId, Duration> = fish
            .iter()
            .filter_map(|&id| self.sim(id).map(|s| (id, s.air.busy())))
            .collect();
        Ended {
            measure: &self.measure,
            missions: &self.mission_states,
            fish,
            elapsed: Fleet::t(self),
            air_busy,
        }
    }

    fn happenings(&self) -> &[(Duration, Happening)] {
        &self.happenings
    }

    fn take_results(&mut self) -> (Measurements, Vec<Record>) {
        (
            std::mem::take(&mut self.measure),
            std::mem::take(&mut self.log),
        )
    }
}
