//! JSON payloads on Zenoh (DESIGN §2). Units are in the field names. Times `_s`
//! without another qualifier are seconds since the UNIX epoch.

use crate::gait::Gait;
use serde::{Deserialize, Serialize};

use crate::ids::FishId;
use crate::wire::{AckCode, GaitKind};

/// `shoal/fish/{id}/servo`: the servo angles a fish commanded, in order, as the
/// fish reported them. The twin is stepped by exactly these samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct ServoBatch {
    pub fish: FishId,
    /// The fish's servo tick (count of servo frames since its boot) of `servo_deg[0]`.
    pub first_tick: u64,
    /// Seconds between two samples (1 / servo frame rate).
    pub period_s: f64,
    /// Commanded servo angles, degrees, oldest first.
    pub servo_deg: Vec<f64>,
    /// Servo ticks lost before `first_tick` (a telemetry frame missed on the air).
    pub gap_ticks: u64,
}

/// `shoal/fish/{id}/telemetry`.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Telemetry {
    pub fish: FishId,
    /// When the bridge received it.
    pub received_s: f64,
    /// Servo tick of the first servo sample of this report.
    pub tick: u64,
    pub gait: GaitKind,
    /// The last gait the fish acknowledged, as it runs it (rounded to radio units).
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub acked_gait: Option<Gait>,
    pub failsafe: bool,
    pub battery_v: f64,
    /// Frames the fish dropped: bad CRC or framing, bad MAC, replayed. Running
    /// totals since the bridge first heard the fish (the radio carries them mod 256).
    pub fish_crc_errors: u64,
    pub fish_mac_rejects: u64,
    pub fish_replay_rejects: u64,
    pub servo_deg: Vec<f64>,
}

/// Radio link state.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// A valid frame was heard within the link timeout.
    Up,
    /// The port is gone, or nothing valid was heard for the link timeout.
    Lost,
}

/// A radio link's counters since its bridge started: in `LinkStatus` (the
/// bridge's), `GET /api/fish`'s link summary (the gateway's) and the metrics,
/// one type for all three (flattened into each: the JSON has them at the top).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct LinkCounters {
    pub frames_rx: u64,
    pub frames_tx: u64,
    pub bytes_rx: u64,
    pub bytes_tx: u64,
    /// Frames the fish sent that never arrived (gaps in its sequence numbers).
    pub frames_lost: u64,
    pub framing_errors: u64,
    pub crc_errors: u64,
    pub mac_rejects: u64,
    pub replay_rejects: u64,
    pub malformed: u64,
    pub cmds_sent: u64,
    pub cmds_acked: u64,
    pub cmds_failed: u64,
    pub retries: u64,
    /// Port (re)opens that succeeded.
    pub port_opens: u64,
    /// Hellos heard: the fish (re)booted or came back from its failsafe, and
    /// runs no gait until commanded (see `LinkStatus::last_hello_s`).
    #[serde(default)]
    pub hellos: u64,
}

impl LinkCounters {
    /// frames_lost / (frames_rx + frames_lost): the share of the fish's
    /// frames that never arrived, 0..1 (0 before any).
    pub fn packet_loss(&self) -> f64 {
        let heard = self.frames_rx + self.frames_lost;
        if heard == 0 {
            0.0
        } else {
            self.frames_lost as f64 / heard as f64
        }
    }
}

/// `shoal/fish/{id}/link`: published on every change and once a second.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct LinkStatus {
    pub fish: FishId,
    pub state: LinkState,
    /// Why the link is lost, in words (port missing, silence), when it is.
    pub reason: Option<String>,
    /// The serial port (path) of this fish.
    pub port: String,
    #[serde(flatten)]
    pub counters: LinkCounters,
    /// When the last valid frame arrived, if ever.
    pub last_heard_s: Option<f64>,
    /// When the fish last said hello (it booted, or came back from its
    /// failsafe, and runs no gait until commanded), if ever: a mission
    /// running since before it has lost its fish's gait.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_hello_s: Option<f64>,
    /// When this status was published.
    pub t_s: f64,
}

/// The reply to a `cmd` query: what became of the command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct CmdOutcome {
    pub fish: FishId,
    /// The command id used on the radio.
    pub cmd_id: u8,
    pub state: CmdState,
    /// The fish's verdict, when it answered.
    pub code: Option<AckCode>,
    /// Radio attempts made (1 = no retry).
    pub attempts: u32,
    /// The gait as the fish runs it (after rounding to radio units).
    pub gait: Gait,
    /// Why it failed, in words, when it did.
    pub error: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum CmdState {
    /// The fish acknowledged it with code ok.
    Acked,
    /// The fish refused it (see `code`).
    Refused,
    /// Never acknowledged after every retry, or the link is down.
    Failed,
    /// A newer command for the same fish replaced it before it was acked.
    Superseded,
}

/// `shoal/fleet/estop` payload (any payload, even empty, triggers the e-stop; this
/// is what shoal's own services send).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Estop {
    /// Who pulled it, for the log.
    pub source: String,
    pub reason: Option<String>,
}

/// The e-stop latch (`{root}/missions/estop`, put on every change by the
/// missions service, which also answers queries on it): after an e-stop no
/// mission but a stop starts until an operator resets it
/// (`{root}/missions/estop/reset`, `POST /api/fleet/estop/reset`).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct EstopLatch {
    pub latched: bool,
    /// Who pulled the e-stop that latched it, and why.
    pub source: Option<String>,
    pub reason: Option<String>,
    /// When it latched (UNIX seconds).
    pub since_s: Option<f64>,
}

/// Parse a `cmd` payload, refusing anything the hardware cannot do with an
/// error that names the field and the limit.
/// `max_servo_deg`: the fish's servo reach (shoal-twin's `gait::max_servo_deg`).
pub fn parse_cmd(payload: &[u8], max_servo_deg: f64) -> Result<Gait, String> {
    let gait: Gait =
        serde_json::from_slice(payload).map_err(|e| format!("cmd is not a valid gait: {e}"))?;
    gait.validate(max_servo_deg).map_err(|e| e.to_string())?;
    Ok(gait)
}

/// Where a twin state comes from.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum TwinSource {
    /// Stepped by servo samples the fish reported.
    Confirmed,
    /// Samples are missing: stepped by the gait generator from the last known gait.
    Predicted,
}

/// `shoal/fish/{id}/twin` (contract: the top-level fields below are relied on by
/// the REST API, the dashboard and users). SI units; angles in degrees.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinSnapshot {
    /// The fish (`id` in logs of schema version 2 and before: still read).
    #[serde(alias = "id")]
    pub fish: FishId,
    /// Twin time: seconds of fish time (servo ticks x period) since the twin started.
    pub t_s: f64,
    /// Servo tick of the fish this state is at.
    pub tick: u64,
    /// Head position in the tank frame (origin at a tank corner, x along the long wall).
    pub x_m: f64,
    pub y_m: f64,
    /// Heading, counter-clockwise from +x, in (-180, 180].
    pub heading_deg: f64,
    pub speed_m_s: f64,
    pub speed_bl_s: f64,
    pub yaw_rate_deg_s: f64,
    /// Commanded servo angle of the last sample.
    pub servo_deg: f64,
    /// Active-body bend.
    pub phi_deg: f64,
    /// 3R PRBM joint angles of the tail.
    pub theta_deg: [f64; 3],
    /// Midline in the tank frame: head, active-body joints, tail points.
    pub midline_m: Vec<[f64; 2]>,
    /// f A / U with A half the trailing edge's peak-to-peak excursion (the
    /// paper's convention; shoal before 2026-12 logged f A_pp / U here).
    pub strouhal: f64,
    pub reynolds: f64,
    /// Lighthill's elongated-body estimate (1 + U/V) / 2, V the body wave speed
    /// measured on the twin (before 2026-12: the large-amplitude wake balance).
    pub froude_efficiency: f64,
    pub tail_amplitude_pp_m: f64,
    pub source: TwinSource,
    /// The estimator's figures once observations have corrected the twin
    /// (absent: open loop, pure lockstep with the servo stream).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<TwinEstimate>,
    /// The moment this state is for, on the fleet's clock: on `twin`, the
    /// moment it was published (a now-cast, carried forward from the last
    /// servo sample by the twin's model). Absent on `twin/confirmed` (a
    /// state at its servo `tick`) and in logs from before 2026-12-25.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moment: Option<TwinMoment>,
}

/// When a [`TwinSnapshot`] is for, and how far it was predicted to get there.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinMoment {
    /// The moment the state describes (UNIX seconds, the fleet's clock).
    pub at_s: f64,
    /// How far ahead of the fish's last servo sample it was predicted (s):
    /// the radio's delay and the time since the last report, more while the
    /// fish is silent.
    pub ahead_of_servo_s: f64,
    /// How far ahead of the last observation the estimator took (s); absent
    /// until one has corrected the twin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ahead_of_observation_s: Option<f64>,
}

/// The twin at a moment asked for: `GET /api/fish/{id}/twin?at=T` (or
/// `?from=&to=&step=`), the `twin` queryable's `at=` / `from=&to=&step=`.
/// A past moment is interpolated between the two states at servo samples
/// around it (the twin service keeps the last `history_s`, 10 min by
/// default); a moment after the fish's last sample is predicted from the
/// live twin with its gait held.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinAt {
    pub fish: FishId,
    /// The moment (UNIX seconds, the fleet's clock).
    pub at_s: f64,
    pub from: TwinAtSource,
    /// The servo tick nearest the moment.
    pub tick: u64,
    pub x_m: f64,
    pub y_m: f64,
    /// Counter-clockwise from +x, in (-180, 180].
    pub heading_deg: f64,
    pub speed_m_s: f64,
    pub yaw_rate_deg_s: f64,
    pub servo_deg: f64,
    pub phi_deg: f64,
    pub theta_deg: [f64; 3],
    /// For a prediction: seconds past the fish's last servo sample, and the
    /// estimator's standard deviations carried over that lead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ahead_of_servo_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<TwinEstimate>,
}

/// Where a [`TwinAt`] came from.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum TwinAtSource {
    /// The twin service's history of confirmed states, interpolated.
    History,
    /// Predicted from the live twin, its gait held.
    Predicted,
}

/// How well the twin knows where its fish is, once assimilating observations.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinEstimate {
    /// Observations that corrected the twin, and those gated out as outliers.
    pub accepted: u64,
    pub rejected: u64,
    /// Standard deviations of the twin's x, y and heading.
    pub sd_x_m: f64,
    pub sd_y_m: f64,
    pub sd_heading_deg: f64,
}

/// `shoal/fish/{id}/observed`: a pose seen from outside (an overhead camera).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct ObservedPose {
    /// The fish (`id` in logs of schema version 2 and before: still read).
    #[serde(alias = "id")]
    pub fish: FishId,
    /// When the pose was taken.
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    /// Which tracker saw it.
    pub source: String,
    /// How sure the tracker is of this pose, 0..1 (`shoal track`: how well
    /// the markers matched what it expects of them); absent from trackers
    /// that do not say.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<f64>,
}

/// One correspondence: a pixel and the tank point it shows.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationPoint {
    /// In the image, pixels from the top-left corner (x right, y down).
    pub px: [f64; 2],
    /// On the tank's floor, metres in the tank frame (origin at a corner).
    pub tank_m: [f64; 2],
}

/// A camera's calibration to the tank (`shoal track --calibration FILE`,
/// `POST /api/camera/calibration`): points of known tank position and where
/// the image shows them (docs/tracking.md).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraCalibration {
    /// The image size the points were clicked on (width, height).
    pub image_px: [u32; 2],
    /// Radial distortion; absent: fitted when there are at least
    /// 6 points (`shoal_track::camera::MIN_POINTS_FOR_K1`), else 0 (a pinhole).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k1: Option<f64>,
    pub points: Vec<CalibrationPoint>,
}

/// How well a camera model fits its calibration points.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFit {
    /// Per point: where its pixel lands on the tank, minus where it is (mm).
    pub residual_mm: Vec<f64>,
    pub rms_mm: f64,
    pub max_mm: f64,
    /// The distortion used (given or fitted).
    pub k1: f64,
    /// With exactly four points the homography passes through all of them:
    /// the residual says nothing. Add points (mid-edges, a ruler) to check.
    pub exact: bool,
}

/// One fish in [`TrackerStatus`].
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct FishTrackStatus {
    pub fish: FishId,
    /// "tracked" (found in the last frame) or "lost".
    pub state: String,
    /// Frames in a row it has not been found (0 while tracked).
    pub lost_frames: u32,
    /// The quality (0..1) of its last pose.
    pub quality: Option<f64>,
}

/// `shoal/tracker/status`: what `shoal track` sees, once a second.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TrackerStatus {
    /// Frames tracked since start.
    pub frames: u64,
    /// Frames tracked per second over the last status period.
    pub fps: f64,
    /// From a frame's time to its poses leaving (ms): the last period's
    /// median and worst.
    pub latency_ms_p50: f64,
    pub latency_ms_max: f64,
    /// Poses not published because the Zenoh side failed them.
    pub dropped: u64,
    pub fish: Vec<FishTrackStatus>,
    /// The calibration's reprojection error (rms over its points, mm).
    pub calibration_rms_mm: Option<f64>,
    /// Set once the stream of frames has ended or failed, with why.
    pub ended: Option<String>,
    /// When this status was published (UNIX seconds).
    pub t_s: f64,
}

/// `shoal/fish/{id}/sim/truth`: where a simulated fish really is (its physics),
/// without the overhead camera's noise: the ground truth tests and benchmarks
/// score the twin against. Published beside `observed`, at the tracker's rate.
/// Only a simulated fish has one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct SimTruth {
    /// The fish (`id` in logs of schema version 2 and before: still read).
    #[serde(alias = "id")]
    pub fish: FishId,
    /// When: the same clock as [`ObservedPose::t_s`] (UNIX seconds), so the two
    /// can be paired.
    pub t_s: f64,
    /// Seconds of physics simulated since the fish started.
    pub sim_t_s: f64,
    /// The fish's servo tick of the last sample stepped: the pose of the
    /// twin's state at the same `tick`, for pairing them exactly. (Absent for
    /// an emulated Nano, whose tick the simulator does not see.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick: Option<u64>,
    /// O' (the head / active body plate), as the twin's `x_m`, `y_m`.
    pub x_m: f64,
    pub y_m: f64,
    /// Heading of the head, wrapped to (-180, 180].
    pub heading_deg: f64,
    /// Forward speed averaged over ~0.5 s, as the twin's `speed_m_s`.
    pub speed_m_s: f64,
    /// A wall of the tank touched the fish in the last physics step.
    pub wall_contact: bool,
    /// Another fish touched it in the last physics step (absent from
    /// recordings older than fish-fish contact: false).
    #[serde(default)]
    pub fish_contact: bool,
}

/// `shoal/fish/{id}/twin/placed`: the twin service moved a twin that had not
/// swum yet to where a tracker saw the fish. An input of the twin, like its
/// servo samples: a replay applies the recorded placement at its tick instead
/// of guessing it again from the tracker's stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinPlacement {
    pub fish: FishId,
    /// The twin took the pose before stepping this servo tick (None: before
    /// its first sample).
    pub before_tick: Option<u64>,
    pub observed: ObservedPose,
}

/// `shoal/fish/{id}/twin/assimilated`: an observation the twin service's
/// estimator took (or gated out), recorded as an input of the twin like the
/// servo samples, so a replay applies it rather than re-deriving it (it depends
/// on when the observation arrived between two servo batches).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinAssimilation {
    pub fish: FishId,
    /// Observations the estimator had taken (accepted or gated) before this
    /// one: a replay seeded from a checkpoint skips those already in it.
    pub seq: u64,
    /// Taken before stepping this servo tick.
    pub before_tick: Option<u64>,
    /// The observation's time.
    pub t_s: f64,
    /// Observed minus twin at the observation's time: x, y (m), heading (deg).
    pub innovation: [f64; 3],
    /// Whether the gate let it in (the replay recomputes it and must agree).
    pub accepted: bool,
    /// Its squared Mahalanobis distance.
    pub chi2: f64,
}

/// `shoal/fish/{id}/twin/residual`: twin minus observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinResidual {
    /// The fish (`id` in logs of schema version 2 and before: still read).
    #[serde(alias = "id")]
    pub fish: FishId,
    pub t_s: f64,
    pub position_error_m: f64,
    /// Twin heading minus observed heading, wrapped to (-180, 180].
    pub heading_error_deg: f64,
}

/// What a mission asks a fish to do (REST and Zenoh; contract).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum MissionRequest {
    /// Swim for a duration or a distance (one of them; neither: until replaced).
    Swim {
        /// Tail-beat frequency (the servo's limit is 3.5 Hz).
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 3.5))]
        frequency_hz: f64,
        /// Bend amplitude of the active body, Phi.
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 80.0))]
        amplitude_deg: f64,
        /// Steering offset of the bend: |bias_deg| + amplitude_deg <= 80.
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = -80.0, maximum = 80.0))]
        bias_deg: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 3600.0))]
        duration_s: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 100.0))]
        distance_m: Option<f64>,
    },
    /// Turn by an angle, closed on the heading.
    Turn {
        direction: crate::TurnDirection,
        #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 360.0))]
        angle_deg: f64,
    },
    /// Swim to a point of the tank: x_m and y_m within the configured tank, less
    /// its margin (2 m x 1 m with 0.03 m by default).
    Goto { x_m: f64, y_m: f64 },
    /// Stop the tail.
    Stop,
    /// Driving by hand (the dashboard's keyboard and gamepad): swim like this
    /// while the operator holds the control. A drive sent to a fish that is
    /// already driving renews that mission in place (same id, new
    /// parameters); with no drive for [`DRIVE_LEASE_S`] the fish stops and
    /// the mission succeeds: a dead-man kept by the server, so a closed tab
    /// or a lost network stops the fish too. Each drive is judged by the
    /// fence as what would happen if it were the last: its lease, then the
    /// coast.
    Drive {
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 3.5))]
        frequency_hz: f64,
        #[cfg_attr(feature = "openapi", schema(minimum = 0.0, maximum = 80.0))]
        amplitude_deg: f64,
        /// Steering: |bias_deg| + amplitude_deg <= 80.
        #[serde(default)]
        #[cfg_attr(feature = "openapi", schema(minimum = -80.0, maximum = 80.0))]
        bias_deg: f64,
    },
}

impl MissionRequest {
    /// The kind, as the JSON's `kind` names it.
    pub fn kind(&self) -> &'static str {
        match self {
            MissionRequest::Swim { .. } => "swim",
            MissionRequest::Turn { .. } => "turn",
            MissionRequest::Goto { .. } => "goto",
            MissionRequest::Stop => "stop",
            MissionRequest::Drive { .. } => "drive",
        }
    }

    /// The gait a swim or a drive runs (None for a turn, a goto or a stop,
    /// whose gaits a controller chooses as it goes).
    pub fn swim_gait(&self) -> Option<Gait> {
        match *self {
            MissionRequest::Swim {
                frequency_hz,
                amplitude_deg,
                bias_deg,
                ..
            }
            | MissionRequest::Drive {
                frequency_hz,
                amplitude_deg,
                bias_deg,
            } => Some(Gait::Swim {
                frequency_hz,
                amplitude_deg,
                bias_deg,
            }),
            _ => None,
        }
    }
}

/// How long a drive lasts without a renewal (contract: the dashboard renews
/// every 0.2 s while a key or stick is held).
pub const DRIVE_LEASE_S: f64 = 0.5;

#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum MissionState {
    Queued,
    Running,
    Succeeded,
    Failed,
    Aborted,
}

impl MissionState {
    pub fn is_final(self) -> bool {
        matches!(
            self,
            MissionState::Succeeded | MissionState::Failed | MissionState::Aborted
        )
    }

    /// How far along a mission is: queued, running, ended. A mission only ever
    /// moves forward, so a copy of lower stage is older news.
    pub fn stage(self) -> u8 {
        match self {
            MissionState::Queued => 0,
            MissionState::Running => 1,
            _ => 2,
        }
    }
}

impl Mission {
    /// Whether `self` may replace `known`, a copy of the same mission learned
    /// earlier. Copies arrive by several roads (a query's reply, the Zenoh
    /// status key, a periodic list) and not in order: a list taken before an
    /// abort and read after it must not bring the mission back to life.
    pub fn supersedes(&self, known: &Mission) -> bool {
        self.state.stage() >= known.state.stage()
    }
}

/// A mission and its state (contract: `shoal/fish/{id}/mission`, the REST API).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Mission {
    pub id: String,
    pub fish: FishId,
    /// The request, flattened: `kind` and its parameters.
    #[serde(flatten)]
    pub request: MissionRequest,
    pub state: MissionState,
    /// Why it failed or was aborted; on a success, a note (a swim the fence
    /// cut short says so and why).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub created_s: f64,
    pub started_s: Option<f64>,
    pub ended_s: Option<f64>,
    /// Fleet missions share a group id, started together.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<String>,
    /// The plan it runs, as the planner chose it from the fish's twin when
    /// the mission was accepted (None: run as asked, unplanned).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<Plan>,
    /// How many times it was planned again because the fish parted from its
    /// plan by more than the tolerance.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub replans: u32,
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

/// `shoal/missions/new` query payload.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct MissionSubmit {
    /// One fish, or several started together (a fleet mission).
    pub fish: Vec<FishId>,
    pub mission: MissionRequest,
}

/// One step of a gait program: `gait` (the `cmd` contract's JSON) run for
/// `duration_s`.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct TimedGait {
    pub gait: Gait,
    pub duration_s: f64,
}

/// The most gaits a program may hold, and its longest total duration.
pub const MAX_PROGRAM_GAITS: usize = 100;
pub const MAX_PROGRAM_S: f64 = 600.0;

/// `shoal/fish/{id}/twin/predict` query payload (contract): a mission, or a
/// program of gaits, to fly ahead on the fish's live twin (exactly one of
/// the two). `POST /api/fish/{id}/predict` takes the mission alone (the same
/// body as a mission) or `{"gaits": [...]}`, and the horizon as a query
/// parameter.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct PredictRequest {
    /// A mission, flown with the missions' own controller in closed loop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mission: Option<MissionRequest>,
    /// Or gaits run one after another, open loop (no controller), then the
    /// tail straight while the fish coasts to rest.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gaits: Vec<TimedGait>,
    /// Longest mission time flown (the coast to rest after it comes on top);
    /// default 60 s, at most 600 s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon_s: Option<f64>,
    /// The tank and margin to judge the flight against; default: the twin
    /// service's own walls with the default 0.03 m margin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tank: Option<crate::Tank>,
    /// Where the other fish are to be meanwhile (the missions service's
    /// reservations: their accepted plans, and the fish at rest): a plan
    /// keeps clear of every one, waiting first if it must. Empty: the tank
    /// is the fish's alone (the predict route's default).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub avoid: Vec<Reservation>,
}

/// A fish's place in the tank over time, reserved for it (contract): an
/// accepted plan's predicted path with its coast, or a fish at rest (one
/// point). Times are seconds from the moment the request is made; before its
/// first point the fish is at the first, after its last at the last (at
/// rest). Open-RMF's schedule, for fish.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Reservation {
    pub fish: FishId,
    /// At least one point, in time order.
    pub path: Vec<PathPoint>,
}

impl Reservation {
    /// At most this many reservations in one request, and points in one.
    pub const MAX_COUNT: usize = 256;
    pub const MAX_POINTS: usize = 4000;

    /// A plan's predicted `path` (times from the plan's start; never empty:
    /// a plan's path ends at its rest point) that started `started_s_ago`
    /// seconds before the request (negative: it starts that much later),
    /// from now on: the points already behind the fish dropped but the one
    /// it is past (the fish is between it and the next).
    pub fn of_path(fish: FishId, path: &[PathPoint], started_s_ago: f64) -> Reservation {
        let first_ahead = path.partition_point(|p| p.t_s - started_s_ago < 0.0);
        let from = first_ahead.min(path.len()).saturating_sub(1);
        let path = path[from..]
            .iter()
            .map(|p| PathPoint {
                t_s: p.t_s - started_s_ago,
                ..*p
            })
            .collect();
        Reservation { fish, path }
    }

    /// A fish at rest where it is.
    pub fn at_rest(fish: FishId, x_m: f64, y_m: f64, heading_deg: f64) -> Reservation {
        Reservation {
            fish,
            path: vec![PathPoint {
                t_s: 0.0,
                x_m,
                y_m,
                mean_heading_deg: heading_deg,
                speed_m_s: 0.0,
            }],
        }
    }

    /// Refuse a reservation the planner cannot use, naming the value.
    pub fn validate(&self) -> Result<(), String> {
        if self.path.is_empty() || self.path.len() > Self::MAX_POINTS {
            return Err(format!(
                "avoid: fish {}'s reservation has {} points: 1..={}",
                self.fish,
                self.path.len(),
                Self::MAX_POINTS
            ));
        }
        for (i, p) in self.path.iter().enumerate() {
            let finite = [p.t_s, p.x_m, p.y_m, p.mean_heading_deg, p.speed_m_s]
                .iter()
                .all(|v| v.is_finite());
            if !finite {
                return Err(format!(
                    "avoid: fish {}'s point {i} is not a number: {p:?}",
                    self.fish
                ));
            }
            if i > 0 && p.t_s < self.path[i - 1].t_s {
                return Err(format!(
                    "avoid: fish {}'s point {i} at {} s comes before the one before it ({} s)",
                    self.fish,
                    p.t_s,
                    self.path[i - 1].t_s
                ));
            }
        }
        Ok(())
    }
}

impl PredictRequest {
    /// A program of gaits that can be flown: at most [`MAX_PROGRAM_GAITS`],
    /// each valid for a servo reaching `max_servo_deg` and lasting 0 < d, all together at most
    /// [`MAX_PROGRAM_S`]. The error names the gait and the value.
    pub fn validate_gaits(gaits: &[TimedGait], max_servo_deg: f64) -> Result<(), String> {
        if gaits.len() > MAX_PROGRAM_GAITS {
            return Err(format!(
                "gaits: {} gaits, at most {MAX_PROGRAM_GAITS}",
                gaits.len()
            ));
        }
        let mut total = 0.0;
        for (i, g) in gaits.iter().enumerate() {
            if !(g.duration_s.is_finite() && g.duration_s > 0.0) {
                return Err(format!(
                    "gaits[{i}].duration_s = {} must be a positive number of seconds",
                    g.duration_s
                ));
            }
            g.gait
                .validate(max_servo_deg)
                .map_err(|e| format!("gaits[{i}].gait: {e}"))?;
            total += g.duration_s;
        }
        if total > MAX_PROGRAM_S {
            return Err(format!(
                "gaits: {total} s in all, at most {MAX_PROGRAM_S} s"
            ));
        }
        Ok(())
    }
}

/// One instant of a predicted flight.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct PathPoint {
    /// Seconds since the start of the flight.
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    /// The head's heading averaged over the last flapping cycle (the head
    /// swings +-20 deg with each stroke), unwrapped, counter-clockwise from +x.
    pub mean_heading_deg: f64,
    pub speed_m_s: f64,
}

/// A point of the tank at a time of a flight.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct FlightEvent {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
}

/// What the fence makes of a mission (contract).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(tag = "verdict", rename_all = "snake_case")]
pub enum FenceVerdict {
    /// It keeps the fish's head the margin off every wall (or, from inside
    /// the margin, no closer than it was), coast included.
    Fits,
    /// A swim that fits only shorter: it runs `duration_s` and stops, so that
    /// its coast ends inside the margin.
    CutShort { duration_s: f64, reason: String },
    /// It does not fit; `advice` names a mission that does, if one was
    /// found, and `instead` is that mission, to submit as it is: at once, or,
    /// with `instead_after_s`, that many seconds from now (nothing fits while
    /// the fish coasts on, and the twin predicts `instead` fits then).
    Refused {
        reason: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        advice: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        instead: Option<MissionRequest>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        instead_after_s: Option<f64>,
    },
}

/// One step of a [`Plan`], run in order by the missions service's executor
/// (and by the predictor that chose it: `shoal_pilot::plan`).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(tag = "step", rename_all = "snake_case", deny_unknown_fields)]
pub enum PlanStep {
    /// A mission's own controller, as the mission asked (a swim, a stop, a
    /// drive) or to a point the plan chose (a goto aimed short of the asked
    /// point by the coast that follows).
    Mission { mission: MissionRequest },
    /// Turn until the fish's mean heading is `heading_deg` from where it
    /// pointed when the plan started (counter-clockwise positive), turning
    /// `direction`: a plan's turns are measured from its start, so a turn
    /// after a braking hold or a goto still ends where the ask said. `fine`:
    /// sized beats only, each from a settled fish (slower, and it travels
    /// and speeds the fish far less than the paper's full cycles).
    Turn {
        direction: crate::TurnDirection,
        heading_deg: f64,
        #[serde(default)]
        fine: bool,
    },
    /// A gait run open loop for `duration_s` (the `cmd` contract's JSON):
    /// beat cycles of a turn program, or the tail held bent (a `servo` gait),
    /// whose drag brakes the fish while it yaws it towards the bend.
    Gait { gait: crate::Gait, duration_s: f64 },
    /// The tail straight until the fish has slowed below `below_m_s` over a
    /// second, or for at most `max_s`: a mission that ends with a glide has
    /// succeeded only once the fish has slowed.
    Glide { below_m_s: f64, max_s: f64 },
}

/// How a mission will be flown: the steps the planner chose, from the fish's
/// live twin, and the flight it predicts for them (contract).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Plan {
    pub steps: Vec<PlanStep>,
    /// The predicted flight, steps and coast, every 0.2 s (times from the
    /// plan's start; positions to the millimetre).
    pub path: Vec<PathPoint>,
    /// Where the fish is predicted to come to rest.
    pub end: PathPoint,
    /// When the steps are predicted to end (s from the start).
    pub steps_end_s: f64,
    /// How many candidate plans the planner flew to choose this one.
    pub candidates: u32,
    /// What the plan was chosen for, in words ("as asked", "braked first",
    /// "aimed 0.21 m short of the point for the glide", ...).
    pub why: String,
}

/// `shoal/fish/{id}/twin/predict` reply (contract): the mission flown from a
/// clone of the fish's live twin (its state and parameters) with the missions'
/// own controller in closed loop, in the twin's walls.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Prediction {
    pub fish: FishId,
    /// "twin": from the fish's live twin; "rest": no twin state was at hand,
    /// flown from rest at the fish's last pose.
    pub from: String,
    /// The twin's time and servo tick the flight starts from.
    pub from_t_s: f64,
    pub from_tick: u64,
    /// 10 Hz, mission and coast, at most 2,000 points.
    pub path: Vec<PathPoint>,
    /// When the controller finished (None: still running at the horizon).
    pub mission_end_s: Option<f64>,
    /// "succeeded", "failed: why", or "running" at the horizon.
    pub outcome: String,
    /// At the end of the coast (at rest, or at the horizon).
    pub end: PathPoint,
    /// The first touch of a wall, if the twin predicts one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_contact: Option<FlightEvent>,
    /// The head's least distance to a wall over the flight (m), and where.
    pub least_clearance_m: f64,
    pub least_clearance_at: FlightEvent,
    pub fence: FenceVerdict,
    /// The plan that would run (a mission that fits; None for a refusal and
    /// for a program of gaits). `path` above is its flight.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<Plan>,
    /// The other fish the plan was kept clear of (their reservations, from
    /// the missions service); empty when it was planned as if alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub avoided: Vec<FishId>,
    /// What predicting cost on the twin service (ms).
    pub compute_ms: f64,
}

// ---- the recorder's logs (`{root}/recorder/logs`, `.../timeline`; GET /api/logs) ----

/// One log file of the recorder's directory.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogFile {
    pub name: String,
    pub bytes: u64,
    /// When it was last written (UNIX seconds).
    pub modified_s: f64,
}

/// A twin state on the timeline (the fields the page draws).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimelineTwin {
    /// UNIX seconds, when the recorder got it.
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    pub speed_m_s: f64,
    pub servo_deg: f64,
    pub phi_deg: f64,
    pub midline_m: Vec<[f64; 2]>,
}

#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimelinePose {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
}

#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimelineMission {
    pub t_s: f64,
    pub mission: Mission,
}

/// One log's fleet on a timeline.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Timeline {
    pub name: String,
    /// First and last message (UNIX seconds).
    pub start_s: f64,
    pub end_s: f64,
    /// Per fish (its id as the key).
    #[cfg_attr(feature = "openapi", schema(value_type = std::collections::HashMap<String, Vec<TimelineTwin>>))]
    pub twin: std::collections::BTreeMap<u8, Vec<TimelineTwin>>,
    #[cfg_attr(feature = "openapi", schema(value_type = std::collections::HashMap<String, Vec<TimelinePose>>))]
    pub observed: std::collections::BTreeMap<u8, Vec<TimelinePose>>,
    /// Every update of every mission, in time order.
    pub missions: Vec<TimelineMission>,
    /// Messages read, and what ended the reading early (a file still being
    /// written or cut by a crash).
    pub messages: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missions_kind_is_its_json_tag_and_only_swims_and_drives_have_a_gait() {
        let swim = Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 30.0,
            bias_deg: 5.0,
        };
        let all = [
            (
                MissionRequest::Swim {
                    frequency_hz: 2.0,
                    amplitude_deg: 30.0,
                    bias_deg: 5.0,
                    duration_s: Some(3.0),
                    distance_m: None,
                },
                Some(swim),
            ),
            (
                MissionRequest::Drive {
                    frequency_hz: 2.0,
                    amplitude_deg: 30.0,
                    bias_deg: 5.0,
                },
                Some(swim),
            ),
            (
                MissionRequest::Turn {
                    direction: crate::TurnDirection::Left,
                    angle_deg: 90.0,
                },
                None,
            ),
            (MissionRequest::Goto { x_m: 1.0, y_m: 0.5 }, None),
            (MissionRequest::Stop, None),
        ];
        for (request, gait) in all {
            let json = serde_json::to_value(request).unwrap();
            assert_eq!(json["kind"], request.kind(), "{json}");
            assert_eq!(request.swim_gait(), gait, "{json}");
        }
    }

    /// Schema version 3 renamed the fish's field `id` to `fish`: logs of
    /// version 2 and before still read, and what is written says `fish`.
    #[test]
    fn poses_of_older_logs_still_read_and_new_ones_say_fish() {
        let old = r#"{"id": 3, "t_s": 1.5, "x_m": 0.4, "y_m": 0.6, "heading_deg": 12.0, "source": "camera"}"#;
        let pose: ObservedPose = serde_json::from_str(old).expect("a version-2 pose");
        assert_eq!(pose.fish.get(), 3);
        let written = serde_json::to_value(&pose).unwrap();
        assert_eq!(written["fish"], 3);
        assert!(written.get("id").is_none(), "{written}");
    }
}
