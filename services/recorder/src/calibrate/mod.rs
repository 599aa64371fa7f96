//! `shoal calibrate`: fit one fish's twin parameters to a recorded session.
//!
//! A twin predicts only as well as its parameters match its fish: a real
//! fish's silicone tail, its drag and its servo are each a few per cent off
//! the paper's. Calibration reads a session from the log (the servo samples
//! the fish commanded, where the overhead tracker saw it, the parameters the
//! twin ran with), flies the open-loop twin through it, and scales surge
//! drag, yaw damping, the servo's rate limit, the tail's stiffness and the
//! added mass until the twin's poses match the tracker's ([`fit`] says how,
//! and how it decides what the recording cannot tell).
//!
//! - [`recording`]: the session out of the log.
//! - [`fit`]: the score, the search (argmin's Nelder-Mead), identifiability.
//!
//! The output is a whole `FishParams` (TOML) that `shoal twin --params`
//! takes. Pure: no Zenoh, no clock; the CLI draws the progress bar.
//!
//! # Known limitations
//! - One fish at a time, and `shoal twin --params` gives every fish the same
//!   parameters: calibrate the fish that matters, or run a twin service per
//!   fish.
//! - The log should start with the fish at rest (as `shoal up --record`
//!   does): the twin starts at rest at the first observed pose.
//! - Only the first stretch of a session without a silence over 2 s is used
//!   (a reboot or a fish out of range ends it).

pub mod fit;
pub mod recording;

pub use fit::{calibrate, score, Calibration, Factor, FactorFit, FitError, FitOptions, Progress};
pub use recording::{load, Observation, Recording, RecordingError};
