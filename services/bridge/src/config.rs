//! What a bridge serves: fish, ports, keys, timing. Keys come from a fleet file
//! or a key file that only its owner can read; the bridge refuses any other.

use std::path::{Path, PathBuf};
use std::time::Duration;

use shoal_proto::fleet::{FleetFile, DEFAULT_BAUD};
use shoal_proto::{FishId, FishKey, Keys};
use shoal_twin::ActiveBodyParams;

/// One fish's radio link.
#[derive(Debug, Clone)]
pub struct FishLinkConfig {
    pub id: FishId,
    /// Serial device path (`/dev/ttyUSB0`, a `/dev/serial/by-id/` link, a sim PTY link).
    pub port: String,
    pub baud: u32,
    pub key: FishKey,
}

/// The link's clocks. Defaults suit the APC220 at 9600 baud (docs/protocol.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkTiming {
    /// A heartbeat goes out when nothing else was sent for this long. 4 Hz: the
    /// fish's 1 s failsafe then needs 4 frames in a row lost to trip.
    pub heartbeat: Duration,
    /// A command not acked within this is sent again (same cmd_id).
    pub retry: Duration,
    /// A command not acked within this has failed.
    pub cmd_timeout: Duration,
    /// The link is "lost" after this long without a valid frame (10 telemetry frames).
    pub link_timeout: Duration,
    /// Reopening a vanished port: first wait, doubling up to `reopen_max`. The cap
    /// keeps "port back -> link up" under a second.
    pub reopen_min: Duration,
    pub reopen_max: Duration,
    /// Link status is published on every change and at this period.
    pub status_period: Duration,
}

impl Default for LinkTiming {
    fn default() -> Self {
        Self {
            heartbeat: Duration::from_millis(250),
            retry: Duration::from_millis(150),
            cmd_timeout: Duration::from_secs(5),
            link_timeout: Duration::from_secs(1),
            reopen_min: Duration::from_millis(50),
            reopen_max: Duration::from_millis(400),
            status_period: Duration::from_secs(1),
        }
    }
}

#[derive(Debug, Clone)]
pub struct BridgeConfig {
    pub fish: Vec<FishLinkConfig>,
    pub keys: Keys,
    pub timing: LinkTiming,
    /// Geometry used to check raw servo commands against the bend limit.
    pub body: ActiveBodyParams,
}

impl BridgeConfig {
    pub fn new(fish: Vec<FishLinkConfig>) -> Self {
        Self {
            fish,
            keys: Keys::default(),
            timing: LinkTiming::default(),
            body: ActiveBodyParams::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path} holds secret keys but others can read it (mode {mode:04o}); run `chmod 600 {path}`"
    )]
    Permissions { path: PathBuf, mode: u32 },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path} lists no fish")]
    Empty { path: PathBuf },
}

/// Read a file that holds secrets, refusing one that group or others can read.
fn read_secret_file(path: &Path) -> Result<String, ConfigError> {
    use shoal_proto::files::{read_secret, SecretFileError};
    read_secret(path).map_err(|e| match e {
        SecretFileError::Read { path, source } => ConfigError::Read { path, source },
        SecretFileError::Exposed { path, mode } => ConfigError::Permissions { path, mode },
    })
}

/// Every fish of a fleet file.
pub fn load_fleet_file(path: &Path) -> Result<Vec<FishLinkConfig>, ConfigError> {
    let text = read_secret_file(path)?;
    let fleet = FleetFile::parse(&text).map_err(|e| ConfigError::Invalid {
        path: path.into(),
        message: e.to_string(),
    })?;
    if fleet.fish.is_empty() {
        return Err(ConfigError::Empty { path: path.into() });
    }
    Ok(fleet
        .fish
        .into_iter()
        .map(|f| FishLinkConfig {
            id: f.id,
            port: f.port,
            baud: f.baud,
            key: f.key,
        })
        .collect())
}

/// One fish from the command line: a port and a key file (64 hex digits).
pub fn single_fish(
    id: FishId,
    port: String,
    baud: Option<u32>,
    key_file: &Path,
) -> Result<FishLinkConfig, ConfigError> {
    let text = read_secret_file(key_file)?;
    let key = FishKey::from_hex(&text).map_err(|e| ConfigError::Invalid {
        path: key_file.into(),
        message: e.to_string(),
    })?;
    Ok(FishLinkConfig {
        id,
        port,
        baud: baud.unwrap_or(DEFAULT_BAUD),
        key,
    })
}
