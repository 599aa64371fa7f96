//! shoal-twin-service: one shoal-twin model per fish, stepped in lockstep with
//! the servo samples the fish reported on Zenoh (DESIGN §4), never by wall clock.
//!
//! Keys (all built with [`shoal_proto::Keys`]):
//! - in: `shoal/fish/*/servo` ([`shoal_proto::messages::ServoBatch`]),
//!   `shoal/fish/*/telemetry` (the acked gait, for gap filling),
//!   `shoal/fish/*/observed` (a tracker's pose, for residuals);
//! - out: `shoal/fish/{id}/twin` ([`shoal_proto::messages::TwinSnapshot`]: the
//!   twin now, carried forward from the last servo sample to the moment it is
//!   published, with that `moment`; at every report and every 25 Hz tick),
//!   `shoal/fish/{id}/twin/confirmed` (the twin at every servo sample, 50 Hz
//!   of fish time while samples flow),
//!   `shoal/fish/{id}/scene` (`foxglove.SceneUpdate` JSON, 12.5 Hz),
//!   `shoal/fish/{id}/twin/residual` (twin minus observed pose, one per
//!   observation), `shoal/fish/{id}/twin/checkpoint` (the full lockstep, 1 Hz);
//! - queryables: `shoal/fish/*/twin` (latest state of every fish that matches the
//!   query), `shoal/fish/*/twin/checkpoint` (the current checkpoints) and
//!   `shoal/fish/*/twin/params` (each twin's effective parameters, also put
//!   when its twin starts), `shoal/fish/{id}/twin/predict` (a mission flown ahead on the fish's live
//!   twin: [`shoal_proto::messages::PredictRequest`] ->
//!   [`shoal_proto::messages::Prediction`]).
//!
//! # Layout
//! - [`lockstep`] (shoal-twin's): [`Lockstep`], one fish's twin: pure,
//!   deterministic, stepped by the servo batches; gap filling, prediction,
//!   checkpoints. What `shoal replay --twin` re-runs.
//! - [`twins`]: the service's pure core: one lockstep per fish (created on its
//!   first batch, resumed from a checkpoint), placement where the tracker
//!   first sees it, the wall time of each state, residuals and the
//!   estimator's corrections, prediction while samples are missing, where a
//!   mission's prediction starts. Inputs and the time in, what to publish out.
//! - [`service`]: [`run`]: its Zenoh shell, owning the clock: subscribers in,
//!   publishers and queryables out, checkpoints on disk and on Zenoh.
//! - [`estimator`] (shoal-twin's): the error-state Kalman filter that corrects
//!   each twin by the tracker's observations (gated, recorded, replayed bit for
//!   bit).
//! - [`scene`]: the `foxglove.SceneUpdate` JSON of a twin state.
//! - [`predict`]: the `twin/predict` answer, flown with `shoal_pilot`.
//!
//! # Resynchronisation
//! The now-casts on `twin` come from a clone of the lockstep at its last
//! confirmed sample run forward by the gait generator, interpolated between
//! servo ticks to the moment of publication. While a fish's samples are
//! silent for more than `predict_after` (250 ms of wall
//! clock), they say `source: predicted`; they come from the same clone of the
//! lockstep run by the gait generator (the last acked gait, phase-locked to the
//! last samples; after the failsafe time, the fish's failsafe ramp to straight).
//! When samples resume, the confirmed lineage continues from its own last state:
//! the gap is filled with the same generator, sample by sample, so the confirmed
//! twin moves through the gap by its own physics, never by more than one servo
//! period of motion per sample; the switch from the published prediction back to
//! confirmed differs only by what the new samples reveal.
//!
//! # Known limitations
//! - Wall times of states (for residuals and scene stamps) are estimated from the
//!   batch's arrival minus a fixed link delay; radio jitter shows in residuals.
//! - A fish first seen after start-up is not looked up in Zenoh storages (only
//!   the start-up query and the state directory are); it starts at its start pose.
//! - The gap filler guesses the fish's phase from two samples; a gait change that
//!   happened inside the gap is only known once its telemetry arrives.
//! - Inputs beyond the bounded queue (`TwinConfig::input_queue`) are dropped and
//!   counted in the log; a dropped servo batch is a gap the twin fills as above.

pub mod checkpoint_writer;
pub mod history;
pub mod predict;
pub mod scene;
pub mod service;
pub mod twins;

pub use lockstep::{Checkpoint, Lockstep, LockstepError, LockstepOptions, Pose, Predictor};
pub use service::{run, TwinConfig, TwinError};
/// The lockstep and its estimator are shoal-twin's (pure, and what `shoal
/// replay --twin` re-runs without this service).
pub use shoal_twin::lockstep::ServiceCheckpoint;
pub use shoal_twin::{estimator, lockstep};
