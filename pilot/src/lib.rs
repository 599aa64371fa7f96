//! shoal-pilot: how a fish is flown, and what a flight would do, with no I/O.
//!
//! Pure (no Zenoh, no clock: time is passed in), so that the missions service
//! that runs missions and the twin service that predicts them share one
//! controller and one predictor, and both are tested in closed loop against the
//! twin, deterministically.
//!
//! # Layout
//! - [`control`]: the mission controllers (swim, turn, goto, stop): the gait a
//!   fish should run, given where it is.
//! - [`predict`]: a mission flown ahead with its controller in closed loop on a
//!   twin, from the fish as it is, in the tank's walls, until it is at rest.
//! - [`fence`]: which missions fit where the fish is (the margin, the way
//!   back, cut-short swims, advice).
//! - [`plan`]: every ask turned into a plan of the fish's own primitives
//!   that fits, searched with the predictor; and the runner that flies it.

pub mod control;
pub mod fence;
pub mod plan;
pub mod predict;

pub use control::{ControlParams, Controller, MeanHeading, Pose, Step};
pub use fence::judge;
pub use predict::{fly, Flight, FlightSetup, FlightStart};
