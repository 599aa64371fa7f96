//! The recorder's logs, for the dashboard's timeline: which files there are
//! (`{root}/recorder/logs`) and one file's fleet on a timeline
//! (`{root}/recorder/timeline`, payload `{"name": "shoal-....mcap"}`).
//!
//! The recorder owns its directory, so it answers about it: the gateway
//! (perhaps on another machine) asks over Zenoh and serves the answers at
//! `GET /api/logs` and `GET /api/logs/{name}/timeline`.
//!
//! A timeline keeps, per fish, the twin at most every [`TIMELINE_STEP_S`]
//! (pose, speed, servo, bend, midline), the camera's poses as often, and every
//! mission update: what the page needs to redraw the tank, the plots and the
//! mission list at any time of the log. A file still being written (or cut by
//! a crash) reads up to its last flushed chunk, and says so (`cut`).

use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use serde::Deserialize;
use shoal_proto::messages::{
    LogFile, Mission, ObservedPose, Timeline, TimelineMission, TimelinePose, TimelineTwin,
    TwinSnapshot,
};
use shoal_proto::{Keys, Topic};

use crate::read::{for_each_message, ReadError};

/// Twin and camera samples are kept at most this often (10 Hz).
pub const TIMELINE_STEP_S: f64 = 0.1;

/// UNIX seconds in an f64 are good to ~0.2 us: a 50 Hz stream's fifth sample
/// may land a hair under 0.1 s after the first.
const STEP_SLACK_S: f64 = 1e-3;

/// The `*.mcap` files of `dir`, newest first.
pub fn list(dir: &Path) -> std::io::Result<Vec<LogFile>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.ends_with(".mcap") {
            continue;
        }
        let meta = entry.metadata()?;
        if !meta.is_file() {
            continue;
        }
        let modified_s = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
            .map_or(0.0, |d| d.as_secs_f64());
        files.push(LogFile {
            name,
            bytes: meta.len(),
            modified_s,
        });
    }
    files.sort_by(|a, b| {
        b.modified_s
            .total_cmp(&a.modified_s)
            .then(a.name.cmp(&b.name))
    });
    Ok(files)
}

/// Why a timeline cannot be given.
#[derive(Debug, thiserror::Error)]
pub enum TimelineError {
    #[error("{0:?} is not a log name: a file name of the recorder's directory ending in .mcap")]
    BadName(String),
    #[error("there is no log {0:?} in the recorder's directory")]
    NotFound(String),
    #[error(transparent)]
    Read(#[from] ReadError),
}

/// The path of log `name` in `dir`, refusing anything that is not a plain
/// file name there (no `..`, no separators: the name comes from a user).
pub fn resolve(dir: &Path, name: &str) -> Result<PathBuf, TimelineError> {
    let plain = !name.is_empty()
        && name.ends_with(".mcap")
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
    if !plain {
        return Err(TimelineError::BadName(name.chars().take(80).collect()));
    }
    let path = dir.join(name);
    if !path.is_file() {
        return Err(TimelineError::NotFound(name.into()));
    }
    Ok(path)
}

/// Whether a sample at `at` is kept after one kept at `last`.
fn due(last: Option<f64>, at: f64) -> bool {
    last.is_none_or(|last| at - last >= TIMELINE_STEP_S - STEP_SLACK_S)
}

/// Read log `path` into a timeline.
pub fn timeline(path: &Path, keys: &Keys) -> Result<Timeline, TimelineError> {
    let mut t = Timeline {
        name: path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        start_s: f64::INFINITY,
        end_s: f64::NEG_INFINITY,
        ..Timeline::default()
    };
    t.cut = for_each_message(path, |m| {
        let at = m.log_time as f64 * 1e-9;
        t.messages += 1;
        t.start_s = t.start_s.min(at);
        t.end_s = t.end_s.max(at);
        let Some((id, topic)) = keys.parse_fish_key(&m.channel.topic) else {
            return;
        };
        let id = id.get();
        match topic {
            Topic::Twin => {
                let Ok(s) = serde_json::from_slice::<TwinSnapshot>(&m.data) else {
                    return;
                };
                let track = t.twin.entry(id).or_default();
                if !due(track.last().map(|p| p.t_s), at) {
                    return;
                }
                track.push(TimelineTwin {
                    t_s: at,
                    x_m: s.x_m,
                    y_m: s.y_m,
                    heading_deg: s.heading_deg,
                    speed_m_s: s.speed_m_s,
                    servo_deg: s.servo_deg,
                    phi_deg: s.phi_deg,
                    midline_m: s.midline_m,
                });
            }
            Topic::Observed => {
                let Ok(o) = serde_json::from_slice::<ObservedPose>(&m.data) else {
                    return;
                };
                let track = t.observed.entry(id).or_default();
                if !due(track.last().map(|p| p.t_s), at) {
                    return;
                }
                track.push(TimelinePose {
                    t_s: at,
                    x_m: o.x_m,
                    y_m: o.y_m,
                    heading_deg: o.heading_deg,
                });
            }
            Topic::Mission => {
                if let Ok(mission) = serde_json::from_slice::<Mission>(&m.data) {
                    t.missions.push(TimelineMission { t_s: at, mission });
                }
            }
            _ => {}
        }
    })?;
    if t.messages == 0 {
        (t.start_s, t.end_s) = (0.0, 0.0);
    }
    t.missions.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    Ok(t)
}

/// Answer `{root}/recorder/logs` and `{root}/recorder/timeline` about `dir`
/// until the task is aborted (when the recorder stops). Reading a log is
/// blocking work: it runs off the async threads, one query at a time.
pub(crate) async fn answer(
    session: &zenoh::Session,
    dir: PathBuf,
    keys: Keys,
) -> Result<tokio::task::JoinHandle<()>, zenoh::Error> {
    let logs = session.declare_queryable(keys.recorder_logs()).await?;
    let timelines = session.declare_queryable(keys.recorder_timeline()).await?;
    let bytes = session.declare_queryable(keys.recorder_log_bytes()).await?;
    Ok(tokio::spawn(async move {
        loop {
            let (query, ask) = tokio::select! {
                q = logs.recv_async() => match q { Ok(q) => (q, Ask::List), Err(_) => break },
                q = timelines.recv_async() => match q { Ok(q) => (q, Ask::Timeline), Err(_) => break },
                q = bytes.recv_async() => match q { Ok(q) => (q, Ask::Bytes), Err(_) => break },
            };
            let dir = dir.clone();
            let keys = keys.clone();
            let payload = query
                .payload()
                .map(|p| p.to_bytes().to_vec())
                .unwrap_or_default();
            let answer = tokio::task::spawn_blocking(move || match ask {
                Ask::Timeline => timeline_answer(&dir, &keys, &payload),
                Ask::Bytes => bytes_answer(&dir, &payload),
                Ask::List => list(&dir)
                    .map_err(|e| refusal(500, format!("cannot list {}: {e}", dir.display())))
                    .and_then(|files| {
                        serde_json::to_vec(&files).map_err(|e| refusal(500, e.to_string()))
                    }),
            })
            .await
            .unwrap_or_else(|e| Err(refusal(500, format!("reading the log failed: {e}"))));
            let encoding = match ask {
                Ask::Bytes => zenoh::bytes::Encoding::APPLICATION_OCTET_STREAM,
                _ => zenoh::bytes::Encoding::APPLICATION_JSON,
            };
            let sent = match answer {
                Ok(body) => query.reply(query.key_expr(), body).encoding(encoding).await,
                Err(json) => query.reply_err(json).await,
            };
            if let Err(e) = sent {
                tracing::warn!("cannot answer a query on {}: {e}", query.key_expr());
            }
        }
    }))
}

/// What a query asks of the library.
#[derive(Debug, Clone, Copy)]
enum Ask {
    List,
    Timeline,
    Bytes,
}

/// The most bytes one reply carries (the gateway streams a file in these).
pub const MAX_CHUNK_BYTES: u64 = 1 << 20;

/// `{"name", "offset", "len"}` to those bytes of the log, or the refusal's.
fn bytes_answer(dir: &Path, payload: &[u8]) -> Result<Vec<u8>, Vec<u8>> {
    use std::io::{Read, Seek, SeekFrom};
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Ask {
        name: String,
        offset: u64,
        len: u64,
    }
    let ask: Ask = serde_json::from_slice(payload).map_err(|e| {
        refusal(
            400,
            format!("a log bytes query is {{\"name\", \"offset\", \"len\"}}: {e}"),
        )
    })?;
    let path = resolve_asked(dir, &ask.name)?;
    let read = || -> std::io::Result<Vec<u8>> {
        let mut f = std::fs::File::open(&path)?;
        f.seek(SeekFrom::Start(ask.offset))?;
        let mut buf = Vec::new();
        f.take(ask.len.min(MAX_CHUNK_BYTES)).read_to_end(&mut buf)?;
        Ok(buf)
    };
    read().map_err(|e| refusal(500, format!("cannot read {}: {e}", path.display())))
}

/// `{"name": "..."}` to the timeline's JSON, or the refusal's.
fn timeline_answer(dir: &Path, keys: &Keys, payload: &[u8]) -> Result<Vec<u8>, Vec<u8>> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Ask {
        name: String,
    }
    let ask: Ask = serde_json::from_slice(payload).map_err(|e| {
        refusal(
            400,
            format!("a timeline query is {{\"name\": \"<file>.mcap\"}}: {e}"),
        )
    })?;
    let path = resolve_asked(dir, &ask.name)?;
    let t = timeline(&path, keys).map_err(|e| refusal(422, e.to_string()))?;
    serde_json::to_vec(&t).map_err(|e| refusal(500, e.to_string()))
}

/// [`resolve`] for a query: a refusal with the status a bad or unknown name earns.
fn resolve_asked(dir: &Path, name: &str) -> Result<PathBuf, Vec<u8>> {
    resolve(dir, name).map_err(|e| match e {
        TimelineError::NotFound(_) => refusal(404, e.to_string()),
        _ => refusal(400, e.to_string()),
    })
}

/// A refusal as the services send it: `{"error", "field", "status"}`.
fn refusal(status: u16, error: String) -> Vec<u8> {
    let field = (status == 400 || status == 404).then_some("name");
    serde_json::to_vec(&serde_json::json!({ "error": error, "field": field, "status": status }))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mcap::records::MessageHeader;
    use shoal_proto::messages::{MissionRequest, MissionState, TwinSource};
    use shoal_proto::FishId;

    fn twin(id: u8, x: f64) -> TwinSnapshot {
        TwinSnapshot {
            fish: FishId::new(id).unwrap(),
            t_s: 0.0,
            tick: 0,
            x_m: x,
            y_m: 0.5,
            heading_deg: 0.0,
            speed_m_s: 0.1,
            speed_bl_s: 0.3,
            yaw_rate_deg_s: 0.0,
            servo_deg: 0.0,
            phi_deg: 0.0,
            theta_deg: [0.0; 3],
            midline_m: vec![[x + 0.1, 0.5], [x, 0.5]],
            strouhal: 0.0,
            reynolds: 0.0,
            froude_efficiency: 0.0,
            tail_amplitude_pp_m: 0.0,
            source: TwinSource::Confirmed,
            estimate: None,
            moment: None,
        }
    }

    /// A log as the recorder writes one: fish 1's twin at 50 Hz for 2 s and a
    /// mission's three updates; `finish` false leaves it as a crash would.
    fn log(dir: &Path, finish: bool) -> PathBuf {
        let path = dir.join("shoal-test-0.mcap");
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .chunk_size(Some(4096))
            .create(file)
            .unwrap();
        let meta = std::collections::BTreeMap::new();
        let twin_ch = w
            .add_channel(0, "shoal/fish/1/twin", "json", &meta)
            .unwrap();
        let mission_ch = w
            .add_channel(0, "shoal/fish/1/mission", "json", &meta)
            .unwrap();
        let other = w
            .add_channel(0, "shoal/fish/1/servo", "json", &meta)
            .unwrap();
        let t0 = 1_800_000_000_000_000_000u64;
        let mut seq = 0;
        let mut put = |w: &mut mcap::Writer<_>, ch, t: u64, data: &[u8]| {
            seq += 1;
            let h = MessageHeader {
                channel_id: ch,
                sequence: seq,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&h, data).unwrap();
        };
        let mut mission = Mission {
            id: "m1-1".into(),
            fish: FishId::new(1).unwrap(),
            request: MissionRequest::Stop,
            state: MissionState::Queued,
            reason: None,
            created_s: 0.0,
            started_s: None,
            ended_s: None,
            group: None,
            plan: None,
            replans: 0,
        };
        for i in 0..100u64 {
            let t = t0 + i * 20_000_000;
            put(
                &mut w,
                twin_ch,
                t,
                &serde_json::to_vec(&twin(1, 0.3 + 0.002 * i as f64)).unwrap(),
            );
            put(&mut w, other, t, b"{}");
            if i == 0 || i == 10 || i == 90 {
                mission.state = match i {
                    0 => MissionState::Queued,
                    10 => MissionState::Running,
                    _ => MissionState::Succeeded,
                };
                put(
                    &mut w,
                    mission_ch,
                    t,
                    &serde_json::to_vec(&mission).unwrap(),
                );
            }
        }
        if finish {
            w.finish().unwrap();
        } else {
            w.flush().unwrap();
            std::mem::forget(w);
        }
        path
    }

    #[test]
    fn a_log_becomes_a_timeline_at_10_hz_with_every_mission_update() {
        let dir = tempfile::tempdir().unwrap();
        let path = log(dir.path(), true);
        let t = timeline(&path, &Keys::default()).unwrap();
        assert_eq!(t.name, "shoal-test-0.mcap");
        assert_eq!(t.messages, 203);
        assert!((t.end_s - t.start_s - 1.98).abs() < 1e-6);
        let track = &t.twin[&1];
        assert_eq!(track.len(), 20, "2 s at 10 Hz");
        assert!(track
            .windows(2)
            .all(|w| w[1].t_s - w[0].t_s >= TIMELINE_STEP_S - STEP_SLACK_S));
        assert_eq!(track[0].midline_m.len(), 2);
        let states: Vec<_> = t.missions.iter().map(|m| m.mission.state).collect();
        assert_eq!(
            states,
            [
                MissionState::Queued,
                MissionState::Running,
                MissionState::Succeeded
            ]
        );
        assert!(t.cut.is_none());
    }

    #[test]
    fn a_log_still_being_written_reads_to_its_last_chunk_and_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let path = log(dir.path(), false);
        let t = timeline(&path, &Keys::default()).unwrap();
        assert!(t.cut.is_some(), "{t:?}");
        assert!(!t.twin[&1].is_empty());
    }

    #[test]
    fn only_plain_log_names_of_the_directory_are_read() {
        let dir = tempfile::tempdir().unwrap();
        log(dir.path(), true);
        assert!(resolve(dir.path(), "shoal-test-0.mcap").is_ok());
        for bad in [
            "../shoal-test-0.mcap",
            "a/b.mcap",
            "/etc/passwd",
            "x.txt",
            ".mcap",
            "",
        ] {
            assert!(
                matches!(resolve(dir.path(), bad), Err(TimelineError::BadName(_))),
                "{bad}"
            );
        }
        assert!(matches!(
            resolve(dir.path(), "other.mcap"),
            Err(TimelineError::NotFound(_))
        ));
        let files = list(dir.path()).unwrap();
        assert_eq!(files.len(), 1);
        assert_eq!(files[0].name, "shoal-test-0.mcap");
        assert!(files[0].bytes > 0);
    }
}
