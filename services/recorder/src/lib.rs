//! shoal-recorder: everything under `{root}/**` on Zenoh into MCAP files, and MCAP
//! files back onto Zenoh (DESIGN §7).
//!
//! The recorder subscribes to `{root}/**` and writes every sample: one channel per
//! key, JSON messages with `jsonschema` schemas generated from the shoal-proto
//! types, `foxglove.SceneUpdate` on the scene channels, raw radio frames on their
//! own schema-less channels ([`catalog`] says which key goes where and why).
//! The message log time and publish time are the sample's Zenoh timestamp; a
//! sample without one (its publisher and every hop had timestamping off) gets the
//! time the recorder received it, and is counted in
//! [`RecorderStatus::without_timestamp`]. Open the recorder's session with
//! [`enable_timestamping`] and Zenoh stamps every sample on arrival.
//!
//! Crash safety: chunks are zstd-compressed, and the writer finishes the open
//! chunk and flushes the file every `flush_every` (1 s): a SIGKILL loses at most
//! that interval; `shoal log recover` rewrites the rest into a valid file.
//! Shutdown (the token; SIGINT/SIGTERM in the binary) finishes the file: last
//! chunk, summary, indexes, footer.
//!
//! The Zenoh callback does no I/O: it stamps the receive time and hands the sample
//! to a bounded queue; one writer thread ([`writer`]) does the MCAP work. When the
//! queue is full the sample is dropped and counted, never silently.
//! Failures (a full disk, a file that cannot be created) are logged and published
//! on `{root}/recorder/status` ([`RecorderStatus`]); the writer retries a new file
//! every flush interval and counts what it could not write.
//!
//! # Layout
//! - [`catalog`]: key -> channel: schema name and document, message encoding.
//! - [`foxglove`]: the `foxglove.SceneUpdate` schema.
//! - [`status`]: [`RecorderStatus`], what the recorder publishes about itself.
//! - [`writer`]: the MCAP writer: flush timer, rotation, file names, failures.
//! - [`read`]: reading logs back: every message in order, `info`, `recover`.
//! - [`replay`]: MCAP -> Zenoh with the original timing; re-running the twin.
//! - [`calibrate`]: fitting a fish's twin parameters to a recorded session.
//! - [`start`] / [`run`]: the service.
//!
//! # Known limitations
//! - A flush is a `write(2)`, not an `fsync`: it survives the process being
//!   killed, not a power cut of the machine.
//! - Log time has the resolution and the clock of whoever stamped the sample (the
//!   publisher's session, a router, or the recorder's own session). Without
//!   timestamping anywhere, samples of different publishers are ordered by
//!   arrival at the recorder.
//! - Zenoh queries and their replies (`cmd` queries and their `CmdOutcome`, the
//!   missions queryables) and liveliness tokens are not samples of `{root}/**`
//!   and are not recorded; a `cmd` sent as a query is not on record.
//! - A JSON channel's messages are replayed with encoding `application/json`
//!   and a raw channel's with the Zenoh encoding of its first sample: a key
//!   whose publishers use different encodings is replayed with one of them.
//! - Non-finite floats (NaN) serialise as JSON `null`, which the generated
//!   schemas (`"type": "number"`) do not accept.

pub mod calibrate;
pub mod catalog;
pub mod foxglove;
pub mod library;
pub mod read;
pub mod replay;
pub mod status;
pub mod writer;

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, RecvTimeoutError, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use shoal_proto::Keys;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::sample::Sample;
use zenoh::Session;

pub use status::{RecorderState, RecorderStatus};
pub use writer::{open_file, OpenFile};

#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Where the files go (created if missing).
    pub dir: PathBuf,
    /// The fleet's keys: what to subscribe to, and how to classify keys.
    pub keys: Keys,
    /// Start a new file once this one holds this many bytes (None: never).
    pub rotate_bytes: Option<u64>,
    /// Start a new file once this one is this old (None: never).
    pub rotate_after: Option<Duration>,
    /// Finish the open chunk and flush the file this often: what a crash loses.
    pub flush_every: Duration,
    /// How often to publish the status while nothing else happens.
    pub status_every: Duration,
    /// Samples the queue between Zenoh and the writer holds; beyond, they are
    /// dropped and counted. 2^16 is more than half a second at 100k msg/s.
    pub queue: usize,
    /// Uncompressed bytes per chunk before it is compressed and written.
    pub chunk_bytes: u64,
    /// File names are `{prefix}-{UTC time}-{n}.mcap`.
    pub prefix: String,
}

impl RecorderConfig {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            keys: Keys::default(),
            rotate_bytes: Some(512 * 1024 * 1024),
            rotate_after: Some(Duration::from_secs(3600)),
            flush_every: Duration::from_secs(1),
            status_every: Duration::from_secs(5),
            queue: 1 << 16,
            chunk_bytes: 1024 * 1024,
            prefix: "shoal".into(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("recorder config: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(#[from] zenoh::Error),
    #[error("the recorder's writer thread failed: {0}")]
    Thread(String),
}

/// Ask Zenoh to stamp every sample that reaches this session without a
/// timestamp (and to stamp this session's own publications). Call it on the
/// config of the session given to the recorder.
pub fn enable_timestamping(config: &mut zenoh::Config) -> Result<(), RecorderError> {
    config
        .insert_json5("timestamping/enabled", "true")
        .map_err(|e| RecorderError::Config(format!("timestamping/enabled = true: {e}")))
}

enum Msg {
    Sample(Sample, u64),
    Stop,
}

/// A running recorder.
pub struct RecorderHandle {
    /// The latest status (also published on Zenoh).
    pub status: watch::Receiver<RecorderStatus>,
    queue: std::sync::mpsc::SyncSender<Msg>,
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
    thread: Option<std::thread::JoinHandle<RecorderStatus>>,
    publisher: Option<JoinHandle<()>>,
    /// Answers the queries about its logs.
    library: Option<JoinHandle<()>>,
    received: Arc<AtomicU64>,
}

impl Drop for RecorderHandle {
    fn drop(&mut self) {
        // A handle dropped without stop() stops answering about its logs.
        if let Some(library) = self.library.take() {
            library.abort();
        }
    }
}

impl RecorderHandle {
    /// Samples the Zenoh callback has received so far (queued or dropped), not
    /// counting the recorder's own status: a caller sees when the recorder hears
    /// the network.
    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }

    /// Stop recording: finish the file, publish the final status, return it.
    pub async fn stop(mut self) -> Result<RecorderStatus, RecorderError> {
        if let Some(library) = self.library.take() {
            library.abort();
        }
        if let Some(sub) = self.subscriber.take() {
            let _ = sub.undeclare().await;
        }
        // Blocks only while the queue is full, which the writer is draining.
        let queue = self.queue.clone();
        let _ = tokio::task::spawn_blocking(move || queue.send(Msg::Stop).is_ok()).await;
        let thread = self.thread.take();
        let status = tokio::task::spawn_blocking(move || match thread {
            Some(t) => t
                .join()
                .map_err(|_| RecorderError::Thread("it panicked".into())),
            None => Err(RecorderError::Thread("already stopped".into())),
        })
        .await
        .map_err(|e| RecorderError::Thread(e.to_string()))??;
        if let Some(p) = self.publisher.take() {
            let _ = p.await;
        }
        Ok(status)
    }
}

fn unix_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Start recording `{root}/**` of `session` (see the crate docs).
pub async fn start(
    config: RecorderConfig,
    session: Session,
) -> Result<RecorderHandle, RecorderError> {
    start_with(config, session, writer::open_file()).await
}

/// As [`start`], with the function that opens each file (tests use it to fail).
pub async fn start_with(
    config: RecorderConfig,
    session: Session,
    open: OpenFile,
) -> Result<RecorderHandle, RecorderError> {
    if config.flush_every.is_zero() {
        return Err(RecorderError::Config(
            "the flush interval must be above 0 s".into(),
        ));
    }
    if config.rotate_bytes == Some(0) || config.rotate_after.is_some_and(|d| d.is_zero()) {
        return Err(RecorderError::Config(
            "rotation limits must be above 0 (leave them out to never rotate)".into(),
        ));
    }
    let (tx, rx) = sync_channel::<Msg>(config.queue.max(1));
    let dropped = Arc::new(AtomicU64::new(0));

    // Status: from the writer thread to Zenoh and the watch channel.
    let (status_tx, mut status_rx) = mpsc::unbounded_channel::<RecorderStatus>();
    let (watch_tx, watch_rx) = watch::channel(RecorderStatus::default());
    let status_key = config.keys.recorder_status();
    let pub_session = session.clone();
    let publisher = tokio::spawn(async move {
        while let Some(status) = status_rx.recv().await {
            let _ = watch_tx.send(status.clone());
            if let Ok(json) = serde_json::to_vec(&status) {
                if let Err(e) = pub_session
                    .put(&status_key, json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .await
                {
                    tracing::warn!("cannot publish the recorder status on {status_key}: {e}");
                }
            }
        }
    });

    let report: writer::Report = Box::new(move |s: &RecorderStatus| {
        let _ = status_tx.send(s.clone());
    });
    // Subscribe first, so the writer's first status (file opened) is on record.
    let queue = tx.clone();
    let drops = Arc::clone(&dropped);
    let received = Arc::new(AtomicU64::new(0));
    let count = Arc::clone(&received);
    let own_status = config.keys.recorder_status();
    let subscriber = session
        .declare_subscriber(config.keys.everything())
        .callback(move |sample: Sample| {
            let now = unix_ns(SystemTime::now());
            if sample.key_expr().as_str() != own_status {
                count.fetch_add(1, Ordering::Relaxed);
            }
            match queue.try_send(Msg::Sample(sample, now)) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    // Counted here, reported in the status (a log line per drop
                    // would make a slow disk slower).
                    drops.fetch_add(1, Ordering::Relaxed);
                }
                Err(TrySendError::Disconnected(_)) => {}
            }
        })
        .await?;
    let mut w = writer::Writer::new(config.clone(), open, report, Arc::clone(&dropped));
    let thread = std::thread::Builder::new()
        .name("shoal-recorder".into())
        .spawn(move || {
            loop {
                let timeout = w.next_deadline().saturating_duration_since(Instant::now());
                match rx.recv_timeout(timeout) {
                    Ok(Msg::Sample(sample, received_ns)) => {
                        let payload = sample.payload().to_bytes();
                        w.on_sample(
                            writer::Incoming {
                                key: sample.key_expr().as_str(),
                                encoding: sample.encoding(),
                                payload: &payload,
                                timestamp_ns: sample.timestamp().map(|t| t.get_time().as_nanos()),
                                received_ns,
                            },
                            Instant::now(),
                        );
                    }
                    Ok(Msg::Stop) | Err(RecvTimeoutError::Disconnected) => break,
                    Err(RecvTimeoutError::Timeout) => {}
                }
                w.tick(Instant::now());
            }
            w.finish()
        })
        .map_err(|e| RecorderError::Thread(format!("cannot start it: {e}")))?;

    // Its logs, for the dashboard's timeline.
    let library = library::answer(&session, config.dir.clone(), config.keys.clone()).await?;
    Ok(RecorderHandle {
        library: Some(library),
        status: watch_rx,
        queue: tx,
        subscriber: Some(subscriber),
        thread: Some(thread),
        publisher: Some(publisher),
        received,
    })
}

/// Record until `shutdown` is cancelled; the file is finished before it returns.
pub async fn run(
    config: RecorderConfig,
    session: Session,
    shutdown: CancellationToken,
) -> Result<RecorderStatus, RecorderError> {
    let handle = start(config, session).await?;
    shutdown.cancelled().await;
    handle.stop().await
}
