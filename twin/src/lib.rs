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
//! - [`servo`]: rate limit and lag of the servo (DESIGN §4 step 1).
//! - [`active`]: the active body, eq. (5), (13)-(17).
//! - [`prbm`]: the 3R pseudo-rigid-body model, eq. (9), (12) and Su 2009.
//! - [`tail`]: the compliant tail under the load of eq. (6): eq. (10)
//!   quasi-statically, or with inertia in time.
//! - [`twin`]: [`Twin`], the whole pipeline and swimming (Lighthill).
//! - [`cycle`]: per-cycle figures (tail amplitude, body wave speed, efficiency).
//! - [`experiments`]: the figures of the paper, for `shoal model`.
//! - [`design`]: the tail design procedure, Steps 1-3 of Section II.
//! - [`spline`]: the smooth tail midline of Fig. 9(b).
//! - [`walls`]: the tank's rigid walls and the body's contact with them.
//! - [`fish_contact`]: fish against fish, the same contact law between two
//!   moving bodies.
//! - [`lockstep`]: one fish's twin as the twin service runs it: stepped by the
//!   servo batches the fish reported (shoal-proto's messages), gaps filled,
//!   predictions, checkpoints; what `shoal replay --twin` re-runs.
//! - [`estimator`]: the error-state Kalman filter (nalgebra) that corrects a
//!   lockstep by the tracker's observations.

pub mod active;
pub mod cycle;
pub mod design;
pub mod estimator;
pub mod experiments;
pub mod fish_contact;
pub mod gait;
mod linalg;
pub mod lockstep;
pub mod params;
pub mod prbm;
pub mod reel;
pub mod servo;
pub mod spline;
pub mod tail;
pub mod twin;
pub mod walls;

pub use gait::{Gait, GaitError, GaitGenerator, TurnDirection};
pub use params::{ActiveBodyParams, FishParams, LeverArms, LoadModel, Mode, StiffnessModel};
pub use twin::{BodyPoint, RigidBody, Twin, TwinState};
pub use walls::{Touch, WallContact, Walls};
