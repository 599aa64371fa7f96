//! `shoal track` as a service: frames from a V4L2 camera (`/dev/video0`) or a
//! YUV4MPEG2 stream (a camera through ffmpeg, a file, the simulator's camera
//! through a FIFO), each fish found in
//! each frame, its pose published on `{root}/fish/{id}/observed` with the
//! frame's time and a quality; nothing for a fish that is not found (the
//! twin runs on its prediction meanwhile, and the dashboard shows the camera's
//! pose stale). `{root}/tracker/status` says, once a second, which fish are
//! tracked and which are lost, the frame rate and the latency from a frame's
//! time to its poses going out.
//!
//! Reading and tracking run on one thread of their own (they are CPU work on
//! a blocking reader); poses reach Zenoh through a bounded queue, so a slow
//! network drops poses (counted), never stalls the camera.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use shoal_proto::messages::ObservedPose;
pub use shoal_proto::messages::{FishTrackStatus, TrackerStatus};
use shoal_proto::{Keys, Topic};
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

use crate::frame::{Frame, FrameReader};
use crate::tracker::{FishMarkers, Seen, Tracker, TrackerConfig};
use crate::CameraModel;

/// The `source` every pose from `shoal track` carries.
pub const SOURCE: &str = "shoal-track";

#[derive(Debug, Clone)]
pub struct TrackServiceConfig {
    /// A `.y4m` file or FIFO, a V4L2 camera (`/dev/video0`); `-` reads
    /// standard input.
    pub input: PathBuf,
    pub camera: CameraModel,
    pub fish: Vec<FishMarkers>,
    pub tracker: TrackerConfig,
    pub keys: Keys,
    /// The calibration's rms reprojection error, for the status.
    pub calibration_rms_mm: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    #[error("cannot open the frames {path}: {why}")]
    Open { path: String, why: String },
    #[error("{0}")]
    Stream(String),
    #[error("cannot declare {key}: {why}")]
    Zenoh { key: String, why: String },
}

/// Where frames come from: a YUV4MPEG2 stream or a V4L2 camera.
enum Frames {
    Stream(FrameReader<Box<dyn Read + Send>>),
    #[cfg(target_os = "linux")]
    Camera(crate::v4l2::V4l2Camera),
}

impl Frames {
    /// The next frame; None when a stream ends (a camera never does).
    fn next(&mut self) -> Result<Option<Frame>, String> {
        match self {
            Frames::Stream(r) => r.next_frame().map_err(|e| e.to_string()),
            #[cfg(target_os = "linux")]
            Frames::Camera(c) => c.next_frame().map(Some),
        }
    }
}

/// Opens `input`: `-` (standard input), a character device (a V4L2 camera),
/// or a `.y4m` file or FIFO (which blocks until its writer opens it). The
/// frames must be `size` (the calibration's).
fn open_frames(input: &Path, (w, h): (usize, usize)) -> Result<Frames, String> {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::FileTypeExt;
        if std::fs::metadata(input).is_ok_and(|m| m.file_type().is_char_device()) {
            return crate::v4l2::V4l2Camera::open(input, w as u32, h as u32).map(Frames::Camera);
        }
    }
    let source: Box<dyn Read + Send> = if input.as_os_str() == "-" {
        Box::new(std::io::stdin())
    } else {
        let f = std::fs::File::open(input)
            .map_err(|e| format!("cannot open the frames {}: {e}", input.display()))?;
        Box::new(std::io::BufReader::with_capacity(1 << 20, f))
    };
    let reader = FrameReader::new(source).map_err(|e| e.to_string())?;
    if reader.size() != (w, h) {
        return Err(format!(
            "the frames are {} x {} px, the calibration is for {w} x {h}",
            reader.size().0,
            reader.size().1
        ));
    }
    Ok(Frames::Stream(reader))
}

/// What the tracking thread hands over, per frame.
struct Tracked {
    t_s: f64,
    seen: Vec<Seen>,
}

use shoal_proto::now_s;

/// Track until the stream ends or `shutdown`. Returns the last status.
pub async fn run(
    config: TrackServiceConfig,
    session: Session,
    shutdown: CancellationToken,
) -> Result<TrackerStatus, TrackError> {
    let mut tracker = Tracker::new(config.camera.clone(), &config.fish, config.tracker)
        .map_err(TrackError::Stream)?;
    let mut publishers = Vec::new();
    for f in &config.fish {
        let key = config.keys.fish(f.id, Topic::Observed);
        let p = session
            .declare_publisher(key.clone())
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .await
            .map_err(|e| TrackError::Zenoh {
                key,
                why: e.to_string(),
            })?;
        publishers.push((f.id, p));
    }
    let status_key = config.keys.tracker_status();
    let status_pub = session
        .declare_publisher(status_key.clone())
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .await
        .map_err(|e| TrackError::Zenoh {
            key: status_key,
            why: e.to_string(),
        })?;

    // The latest frame, for `{root}/tracker/still` (moved in, not copied:
    // every frame read is a new one anyway).
    let latest: Arc<Mutex<Option<Frame>>> = Arc::default();
    let still_key = config.keys.tracker_still();
    let still = session
        .declare_queryable(still_key.clone())
        .await
        .map_err(|e| TrackError::Zenoh {
            key: still_key,
            why: e.to_string(),
        })?;
    let (tx, mut rx) = mpsc::channel::<Result<Tracked, String>>(8);
    let last = Arc::clone(&latest);
    let input = config.input.clone();
    let stop = shutdown.clone();
    let (w, h) = (config.camera.width as usize, config.camera.height as usize);
    // Opening a FIFO blocks until its writer opens it: on the thread too.
    let reader = std::thread::Builder::new()
        .name("shoal-track".into())
        .spawn(move || {
            let mut frames = match open_frames(&input, (w, h)) {
                Ok(frames) => frames,
                Err(e) => {
                    let _ = tx.blocking_send(Err(e));
                    return;
                }
            };
            while !stop.is_cancelled() {
                match frames.next() {
                    Ok(Some(frame)) => {
                        let t_s = frame.t_s.unwrap_or_else(now_s);
                        let out = tracker.track(&frame, t_s).map(|seen| Tracked { t_s, seen });
                        *last.lock().unwrap_or_else(|p| p.into_inner()) = Some(frame);
                        if tx.blocking_send(out).is_err() {
                            return;
                        }
                    }
                    Ok(None) => return,
                    Err(e) => {
                        let _ = tx.blocking_send(Err(e));
                        return;
                    }
                }
            }
        })
        .map_err(|e| TrackError::Stream(format!("cannot start the tracking thread: {e}")))?;

    let mut status = TrackerStatus {
        frames: 0,
        fps: 0.0,
        latency_ms_p50: 0.0,
        latency_ms_max: 0.0,
        dropped: 0,
        fish: config
            .fish
            .iter()
            .map(|f| FishTrackStatus {
                fish: f.id,
                state: "lost".into(),
                lost_frames: 0,
                quality: None,
            })
            .collect(),
        calibration_rms_mm: config.calibration_rms_mm,
        ended: None,
        t_s: now_s(),
    };
    let mut latencies = Vec::new();
    let mut period_frames = 0u64;
    let mut period_start = std::time::Instant::now();
    let mut tick = tokio::time::interval(std::time::Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let publish_status =
        |status: &mut TrackerStatus, latencies: &mut Vec<f64>, frames: u64, secs: f64| {
            latencies.sort_by(f64::total_cmp);
            status.latency_ms_p50 = latencies.get(latencies.len() / 2).copied().unwrap_or(0.0);
            status.latency_ms_max = latencies.last().copied().unwrap_or(0.0);
            status.fps = frames as f64 / secs.max(1e-3);
            status.t_s = now_s();
            latencies.clear();
            serde_json::to_vec(status).unwrap_or_default()
        };
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            q = still.recv_async() => if let Ok(q) = q {
                let frame = latest.lock().unwrap_or_else(|p| p.into_inner()).clone();
                let sent = match frame {
                    Some(f) => {
                        let bmp = tokio::task::spawn_blocking(move || f.to_bmp()).await.unwrap_or_default();
                        q.reply(q.key_expr(), bmp).encoding(zenoh::bytes::Encoding::IMAGE_BMP).await
                    }
                    None => q.reply_err(r#"{"error":"no frame yet: the camera has sent nothing","status":503}"#).await,
                };
                if let Err(e) = sent {
                    tracing::warn!("cannot answer a still: {e}");
                }
            },
            _ = tick.tick() => {
                let secs = period_start.elapsed().as_secs_f64();
                let json = publish_status(&mut status, &mut latencies, period_frames, secs);
                period_frames = 0;
                period_start = std::time::Instant::now();
                if let Err(e) = status_pub.put(json).await {
                    tracing::warn!("cannot publish the tracker's status: {e}");
                }
            }
            got = rx.recv() => match got {
                None => {
                    status.ended = Some("the stream of frames ended".into());
                    break;
                }
                Some(Err(why)) => {
                    tracing::error!("shoal track: {why}");
                    status.ended = Some(why);
                    break;
                }
                Some(Ok(tracked)) => {
                    status.frames += 1;
                    period_frames += 1;
                    for (k, seen) in tracked.seen.iter().enumerate() {
                        let entry = &mut status.fish[k];
                        match *seen {
                            Seen::Found { id, x_m, y_m, heading_deg, quality } => {
                                entry.state = "tracked".into();
                                entry.lost_frames = 0;
                                entry.quality = Some(quality);
                                let pose = ObservedPose {
                                    fish: id,
                                    t_s: tracked.t_s,
                                    x_m,
                                    y_m,
                                    heading_deg,
                                    source: SOURCE.into(),
                                    quality: Some(quality),
                                };
                                let json = serde_json::to_vec(&pose).unwrap_or_default();
                                if let Err(e) = publishers[k].1.put(json).await {
                                    status.dropped += 1;
                                    tracing::warn!(fish = %id, "cannot publish a pose: {e}");
                                }
                            }
                            Seen::Lost { frames, .. } => {
                                entry.state = "lost".into();
                                entry.lost_frames = frames;
                            }
                        }
                    }
                    latencies.push(1000.0 * (now_s() - tracked.t_s));
                }
            }
        }
    }
    let secs = period_start.elapsed().as_secs_f64();
    let json = publish_status(&mut status, &mut latencies, period_frames, secs);
    let _ = status_pub.put(json).await;
    drop(rx);
    // The reader may be blocked in a read of a stream nobody writes to: it
    // ends with the process, not here.
    drop(reader);
    Ok(status)
}
