//! A played scenario as an MCAP file, written by the recorder's own writer
//! (the channels, schemas, chunking and metadata of `shoal record`), with
//! the fleet's times (virtual, or the wall clock's on the real stack) as
//! log times. So `shoal replay`, `shoal log info`, the dashboard's log
//! timeline and Foxglove open it as they open a recording of the real
//! stack, and the same scenario and seed write the same bytes.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::{Duration, Instant};

use shoal_recorder::writer::{Incoming, Writer};
use shoal_recorder::RecorderConfig;
use zenoh::bytes::Encoding;

use crate::fleet::Record;

/// Write `records` to `path` (replacing it).
pub fn write_mcap(records: &[Record], path: &Path) -> Result<PathBuf, String> {
    let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    std::fs::create_dir_all(&dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
    // The writer names its files by the wall clock; it writes into a
    // private directory and the file is moved to its name after.
    let scratch = dir.join(format!(
        ".{}.partial",
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    let _ = std::fs::remove_dir_all(&scratch);
    let mut config = RecorderConfig::new(&scratch);
    config.rotate_bytes = None;
    config.rotate_after = None;
    config.prefix = "scenario".into();
    let mut writer = Writer::new(
        config,
        shoal_recorder::open_file(),
        Box::new(|_| {}),
        Arc::new(AtomicU64::new(0)),
    );
    // Instants for the writer's timers from the records' own times (virtual
    // or wall): only their differences count.
    let base = Instant::now();
    let start_ns = records.iter().map(|r| r.t_ns).min().unwrap_or(0);
    let json = Encoding::APPLICATION_JSON;
    let raw = Encoding::APPLICATION_OCTET_STREAM;
    for r in records {
        let now = base + Duration::from_nanos(r.t_ns.saturating_sub(start_ns));
        writer.tick(now);
        writer.on_sample(
            Incoming {
                key: &r.key,
                encoding: if r.raw { &raw } else { &json },
                payload: &r.payload,
                timestamp_ns: Some(r.t_ns),
                received_ns: r.t_ns,
            },
            now,
        );
    }
    let status = writer.finish();
    if let Some(e) = status.error {
        return Err(e);
    }
    let written = std::fs::read_dir(&scratch)
        .map_err(|e| format!("reading {}: {e}", scratch.display()))?
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .ok_or_else(|| format!("the writer left no file in {}", scratch.display()))?;
    std::fs::rename(&written, path).map_err(|e| format!("moving it to {}: {e}", path.display()))?;
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(path.to_path_buf())
}
