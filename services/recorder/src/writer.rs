//! The MCAP side of the recorder: one writer, off the Zenoh callback path, that
//! turns samples into messages, flushes on a timer, rotates files by size and
//! age, and turns every I/O failure into a reported state (never a panic, never
//! a silent loss).
//!
//! It is synchronous and single-threaded on purpose: zstd compression and file
//! writes are blocking work, and one thread that owns the file needs no locks.
//! [`crate::start`] feeds it through a bounded queue.

use std::collections::HashMap;
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};
use serde::de::IgnoredAny;

use crate::catalog::{is_json_encoding, Catalog, KeyClass, JSON, JSONSCHEMA, OCTET_STREAM};
use crate::status::{RecorderState, RecorderStatus};
use crate::RecorderConfig;

/// A file the writer can write an MCAP into.
pub trait WriteSeek: Write + Seek + Send {}
impl<T: Write + Seek + Send> WriteSeek for T {}

/// Opens the file of a new segment. The default creates it (refusing to
/// overwrite) behind a 256 KiB buffer; tests pass one that fails on purpose.
pub type OpenFile = Box<dyn FnMut(&Path) -> io::Result<Box<dyn WriteSeek>> + Send>;

/// Publishes a status (the recorder sends it on Zenoh).
pub type Report = Box<dyn FnMut(&RecorderStatus) + Send>;

pub fn open_file() -> OpenFile {
    Box::new(|path: &Path| {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)?;
        Ok(Box::new(io::BufWriter::with_capacity(256 * 1024, f)) as Box<dyn WriteSeek>)
    })
}

/// One sample, as the writer needs it.
pub struct Incoming<'a> {
    pub key: &'a str,
    pub encoding: &'a zenoh::bytes::Encoding,
    pub payload: &'a [u8],
    /// The sample's Zenoh timestamp, nanoseconds since the UNIX epoch.
    pub timestamp_ns: Option<u64>,
    /// When the recorder's callback received it.
    pub received_ns: u64,
}

/// Counts the bytes that reach the file (its size, for rotation), passing
/// everything through.
struct Counting {
    inner: Box<dyn WriteSeek>,
    pos: u64,
    size: Arc<AtomicU64>,
}

impl Write for Counting {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.size.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counting {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.pos)
    }
}

/// One MCAP file being written.
struct Segment {
    path: PathBuf,
    mcap: mcap::Writer<Counting>,
    size: Arc<AtomicU64>,
    opened: Instant,
    /// Distinguishes this segment's channel ids from an earlier segment's.
    generation: u64,
    schemas: HashMap<&'static str, u16>,
}

/// What the writer remembers about a key across files.
struct KeyState {
    class: KeyClass,
    /// The Zenoh encoding of its first sample (channel metadata, and the raw
    /// channel's message encoding).
    zenoh_encoding: String,
    /// Per channel slot (0 = JSON, 1 = raw): the message sequence number of the
    /// last message, continued across rotated files so that readers can check
    /// there is no gap and no duplicate.
    seq: [u32; 2],
    /// Per slot: the channel id in the segment of that generation.
    channel: [Option<(u64, u16)>; 2],
}

pub struct Writer {
    config: RecorderConfig,
    catalog: Catalog,
    open: OpenFile,
    report: Report,
    dropped: Arc<AtomicU64>,
    segment: Option<Segment>,
    keys: HashMap<String, KeyState>,
    status: RecorderStatus,
    /// Bytes of the files already finished.
    bytes_done: u64,
    generation: u64,
    next_flush: Instant,
    next_status: Instant,
    /// When to try opening a file again after a failure.
    retry_at: Option<Instant>,
    /// Per run file counter, the last part of the file names.
    file_index: u64,
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// `err` and its sources, in one line (McapError's own text hides the OS error).
fn chain(err: &dyn std::error::Error) -> String {
    let mut s = err.to_string();
    let mut e = err.source();
    while let Some(inner) = e {
        s.push_str(": ");
        s.push_str(&inner.to_string());
        e = inner.source();
    }
    s
}

impl Writer {
    pub fn new(
        config: RecorderConfig,
        open: OpenFile,
        report: Report,
        dropped: Arc<AtomicU64>,
    ) -> Self {
        let now = Instant::now();
        Self {
            catalog: Catalog::new(&config.keys),
            next_flush: now + config.flush_every,
            next_status: now + config.status_every,
            config,
            open,
            report,
            dropped,
            segment: None,
            keys: HashMap::new(),
            status: RecorderStatus::default(),
            bytes_done: 0,
            generation: 0,
            retry_at: Some(now),
            file_index: 0,
        }
    }

    pub fn status(&self) -> &RecorderStatus {
        &self.status
    }

    /// The earliest time [`Writer::tick`] has something to do.
    pub fn next_deadline(&self) -> Instant {
        let mut t = self.next_flush.min(self.next_status);
        if let Some(r) = self.retry_at {
            t = t.min(r);
        }
        if let (Some(s), Some(age)) = (&self.segment, self.config.rotate_after) {
            t = t.min(s.opened + age);
        }
        t
    }

    fn publish(&mut self) {
        self.status.dropped_queue_full = self.dropped.load(Ordering::Relaxed);
        self.status.bytes_written = self.bytes_done
            + self
                .segment
                .as_ref()
                .map(|s| s.size.load(Ordering::Relaxed))
                .unwrap_or(0);
        self.status.t_s = now_ns() as f64 * 1e-9;
        (self.report)(&self.status);
        self.next_status = Instant::now() + self.config.status_every;
    }

    fn file_name(&mut self) -> PathBuf {
        self.file_index += 1;
        let name = format!(
            "{}-{}-{:04}.mcap",
            self.config.prefix,
            utc_stamp(SystemTime::now()),
            self.file_index
        );
        self.config.dir.join(name)
    }

    /// Open a new segment; on failure report it and schedule a retry.
    fn open_segment(&mut self, now: Instant) {
        self.retry_at = None;
        let path = self.file_name();
        let result = (|| -> Result<(mcap::Writer<Counting>, Arc<AtomicU64>), String> {
            std::fs::create_dir_all(&self.config.dir)
                .map_err(|e| format!("creating {}: {e}", self.config.dir.display()))?;
            let file =
                (self.open)(&path).map_err(|e| format!("creating {}: {e}", path.display()))?;
            let size = Arc::new(AtomicU64::new(0));
            let w = Counting {
                inner: file,
                pos: 0,
                size: Arc::clone(&size),
            };
            let mcap = WriteOptions::new()
                .compression(Some(Compression::Zstd))
                // One thread: the recorder's budget is one core, and multithreaded
                // zstd only pays off on chunks far larger than ours.
                .compression_threads(0)
                .chunk_size(Some(self.config.chunk_bytes))
                .profile("")
                .library(format!("shoal-recorder/{}", env!("CARGO_PKG_VERSION")))
                .create(w)
                .map_err(|e| format!("writing {}: {}", path.display(), chain(&e)))?;
            let mut mcap = mcap;
            // Which meaning the messages' fields have (proto's SCHEMA_VERSION),
            // first in the file so a reader finds it without the summary.
            mcap.write_metadata(&crate::read::schema_metadata())
                .map_err(|e| format!("writing {}: {}", path.display(), chain(&e)))?;
            Ok((mcap, size))
        })();
        match result {
            Ok((mcap, size)) => {
                self.generation += 1;
                tracing::info!("recording to {}", path.display());
                self.segment = Some(Segment {
                    path: path.clone(),
                    mcap,
                    size,
                    opened: now,
                    generation: self.generation,
                    schemas: HashMap::new(),
                });
                self.status.state = RecorderState::Recording;
                self.status.file = Some(path.display().to_string());
                self.status.files += 1;
                self.next_flush = now + self.config.flush_every;
                self.publish();
            }
            Err(e) => self.fail(e, now),
        }
    }

    fn fail(&mut self, error: String, now: Instant) {
        tracing::error!("recorder: {error}; samples are lost until a file can be written again");
        if let Some(s) = self.segment.take() {
            self.bytes_done += s.size.load(Ordering::Relaxed);
            // Dropping a failed mcap writer tries to finish it and ignores the error.
            drop(s);
        }
        self.status.state = RecorderState::Error;
        self.status.error = Some(error);
        self.retry_at = Some(now + self.config.flush_every);
        self.publish();
    }

    /// Finish the current segment: last chunk, summary, index, footer.
    fn close_segment(&mut self) {
        let Some(mut s) = self.segment.take() else {
            return;
        };
        let result = s
            .mcap
            .finish()
            .map_err(|e| chain(&e))
            .map(|_| ())
            .and_then(|()| {
                let mut inner = s.mcap.into_inner();
                inner.flush().map_err(|e| e.to_string())
            });
        self.bytes_done += s.size.load(Ordering::Relaxed);
        match result {
            Ok(()) => tracing::info!("finished {}", s.path.display()),
            Err(e) => {
                let e = format!("finishing {}: {e}", s.path.display());
                tracing::error!("recorder: {e}");
                self.status.state = RecorderState::Error;
                self.status.error = Some(e);
            }
        }
    }

    /// Record one sample.
    pub fn on_sample(&mut self, s: Incoming<'_>, now: Instant) {
        if self.segment.is_none() {
            if self.retry_at.is_some_and(|t| now >= t) {
                self.open_segment(now);
            }
            if self.segment.is_none() {
                self.status.lost_write_error += 1;
                return;
            }
        }
        let time = match s.timestamp_ns {
            Some(t) => t,
            None => {
                self.status.without_timestamp += 1;
                s.received_ns
            }
        };
        if !self.keys.contains_key(s.key) {
            let zenoh_encoding = s.encoding.to_string();
            let class = self.catalog.classify(s.key, &zenoh_encoding);
            self.keys.insert(
                s.key.to_string(),
                KeyState {
                    class,
                    zenoh_encoding,
                    seq: [0; 2],
                    channel: [None; 2],
                },
            );
        }
        let Some(ks) = self.keys.get_mut(s.key) else {
            return;
        };
        let slot = match ks.class {
            KeyClass::Raw => 1,
            _ if serde_json::from_slice::<IgnoredAny>(s.payload).is_ok() => 0,
            _ => 1,
        };
        let Some(seg) = self.segment.as_mut() else {
            return;
        };
        let result = (|| -> mcap::McapResult<()> {
            let channel_id = match ks.channel[slot] {
                Some((g, id)) if g == seg.generation => id,
                _ => {
                    let (schema_id, encoding) = match (&ks.class, slot) {
                        (KeyClass::Json(spec), 0) => {
                            let id = match seg.schemas.get(spec.name) {
                                Some(id) => *id,
                                None => {
                                    let id =
                                        seg.mcap.add_schema(spec.name, JSONSCHEMA, &spec.data)?;
                                    seg.schemas.insert(spec.name, id);
                                    id
                                }
                            };
                            (id, JSON.to_string())
                        }
                        (_, 0) => (0, JSON.to_string()),
                        _ if is_json_encoding(&ks.zenoh_encoding)
                            || ks.zenoh_encoding.is_empty() =>
                        {
                            (0, OCTET_STREAM.to_string())
                        }
                        _ => (0, ks.zenoh_encoding.clone()),
                    };
                    let mut meta = std::collections::BTreeMap::new();
                    meta.insert("zenoh_encoding".to_string(), ks.zenoh_encoding.clone());
                    let id = seg.mcap.add_channel(schema_id, s.key, &encoding, &meta)?;
                    ks.channel[slot] = Some((seg.generation, id));
                    id
                }
            };
            ks.seq[slot] = ks.seq[slot].wrapping_add(1);
            seg.mcap.write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: ks.seq[slot],
                    log_time: time,
                    publish_time: time,
                },
                s.payload,
            )
        })();
        match result {
            Ok(()) => {
                self.status.messages_written += 1;
                let full = self
                    .config
                    .rotate_bytes
                    .is_some_and(|max| seg.size.load(Ordering::Relaxed) >= max);
                if full {
                    self.rotate(now);
                }
            }
            Err(e) => {
                self.status.lost_write_error += 1;
                let path = seg.path.display().to_string();
                self.fail(format!("writing {path}: {}", chain(&e)), now);
            }
        }
    }

    fn rotate(&mut self, now: Instant) {
        self.close_segment();
        self.open_segment(now);
    }

    /// Timers: flush, rotation by age, status, retry after a failure.
    pub fn tick(&mut self, now: Instant) {
        if now >= self.next_flush {
            self.next_flush = now + self.config.flush_every;
            if let Some(seg) = self.segment.as_mut() {
                if let Err(e) = seg.mcap.flush() {
                    let path = seg.path.display().to_string();
                    self.fail(format!("flushing {path}: {}", chain(&e)), now);
                }
            }
        }
        let old = match (&self.segment, self.config.rotate_after) {
            (Some(s), Some(age)) => now >= s.opened + age,
            _ => false,
        };
        if old {
            self.rotate(now);
        }
        if self.segment.is_none() && self.retry_at.is_some_and(|t| now >= t) {
            self.open_segment(now);
        }
        if now >= self.next_status {
            self.publish();
        }
    }

    /// Finish the file and report the final status.
    pub fn finish(mut self) -> RecorderStatus {
        self.close_segment();
        if self.status.state != RecorderState::Error {
            self.status.state = RecorderState::Stopped;
        }
        self.publish();
        self.status
    }
}

/// `20260314T091500.123Z`: UTC, sorts as text in time order, no `:` (which some
/// file systems and tools dislike).
pub fn utc_stamp(t: SystemTime) -> String {
    let d = t.duration_since(UNIX_EPOCH).unwrap_or(Duration::ZERO);
    let secs = d.as_secs();
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, dd) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{dd:02}T{:02}{:02}{:02}.{:03}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60,
        d.subsec_millis()
    )
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian
/// (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_are_utc_and_sort() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101T000000.000Z");
        let t = UNIX_EPOCH + Duration::from_millis(1_709_251_199_999);
        assert_eq!(utc_stamp(t), "20240229T235959.999Z");
        let t2 = t + Duration::from_millis(1);
        assert_eq!(utc_stamp(t2), "20240301T000000.000Z");
        assert!(utc_stamp(t) < utc_stamp(t2));
    }
}
