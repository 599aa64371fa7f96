//! shoal-scenario: multi-fish mission tests on the fleet's own code, in
//! virtual time.
//!
//! - [`fleet`]: the virtual fleet, the test fixture under it all: N
//!   simulated fish (firmware logic, perturbed physics, walls, radio
//!   channel) and the services' pure cores (the bridge's link, the twin
//!   service, the missions executor and fence), on one clock, in one
//!   process. A Rust test starts one, asks it missions, runs it for a while
//!   and looks at what happened.
//! - [`file`]: the scenario file (TOML): tank, fish, faults and the
//!   operator's actions on a timeline, expectations; every unknown key and
//!   bad value an error naming the file, the line and the value.
//! - [`play`]: a scenario played on a [`stage`] (the virtual fleet, or the
//!   real stack in real time), its expectations judged ([`expect`]) into
//!   verdicts ([`report`]: lines, a summary, JUnit).
//! - [`suite`]: what `shoal test` runs: files and directories, seeds,
//!   a pool of threads, reports in a fixed order.
//! - [`log`]: a run as an MCAP file (the recorder's own writer), for `shoal
//!   replay`, the dashboard's log timeline and Foxglove.

pub mod expect;
pub mod file;
pub mod fleet;
pub mod log;
pub mod play;
pub mod report;
pub mod stage;
pub mod suite;

pub use fleet::{Asked, FishSetup, Fleet, FleetError, FleetSetup, Service};
