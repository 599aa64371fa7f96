//! shoal-missions: the mission executor.
//!
//! Missions (DESIGN §5): swim (frequency, amplitude, optional bias, a duration or a
//! distance), turn (left/right by an angle, closed on the heading), goto (a tank
//! point: heading control plus swim), stop; fleet missions (one spec for several
//! fish, started together); e-stop for all. Each mission goes
//! queued -> running -> succeeded | failed | aborted, with a reason. A new mission
//! for a fish replaces (aborts) its running one. Link loss and the geofence (the
//! tank walls) fail a mission and stop the fish. Out-of-range requests are refused
//! with an error naming the field and the limit. Every mission is first flown
//! ahead on the fish's live twin (the twin service's `twin/predict`) and judged
//! by the fence (`shoal_pilot::fence`): a swim whose coast would reach the
//! tank's margin is cut short (and succeeds, saying so); a turn or goto that
//! would is refused (409) with advice, before any command goes out.
//!
//! On Zenoh: queryables `shoal/missions/new` (payload `MissionSubmit`, reply the
//! created missions or an error `{"error","field","status"}`), `shoal/missions/list`
//! (`?fish=1;state=running`), `shoal/missions/abort` (`{"id"}`); status changes on
//! `shoal/fish/{id}/mission`. Commands go to the bridge as queries on
//! `shoal/fish/{id}/cmd`, so a mission is "running" once the fish acked it.
//!
//! # Layout
//! - `shoal_pilot` (its own crate): the pure controllers, the predictor and
//!   the fence, shared with the twin service.
//! - [`validate`] (shoal-proto's `mission`): limits and the tank; errors that
//!   name the field.
//! - [`executor`]: the pure core: every mission's state and rule, fed plain
//!   values (requests, poses, links, command outcomes, the time) and saying
//!   what to do as effects; unit-tested without Zenoh or a clock.
//! - [`service`]: the executor wired to Zenoh and the journal;
//!   `run(config, session, shutdown)`.
//! - [`journal`]: the missions on disk, for restarts.
//! - [`prediction`]: the fence's question to the twin service, and the
//!   fallback from rest when no twin answers.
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

pub mod executor;
pub mod journal;
pub mod prediction;
pub mod service;
/// The checks live in shoal-proto, shared with the gateway.
pub use shoal_proto::mission as validate;

pub use service::{command, run, MissionsConfig, MissionsServiceError};
pub use shoal_pilot::ControlParams;
pub use validate::{MissionError, Tank};
