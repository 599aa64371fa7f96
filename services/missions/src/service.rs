//! The missions service: the executor's core ([`crate::executor`]) wired to
//! Zenoh and the journal. It drives each fish through the bridge's `cmd`
//! queryable (so every command is acknowledged by the fish before the mission
//! counts it as sent).
//!
//! One loop owns the executor and is fed by an event channel; Zenoh
//! subscribers and queryables are thin tasks that turn samples and queries
//! into events, and the slow work (a command's round trip to the fish, the
//! fence's prediction on the twin) runs in tasks of its own whose answers come
//! back as events. After each event or control tick the loop carries out the
//! executor's effects in order.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Duration;

use shoal_proto::clock::Clock;
use shoal_proto::messages::{
    CmdOutcome, Estop, EstopLatch, LinkStatus, Mission, MissionRequest, MissionState,
    MissionSubmit, ObservedPose, Reservation, TwinSnapshot,
};
use shoal_proto::{now_s, FishId, Gait, Keys, Topic};
use tokio::sync::{mpsc, oneshot};
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::Sample;
use zenoh::Session;

use crate::executor::{Effect, Executor, Flights, Ticket};
use crate::journal::{Journal, JournalError};
use crate::prediction;
use crate::validate::{MissionError, Tank};
use shoal_kit::{self as kit, QueryError, Retry};
use shoal_pilot::{ControlParams, Pose};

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

/// Everything the service's loop reacts to: samples and queries from the
/// Zenoh tasks, and the answers of the tasks it started itself.
enum Event {
    Submit(
        MissionSubmit,
        oneshot::Sender<Result<Vec<Mission>, MissionError>>,
    ),
    /// The fence's flights of an admitted submission.
    Fenced(Ticket, Flights),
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
    /// Where the fish but these are to be (what a plan keeps clear of).
    Traffic(Vec<FishId>, oneshot::Sender<Vec<Reservation>>),
    /// The bridge's answer to a command sent for a mission.
    CmdDone {
        mission: String,
        first: bool,
        outcome: Result<CmdOutcome, String>,
    },
}

/// What carries out the executor's effects: the session, the journal and the
/// requests waiting for an answer.
struct Shell {
    config: MissionsConfig,
    session: Session,
    events: mpsc::Sender<Event>,
    journal: Option<Journal>,
    replies: HashMap<Ticket, oneshot::Sender<Result<Vec<Mission>, MissionError>>>,
    clock: Clock,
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
        traffic: session.declare_queryable(keys.missions_traffic()).await?,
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
    // A latch survives a restart: the fleet stays e-stopped until a reset.
    let latch = journal
        .as_ref()
        .map(Journal::load_latch)
        .unwrap_or_default();
    if latch.latched {
        tracing::warn!("the fleet is still e-stopped from before the restart: reset to go on");
    }
    let control_period = config.control_period;
    let mut ex = Executor::new(config.clone(), id_prefix, latch);
    let mut shell = Shell {
        config,
        session,
        events: tx,
        journal,
        replies: HashMap::new(),
        // The one clock of this service (the executor is handed its moments).
        clock: Clock::system(),
    };
    ex.recover(recovered, shell.clock.now().wall_s);
    shell.carry_out(&mut ex).await;
    let mut tick = tokio::time::interval(control_period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = tick.tick() => ex.tick(shell.clock.now().wall_s),
            Some(ev) = rx.recv() => shell.handle(&mut ex, ev).await,
        }
        shell.carry_out(&mut ex).await;
    }
    ex.shut_down(shell.clock.now().wall_s);
    shell.carry_out(&mut ex).await;
    tasks.abort_all();
    Ok(())
}

impl Shell {
    /// Hand an event to the executor (or answer it from the executor's state).
    async fn handle(&mut self, ex: &mut Executor, ev: Event) {
        let now = self.clock.now().wall_s;
        match ev {
            Event::Submit(submit, reply) => match ex.admit(submit, now) {
                Err(e) => {
                    let _ = reply.send(Err(e));
                }
                Ok(ticket) => {
                    self.replies.insert(ticket, reply);
                }
            },
            Event::Fenced(ticket, flights) => ex.fenced(ticket, flights, now),
            Event::Abort(id, reply) => {
                // Answered once the aborted state is out and the stop sent.
                let answer = ex.abort(&id, now);
                self.carry_out(ex).await;
                let _ = reply.send(answer);
            }
            Event::List(fish, state, reply) => {
                let _ = reply.send(ex.list(fish, state));
            }
            Event::Twin(t) => ex.twin(&t, now),
            Event::Observed(o) => ex.observed(&o, now),
            Event::Link(l) => ex.link(l),
            Event::Estop(e) => ex.estop(e, now),
            Event::ResetEstop(reply) => {
                // Answered once the reset latch is kept and published.
                let was = ex.reset_estop();
                self.carry_out(ex).await;
                let _ = reply.send(was);
            }
            Event::Latch(reply) => {
                let _ = reply.send(ex.latch().clone());
            }
            Event::Traffic(except, reply) => {
                let _ = reply.send(ex.traffic(&except, now));
            }
            Event::CmdDone {
                mission,
                first,
                outcome,
            } => ex.cmd_done(&mission, first, outcome, now),
        }
    }

    /// Fly a submission on its fish's twins in the background (the control
    /// ticks go on meanwhile); the flights come back as an event.
    fn fly(
        &self,
        ticket: Ticket,
        mission: MissionRequest,
        fish: Vec<(FishId, Option<Pose>)>,
        avoid: Vec<Reservation>,
    ) {
        let session = self.session.clone();
        let tx = self.events.clone();
        let c = &self.config;
        let (keys, tank, control, timeout) = (c.keys.clone(), c.tank, c.control, c.predict_timeout);
        tokio::spawn(async move {
            let asked = prediction::Asked {
                mission,
                tank,
                control,
                timeout,
            };
            let flights = prediction::fly(&session, &keys, asked, &fish, avoid).await;
            let _ = tx.send(Event::Fenced(ticket, flights)).await;
        });
    }

    /// Carry out what the executor asked for, in its order.
    async fn carry_out(&mut self, ex: &mut Executor) {
        for effect in ex.take_effects() {
            match effect {
                Effect::Publish(m) => self.publish(&m).await,
                Effect::PublishLatch(latch) => self.publish_latch(&latch).await,
                Effect::SaveJournal(list) => {
                    let Some(j) = &self.journal else { continue };
                    if let Err(e) = j.save(&list.iter().collect::<Vec<_>>()) {
                        // Kept dirty: the next tick tries again.
                        tracing::warn!("{e}");
                        ex.journal_failed();
                    }
                }
                Effect::Command {
                    mission,
                    fish,
                    gait,
                    first,
                } => self.send(mission, fish, gait, first),
                Effect::Fly {
                    ticket,
                    mission,
                    fish,
                    avoid,
                } => self.fly(ticket, mission, fish, avoid),
                Effect::Reply(ticket, answer) => {
                    if let Some(reply) = self.replies.remove(&ticket) {
                        let _ = reply.send(answer);
                    }
                }
            }
        }
    }

    /// The latch on `{root}/missions/estop`, for the gateway and the dashboard,
    /// and beside the journal, for a restart.
    async fn publish_latch(&self, latch: &EstopLatch) {
        if let Some(j) = &self.journal {
            if let Err(e) = j.save_latch(latch) {
                tracing::error!("cannot keep the e-stop latch: {e}");
            }
        }
        let key = self.config.keys.missions_estop();
        let json = serde_json::to_vec(latch).unwrap_or_default();
        if let Err(e) = self
            .session
            .put(&key, json)
            .encoding(Encoding::APPLICATION_JSON)
            .await
        {
            tracing::warn!("cannot publish the e-stop latch on {key}: {e}");
        }
    }

    /// Publish a mission's new state.
    async fn publish(&self, m: &Mission) {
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

    /// Send `gait` to `fish` through the bridge's cmd queryable, in the
    /// background; the outcome comes back as an event.
    fn send(&self, mission: String, fish: FishId, gait: Gait, first: bool) {
        let key = self.config.keys.fish(fish, Topic::Cmd);
        let session = self.session.clone();
        let tx = self.events.clone();
        let timeout = self.config.cmd_timeout;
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
    traffic: Queryable<FifoChannelHandler<Query>>,
}

/// Answer the queryables: new, list, abort, the latch and its reset, the traffic.
async fn serve_queries(q: Queries, tx: mpsc::Sender<Event>, shutdown: CancellationToken) {
    let Queries {
        new,
        list,
        abort,
        latch,
        reset,
        traffic,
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
                            rrx.await.unwrap_or_else(|_| Err(MissionError { error: "missions service stopping".into(), field: None, status: 503, instead: None, instead_after_s: None }))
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
            q = traffic.recv_async() => {
                let Ok(q) = q else { break };
                // `except=1,2`: a fish id that does not parse is named, not dropped.
                let except: Result<Vec<FishId>, String> = q
                    .parameters()
                    .get("except")
                    .map(|e| {
                        e.split(',')
                            .filter(|s| !s.is_empty())
                            .map(|s| s.parse::<FishId>().map_err(|_| format!("except: {s:?} is not a fish id")))
                            .collect()
                    })
                    .unwrap_or(Ok(Vec::new()));
                let ke = q.key_expr().clone();
                match except {
                    Err(e) => {
                        let _ = q.reply_err(error_json(&MissionError::bad("except", e))).encoding(Encoding::APPLICATION_JSON).await;
                    }
                    Ok(except) => {
                        let (rtx, rrx) = oneshot::channel();
                        let _ = tx.send(Event::Traffic(except, rtx)).await;
                        if let Ok(r) = rrx.await {
                            let _ = q.reply(ke, serde_json::to_vec(&r).unwrap_or_default()).encoding(Encoding::APPLICATION_JSON).await;
                        }
                    }
                }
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
                        rrx.await.unwrap_or_else(|_| Err(MissionError { error: "missions service stopping".into(), field: None, status: 503, instead: None, instead_after_s: None }))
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

/// One command through the bridge's queryable: the fish's outcome, or why none came.
pub async fn command(
    session: &Session,
    key: &str,
    gait: &Gait,
    timeout: Duration,
) -> Result<CmdOutcome, String> {
    let payload = serde_json::to_vec(gait).map_err(|e| e.to_string())?;
    // The bridge's queryable may not be known to this session yet (declarations
    // propagate asynchronously): ask again while none answers, until the deadline.
    let asked = kit::query_json(
        session,
        key,
        Some(&payload),
        timeout,
        Retry::UntilAnswered,
        "a command outcome",
    );
    asked.await.map_err(|e| match e {
        QueryError::Unanswered { .. } => {
            format!("no bridge answered on {key}: is the fish's bridge running?")
        }
        QueryError::Refused { refusal, .. } => {
            format!("the bridge refused the command: {}", refusal.error)
        }
        other => other.to_string(),
    })
}
