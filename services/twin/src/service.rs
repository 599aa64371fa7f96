//! The twin service on Zenoh: one [`Lockstep`] per fish, fed by `servo` and
//! `telemetry`, publishing `twin`, `scene`, `twin/residual` and
//! `twin/checkpoint`, answering the latest state on a queryable.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use shoal_proto::clock::Now;
use shoal_proto::messages::{ObservedPose, PredictRequest, ServoBatch, Telemetry};
use shoal_proto::{FishId, Keys, Topic};
use shoal_twin::FishParams;
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::pubsub::Publisher;
use zenoh::Session;

use crate::checkpoint_writer::{Batch, CheckpointWriter};
use crate::lockstep::{LockstepError, LockstepOptions, Pose};
use crate::twins::{TwinOutput, Twins};

/// What the service needs to know. `TwinConfig::default()` is the fleet default.
#[derive(Debug, Clone)]
pub struct TwinConfig {
    pub keys: Keys,
    /// The model of every fish (the calibrated default unless a file says otherwise).
    pub params: FishParams,
    /// Start pose of a fish that has no checkpoint; per fish, else `default_start`.
    pub start_poses: BTreeMap<FishId, Pose>,
    pub default_start: Pose,
    pub options: LockstepOptions,
    /// Where to keep checkpoints on disk (`fish-{id}.json`), if anywhere.
    pub state_dir: Option<PathBuf>,
    /// Samples silent this long (wall clock) start the published prediction:
    /// 2.5 telemetry periods, so one lost report does not flip the source.
    pub predict_after: Duration,
    /// How often predictions (and the silence check) run: 25 Hz.
    pub predict_period: Duration,
    /// How often checkpoints go to Zenoh and disk.
    pub checkpoint_period: Duration,
    /// Inputs (servo batches, telemetry, observations) waiting for the loop;
    /// beyond, they are dropped and counted.
    pub input_queue: usize,
    /// How long the start-up query for checkpoints waits for a storage.
    pub resume_timeout: Duration,
    /// Estimated age of a batch's last sample when it arrives
    /// ([`shoal_proto::wire::REPORT_DELAY_S`] by default; 40 ms was assumed
    /// before 2026-12-25 and cost the now-cast ~1 deg of heading p95).
    /// Stamps wall times on states, for residuals, and is where the
    /// now-cast starts.
    pub link_delay_s: f64,
    /// How much of each fish's past is kept for `twin?at=` (s): 10 min.
    pub history_s: f64,
    /// Publish a scene every n-th twin state (2: 12.5 Hz).
    pub scene_every: u64,
}

impl Default for TwinConfig {
    fn default() -> Self {
        Self {
            keys: Keys::default(),
            params: FishParams::default(),
            start_poses: BTreeMap::new(),
            default_start: Pose::default(),
            options: LockstepOptions::in_the_tank(),
            state_dir: None,
            predict_after: Duration::from_millis(250),
            predict_period: Duration::from_millis(40),
            checkpoint_period: Duration::from_secs(1),
            // 100 fish send ~5,000 inputs/s: over a second of slack.
            input_queue: 8192,
            resume_timeout: Duration::from_secs(1),
            link_delay_s: shoal_proto::wire::REPORT_DELAY_S,
            scene_every: 2,
            history_s: 600.0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    #[error("zenoh: {0}")]
    Zenoh(#[from] zenoh::Error),
    #[error("twin parameters: {0}")]
    Params(#[from] LockstepError),
    #[error("state directory {path}: {source}")]
    StateDir {
        path: PathBuf,
        source: std::io::Error,
    },
}

pub use shoal_twin::lockstep::ServiceCheckpoint;

use shoal_proto::now_s;

/// Inputs, in the order Zenoh delivered them (one channel for all keys, so the
/// lockstep sees servo and telemetry interleaved as they arrived).
enum Input {
    Servo(Vec<u8>),
    Telemetry(Vec<u8>),
    Observed(Vec<u8>),
}

/// One fish's publishers, declared when its twin starts.
struct Publishers {
    twin: Publisher<'static>,
    confirmed: Publisher<'static>,
    scene: Publisher<'static>,
    residual: Publisher<'static>,
    checkpoint: Publisher<'static>,
    placed: Publisher<'static>,
    assimilated: Publisher<'static>,
}

impl Publishers {
    async fn declare(session: &Session, keys: &Keys, id: FishId) -> Result<Self, TwinError> {
        Ok(Publishers {
            twin: json_publisher(session, keys.fish(id, Topic::Twin)).await?,
            confirmed: json_publisher(session, keys.twin_confirmed(id)).await?,
            scene: json_publisher(session, keys.fish(id, Topic::Scene)).await?,
            residual: json_publisher(session, keys.twin_residual(id)).await?,
            checkpoint: json_publisher(session, keys.twin_checkpoint(id)).await?,
            placed: json_publisher(session, keys.twin_placed(id)).await?,
            assimilated: json_publisher(session, keys.twin_assimilated(id)).await?,
        })
    }
}

/// The shell's clock: tokio's monotonic instant and the wall clock.
fn now() -> Now {
    Now {
        mono: Instant::now().into_std(),
        wall_s: now_s(),
    }
}

async fn json_publisher(session: &Session, key: String) -> Result<Publisher<'static>, TwinError> {
    Ok(session
        .declare_publisher(key)
        .encoding(Encoding::APPLICATION_JSON)
        .await?)
}

async fn put<T: Serialize>(publisher: &Publisher<'static>, value: &T) {
    match serde_json::to_vec(value) {
        Ok(json) => {
            if let Err(e) = publisher.put(json).await {
                tracing::warn!("cannot publish on {}: {e}", publisher.key_expr());
            }
        }
        Err(e) => tracing::error!("cannot encode for {}: {e}", publisher.key_expr()),
    }
}

/// Publish what the core said, declaring a new twin's publishers first.
async fn carry_out(
    twins: &mut Twins,
    session: &Session,
    publishers: &mut BTreeMap<FishId, Publishers>,
) {
    let keys = twins.config().keys.clone();
    for out in twins.take_outputs() {
        let fish = match &out {
            TwinOutput::Params(id, _) | TwinOutput::Scene(id, _) => *id,
            TwinOutput::Placed(id, _) | TwinOutput::Assimilated(id, _) => *id,
            TwinOutput::Twin(s) | TwinOutput::Confirmed(s) => s.fish,
            TwinOutput::Residual(r) => r.fish,
        };
        if !publishers.contains_key(&fish) {
            match Publishers::declare(session, &keys, fish).await {
                Ok(p) => {
                    publishers.insert(fish, p);
                }
                Err(e) => {
                    tracing::error!(fish = %fish, "cannot publish its twin: {e}");
                    continue;
                }
            }
        }
        let p = &publishers[&fish];
        match out {
            TwinOutput::Params(id, params) => {
                // Latched: put once for those listening (the recorder),
                // answered to queries for the rest.
                let key = keys.twin_params(id);
                let json = serde_json::to_vec(&params).unwrap_or_default();
                if let Err(e) = session
                    .put(&key, json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .await
                {
                    tracing::warn!(fish = %id, "cannot publish its parameters on {key}: {e}");
                }
            }
            TwinOutput::Twin(s) => put(&p.twin, &s).await,
            TwinOutput::Confirmed(s) => put(&p.confirmed, &s).await,
            TwinOutput::Scene(_, scene) => put(&p.scene, &scene).await,
            TwinOutput::Residual(r) => put(&p.residual, &r).await,
            TwinOutput::Placed(_, placed) => put(&p.placed, &placed).await,
            TwinOutput::Assimilated(_, a) => put(&p.assimilated, &a).await,
        }
    }
}

/// Checkpoints found in `dir`; unreadable ones are reported and skipped.
fn read_state_dir(dir: &Path) -> BTreeMap<FishId, ServiceCheckpoint> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let Some(id) = name
            .strip_prefix("fish-")
            .and_then(|n| n.strip_suffix(".json"))
            .and_then(|n| n.parse::<FishId>().ok())
        else {
            continue;
        };
        match std::fs::read(&path)
            .map_err(|e| e.to_string())
            .and_then(|b| {
                serde_json::from_slice::<ServiceCheckpoint>(&b).map_err(|e| e.to_string())
            }) {
            Ok(c) if c.checkpoint.lockstep.id() == id => {
                out.insert(id, c);
            }
            Ok(_) => tracing::warn!(
                "{} holds another fish's checkpoint; ignored",
                path.display()
            ),
            Err(e) => tracing::warn!("cannot read checkpoint {}: {e}", path.display()),
        }
    }
    out
}

/// Ask Zenoh (a storage, or another twin service) for every fish's checkpoint.
async fn query_checkpoints(
    session: &Session,
    keys: &Keys,
    timeout: Duration,
) -> BTreeMap<FishId, ServiceCheckpoint> {
    let mut out: BTreeMap<FishId, ServiceCheckpoint> = BTreeMap::new();
    let replies = match session
        .get(keys.every_twin_checkpoint())
        .timeout(timeout)
        .await
    {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("cannot query twin checkpoints: {e}");
            return out;
        }
    };
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let key = sample.key_expr().as_str().to_string();
        match serde_json::from_slice::<ServiceCheckpoint>(&sample.payload().to_bytes()) {
            Ok(c) if keys.fish_id_of(&key) == Some(c.checkpoint.lockstep.id()) => {
                let id = c.checkpoint.lockstep.id();
                if out.get(&id).is_none_or(|o| o.saved_s < c.saved_s) {
                    out.insert(id, c);
                }
            }
            Ok(_) => tracing::warn!("checkpoint on {key} is another fish's; ignored"),
            Err(e) => tracing::warn!("checkpoint on {key} is not readable: {e}"),
        }
    }
    out
}

/// Run the twin service until `shutdown`.
pub async fn run(
    config: TwinConfig,
    session: Session,
    shutdown: CancellationToken,
) -> Result<(), TwinError> {
    // The core first: it refuses bad parameters before the network is touched.
    let mut twins = Twins::new(config.clone())?;
    let keys = config.keys.clone();
    if let Some(dir) = &config.state_dir {
        std::fs::create_dir_all(dir).map_err(|source| TwinError::StateDir {
            path: dir.clone(),
            source,
        })?;
    }

    // One channel for every input, filled by callbacks in arrival order. It is
    // bounded: a loop that falls behind drops inputs (counted and logged)
    // rather than growing without limit.
    let (tx, mut rx) = mpsc::channel::<Input>(config.input_queue.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    // Servo last: when the first batch arrives, telemetry is already subscribed,
    // so a replay from that batch on sees what the service saw.
    for topic in [Topic::Telemetry, Topic::Observed, Topic::Servo] {
        let tx = tx.clone();
        let dropped = Arc::clone(&dropped);
        let sub = session
            .declare_subscriber(keys.every_fish(topic))
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes().to_vec();
                let input = match topic {
                    Topic::Servo => Input::Servo(bytes),
                    Topic::Telemetry => Input::Telemetry(bytes),
                    _ => Input::Observed(bytes),
                };
                if let Err(mpsc::error::TrySendError::Full(_)) = tx.try_send(input) {
                    let n = dropped.fetch_add(1, Ordering::Relaxed) + 1;
                    if n.is_power_of_two() {
                        tracing::warn!(
                            "the twin service is behind: {n} inputs dropped so far (queue of {})",
                            tx.max_capacity()
                        );
                    }
                }
            })
            .await?;
        subscribers.push(sub);
    }
    drop(tx);

    // Resume: the newest of the disk's and Zenoh's checkpoints, per fish.
    let mut resume = config
        .state_dir
        .as_deref()
        .map(read_state_dir)
        .unwrap_or_default();
    for (id, c) in query_checkpoints(&session, &keys, config.resume_timeout).await {
        if resume.get(&id).is_none_or(|o| o.saved_s < c.saved_s) {
            resume.insert(id, c);
        }
    }
    if !resume.is_empty() {
        tracing::info!("resuming {} fish from checkpoints", resume.len());
    }

    let twin_queryable = session
        .declare_queryable(keys.every_fish(Topic::Twin))
        .await?;
    let checkpoint_queryable = session
        .declare_queryable(keys.every_twin_checkpoint())
        .await?;
    let predict_queryable = session.declare_queryable(keys.every_twin_predict()).await?;
    let params_queryable = session.declare_queryable(keys.every_twin_params()).await?;

    twins.resume_from(resume);
    let mut publishers: BTreeMap<FishId, Publishers> = BTreeMap::new();
    let mut predict = tokio::time::interval(config.predict_period);
    predict.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut checkpoint = tokio::time::interval(config.checkpoint_period);
    checkpoint.set_missed_tick_behavior(MissedTickBehavior::Skip);

    let mut disk =
        match &config.state_dir {
            Some(dir) => Some(CheckpointWriter::start(dir.clone()).map_err(|source| {
                TwinError::StateDir {
                    path: dir.clone(),
                    source,
                }
            })?),
            None => None,
        };

    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            input = rx.recv() => {
                let Some(input) = input else { break };
                on_input(input, &mut twins);
            }
            _ = predict.tick() => twins.tick(now()),
            _ = checkpoint.tick() => save_checkpoints(disk.as_ref(), &twins, &publishers).await,
            query = twin_queryable.recv_async() => {
                let Ok(query) = query else { break };
                answer_twin(&query, &keys, &twins).await;
            }
            query = params_queryable.recv_async() => {
                let Ok(query) = query else { break };
                for id in twins.fish() {
                    let key = keys.twin_params(id);
                    if intersects(&key, query.key_expr()) {
                        let json = twins.params_json(id).unwrap_or_default();
                        let _ = query.reply(key, json).encoding(Encoding::APPLICATION_JSON).await;
                    }
                }
            }
            query = predict_queryable.recv_async() => {
                let Ok(query) = query else { break };
                answer_predict(query, &keys, &twins, config.options.walls);
            }
            query = checkpoint_queryable.recv_async() => {
                let Ok(query) = query else { break };
                for (id, c) in twins.checkpoints(now()) {
                    let key = keys.twin_checkpoint(id);
                    if intersects(&key, query.key_expr()) {
                        if let Ok(json) = serde_json::to_vec(&c) {
                            let _ = query.reply(key, json).encoding(Encoding::APPLICATION_JSON).await;
                        }
                    }
                }
            }
        }
        carry_out(&mut twins, &session, &mut publishers).await;
    }
    // The last state, so a restart resumes exactly here: written before exit.
    save_checkpoints(disk.as_ref(), &twins, &publishers).await;
    if let Some(w) = disk.take() {
        let stats = tokio::task::spawn_blocking(move || w.finish())
            .await
            .unwrap_or_default();
        tracing::info!(
            "checkpoints: {} batches written, {} superseded by newer ones, {} write errors",
            stats.written,
            stats.superseded,
            stats.errors
        );
    }
    let dropped = dropped.load(Ordering::Relaxed);
    if dropped > 0 {
        tracing::warn!("{dropped} inputs were dropped because the twin service fell behind");
    }
    drop(subscribers);
    Ok(())
}

/// Answer a `twin/predict` query off the loop: the flight is flown on a clone
/// of the fish's lockstep on a blocking thread (a cut-short swim is a dozen
/// flights, tens of milliseconds), and the reply sent from a task.
fn answer_predict(
    query: zenoh::query::Query,
    keys: &Keys,
    twins: &Twins,
    walls: Option<shoal_twin::Walls>,
) {
    let key = query.key_expr().as_str().to_string();
    // Errors carry the status the gateway passes on: the refusal shape of the
    // missions service's queryables, `{"error", "status"}`.
    let bad = |e: String| (400u16, e);
    let parsed: Result<(FishId, PredictRequest), (u16, String)> = keys
        .parse_twin_predict(&key)
        .ok_or_else(|| bad(format!("{key} is not one fish's twin/predict key")))
        .and_then(|id| {
            let bytes = query
                .payload()
                .map(|p| p.to_bytes().to_vec())
                .unwrap_or_default();
            serde_json::from_slice::<PredictRequest>(&bytes)
                .map(|r| (id, r))
                .map_err(|e| bad(format!("the payload is not a PredictRequest: {e}")))
        });
    let job = parsed.and_then(|(id, request)| {
        twins
            .flight_from(id, now())
            .map(|from| (from, request))
            .map_err(|e| (409, e))
    });
    tokio::spawn(async move {
        let answer = match job {
            Ok((from, request)) => tokio::task::spawn_blocking(move || {
                crate::predict::predict_from(from, &request, walls).map_err(bad)
            })
            .await
            .unwrap_or_else(|e| Err((500, format!("the prediction failed: {e}")))),
            Err(e) => Err(e),
        };
        let answer = answer.and_then(|p| serde_json::to_vec(&p).map_err(|e| (500, e.to_string())));
        let sent = match answer {
            Ok(json) => {
                query
                    .reply(key.clone(), json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .await
            }
            Err((status, error)) => refuse(&query, status, &error).await,
        };
        if let Err(e) = sent {
            tracing::warn!("cannot answer {key}: {e}");
        }
    });
}

/// Answer a `twin` query: each matching fish's latest state (a now-cast),
/// or, with `at=T` or `from=&to=&step=` (UNIX seconds), its twin at those
/// moments ([`Twins::twin_at`]: a JSON array of `TwinAt`).
async fn answer_twin(query: &zenoh::query::Query, keys: &Keys, twins: &Twins) {
    let params = query.parameters();
    let get = |name: &str| params.get(name);
    let asked = moments_asked(get("at"), get("from"), get("to"), get("step"));
    for id in twins.fish() {
        let key = keys.fish(id, Topic::Twin);
        if !intersects(&key, query.key_expr()) {
            continue;
        }
        let answer = match &asked {
            Ok(None) => twins
                .latest(id)
                .map(serde_json::to_vec)
                .transpose()
                .map_err(|e| (500u16, e.to_string())),
            Ok(Some(moments)) => twins
                .twin_at(id, moments)
                .map_err(|e| (404, e.to_string()))
                .and_then(|t| serde_json::to_vec(&t).map_err(|e| (500, e.to_string())))
                .map(Some),
            Err(e) => Err((400, e.clone())),
        };
        let _ = match answer {
            Ok(Some(json)) => {
                query
                    .reply(key, json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .await
            }
            Ok(None) => Ok(()),
            Err((status, error)) => refuse(&query, status, &error).await,
        };
    }
}

/// The moments a `twin` query asks for: none (the latest), `at`, or the
/// range `from`..`to` every `step` (default 0.1 s); a value that is not a
/// number, or a mix of the two forms, is named.
pub fn moments_asked(
    at: Option<&str>,
    from: Option<&str>,
    to: Option<&str>,
    step: Option<&str>,
) -> Result<Option<Vec<f64>>, String> {
    let number = |name: &str, v: &str| {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{name} = {v:?} is not a number of UNIX seconds"))
    };
    match (at, from, to, step) {
        (None, None, None, None) => Ok(None),
        (Some(at), None, None, None) => Ok(Some(vec![number("at", at)?])),
        (None, Some(from), Some(to), step) => {
            let step = step.map(|s| number("step", s)).transpose()?.unwrap_or(0.1);
            crate::history::moments(number("from", from)?, number("to", to)?, step).map(Some)
        }
        (Some(_), ..) => Err("give at=, or from= and to= (with step=), not both".into()),
        _ => Err("a range needs both from= and to= (UNIX seconds; step= optional, 0.1 s)".into()),
    }
}

/// A refusal in the shape of the missions service's queryables,
/// `{"error", "status"}`: the gateway passes the status on.
async fn refuse(query: &zenoh::query::Query, status: u16, error: &str) -> zenoh::Result<()> {
    let refusal = serde_json::json!({ "error": error, "status": status });
    query
        .reply_err(refusal.to_string())
        .encoding(Encoding::APPLICATION_JSON)
        .await
}

fn intersects(key: &str, query: &KeyExpr<'_>) -> bool {
    KeyExpr::try_from(key).is_ok_and(|k| k.intersects(query))
}

/// Every fish's checkpoint: on Zenoh now, to disk by the writer thread.
async fn save_checkpoints(
    disk: Option<&CheckpointWriter>,
    twins: &Twins,
    publishers: &BTreeMap<FishId, Publishers>,
) {
    let mut batch = Batch::new();
    for (id, c) in twins.checkpoints(now()) {
        let Ok(json) = serde_json::to_vec(&c) else {
            continue;
        };
        if let Some(p) = publishers.get(&id) {
            if let Err(e) = p.checkpoint.put(json.clone()).await {
                tracing::warn!(fish = %id, "cannot publish checkpoint: {e}");
            }
        }
        batch.insert(id, json);
    }
    if let Some(w) = disk {
        if !batch.is_empty() {
            w.submit(batch);
        }
    }
}

/// Hand an input to the core; one it cannot read is logged and dropped.
fn on_input(input: Input, twins: &mut Twins) {
    match input {
        Input::Servo(bytes) => match serde_json::from_slice::<ServoBatch>(&bytes) {
            Ok(b) => twins.on_servo(&b, now()),
            Err(e) => tracing::warn!("servo batch refused: {e}"),
        },
        Input::Telemetry(bytes) => match serde_json::from_slice::<Telemetry>(&bytes) {
            Ok(t) => twins.on_telemetry(&t),
            Err(e) => tracing::warn!("telemetry refused: {e}"),
        },
        Input::Observed(bytes) => match serde_json::from_slice::<ObservedPose>(&bytes) {
            Ok(o) => twins.on_observed(o),
            Err(e) => tracing::warn!("observed pose refused: {e}"),
        },
    }
}
