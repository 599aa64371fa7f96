//! The executor: owns every mission, reacts to poses, links and e-stops, and
//! drives each fish through the bridge's `cmd` queryable (so every command is
//! acknowledged by the fish before the mission counts it as sent).
//!
//! One task owns all state and is fed by an event channel; Zenoh subscribers and
//! queryables are thin tasks that turn samples and queries into events.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use shoal_proto::messages::{
    CmdOutcome, CmdState, Estop, EstopLatch, LinkState, LinkStatus, Mission, MissionRequest,
    MissionState, MissionSubmit, ObservedPose, TwinSnapshot,
};
use shoal_proto::{FishId, Gait, Keys, Topic};
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::Sample;
use zenoh::Session;

use crate::journal::{Journal, JournalError};
use crate::prediction;
use crate::validate::{validate, MissionError, Tank};
use shoal_pilot::{ControlParams, Controller, Pose, Step};
use shoal_proto::messages::FenceVerdict;

#[derive(Debug, Clone)]
pub struct MissionsConfig {
    pub keys: Keys,
    pub tank: Tank,
    /// The fleet, if fixed; None: any fish whose link status has been seen.
    pub fleet: Option<Vec<FishId>>,
    pub control: ControlParams,
    /// How often running missions are stepped.
    pub control_period: Duration,
    /// A pose older than this is not used (the fish is treated as unseen).
    pub pose_max_age: Duration,
    /// How long to wait for the bridge's answer to a command.
    pub cmd_timeout: Duration,
    /// Finished missions kept for the list.
    pub history: usize,
    /// Keep the missions here (`missions.json`), so a restart still lists them
    /// and stops the fish a crash left on a mission. None: in memory only.
    pub state_dir: Option<PathBuf>,
    /// Judge every mission by the fence first (`shoal_pilot::fence`): flown
    /// on the fish's live twin, a swim that would bring the head within the
    /// tank's margin of a wall is cut short, a turn or goto refused (409).
    /// False: no prediction, only the geofence on the running mission.
    pub fence: bool,
    /// How long to wait for the twin service's prediction before flying the
    /// mission here from rest at the fish's pose.
    pub predict_timeout: Duration,
}

impl Default for MissionsConfig {
    fn default() -> Self {
        Self {
            keys: Keys::default(),
            tank: Tank::default(),
            fleet: None,
            control: ControlParams::default(),
            control_period: Duration::from_millis(40),
            pose_max_age: Duration::from_millis(600),
            cmd_timeout: Duration::from_secs(8),
            history: 1000,
            state_dir: None,
            fence: true,
            predict_timeout: Duration::from_millis(800),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum MissionsServiceError {
    #[error("zenoh: {0}")]
    Zenoh(#[from] zenoh::Error),
    #[error(transparent)]
    Journal(#[from] JournalError),
}

/// Everything the executor reacts to.
enum Event {
    Submit(
        MissionSubmit,
        oneshot::Sender<Result<Vec<Mission>, MissionError>>,
    ),
    Abort(String, oneshot::Sender<Result<Mission, MissionError>>),
    List(
        Option<FishId>,
        Option<MissionState>,
        oneshot::Sender<Vec<Mission>>,
    ),
    Twin(TwinSnapshot),
    Observed(ObservedPose),
    Link(LinkStatus),
    Estop(Estop),
    /// Reset the e-stop latch; the reply is the latch as it was.
    ResetEstop(oneshot::Sender<EstopLatch>),
    /// The latch as it is.
    Latch(oneshot::Sender<EstopLatch>),
    /// The bridge's answer to a command sent for a mission.
    CmdDone {
        mission: String,
        first: bool,
        outcome: Result<CmdOutcome, String>,
    },
}

use shoal_proto::now_s;

/// What the executor knows of one fish.
#[derive(Default)]
struct FishState {
    twin: Option<(Pose, Instant)>,
    /// The twin's heading over its last second: a turn is measured from the
    /// way the fish is going, not from its head's swing.
    heading: shoal_pilot::control::MeanHeading,
    observed: Option<(Pose, Instant)>,
    link: Option<(LinkState, Option<String>)>,
    /// The fish's running or queued mission.
    active: Option<String>,
}

struct Active {
    ctl: Controller,
    /// Last gait sent, so a final stop is not sent twice.
    last_sent: Option<Gait>,
    /// Said when it succeeds (a swim the fence cut short says so).
    note: Option<String>,
    /// How far outside the geofence (the margin's rectangle) the fish's O'
    /// was when the mission first saw it (0 inside).
    start_beyond_m: Option<f64>,
    /// How far outside it the accepted flight was predicted to take O' (0:
    /// never): the way back from a wall may brush it, and the fence allowed
    /// that.
    planned_beyond_m: f64,
}

/// The fence's word on one fish of a submission.
#[derive(Debug, Default)]
struct Judged {
    /// The cut-short swim it must run instead, and why.
    cut: Option<(MissionRequest, String)>,
    /// How far outside the margin's rectangle the accepted flight takes O'.
    planned_beyond_m: f64,
}

/// The geofence's tolerance beyond the mission's envelope: the twin's error
/// over a mission and the head's recoil.
const GEOFENCE_TOLERANCE_M: f64 = 0.02;

/// The geofence: a mission that started with O' `start_beyond_m` outside the
/// margin rectangle (0: inside), and whose accepted flight was predicted to
/// take it `planned_beyond_m` outside, has broken it with O' now `beyond_m`
/// outside. A mission planned and started inside fails on leaving the
/// rectangle at all; one that started in the margin (a fish that crept there)
/// or was allowed to brush a wall on its way back fails only for going
/// further out than that envelope by more than the tolerance. A safety
/// monitor of the plan: the fish is not doing what was accepted.
fn geofence_broken(start_beyond_m: f64, planned_beyond_m: f64, beyond_m: f64) -> bool {
    let envelope = start_beyond_m.max(planned_beyond_m);
    let limit = if envelope > 0.0 {
        envelope + GEOFENCE_TOLERANCE_M
    } else {
        0.0
    };
    beyond_m > limit
}

struct Executor {
    config: MissionsConfig,
    session: Session,
    events: mpsc::Sender<Event>,
    fish: BTreeMap<FishId, FishState>,
    missions: BTreeMap<String, Mission>,
    /// Creation order, for the list and for trimming history.
    order: Vec<String>,
    active: BTreeMap<String, Active>,
    next_id: u64,
    id_prefix: String,
    journal: Option<Journal>,
    /// Missions changed since the journal was last written (written on the
    /// next control tick, so a burst of fleet changes is one write).
    dirty: bool,
    /// Set by an e-stop, cleared only by a reset: no mission but a stop starts
    /// while it is latched.
    latch: EstopLatch,
}

/// Run the missions service until `shutdown`.
pub async fn run(
    config: MissionsConfig,
    session: Session,
    shutdown: CancellationToken,
) -> Result<(), MissionsServiceError> {
    let (tx, mut rx) = mpsc::channel::<Event>(1024);
    let keys = config.keys.clone();
    // Every declaration before any task: one that fails fails the service
    // (it would otherwise look alive and be deaf).
    let tank_queryable = session.declare_queryable(keys.config_tank()).await?;
    let queries = Queries {
        new: session.declare_queryable(keys.missions_new()).await?,
        list: session.declare_queryable(keys.missions_list()).await?,
        abort: session.declare_queryable(keys.missions_abort()).await?,
        latch: session.declare_queryable(keys.missions_estop()).await?,
        reset: session
            .declare_queryable(keys.missions_estop_reset())
            .await?,
    };
    let twins = session
        .declare_subscriber(keys.every_fish(Topic::Twin))
        .await?;
    let observed = session
        .declare_subscriber(keys.every_fish(Topic::Observed))
        .await?;
    let links = session
        .declare_subscriber(keys.every_fish(Topic::Link))
        .await?;
    let estops = session.declare_subscriber(keys.estop()).await?;
    let mut tasks = tokio::task::JoinSet::new();
    tasks.spawn(serve_tank(
        session.clone(),
        tank_queryable,
        keys.config_tank(),
        config.tank,
        shutdown.clone(),
    ));
    tasks.spawn(forward_samples(twins, tx.clone(), shutdown.clone(), |b| {
        serde_json::from_slice(b).ok().map(Event::Twin)
    }));
    tasks.spawn(forward_samples(
        observed,
        tx.clone(),
        shutdown.clone(),
        |b| serde_json::from_slice(b).ok().map(Event::Observed),
    ));
    tasks.spawn(forward_samples(links, tx.clone(), shutdown.clone(), |b| {
        serde_json::from_slice(b).ok().map(Event::Link)
    }));
    tasks.spawn(forward_samples(estops, tx.clone(), shutdown.clone(), |b| {
        // An e-stop whatever its payload: a stop is never refused.
        let e = serde_json::from_slice::<Estop>(b).unwrap_or_else(|_| Estop {
            source: "unknown".into(),
            reason: None,
        });
        Some(Event::Estop(e))
    }));
    tasks.spawn(serve_queries(queries, tx.clone(), shutdown.clone()));

    let id_prefix = format!("{:x}", (now_s() as u64) & 0xff_ffff);
    let journal = config.state_dir.as_deref().map(Journal::open).transpose()?;
    let recovered = match &journal {
        Some(j) => match j.load() {
            Ok(m) => m,
            // Moved aside and named: start with an empty journal, lose nothing.
            Err(e @ JournalError::Unreadable { .. }) => {
                tracing::error!("{e}");
                Vec::new()
            }
            Err(e) => return Err(e.into()),
        },
        None => Vec::new(),
    };
    let mut ex = Executor {
        config,
        session,
        events: tx,
        fish: BTreeMap::new(),
        missions: BTreeMap::new(),
        order: Vec::new(),
        active: BTreeMap::new(),
        next_id: 1,
        id_prefix,
        journal,
        dirty: false,
        latch: EstopLatch::default(),
    };
    // A latch survives a restart: the fleet stays e-stopped until a reset.
    if let Some(j) = &ex.journal {
        ex.latch = j.load_latch();
        if ex.latch.latched {
            tracing::warn!("the fleet is still e-stopped from before the restart: reset to go on");
        }
    }
    ex.publish_latch().await;
    ex.recover(recovered).await;
    let mut tick = tokio::time::interval(ex.config.control_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = tick.tick() => {
                ex.step_all().await;
                ex.save_journal();
            }
            Some(ev) = rx.recv() => ex.handle(ev).await,
        }
    }
    // Leave nothing running: abort what is left (the fish are not stopped here;
    // a stopped missions service must not touch the fleet. Their gaits go on
    // until another mission, an e-stop or their failsafe).
    let ids: Vec<String> = ex.active.keys().cloned().collect();
    for id in ids {
        ex.finish(
            &id,
            MissionState::Aborted,
            Some("the missions service stopped".into()),
        )
        .await;
    }
    ex.save_journal();
    tasks.abort_all();
    Ok(())
}

/// Forward what `parse` makes of each sample of `sub`.
async fn forward_samples(
    sub: Subscriber<FifoChannelHandler<Sample>>,
    tx: mpsc::Sender<Event>,
    shutdown: CancellationToken,
    parse: fn(&[u8]) -> Option<Event>,
) {
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            s = sub.recv_async() => {
                let Ok(sample) = s else { break };
                if let Some(ev) = parse(&sample.payload().to_bytes()) {
                    if tx.send(ev).await.is_err() {
                        break;
                    }
                }
            }
        }
    }
}

fn error_json(e: &MissionError) -> String {
    serde_json::to_string(e).unwrap_or_else(|_| r#"{"error":"internal","status":500}"#.into())
}

/// The configured tank, latched on `{root}/config/tank`: put once at start
/// (for those listening) and answered to every query (for those who join
/// later), until shutdown.
async fn serve_tank(
    session: Session,
    queryable: Queryable<FifoChannelHandler<Query>>,
    key: String,
    tank: shoal_proto::Tank,
    shutdown: CancellationToken,
) {
    let json = serde_json::to_vec(&tank).unwrap_or_default();
    if let Err(e) = session
        .put(&key, json.clone())
        .encoding(Encoding::APPLICATION_JSON)
        .await
    {
        tracing::warn!("cannot publish the tank on {key}: {e}");
    }
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            q = queryable.recv_async() => {
                let Ok(q) = q else { break };
                let _ = q.reply(&key, json.clone()).encoding(Encoding::APPLICATION_JSON).await;
            }
        }
    }
}

/// The missions service's queryables, declared.
struct Queries {
    new: Queryable<FifoChannelHandler<Query>>,
    list: Queryable<FifoChannelHandler<Query>>,
    abort: Queryable<FifoChannelHandler<Query>>,
    latch: Queryable<FifoChannelHandler<Query>>,
    reset: Queryable<FifoChannelHandler<Query>>,
}

/// Answer the queryables: new, list, abort, the latch and its reset.
async fn serve_queries(q: Queries, tx: mpsc::Sender<Event>, shutdown: CancellationToken) {
    let Queries {
        new,
        list,
        abort,
        latch,
        reset,
    } = q;
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            q = new.recv_async() => {
                let Ok(q) = q else { break };
                let payload = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                let tx = tx.clone();
                tokio::spawn(async move {
                    let answer = match serde_json::from_slice::<MissionSubmit>(&payload) {
                        Err(e) => Err(MissionError::bad("mission", format!("not a valid mission request: {e}"))),
                        Ok(submit) => {
                            let (rtx, rrx) = oneshot::channel();
                            let _ = tx.send(Event::Submit(submit, rtx)).await;
                            rrx.await.unwrap_or_else(|_| Err(MissionError { error: "missions service stopping".into(), field: None, status: 503, instead: None }))
                        }
                    };
                    let ke = q.key_expr().clone();
                    let _ = match answer {
                        Ok(m) => q.reply(ke, serde_json::to_vec(&m).unwrap_or_default()).encoding(Encoding::APPLICATION_JSON).await,
                        Err(e) => q.reply_err(error_json(&e)).encoding(Encoding::APPLICATION_JSON).await,
                    };
                });
            }
            q = list.recv_async() => {
                let Ok(q) = q else { break };
                let params = q.parameters();
                let fish = params.get("fish").and_then(|f| f.parse::<FishId>().ok());
                let state = params.get("state").and_then(|s| serde_json::from_value::<MissionState>(serde_json::Value::String(s.to_string())).ok());
                let (rtx, rrx) = oneshot::channel();
                let _ = tx.send(Event::List(fish, state, rtx)).await;
                let list = rrx.await.unwrap_or_default();
                let ke = q.key_expr().clone();
                let _ = q.reply(ke, serde_json::to_vec(&list).unwrap_or_default()).encoding(Encoding::APPLICATION_JSON).await;
            }
            q = latch.recv_async() => {
                let Ok(q) = q else { break };
                let (rtx, rrx) = oneshot::channel();
                let _ = tx.send(Event::Latch(rtx)).await;
                if let Ok(l) = rrx.await {
                    let ke = q.key_expr().clone();
                    let _ = q.reply(ke, serde_json::to_vec(&l).unwrap_or_default()).encoding(Encoding::APPLICATION_JSON).await;
                }
            }
            q = reset.recv_async() => {
                let Ok(q) = q else { break };
                let (rtx, rrx) = oneshot::channel();
                let _ = tx.send(Event::ResetEstop(rtx)).await;
                if let Ok(was) = rrx.await {
                    let ke = q.key_expr().clone();
                    let _ = q.reply(ke, serde_json::to_vec(&was).unwrap_or_default()).encoding(Encoding::APPLICATION_JSON).await;
                }
            }
            q = abort.recv_async() => {
                let Ok(q) = q else { break };
                let payload = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                let id = serde_json::from_slice::<serde_json::Value>(&payload).ok()
                    .and_then(|v| v.get("id").and_then(|i| i.as_str()).map(str::to_string));
                let answer = match id {
                    None => Err(MissionError::bad("id", "abort needs {\"id\": \"<mission id>\"}".into())),
                    Some(id) => {
                        let (rtx, rrx) = oneshot::channel();
                        let _ = tx.send(Event::Abort(id, rtx)).await;
                        rrx.await.unwrap_or_else(|_| Err(MissionError { error: "missions service stopping".into(), field: None, status: 503, instead: None }))
                    }
                };
                let ke = q.key_expr().clone();
                let _ = match answer {
                    Ok(m) => q.reply(ke, serde_json::to_vec(&m).unwrap_or_default()).encoding(Encoding::APPLICATION_JSON).await,
                    Err(e) => q.reply_err(error_json(&e)).encoding(Encoding::APPLICATION_JSON).await,
                };
            }
        }
    }
}

impl Executor {
    /// Take back the missions of the journal. Any still queued or running was
    /// left so by a crash: its fish has been swimming its last gait with nobody
    /// watching the walls, so fail the mission, say why, and stop the fish.
    async fn recover(&mut self, missions: Vec<Mission>) {
        let now = now_s();
        let mut left = 0;
        for mut m in missions {
            if self.missions.contains_key(&m.id) {
                continue;
            }
            if !m.state.is_final() {
                left += 1;
                let was = format!("{:?}", m.state).to_lowercase();
                m.state = MissionState::Failed;
                m.reason = Some(format!(
                    "the missions service restarted while this mission was {was}; \
                     its fish was told to stop"
                ));
                m.ended_s = Some(now);
                self.publish(&m).await;
                // Not an active mission: the stop's outcome is only logged.
                self.send(&m.id, m.fish, Gait::Stop, false);
            }
            self.order.push(m.id.clone());
            self.missions.insert(m.id.clone(), m);
        }
        if !self.missions.is_empty() {
            tracing::info!(
                "{} missions from the journal; {left} left unfinished by the last run were failed and their fish stopped",
                self.missions.len()
            );
        }
        // New ids never repeat a recovered one: the prefix (24 bits of the start
        // second) can recur, so start past the highest number under it.
        let prefix = self.id_prefix.clone();
        let under_prefix = |id: &str| -> Option<u64> {
            let rest = id.strip_prefix('m').or_else(|| id.strip_prefix('g'))?;
            let (p, n) = rest.rsplit_once('-')?;
            if p == prefix {
                n.parse().ok()
            } else {
                None
            }
        };
        let highest = self
            .missions
            .values()
            .flat_map(|m| [Some(m.id.as_str()), m.group.as_deref()])
            .flatten()
            .filter_map(under_prefix)
            .max();
        if let Some(n) = highest {
            self.next_id = self.next_id.max(n + 1);
        }
        self.dirty = left > 0;
        self.save_journal();
    }

    /// Write the journal if anything changed since the last write.
    fn save_journal(&mut self) {
        let Some(j) = &self.journal else {
            return;
        };
        if !self.dirty {
            return;
        }
        let list: Vec<&Mission> = self
            .order
            .iter()
            .filter_map(|id| self.missions.get(id))
            .collect();
        match j.save(&list) {
            Ok(()) => self.dirty = false,
            // Kept dirty: the next tick tries again.
            Err(e) => tracing::warn!("{e}"),
        }
    }

    fn known(&self, id: FishId) -> bool {
        match &self.config.fleet {
            Some(fleet) => fleet.contains(&id),
            None => self.fish.get(&id).is_some_and(|f| f.link.is_some()),
        }
    }

    async fn handle(&mut self, ev: Event) {
        match ev {
            Event::Submit(submit, reply) => {
                let r = self.submit(submit).await;
                let _ = reply.send(r);
            }
            Event::Abort(id, reply) => {
                let r = match self.missions.get(&id) {
                    None => Err(MissionError::not_found("id", format!("no mission {id}"))),
                    Some(m) if m.state.is_final() => Ok(m.clone()),
                    Some(m) => {
                        let fish = m.fish;
                        self.finish(
                            &id,
                            MissionState::Aborted,
                            Some("aborted by the operator".into()),
                        )
                        .await;
                        self.send(&id, fish, Gait::Stop, false);
                        Ok(self.missions[&id].clone())
                    }
                };
                let _ = reply.send(r);
            }
            Event::List(fish, state, reply) => {
                let list = self
                    .order
                    .iter()
                    .filter_map(|id| self.missions.get(id))
                    .filter(|m| {
                        fish.is_none_or(|f| m.fish == f) && state.is_none_or(|s| m.state == s)
                    })
                    .cloned()
                    .collect();
                let _ = reply.send(list);
            }
            Event::Twin(t) => {
                let pose = Pose {
                    x_m: t.x_m,
                    y_m: t.y_m,
                    heading_deg: t.heading_deg,
                };
                let f = self.fish.entry(t.fish).or_default();
                f.twin = Some((pose, Instant::now()));
                f.heading.push(t.t_s, t.heading_deg);
            }
            Event::Observed(o) => {
                let pose = Pose {
                    x_m: o.x_m,
                    y_m: o.y_m,
                    heading_deg: o.heading_deg,
                };
                self.fish.entry(o.fish).or_default().observed = Some((pose, Instant::now()));
            }
            Event::Link(l) => {
                self.fish.entry(l.fish).or_default().link = Some((l.state, l.reason));
            }
            Event::Estop(Estop { source, reason }) => {
                tracing::warn!(
                    "e-stop from {source}: aborting {} missions; latched until a reset",
                    self.active.len()
                );
                if !self.latch.latched {
                    self.latch = EstopLatch {
                        latched: true,
                        source: Some(source.clone()),
                        reason,
                        since_s: Some(now_s()),
                    };
                    self.publish_latch().await;
                }
                let ids: Vec<String> = self.active.keys().cloned().collect();
                for id in ids {
                    self.finish(
                        &id,
                        MissionState::Aborted,
                        Some(format!("e-stop ({source})")),
                    )
                    .await;
                }
            }
            Event::ResetEstop(reply) => {
                let was = std::mem::take(&mut self.latch);
                if was.latched {
                    tracing::warn!("e-stop latch reset: missions may start again");
                }
                self.publish_latch().await;
                let _ = reply.send(was);
            }
            Event::Latch(reply) => {
                let _ = reply.send(self.latch.clone());
            }
            Event::CmdDone {
                mission,
                first,
                outcome,
            } => self.on_cmd_done(mission, first, outcome).await,
        }
    }

    async fn submit(&mut self, submit: MissionSubmit) -> Result<Vec<Mission>, MissionError> {
        if submit.fish.is_empty() {
            return Err(MissionError::bad(
                "fish",
                "a mission needs at least one fish".into(),
            ));
        }
        validate(&submit.mission, &self.config.tank)?;
        if self.latch.latched && !matches!(submit.mission, MissionRequest::Stop) {
            let l = &self.latch;
            return Err(MissionError::conflict(
                "mission",
                format!(
                    "the fleet is e-stopped ({} {}): no mission but a stop starts until \
                     an operator resets the e-stop (POST /api/fleet/estop/reset)",
                    l.source.as_deref().unwrap_or("unknown"),
                    l.reason
                        .as_deref()
                        .map(|r| format!("\"{r}\""))
                        .unwrap_or_default()
                ),
            ));
        }
        for (i, id) in submit.fish.iter().enumerate() {
            if !self.known(*id) {
                return Err(MissionError::not_found(
                    "fish",
                    format!("fish {id} is unknown: no bridge has reported it"),
                ));
            }
            if submit.fish[..i].contains(id) {
                return Err(MissionError::bad(
                    "fish",
                    format!("fish {id} is listed twice"),
                ));
            }
        }
        let judged = self.fence(&submit).await?;
        if let Some(renewed) = self.renew_drives(&submit, &judged).await {
            return Ok(renewed);
        }
        let group =
            (submit.fish.len() > 1).then(|| format!("g{}-{}", self.id_prefix, self.next_id));
        let now = now_s();
        let mut created = Vec::new();
        let mut first_commands = Vec::new();
        for (&fish, judged) in submit.fish.iter().zip(judged) {
            let id = format!("m{}-{}", self.id_prefix, self.next_id);
            self.next_id += 1;
            // A new mission for a fish replaces its running one.
            if let Some(old) = self.fish.get(&fish).and_then(|f| f.active.clone()) {
                self.finish(
                    &old,
                    MissionState::Aborted,
                    Some(format!("replaced by mission {id}")),
                )
                .await;
            }
            let mission = Mission {
                id: id.clone(),
                fish,
                request: submit.mission,
                state: MissionState::Queued,
                reason: None,
                created_s: now,
                started_s: None,
                ended_s: None,
                group: group.clone(),
            };
            // A swim the fence cut short runs the shorter duration.
            let (run, note) = match judged.cut {
                Some((run, note)) => (run, Some(note)),
                None => (submit.mission, None),
            };
            let mut ctl = Controller::new(run, self.config.control);
            if let Some(mean) = self.fish.get(&fish).and_then(|f| f.heading.mean_deg()) {
                ctl.set_mean_heading(mean);
            }
            let first = ctl.first_gait();
            self.active.insert(
                id.clone(),
                Active {
                    ctl,
                    last_sent: None,
                    note,
                    start_beyond_m: None,
                    planned_beyond_m: judged.planned_beyond_m,
                },
            );
            self.fish.entry(fish).or_default().active = Some(id.clone());
            self.insert(mission.clone()).await;
            created.push(mission);
            first_commands.push((id, fish, first));
        }
        // On disk before any fish moves: a crash from here on leaves a journal
        // that tells the next run which fish to stop.
        self.save_journal();
        // All fish of a fleet mission get their command at once, in parallel.
        for (id, fish, gait) in first_commands {
            self.send(&id, fish, gait, true);
        }
        Ok(created)
    }

    /// A drive for fish that are all driving already renews their drives in
    /// place (same missions, new parameters, the lease started again) and
    /// returns them; anything else is a new mission (None).
    async fn renew_drives(
        &mut self,
        submit: &MissionSubmit,
        judged: &[Judged],
    ) -> Option<Vec<Mission>> {
        if !matches!(submit.mission, MissionRequest::Drive { .. }) {
            return None;
        }
        let driving: Vec<String> = submit
            .fish
            .iter()
            .filter_map(|fish| self.fish.get(fish).and_then(|f| f.active.clone()))
            .filter(|id| self.active.get(id).is_some_and(|a| a.ctl.is_drive()))
            .collect();
        if driving.len() != submit.fish.len() {
            return None;
        }
        let now = now_s();
        let mut renewed = Vec::new();
        for (id, judged) in driving.iter().zip(judged) {
            let Some(active) = self.active.get_mut(id) else {
                continue;
            };
            let gait = active.ctl.renew(submit.mission, now);
            active.planned_beyond_m = active.planned_beyond_m.max(judged.planned_beyond_m);
            let Some(m) = self.missions.get_mut(id) else {
                continue;
            };
            let changed = m.request != submit.mission;
            m.request = submit.mission;
            let (m, fish) = (m.clone(), m.fish);
            if changed {
                self.publish(&m).await;
            }
            if let Some(gait) = gait {
                self.send(id, fish, gait, false);
            }
            renewed.push(m);
        }
        Some(renewed)
    }

    /// The fence (`shoal_pilot::fence`) on every fish of a submission, each
    /// flown from its live twin (the twin service's prediction, all fish at
    /// once), or from rest at its pose if no twin answers (a fish with neither
    /// is not judged). Returns, per fish, the cut-short swim it must run
    /// instead and why; or the refusal, with the fence's advice.
    async fn fence(&self, submit: &MissionSubmit) -> Result<Vec<Judged>, MissionError> {
        let none = || submit.fish.iter().map(|_| Judged::default()).collect();
        if !self.config.fence || matches!(submit.mission, MissionRequest::Stop) {
            return Ok(none());
        }
        let asks = submit.fish.iter().map(|&fish| {
            prediction::ask_twin(
                &self.session,
                &self.config.keys,
                fish,
                submit.mission,
                self.config.tank,
                self.config.predict_timeout,
            )
        });
        let answers = futures::future::join_all(asks).await;
        let mut judged = Vec::new();
        for (&fish, answer) in submit.fish.iter().zip(answers) {
            let tank = &self.config.tank;
            let (verdict, planned_beyond_m) = match answer {
                Ok(p) => (p.fence, prediction::planned_beyond_m(tank, &p.path)),
                Err(why) => {
                    let Some(pose) = self.pose(fish) else {
                        tracing::warn!("fish {fish}: {why}; no pose either, so not judged");
                        judged.push(Judged::default());
                        continue;
                    };
                    tracing::warn!("fish {fish}: {why}; judged from rest at its pose");
                    prediction::from_rest(
                        pose,
                        submit.mission,
                        &self.config.tank,
                        self.config.control,
                    )
                    .map_err(|e| MissionError::bad("mission", format!("cannot fly it: {e}")))?
                }
            };
            match verdict {
                FenceVerdict::Fits => judged.push(Judged {
                    cut: None,
                    planned_beyond_m,
                }),
                FenceVerdict::CutShort { duration_s, reason } => {
                    let MissionRequest::Swim {
                        frequency_hz,
                        amplitude_deg,
                        bias_deg,
                        distance_m,
                        ..
                    } = submit.mission
                    else {
                        return Err(MissionError::conflict(
                            "mission",
                            format!("fish {fish}: the fence cut short a mission that is not a swim: {reason}"),
                        ));
                    };
                    let run = MissionRequest::Swim {
                        frequency_hz,
                        amplitude_deg,
                        bias_deg,
                        duration_s: Some(duration_s),
                        distance_m,
                    };
                    judged.push(Judged {
                        cut: Some((run, format!("fish {fish}: {reason}"))),
                        planned_beyond_m,
                    });
                }
                FenceVerdict::Refused {
                    reason,
                    advice,
                    instead,
                } => {
                    let t = &self.config.tank;
                    return Err(MissionError::conflict(
                        "fish",
                        format!(
                            "fish {fish}: {reason} (the tank is {} x {} m, margin {} m); {}",
                            t.length_m,
                            t.width_m,
                            t.margin_m,
                            advice.unwrap_or_else(|| {
                                "no turn or goto was found that fits from here: stop the fish and let it come to rest".into()
                            })
                        ),
                    )
                    .instead(instead));
                }
            }
        }
        Ok(judged)
    }

    async fn insert(&mut self, mission: Mission) {
        self.order.push(mission.id.clone());
        self.missions.insert(mission.id.clone(), mission.clone());
        // Trim finished missions beyond the history length.
        while self.order.len() > self.config.history {
            let oldest = self.order[0].clone();
            if !self
                .missions
                .get(&oldest)
                .is_some_and(|m| m.state.is_final())
            {
                break;
            }
            self.order.remove(0);
            self.missions.remove(&oldest);
        }
        self.publish(&mission).await;
    }

    /// The latch on `{root}/missions/estop`, for the gateway and the dashboard,
    /// and beside the journal, for a restart.
    async fn publish_latch(&self) {
        if let Some(j) = &self.journal {
            if let Err(e) = j.save_latch(&self.latch) {
                tracing::error!("cannot keep the e-stop latch: {e}");
            }
        }
        let key = self.config.keys.missions_estop();
        let json = serde_json::to_vec(&self.latch).unwrap_or_default();
        if let Err(e) = self
            .session
            .put(&key, json)
            .encoding(Encoding::APPLICATION_JSON)
            .await
        {
            tracing::warn!("cannot publish the e-stop latch on {key}: {e}");
        }
    }

    /// Publish a mission's new state (and note it for the journal).
    async fn publish(&mut self, m: &Mission) {
        self.dirty = true;
        let key = self.config.keys.fish(m.fish, Topic::Mission);
        match serde_json::to_vec(m) {
            Ok(json) => {
                if let Err(e) = self
                    .session
                    .put(key, json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .await
                {
                    tracing::warn!("cannot publish mission {}: {e}", m.id);
                }
            }
            Err(e) => tracing::error!("cannot encode mission {}: {e}", m.id),
        }
    }

    /// Send `gait` to `fish` through the bridge's cmd queryable, in the background;
    /// the outcome comes back as an event.
    fn send(&mut self, mission: &str, fish: FishId, gait: Gait, first: bool) {
        if let Some(a) = self.active.get_mut(mission) {
            a.last_sent = Some(gait);
        }
        let key = self.config.keys.fish(fish, Topic::Cmd);
        let session = self.session.clone();
        let tx = self.events.clone();
        let timeout = self.config.cmd_timeout;
        let mission = mission.to_string();
        tokio::spawn(async move {
            let outcome = command(&session, &key, &gait, timeout).await;
            let _ = tx
                .send(Event::CmdDone {
                    mission,
                    first,
                    outcome,
                })
                .await;
        });
    }

    async fn on_cmd_done(&mut self, id: String, first: bool, outcome: Result<CmdOutcome, String>) {
        if !self.active.contains_key(&id) {
            return; // the mission ended meanwhile
        }
        match outcome {
            Ok(o) if o.state == CmdState::Acked => {
                if first {
                    let now = now_s();
                    if let Some(m) = self.missions.get_mut(&id) {
                        m.state = MissionState::Running;
                        m.started_s = Some(now);
                        let m = m.clone();
                        self.publish(&m).await;
                    }
                }
            }
            // A newer command for the same fish took its place: not a failure.
            Ok(o) if o.state == CmdState::Superseded => {}
            Ok(o) => {
                let why = o.error.unwrap_or_else(|| format!("command {:?}", o.state));
                self.finish(
                    &id,
                    MissionState::Failed,
                    Some(format!("the fish did not take the command: {why}")),
                )
                .await;
            }
            Err(e) => self.finish(&id, MissionState::Failed, Some(e)).await,
        }
    }

    async fn finish(&mut self, id: &str, state: MissionState, reason: Option<String>) {
        self.active.remove(id);
        let Some(m) = self.missions.get_mut(id) else {
            return;
        };
        if m.state.is_final() {
            return;
        }
        m.state = state;
        m.reason = reason;
        m.ended_s = Some(now_s());
        let m = m.clone();
        if let Some(f) = self.fish.get_mut(&m.fish) {
            if f.active.as_deref() == Some(id) {
                f.active = None;
            }
        }
        tracing::info!(mission = %m.id, fish = %m.fish, "mission {:?}{}", m.state, m.reason.as_deref().map(|r| format!(": {r}")).unwrap_or_default());
        self.publish(&m).await;
    }

    /// Where a fish is: its twin's pose (assimilated: the tracker's poses
    /// corrected into it, without their noise, and what the fence's
    /// predictions flew the controller on), else the camera's if recent.
    fn pose(&self, fish: FishId) -> Option<Pose> {
        let f = self.fish.get(&fish)?;
        let fresh = |p: &Option<(Pose, Instant)>| {
            p.filter(|(_, t)| t.elapsed() <= self.config.pose_max_age)
                .map(|(p, _)| p)
        };
        fresh(&f.twin).or_else(|| fresh(&f.observed))
    }

    async fn step_all(&mut self) {
        let ids: Vec<String> = self.active.keys().cloned().collect();
        let now = now_s();
        for id in ids {
            let Some(m) = self.missions.get(&id) else {
                continue;
            };
            if m.state != MissionState::Running {
                continue;
            }
            let fish = m.fish;
            // Link loss and the geofence fail a mission and stop the fish.
            if let Some((LinkState::Lost, reason)) =
                self.fish.get(&fish).and_then(|f| f.link.clone())
            {
                let why = format!("link to fish {fish} lost: {}", reason.unwrap_or_default());
                self.finish(&id, MissionState::Failed, Some(why)).await;
                self.send(&id, fish, Gait::Stop, false);
                continue;
            }
            let pose = self.pose(fish);
            // A stop is already what the geofence would do: a fish coasting
            // past the fence while it stops is not a failed stop.
            let stopping = matches!(m.request, MissionRequest::Stop);
            if let Some(p) = pose.filter(|_| !stopping) {
                let beyond = self.config.tank.beyond_margin(p.x_m, p.y_m);
                let (start, planned) = self
                    .active
                    .get_mut(&id)
                    .map(|a| {
                        (
                            *a.start_beyond_m.get_or_insert(beyond.max(0.0)),
                            a.planned_beyond_m,
                        )
                    })
                    .unwrap_or((0.0, 0.0));
                if geofence_broken(start, planned, beyond) {
                    let t = self.config.tank;
                    let why = format!(
                        "geofence: fish {fish} at ({:.2}, {:.2}) m left the tank area {:.2}..{:.2} x {:.2}..{:.2} m{}",
                        p.x_m, p.y_m, t.margin_m, t.length_m - t.margin_m, t.margin_m, t.width_m - t.margin_m,
                        if start.max(planned) > 0.0 { format!(" further than the {:.3} m beyond it the mission started or was planned at", start.max(planned)) } else { String::new() }
                    );
                    self.finish(&id, MissionState::Failed, Some(why)).await;
                    self.send(&id, fish, Gait::Stop, false);
                    continue;
                }
            }
            let Some(active) = self.active.get_mut(&id) else {
                continue;
            };
            match active.ctl.step(now, pose) {
                Step::Run(None) => {}
                Step::Run(Some(gait)) => self.send(&id, fish, gait, false),
                Step::Done(gait) => {
                    let resend = active.last_sent != Some(gait);
                    let note = active.note.take();
                    self.finish(&id, MissionState::Succeeded, note).await;
                    if resend {
                        self.send(&id, fish, gait, false);
                    }
                }
                Step::Fail(why) => {
                    self.finish(&id, MissionState::Failed, Some(why)).await;
                    self.send(&id, fish, Gait::Stop, false);
                }
            }
        }
    }
}

/// One command through the bridge's queryable: the fish's outcome, or why none came.
pub async fn command(
    session: &Session,
    key: &str,
    gait: &Gait,
    timeout: Duration,
) -> Result<CmdOutcome, String> {
    let payload = serde_json::to_vec(gait).map_err(|e| e.to_string())?;
    let deadline = Instant::now() + timeout;
    // The bridge's queryable may not be known to this session yet (declarations
    // propagate asynchronously): retry an unanswered query until the deadline.
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let replies = session
            .get(key)
            .payload(payload.clone())
            .timeout(left)
            .await
            .map_err(|e| format!("cannot query {key}: {e}"))?;
        if let Ok(reply) = replies.recv_async().await {
            return match reply.result() {
                Ok(sample) => serde_json::from_slice(&sample.payload().to_bytes()).map_err(|e| {
                    format!("the bridge's answer on {key} is not a command outcome: {e}")
                }),
                Err(err) => Err(format!(
                    "the bridge refused the command: {}",
                    String::from_utf8_lossy(&err.payload().to_bytes())
                )),
            };
        }
        if Instant::now() + Duration::from_millis(100) >= deadline {
            return Err(format!(
                "no bridge answered on {key}: is the fish's bridge running?"
            ));
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_geofence_lets_a_fish_in_the_margin_come_back_but_not_go_further() {
        let tank = Tank::default();
        // Inside the 0.03 m margin rectangle: negative.
        assert!(tank.beyond_margin(1.0, 0.5) < 0.0);
        // 1 cm from the end wall: 2 cm beyond the margin.
        assert!((tank.beyond_margin(1.99, 0.5) - 0.02).abs() < 1e-12);
        // Started and planned inside: leaving the rectangle at all breaks it.
        assert!(!geofence_broken(0.0, 0.0, -0.01));
        assert!(geofence_broken(0.0, 0.0, 0.001));
        // Started 2 cm into the margin: back in, or brushing as close, is fine;
        // 2 cm further out than that is not.
        let start = tank.beyond_margin(1.99, 0.5);
        assert!(!geofence_broken(start, 0.0, tank.beyond_margin(1.5, 0.5)));
        assert!(!geofence_broken(start, 0.0, start + 0.015));
        assert!(geofence_broken(start, 0.0, start + 0.025));
    }

    #[test]
    fn the_geofence_allows_what_the_fence_accepted_and_no_more() {
        // A way back from a wall the fence let brush it (O' planned 2.5 cm
        // into the margin) is not failed for doing so; 2 cm beyond the plan is.
        assert!(!geofence_broken(0.0, 0.025, 0.03));
        assert!(geofence_broken(0.0, 0.025, 0.05));
    }
}
