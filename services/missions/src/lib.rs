//! shoal-missions: the mission executor.
//!
//! Missions (DESIGN §5): swim (frequency, amplitude, optional bias, a duration or a
//! distance), turn (left/right by an angle, closed on the heading), goto (a tank
//! point: heading control plus swim), stop; fleet missions (one spec for several
//! fish, started together); e-stop for all. Each mission goes
//! queued -> running -> succeeded | failed | aborted, with a reason. A new mission
//! for a fish replaces (aborts) its running one. Link loss and the geofence (the
//! tank walls) fail a mission and stop the fish. Out-of-range requests are refused
//! with an error naming the field and the limit; a turn, goto or bounded swim
//! the twin predicts would take the fish into a wall is refused (409) before
//! any command goes out (`predict`).
//!
//! On Zenoh: queryables `shoal/missions/new` (payload `MissionSubmit`, reply the
//! created missions or an error `{"error","field","status"}`), `shoal/missions/list`
//! (`?fish=1;state=running`), `shoal/missions/abort` (`{"id"}`); status changes on
//! `shoal/fish/{id}/mission`. Commands go to the bridge as queries on
//! `shoal/fish/{id}/cmd`, so a mission is "running" once the fish acked it.
//!
//! # Layout
//! - [`control`]: pure controllers, tested in closed loop against the twin.
//! - [`validate`]: limits and the tank; errors that name the field.
//! - [`service`]: the executor and its Zenoh endpoints; `run(config, session, shutdown)`.
//! - [`journal`]: the missions on disk, for restarts.
//! - [`predict`]: a mission flown ahead on the twin (closed loop), to refuse
//!   one that would drive the fish into a wall.
//!
//! # Known limitations
//! - Without a state directory, mission state lives in memory: a restarted
//!   missions service forgets its missions (the fish keep their last gait until
//!   told otherwise or e-stopped). With one (`--state-dir`), it keeps them in
//!   `missions.json`; a mission a crash left running is failed at the restart
//!   and its fish stopped. A running mission is not resumed: its controller's
//!   state (beats, settling) is not journalled.
//! - Turn corrections use a gain table measured on the calibrated twin; a real
//!   fish that turns very differently needs more corrective beats (up to 5 extra).

pub mod control;
pub mod journal;
pub mod predict;
pub mod service;
pub mod validate;

pub use control::ControlParams;
pub use service::{command, run, MissionsConfig, MissionsServiceError};
pub use validate::{MissionError, Tank};
