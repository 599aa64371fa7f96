//! `shoal test --real-time`: a scenario played through the real stack in
//! wall-clock time — the simulated fish on PTYs, the bridge, twin service,
//! missions service and gateway on a private Zenoh session, the operator's
//! actions through the REST API — judged by the same expectations as the
//! virtual fleet (`shoal_scenario::stage`). With `--http`, the dashboard
//! shows it as it plays.
//!
//! - [`stack`]: the fish and the services, and a service's restart.
//! - [`watch`]: the measurements (the sim's truth in this process, the
//!   services' states on Zenoh).
//! - [`rest`]: the operator's REST client.
//!
//! t = 0 is when every fish's link is up and the gateway knows it (the
//! virtual fleet's t = 0 is the fish's boot, its links up ~0.1 s later).

mod rest;
mod stack;
mod watch;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use shoal_missions::MissionError;
use shoal_proto::messages::{LinkState, LinkStatus, Mission, MissionRequest};
use shoal_proto::{FishId, Topic};
use shoal_scenario::expect::Ended;
use shoal_scenario::file::{Fault, FaultKind, Scenario};
use shoal_scenario::fleet::{Happening, Measurements, Record};
use shoal_scenario::play::{self, play_on, PlayError, Played};
use shoal_scenario::stage::Stage;
use shoal_scenario::Asked;
use shoal_sim::Control;
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

use rest::Rest;
use stack::Stack;
use watch::{Seen, Shared};

/// How the real stack is played.
#[derive(Debug, Clone)]
pub struct RealTimeOptions {
    /// Where the gateway (REST API and dashboard) listens; port 0: any.
    pub http: SocketAddr,
}

/// How long the stack may take to come up before the run is an error.
const READY_WITHIN: Duration = Duration::from_secs(20);

/// Play `scenario` with `seed` on the real stack.
pub fn play(
    scenario: &Scenario,
    seed: u64,
    record: bool,
    options: &RealTimeOptions,
) -> Result<Played, PlayError> {
    let started = Instant::now();
    let refused = |message| PlayError::refused(scenario, message);
    if let Some(id) = play::avr_fish(scenario) {
        return Err(refused(format!(
            "fish {id} runs the AVR firmware: the real-time engine runs the Rust firmware for \
             now (the emulated Nano runs under `shoal up --firmware`)"
        )));
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| refused(format!("cannot start the async runtime: {e}")))?;
    let mut setup = scenario.setup.clone();
    setup.seed = seed;
    let handle = runtime.handle().clone();
    let mut stage = runtime
        .block_on(RealStage::start(handle, &setup, record, options))
        .map_err(|e| refused(format!("{e:#}")))?;
    let played = play_on(&mut stage, scenario, seed, started);
    drop(stage);
    runtime.shutdown_timeout(Duration::from_secs(5));
    Ok(played)
}

/// The real stack as a stage.
pub struct RealStage {
    runtime: tokio::runtime::Handle,
    stack: Option<Stack>,
    rest: Rest,
    shared: Shared,
    start_wall_s: f64,
    channel: shoal_sim::ChannelConfig,
    next_asked: u64,
    /// Air time each fish's radio had used by t = 0.
    air_at_start: BTreeMap<FishId, f64>,
    watching: CancellationToken,
    watchers: JoinSet<()>,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// What there is to judge, once finished.
    done: Done,
}

#[derive(Default)]
struct Done {
    measure: Measurements,
    missions: BTreeMap<String, Mission>,
    happenings: Vec<(Duration, Happening)>,
    log: Vec<Record>,
    fish: Vec<FishId>,
    elapsed: Duration,
    air_busy: BTreeMap<FishId, Duration>,
}

impl RealStage {
    async fn start(
        runtime: tokio::runtime::Handle,
        setup: &shoal_scenario::FleetSetup,
        record: bool,
        options: &RealTimeOptions,
    ) -> anyhow::Result<RealStage> {
        let session = crate::cmd_bench::private_session().await?;
        let run_dir = std::env::temp_dir().join(format!(
            "shoal-test-real-time-{}-{}",
            std::process::id(),
            shoal_proto::now_s() as u64
        ));
        let stack = match Stack::start(setup, session, options.http, &run_dir).await {
            Ok(s) => s,
            Err(e) => {
                // What did start ends with the runtime; its files go now.
                let _ = std::fs::remove_dir_all(&run_dir);
                return Err(e);
            }
        };
        eprintln!(
            "real-time: the dashboard is at http://{}/#token={}",
            stack.http,
            stack.token.expose()
        );
        let rest = Rest::new(stack.http, stack.token.expose());
        if let Err(e) = ready(&stack, &rest).await {
            stack.shut_down().await;
            return Err(e);
        }
        let shared = Shared {
            seen: Arc::new(Mutex::new(Seen {
                measure: Measurements::new(stack.fish.keys().copied()),
                ..Seen::default()
            })),
            t0: Instant::now(),
        };
        let start_wall_s = shoal_proto::now_s();
        let air_at_start = stack
            .fish
            .iter()
            .map(|(id, f)| (*id, f.status().air_busy_s))
            .collect();
        let watching = CancellationToken::new();
        let mut watchers = JoinSet::new();
        let receivers = stack.fish.iter().map(|(id, f)| (*id, f.watch())).collect();
        let subscribers = watch::start(
            &shared,
            &stack.session,
            &stack.keys,
            receivers,
            record,
            &watching,
            &mut watchers,
        )
        .await?;
        Ok(RealStage {
            runtime,
            rest,
            shared,
            start_wall_s,
            channel: setup.channel,
            next_asked: 0,
            air_at_start,
            watching,
            watchers,
            subscribers,
            stack: Some(stack),
            done: Done::default(),
        })
    }

    fn control(&self, fish: Option<FishId>, c: Control) {
        if let Some(stack) = &self.stack {
            for (id, f) in &stack.fish {
                if fish.is_none_or(|only| only == *id) {
                    f.control(c.clone());
                }
            }
        }
    }

    fn happened(&self, h: Happening) {
        let t = self.shared.t();
        self.shared.lock().happenings.push((t, h));
    }
}

/// Wait until every fish's link is up, its twin is published and the
/// gateway knows it: the stack as an operator finds it after `shoal up`.
async fn ready(stack: &Stack, rest: &Rest) -> anyhow::Result<()> {
    let up: Arc<Mutex<BTreeMap<FishId, bool>>> = Arc::default();
    let u = Arc::clone(&up);
    let keys = stack.keys.clone();
    let _links = stack
        .session
        .declare_subscriber(keys.every_fish(Topic::Link))
        .callback(move |sample| {
            if let Ok(s) = serde_json::from_slice::<LinkStatus>(&sample.payload().to_bytes()) {
                let mut u = u.lock().unwrap_or_else(|p| p.into_inner());
                u.insert(s.fish, s.state == LinkState::Up);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to the links: {e}"))?;
    let deadline = Instant::now() + READY_WITHIN;
    let ids: Vec<FishId> = stack.fish.keys().copied().collect();
    loop {
        let links_up = {
            let u = up.lock().unwrap_or_else(|p| p.into_inner());
            ids.iter().all(|id| u.get(id) == Some(&true))
        };
        let known = links_up && {
            let rest = rest.clone();
            let ids = ids.clone();
            tokio::task::spawn_blocking(move || {
                ids.iter()
                    .all(|id| rest.status_of(&format!("/api/fish/{id}/twin")) == Ok(200))
            })
            .await
            .unwrap_or(false)
        };
        if known {
            return Ok(());
        }
        if Instant::now() > deadline {
            let u = up.lock().unwrap_or_else(|p| p.into_inner());
            let down: Vec<String> = ids
                .iter()
                .filter(|id| u.get(id) != Some(&true))
                .map(|id| id.to_string())
                .collect();
            anyhow::bail!(
                "the stack did not come up within {READY_WITHIN:?}: {}",
                if down.is_empty() {
                    "the gateway does not know every fish's twin".to_string()
                } else {
                    format!("the links of fish {} are not up", down.join(", "))
                }
            );
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

impl Stage for RealStage {
    fn t(&self) -> Duration {
        self.shared.t()
    }

    fn run_until(&mut self, t: Duration) {
        let now = self.shared.t();
        if t > now {
            std::thread::sleep(t - now);
        }
    }

    fn ask(&mut self, fish: Vec<FishId>, mission: MissionRequest) -> Asked {
        let asked = Asked(self.next_asked);
        self.next_asked += 1;
        let (rest, shared) = (self.rest.clone(), self.shared.clone());
        // The fence may take a while: the answer comes when it comes, as
        // the virtual fleet's does, while the scenario's time runs on.
        self.runtime.spawn_blocking(move || {
            let answer = rest.submit(&fish, &mission);
            let t = shared.t();
            let mut seen = shared.lock();
            seen.happenings.push((
                t,
                Happening::Answered {
                    asked,
                    answer: answer.clone(),
                },
            ));
            seen.answers.insert(asked, answer);
        });
        asked
    }

    fn answer(&self, asked: Asked) -> Option<Result<Vec<Mission>, MissionError>> {
        self.shared.lock().answers.get(&asked).cloned()
    }

    fn mission(&self, id: &str) -> Option<Mission> {
        self.shared.lock().missions.get(id).cloned()
    }

    fn start_wall_s(&self) -> f64 {
        self.start_wall_s
    }

    fn estop(&mut self, reason: &str) {
        let t = self.shared.t();
        if let Some(stack) = &self.stack {
            let applied = stack
                .fish
                .iter()
                .map(|(id, f)| (*id, f.status().firmware.commands_applied))
                .collect();
            self.shared.lock().measure.estop_at(t, applied);
        }
        self.happened(Happening::Estop);
        if let Err(e) = self.rest.estop(reason) {
            tracing::error!("{e}");
        }
    }

    fn release(&mut self) {
        self.happened(Happening::Released);
        if let Err(e) = self.rest.release() {
            tracing::error!("{e}");
        }
    }

    fn abort(&mut self, mission: &str) {
        // Refused when the mission has ended: the expectations judge that.
        if let Err(e) = self.rest.abort(mission) {
            tracing::info!("{e}");
        }
    }

    fn fault(&mut self, f: &Fault, start: bool) {
        match f.kind {
            FaultKind::RadioOutage => self.control(f.fish, Control::Silence(start)),
            FaultKind::RadioLoss(loss) => {
                let mut c = self.channel;
                if start {
                    c.loss = loss;
                }
                self.control(f.fish, Control::SetChannel(c));
            }
            FaultKind::CameraDropout => self.control(f.fish, Control::Unseen(start)),
            FaultKind::Reboot if start => self.control(f.fish, Control::Reboot),
            FaultKind::Restart(service) if start => {
                if let Some(stack) = self.stack.as_mut() {
                    self.runtime.block_on(stack.restart(service));
                }
            }
            FaultKind::Reboot | FaultKind::Restart(_) => {}
        }
    }

    fn finish(&mut self) {
        let elapsed = self.shared.t();
        self.watching.cancel();
        let mut watchers = std::mem::take(&mut self.watchers);
        self.runtime
            .block_on(async move { while watchers.join_next().await.is_some() {} });
        self.subscribers.clear();
        let air_busy = self
            .stack
            .as_ref()
            .map(|s| {
                s.fish
                    .iter()
                    .map(|(id, f)| {
                        let before = self.air_at_start.get(id).copied().unwrap_or(0.0);
                        let s = (f.status().air_busy_s - before).max(0.0);
                        (*id, Duration::from_secs_f64(s))
                    })
                    .collect()
            })
            .unwrap_or_default();
        let fish = self
            .stack
            .as_ref()
            .map(|s| s.fish.keys().copied().collect())
            .unwrap_or_default();
        if let Some(stack) = self.stack.take() {
            self.runtime.block_on(stack.shut_down());
        }
        let seen = std::mem::take(&mut *self.shared.lock());
        let mut happenings = seen.happenings;
        // Answers arrive on other threads: in time order for the timeline.
        happenings.sort_by_key(|(t, _)| *t);
        self.done = Done {
            measure: seen.measure,
            missions: seen.missions,
            happenings,
            log: seen.log,
            fish,
            elapsed,
            air_busy,
        };
    }

    fn ended(&self) -> Ended<'_> {
        Ended {
            measure: &self.done.measure,
            missions: &self.done.missions,
            fish: self.done.fish.clone(),
            elapsed: self.done.elapsed,
            air_busy: self.done.air_busy.clone(),
        }
    }

    fn happenings(&self) -> &[(Duration, Happening)] {
        &self.done.happenings
    }

    fn take_results(&mut self) -> (Measurements, Vec<Record>) {
        (
            std::mem::take(&mut self.done.measure),
            std::mem::take(&mut self.done.log),
        )
    }
}

impl Drop for RealStage {
    fn drop(&mut self) {
        // A play that ended early (a panic in the player) still stops the
        // stack and removes its files.
        if let Some(stack) = self.stack.take() {
            self.watching.cancel();
            self.runtime.block_on(stack.shut_down());
        }
    }
}
