//! shoal-twin: the digital twin of the wire-driven robot fish of Zhong & Du
//! ("a novel robot fish with active and compliant propulsion mechanism").
//!
//! Pure and deterministic: no tokio, no clock, no I/O. The twin is stepped by the
//! servo angles the fish commanded, one sample at a time, so the same servo stream
//! always gives the same states, bit for bit.
//!
//! # Layout
//! - [`params`]: every physical quantity of the fish, with units in the names.
//! - [`reel`]: eq. (4), the servo angle <-> active-body bending angle mapping.
//! - [`gait`]: the gait generator shared by the simulated fish firmware and the
//!   twin's prediction: swim and turn waveforms at the servo frame rate.

pub mod gait;
pub mod params;
pub mod reel;

pub use gait::{Gait, GaitError, GaitGenerator, TurnDirection};
pub use params::{ActiveBodyParams, FishParams};
