//! The twin service on Zenoh: one [`Lockstep`] per fish, fed by `servo` and
//! `telemetry`, publishing `twin`, `scene`, `twin/residual` and
//! `twin/checkpoint`, answering the latest state on a queryable.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use shoal_proto::messages::{
    ObservedPose, PredictRequest, ServoBatch, Telemetry, TwinResidual, TwinSnapshot,
};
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
use crate::lockstep::{Lockstep, LockstepError, LockstepOptions, Pose, Predictor};
use crate::scene::scene_update;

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
    /// Estimated age of a batch's last sample when it arrives: the fish sends
    /// its report right after the sample, then a 31-byte frame at 960 B/s (32 ms)
    /// plus the radio's latency. Stamps wall times on states, for residuals.
    pub link_delay_s: f64,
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
            link_delay_s: 0.04,
            scene_every: 2,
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

/// A twin state with the wall time it describes, for residuals.
#[derive(Debug, Clone, Copy)]
struct Stamped {
    wall_s: f64,
    x_m: f64,
    y_m: f64,
    heading_deg: f64,
}

struct Fish {
    lockstep: Lockstep,
    /// When the last batch arrived (for the silence check) and the wall time of
    /// its last sample.
    last_batch_at: Instant,
    last_sample_wall_s: f64,
    /// While samples are missing: the projection being published.
    predictor: Option<Predictor>,
    /// The latest state published (confirmed or predicted), for the queryable.
    latest: TwinSnapshot,
    /// Recent states (2 s) and observations not yet matched, for residuals.
    history: VecDeque<Stamped>,
    pending_obs: VecDeque<ObservedPose>,
    /// The latest observation since the last servo batch, to place a twin
    /// still at its start with (`place_from_observation`).
    unplaced: Option<ObservedPose>,
    published: u64,
    twin_pub: Publisher<'static>,
    scene_pub: Publisher<'static>,
    residual_pub: Publisher<'static>,
    checkpoint_pub: Publisher<'static>,
    placed_pub: Publisher<'static>,
    assimilated_pub: Publisher<'static>,
}

impl Fish {
    /// The heading of the last second of published states, averaged (the
    /// head swings with every stroke; this is the way the fish is going).
    fn mean_heading_deg(&self) -> Option<f64> {
        let newest = self.history.back()?.wall_s;
        let mut mean = shoal_pilot::control::MeanHeading::default();
        for s in self.history.iter().filter(|s| newest - s.wall_s <= 1.0) {
            mean.push(s.wall_s, s.heading_deg);
        }
        mean.mean_deg()
    }

    /// The twin's effective parameters as published on `twin/params`.
    fn params_json(&self) -> Vec<u8> {
        serde_json::to_vec(self.lockstep.twin().params()).unwrap_or_default()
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

fn wrap_deg(d: f64) -> f64 {
    let w = d.rem_euclid(360.0);
    if w > 180.0 {
        w - 360.0
    } else {
        w
    }
}

impl Fish {
    /// Start the twin where the tracker sees the fish, if it has not swum yet,
    /// and publish the placement: it is an input of the twin, recorded so a
    /// replay applies it. The states before the move are at the old pose: drop
    /// them from the residual history, and show the new pose at once.
    ///
    /// Called with the latest observation once the servo batch after it has
    /// arrived (`unplaced`), not as it comes: the servo is what says the
    /// fish was still at rest when it was seen. An observation may already
    /// show the first stroke (a beat turns the head 10-30 deg in the ~0.1 s
    /// before its samples arrive: past `REPLACE_BEYOND_DEG`), and a twin
    /// placed there before it steps the same stroke would turn twice; after
    /// that batch, a twin that has stepped it is no longer at its start and
    /// is not placed. Arrival order, not time stamps: a camera's clock may
    /// be skewed. (A race found by reading, not seen in a recording: at rest
    /// the servo reports 10 times a second, so placement waits <= 0.1 s.)
    async fn place_from_observation(&mut self, o: &ObservedPose) {
        if let Some(p) = self.lockstep.on_observed(o) {
            tracing::info!(
                fish = %o.fish,
                "twin placed where {} sees the fish: ({:.3}, {:.3}) m, {:.1} deg",
                o.source,
                o.x_m,
                o.y_m,
                o.heading_deg
            );
            put(&self.placed_pub, &p).await;
            self.history.clear();
            self.latest = self.lockstep.latest();
        }
    }

    /// Publish a state: twin, scene (every `scene_every`), and residuals.
    async fn publish(&mut self, s: TwinSnapshot, wall_s: f64, scene_every: u64) {
        put(&self.twin_pub, &s).await;
        if self.published % scene_every.max(1) == 0 {
            put(&self.scene_pub, &scene_update(&s, wall_s)).await;
        }
        self.published += 1;
        self.history.push_back(Stamped {
            wall_s,
            x_m: s.x_m,
            y_m: s.y_m,
            heading_deg: s.heading_deg,
        });
        while self
            .history
            .front()
            .is_some_and(|h| h.wall_s < wall_s - 2.0)
        {
            self.history.pop_front();
        }
        self.latest = s;
        self.residuals().await;
    }

    /// Match waiting observations against the twin at their time (linear
    /// interpolation between the two states around it).
    async fn residuals(&mut self) {
        let Some(newest) = self.history.back().copied() else {
            return;
        };
        while let Some(obs) = self.pending_obs.front() {
            if obs.t_s > newest.wall_s {
                break; // the twin has not got there yet
            }
            let obs = self.pending_obs.pop_front().expect("front exists");
            let i = self.history.partition_point(|h| h.wall_s < obs.t_s);
            if i == 0 {
                continue; // older than anything kept
            }
            let (a, b) = (
                self.history[i - 1],
                self.history[i.min(self.history.len() - 1)],
            );
            let f = if b.wall_s > a.wall_s {
                ((obs.t_s - a.wall_s) / (b.wall_s - a.wall_s)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let x = a.x_m + f * (b.x_m - a.x_m);
            let y = a.y_m + f * (b.y_m - a.y_m);
            let h = a.heading_deg + f * wrap_deg(b.heading_deg - a.heading_deg);
            let residual = TwinResidual {
                fish: self.lockstep.id(),
                t_s: obs.t_s,
                position_error_m: (x - obs.x_m).hypot(y - obs.y_m),
                heading_error_deg: wrap_deg(h - obs.heading_deg),
            };
            put(&self.residual_pub, &residual).await;
            // The estimator: correct the twin by the innovation, and shift the
            // states kept for matching by the same correction, so the next
            // observation is compared with the corrected trajectory.
            let before = self.lockstep.twin().state().clone();
            let innovation = [obs.x_m - x, obs.y_m - y, wrap_deg(obs.heading_deg - h)];
            if let Some(a) = self.lockstep.assimilate(innovation, obs.t_s) {
                put(&self.assimilated_pub, &a).await;
                let after = self.lockstep.twin().state();
                let (dx, dy) = (after.x_m - before.x_m, after.y_m - before.y_m);
                let dh = after.heading_unwrapped_deg - before.heading_unwrapped_deg;
                for s in &mut self.history {
                    s.x_m += dx;
                    s.y_m += dy;
                    s.heading_deg = wrap_deg(s.heading_deg + dh);
                }
            }
        }
        // Observations far ahead of the twin (a twin that stopped) are not kept forever.
        while self.pending_obs.len() > 64 {
            self.pending_obs.pop_front();
        }
    }

    fn service_checkpoint(&self) -> ServiceCheckpoint {
        ServiceCheckpoint {
            saved_s: now_s(),
            checkpoint: self.lockstep.checkpoint(),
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
    // Refuse bad parameters before touching the network.
    Lockstep::with_options(
        FishId::new(1).expect("1 is a fish id"),
        config.params.clone(),
        config.default_start,
        config.options,
    )?;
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

    let mut fleet: BTreeMap<FishId, Fish> = BTreeMap::new();
    // The latest observation of each fish that has no twin yet: where its twin
    // starts (`LockstepOptions::start_from_observed`).
    let mut seen: BTreeMap<FishId, ObservedPose> = BTreeMap::new();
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
                on_input(input, &config, &session, &mut fleet, &mut resume, &mut seen).await;
            }
            _ = predict.tick() => {
                for fish in fleet.values_mut() {
                    let silent = fish.last_batch_at.elapsed();
                    if silent < config.predict_after {
                        continue;
                    }
                    let p = fish.predictor.get_or_insert_with(|| fish.lockstep.predictor());
                    let s = p.advance_to(silent.as_secs_f64());
                    let wall = fish.last_sample_wall_s + p.elapsed_s();
                    fish.publish(s, wall, config.scene_every).await;
                }
            }
            _ = checkpoint.tick() => save_checkpoints(disk.as_ref(), &fleet).await,
            query = twin_queryable.recv_async() => {
                let Ok(query) = query else { break };
                for (id, fish) in &fleet {
                    let key = keys.fish(*id, Topic::Twin);
                    if intersects(&key, query.key_expr()) {
                        if let Ok(json) = serde_json::to_vec(&fish.latest) {
                            let _ = query.reply(key, json).encoding(Encoding::APPLICATION_JSON).await;
                        }
                    }
                }
            }
            query = params_queryable.recv_async() => {
                let Ok(query) = query else { break };
                for (id, fish) in &fleet {
                    let key = keys.twin_params(*id);
                    if intersects(&key, query.key_expr()) {
                        let _ = query.reply(key, fish.params_json()).encoding(Encoding::APPLICATION_JSON).await;
                    }
                }
            }
            query = predict_queryable.recv_async() => {
                let Ok(query) = query else { break };
                answer_predict(query, &keys, &fleet, config.options.walls, config.link_delay_s);
            }
            query = checkpoint_queryable.recv_async() => {
                let Ok(query) = query else { break };
                for (id, fish) in &fleet {
                    let key = keys.twin_checkpoint(*id);
                    if intersects(&key, query.key_expr()) {
                        if let Ok(json) = serde_json::to_vec(&fish.service_checkpoint()) {
                            let _ = query.reply(key, json).encoding(Encoding::APPLICATION_JSON).await;
                        }
                    }
                }
            }
        }
    }
    // The last state, so a restart resumes exactly here: written before exit.
    save_checkpoints(disk.as_ref(), &fleet).await;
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

/// How long after a prediction a mission's first command takes effect on the
/// fish: the missions service's query and the radio (one command frame at
/// 960 B/s, the ack wait), ~0.1 s.
const COMMAND_LEAD_S: f64 = 0.1;

/// Answer a `twin/predict` query off the loop: the flight is flown on a clone
/// of the fish's lockstep on a blocking thread (a cut-short swim is a dozen
/// flights, tens of milliseconds), and the reply sent from a task.
fn answer_predict(
    query: zenoh::query::Query,
    keys: &Keys,
    fleet: &BTreeMap<FishId, Fish>,
    walls: Option<shoal_twin::Walls>,
    link_delay_s: f64,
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
        fleet
            .get(&id)
            .map(|f| {
                // The last confirmed state is from the last report, which is
                // already old, and a mission's first command reaches the fish
                // later still: fly from the twin projected to then (a gliding
                // fish is centimetres further on).
                let lead = f.last_batch_at.elapsed().as_secs_f64() + link_delay_s + COMMAND_LEAD_S;
                (f.lockstep.predictor(), lead, request, f.mean_heading_deg())
            })
            .ok_or_else(|| {
                (
                    409,
                    format!("fish {id} has no twin yet: no servo samples seen"),
                )
            })
    });
    tokio::spawn(async move {
        let answer = match job {
            Ok((mut projected, lead, request, mean)) => tokio::task::spawn_blocking(move || {
                projected.advance_to(lead);
                crate::predict::predict(projected.lockstep(), &request, walls, mean).map_err(bad)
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
            Err((status, error)) => {
                let refusal = serde_json::json!({ "error": error, "status": status });
                query
                    .reply_err(refusal.to_string())
                    .encoding(Encoding::APPLICATION_JSON)
                    .await
            }
        };
        if let Err(e) = sent {
            tracing::warn!("cannot answer {key}: {e}");
        }
    });
}

fn intersects(key: &str, query: &KeyExpr<'_>) -> bool {
    KeyExpr::try_from(key).is_ok_and(|k| k.intersects(query))
}

/// Every fish's checkpoint: on Zenoh now, to disk by the writer thread.
async fn save_checkpoints(disk: Option<&CheckpointWriter>, fleet: &BTreeMap<FishId, Fish>) {
    let mut batch = Batch::new();
    for (id, fish) in fleet {
        let Ok(json) = serde_json::to_vec(&fish.service_checkpoint()) else {
            continue;
        };
        if let Err(e) = fish.checkpoint_pub.put(json.clone()).await {
            tracing::warn!(fish = %id, "cannot publish checkpoint: {e}");
        }
        batch.insert(*id, json);
    }
    if let Some(w) = disk {
        if !batch.is_empty() {
            w.submit(batch);
        }
    }
}

async fn on_input(
    input: Input,
    config: &TwinConfig,
    session: &Session,
    fleet: &mut BTreeMap<FishId, Fish>,
    resume: &mut BTreeMap<FishId, ServiceCheckpoint>,
    seen: &mut BTreeMap<FishId, ObservedPose>,
) {
    match input {
        Input::Servo(bytes) => {
            let batch: ServoBatch = match serde_json::from_slice(&bytes) {
                Ok(b) => b,
                Err(e) => {
                    tracing::warn!("servo batch refused: {e}");
                    return;
                }
            };
            let id = batch.fish;
            if !fleet.contains_key(&id) {
                match new_fish(id, config, session, resume.remove(&id)).await {
                    Ok(mut f) => {
                        // Latched: put once for those listening (the recorder),
                        // answered to queries for the rest.
                        let key = config.keys.twin_params(id);
                        if let Err(e) = session
                            .put(&key, f.params_json())
                            .encoding(Encoding::APPLICATION_JSON)
                            .await
                        {
                            tracing::warn!(fish = %id, "cannot publish its parameters on {key}: {e}");
                        }
                        if let Some(o) = seen.remove(&id) {
                            f.place_from_observation(&o).await;
                        }
                        fleet.insert(id, f);
                    }
                    Err(e) => {
                        tracing::error!(fish = %id, "cannot start its twin: {e}");
                        return;
                    }
                }
            }
            let Some(fish) = fleet.get_mut(&id) else {
                return;
            };
            let states = match fish.lockstep.on_servo(&batch) {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!(fish = %id, "servo batch refused: {e}");
                    return;
                }
            };
            let arrived = now_s();
            fish.last_batch_at = Instant::now();
            let last_tick = batch.first_tick + batch.servo_deg.len() as u64 - 1;
            fish.last_sample_wall_s = arrived - config.link_delay_s;
            fish.predictor = None;
            for s in states {
                let wall = fish.last_sample_wall_s
                    - (last_tick.saturating_sub(s.tick)) as f64 * batch.period_s;
                fish.publish(s, wall, config.scene_every).await;
            }
            if let Some(o) = fish.unplaced.take() {
                fish.place_from_observation(&o).await;
            }
        }
        Input::Telemetry(bytes) => match serde_json::from_slice::<Telemetry>(&bytes) {
            Ok(t) => {
                if let Some(fish) = fleet.get_mut(&t.fish) {
                    fish.lockstep.on_telemetry(&t);
                } else if let Some(c) = resume.get_mut(&t.fish) {
                    // Not started yet: the resumed lockstep takes it when it starts.
                    c.checkpoint.lockstep.on_telemetry(&t);
                }
                // Otherwise the fish has no twin yet: the bridge sends a report's
                // servo batch before its telemetry, so nothing is lost.
            }
            Err(e) => tracing::warn!("telemetry refused: {e}"),
        },
        Input::Observed(bytes) => match serde_json::from_slice::<ObservedPose>(&bytes) {
            Ok(o) => {
                if let Some(fish) = fleet.get_mut(&o.fish) {
                    // Only a twin still at its start is placed (once it has
                    // swum, nothing to keep).
                    if fish.lockstep.at_start() {
                        fish.unplaced = Some(o.clone());
                    }
                    fish.pending_obs.push_back(o);
                    fish.residuals().await;
                } else {
                    // No twin yet (resumed or new): it starts from the latest.
                    seen.insert(o.fish, o);
                }
            }
            Err(e) => tracing::warn!("observed pose refused: {e}"),
        },
    }
}

async fn new_fish(
    id: FishId,
    config: &TwinConfig,
    session: &Session,
    resume: Option<ServiceCheckpoint>,
) -> Result<Fish, TwinError> {
    let lockstep = match resume.map(|c| Lockstep::restore(c.checkpoint)) {
        Some(Ok(mut l)) => {
            tracing::info!(fish = %id, "twin resumed from its checkpoint");
            // This service's say, not the checkpoint's.
            l.set_start_from_observed(config.options.start_from_observed);
            l.set_walls(config.options.walls);
            l.set_estimator(config.options.estimator);
            l
        }
        other => {
            if let Some(Err(e)) = other {
                tracing::warn!(fish = %id, "checkpoint not usable ({e}); starting afresh");
            }
            let start = config
                .start_poses
                .get(&id)
                .copied()
                .unwrap_or(config.default_start);
            Lockstep::with_options(id, config.params.clone(), start, config.options)?
        }
    };
    let keys = &config.keys;
    Ok(Fish {
        latest: lockstep.latest(),
        lockstep,
        last_batch_at: Instant::now(),
        last_sample_wall_s: now_s(),
        predictor: None,
        history: VecDeque::new(),
        pending_obs: VecDeque::new(),
        unplaced: None,
        published: 0,
        twin_pub: json_publisher(session, keys.fish(id, Topic::Twin)).await?,
        scene_pub: json_publisher(session, keys.fish(id, Topic::Scene)).await?,
        residual_pub: json_publisher(session, keys.twin_residual(id)).await?,
        checkpoint_pub: json_publisher(session, keys.twin_checkpoint(id)).await?,
        placed_pub: json_publisher(session, keys.twin_placed(id)).await?,
        assimilated_pub: json_publisher(session, keys.twin_assimilated(id)).await?,
    })
}
