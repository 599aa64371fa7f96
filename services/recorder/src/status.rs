//! What the recorder says about itself on `{root}/recorder/status`.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RecorderState {
    /// Writing to `file`.
    Recording,
    /// The last write or file open failed (see `error`); samples arriving now
    /// are counted in `lost_write_error`. The recorder retries a new file every
    /// flush interval.
    Error,
    /// Shut down; the last file is finished (summary and index written).
    Stopped,
}

/// `{root}/recorder/status`: published on every change of state or file and every
/// few seconds while recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RecorderStatus {
    pub state: RecorderState,
    /// The file being written (or last written).
    pub file: Option<String>,
    /// Files opened since start (rotation makes more than one).
    pub files: u64,
    /// Samples written into MCAP files since start.
    pub messages_written: u64,
    /// Bytes of the files written since start (the current one up to its last flush).
    pub bytes_written: u64,
    /// Samples dropped because the writer fell behind (its queue was full).
    pub dropped_queue_full: u64,
    /// Samples lost because a file could not be opened or written.
    pub lost_write_error: u64,
    /// Samples that carried no Zenoh timestamp: their log time is the time the
    /// recorder received them.
    pub without_timestamp: u64,
    /// The last error, in words, naming the file; kept after recovery.
    pub error: Option<String>,
    /// When this status was published, seconds since the UNIX epoch.
    pub t_s: f64,
}

impl Default for RecorderStatus {
    fn default() -> Self {
        Self {
            state: RecorderState::Recording,
            file: None,
            files: 0,
            messages_written: 0,
            bytes_written: 0,
            dropped_queue_full: 0,
            lost_write_error: 0,
            without_timestamp: 0,
            error: None,
            t_s: 0.0,
        }
    }
}
