//! shoal-proto: everything two shoal components must agree on, and nothing else.
//! No tokio runtime, and no I/O but [`files`]' two rules: the radio codec is a
//! pure byte transformation that plugs into `tokio_util::codec` framing.
//!
//! # Layout
//! - [`clock`]: the one clock a shell hands its pure cores ([`clock::Now`]),
//!   the machine's or a virtual one.
//! - [`files`]: atomic, durable writes and private secret files (the fleet file,
//!   keys, tokens, the journal, checkpoints): one rule for every writer.
//! - [`fleet`]: the fleet file (which fish, their radios, their keys).
//! - [`mission`]: mission requests checked against the hardware and the tank,
//!   and the error the missions service answers with (both sides of its query).
//! - [`gait`]: gaits (the `cmd` contract), their waveforms and the hardware's
//!   limits, which the firmware, the sim, the twin and the missions share.
//! - [`ids`]: [`FishId`], the 1..=250 fish address used on the radio and in keys.
//! - [`keys`]: typed builders for the Zenoh key expressions of DESIGN §2; no other
//!   crate formats a key string by hand.
//! - [`messages`]: the JSON payloads on Zenoh (`cmd`, `servo`, `telemetry`, `link`),
//!   with units in field names.
//! - `schemas` (feature `schemas`): JSON Schemas of the messages, for MCAP files
//!   and any other reader that wants to check a payload.
//! - `openapi` (feature `openapi`): OpenAPI schemas for the types the REST API
//!   shows that live outside this crate (fish ids, turn directions).
//! - [`secret`]: [`FishKey`], a per-fish secret that cannot be printed or serialised.
//! - [`wire`]: the radio wire format (docs/protocol.md): framing, CRC, MAC, replay
//!   counter, message payloads, and the codec.

pub mod angle;
pub mod clock;
pub mod files;
pub mod fleet;
pub mod gait;
pub mod ids;
pub mod keys;
pub mod messages;
pub mod mission;
#[cfg(feature = "openapi")]
pub mod openapi;
#[cfg(feature = "schemas")]
pub mod schemas;
pub mod secret;
pub mod stats;
pub mod tank;
pub mod wire;

pub use gait::{Gait, TurnDirection};
pub use ids::FishId;
pub use keys::{Keys, Topic};
pub use secret::FishKey;
pub use tank::Tank;

/// The clock every time in shoal's messages is on (`t_s`, `received_s`, ...):
/// seconds since the UNIX epoch, now (0 from a clock set before 1970).
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The version of the messages' meanings (their JSON fields and what they
/// mean), recorded in every MCAP file (a metadata record `shoal` with
/// `schema_version`), so a log says which meaning its fields have:
/// - 1 (files without the record, before 2026-12-20): `TwinSnapshot.strouhal`
///   and `froude_efficiency` changed meaning in place during it;
/// - 2: `ObservedPose.quality` (optional), `shoal/tracker/status`
///   (`TrackerStatus`); `LinkStatus`'s fields unchanged (now one
///   `LinkCounters` flattened into it);
/// - 3: the fish is `fish` in `TwinSnapshot`, `ObservedPose`, `SimTruth` and
///   `TwinResidual` (was `id`; `id` is still read, so older logs replay).
pub const SCHEMA_VERSION: u32 = 3;
