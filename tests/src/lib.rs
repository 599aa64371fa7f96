//! The test rig: simulated fish on real PTYs, the real bridge opening them with
//! tokio-serial, and two real Zenoh sessions on loopback (multicast off): the
//! bridge's and a client's, as another process would have.

use std::net::TcpListener;
use std::time::Duration;

use serde::de::DeserializeOwned;
use shoal_bridge::{BridgeConfig, FishLinkConfig, LinkTiming};
use shoal_proto::messages::CmdOutcome;
use shoal_proto::{FishId, Keys, Topic};
use shoal_sim::{ChannelConfig, FirmwareConfig, SimFishConfig, SimFishHandle};
use tokio::task::JoinHandle;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Session;

/// A test's subscriber: a ring of the last [`SUB_CAPACITY`] samples. Zenoh's
/// default FIFO handler blocks the session's thread when full, so one undrained
/// 30 Hz subscriber held across a long wait (~8 s at the default 256) stalls
/// every other subscriber of the client; a ring drops its oldest sample
/// instead. Tests that want "the latest" drain it first (`try_recv` until empty).
pub type Sub = Subscriber<RingChannelHandler<Sample>>;

/// Samples a [`Sub`] keeps: ~34 s of a 30 Hz stream, more than any test
/// collects between two reads.
pub const SUB_CAPACITY: usize = 1024;

/// Subscribe `session` to `key` with a [`Sub`]'s ring.
pub async fn subscribe_key(session: &Session, key: impl Into<String>) -> Sub {
    let key: String = key.into();
    session
        .declare_subscriber(key.clone())
        .with(RingChannel::new(SUB_CAPACITY))
        .await
        .unwrap_or_else(|e| panic!("subscriber on {key}: {e}"))
}

/// Log to the test output when RUST_LOG is set.
pub fn init_logs() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_test_writer()
        .try_init();
}

/// A TCP port nobody listens on right now.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

fn loopback_config(listen: Option<u16>, connect: Option<u16>) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", r#""peer""#).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("scouting/gossip/enabled", "false").unwrap();
    c.insert_json5(
        "listen/endpoints",
        &match listen {
            Some(p) => format!(r#"["tcp/127.0.0.1:{p}"]"#),
            None => "[]".into(),
        },
    )
    .unwrap();
    if let Some(p) = connect {
        c.insert_json5("connect/endpoints", &format!(r#"["tcp/127.0.0.1:{p}"]"#))
            .unwrap();
    }
    c
}

/// Two Zenoh peers on loopback: the first listens, the second connects to it.
pub async fn zenoh_pair() -> (Session, Session) {
    let port = free_port();
    let a = zenoh::open(loopback_config(Some(port), None))
        .await
        .expect("zenoh session a");
    let b = zenoh::open(loopback_config(None, Some(port)))
        .await
        .expect("zenoh session b");
    (a, b)
}

/// Link timing for tests: the defaults, with a longer command timeout so that a
/// lossy channel gets enough retries.
pub fn timing() -> LinkTiming {
    LinkTiming::default()
}

pub struct Rig {
    /// Which firmware the fish run ([`FishKind`]).
    pub kind: FishKind,
    /// The Rust fish (kind `Rust`).
    pub fish: Vec<SimFishHandle>,
    /// The emulated Nanos (kind `Emulated`).
    pub emulated: Vec<shoal_sim::EmulatedFishHandle>,
    pub links: Vec<FishLinkConfig>,
    pub client: Session,
    pub bridge_session: Session,
    pub keys: Keys,
    sim_stop: CancellationToken,
    bridge_stop: CancellationToken,
    bridge: Option<JoinHandle<()>>,
    _dir: tempfile::TempDir,
}

impl Rig {
    /// `n` simulated fish on PTYs and a bridge serving them.
    pub async fn start(n: u8, channel: ChannelConfig, timing: LinkTiming) -> Rig {
        Self::start_with(n, channel, timing, |_| {}).await
    }

    /// As [`Rig::start`], letting the test alter the bridge's view of the fleet
    /// (a wrong key, say) before it starts.
    pub async fn start_with(
        n: u8,
        channel: ChannelConfig,
        timing: LinkTiming,
        alter: impl FnOnce(&mut Vec<FishLinkConfig>),
    ) -> Rig {
        Self::build(n, channel, timing, None, alter).await
    }

    /// The rig: `n` simulated fish (with physics and a tracker when `physics`
    /// is given), two Zenoh sessions, and the bridge.
    async fn build(
        n: u8,
        channel: ChannelConfig,
        timing: LinkTiming,
        physics: Option<shoal_sim::PhysicsConfig>,
        alter: impl FnOnce(&mut Vec<FishLinkConfig>),
    ) -> Rig {
        Self::build_filmed(n, channel, timing, physics, None, alter).await
    }

    /// As [`Rig::start_tracked`], but one overhead camera films the fish
    /// into `camera.path` (`shoal sim --camera`): the fish publish only
    /// `sim/truth`, and `observed` is up to a tracker reading the frames.
    pub async fn start_filmed(
        n: u8,
        channel: ChannelConfig,
        timing: LinkTiming,
        physics: shoal_sim::PhysicsConfig,
        camera: shoal_sim::world_camera::WorldCameraConfig,
    ) -> Rig {
        Self::build_filmed(n, channel, timing, Some(physics), Some(camera), |_| {}).await
    }

    async fn build_filmed(
        n: u8,
        channel: ChannelConfig,
        timing: LinkTiming,
        physics: Option<shoal_sim::PhysicsConfig>,
        camera: Option<shoal_sim::world_camera::WorldCameraConfig>,
        alter: impl FnOnce(&mut Vec<FishLinkConfig>),
    ) -> Rig {
        let scene = camera
            .as_ref()
            .map(|_| shoal_sim::world_camera::Scene::default());
        init_logs();
        let dir = tempfile::tempdir().expect("temp dir");
        let sim_stop = CancellationToken::new();
        let (bridge_session, client) = zenoh_pair().await;
        let mut fish = Vec::new();
        let mut links = Vec::new();
        for i in 1..=n {
            let id = FishId::new(i).unwrap();
            let key = shoal_proto::FishKey::generate().expect("a random key");
            let port_link = dir.path().join(format!("fish-{i}"));
            let cfg = SimFishConfig {
                id,
                key: key.clone(),
                port_link: port_link.clone(),
                channel,
                firmware: FirmwareConfig::default(),
                seed: 1000 + u64::from(i),
            };
            let handle = match &physics {
                None => shoal_sim::fish::spawn(cfg, sim_stop.child_token()),
                Some(physics) => {
                    let tracker = shoal_sim::Tracker {
                        session: bridge_session.clone(),
                        keys: Keys::default(),
                        scene: scene.clone(),
                    };
                    // Fish side by side along y, as `shoal sim` starts them.
                    let mut physics = physics.clone();
                    if scene.is_some() {
                        physics.start_y_m = f64::from(i) / (f64::from(n) + 1.0);
                    }
                    shoal_sim::fish::spawn_with_tracker(
                        cfg,
                        physics,
                        Some(tracker),
                        sim_stop.child_token(),
                    )
                }
            };
            fish.push(handle.expect("sim fish"));
            links.push(FishLinkConfig {
                id,
                port: port_link.display().to_string(),
                baud: 9600,
                key,
            });
        }
        alter(&mut links);
        if let (Some(c), Some(scene)) = (camera, &scene) {
            shoal_sim::world_camera::spawn(c, scene.clone(), sim_stop.clone())
                .expect("camera thread");
        }
        let mut rig = Rig {
            kind: FishKind::Rust,
            fish,
            emulated: Vec::new(),
            links,
            client,
            bridge_session,
            keys: Keys::default(),
            sim_stop,
            bridge_stop: CancellationToken::new(),
            bridge: None,
            _dir: dir,
        };
        rig.start_bridge(timing);
        rig
    }

    pub fn start_bridge(&mut self, timing: LinkTiming) {
        let mut config = BridgeConfig::new(self.links.clone());
        config.timing = timing;
        self.bridge_stop = CancellationToken::new();
        let stop = self.bridge_stop.clone();
        let session = self.bridge_session.clone();
        self.bridge = Some(tokio::spawn(async move {
            shoal_bridge::run(config, session, stop)
                .await
                .expect("bridge runs");
        }));
    }

    /// Stop the bridge (as a crash or Ctrl-C would) and wait for it to finish.
    pub async fn stop_bridge(&mut self) {
        self.bridge_stop.cancel();
        if let Some(b) = self.bridge.take() {
            let _ = b.await;
        }
    }

    pub fn fish(&self, id: u8) -> &SimFishHandle {
        &self.fish[usize::from(id - 1)]
    }

    pub fn key(&self, id: u8, topic: Topic) -> String {
        self.keys.fish(FishId::new(id).unwrap(), topic)
    }

    pub async fn subscribe(&self, id: u8, topic: Topic) -> Sub {
        subscribe_key(&self.client, self.key(id, topic)).await
    }

    /// Send a command as a Zenoh query and wait for its outcome. Retries the query
    /// while no queryable answers yet (declarations propagate asynchronously).
    pub async fn command(&self, id: u8, gait: serde_json::Value, within: Duration) -> CmdOutcome {
        let key = self.key(id, Topic::Cmd);
        let payload = gait.to_string();
        let asked = shoal_kit::query_json(
            &self.client,
            &key,
            Some(payload.as_bytes()),
            within,
            shoal_kit::Retry::UntilAnswered,
            "a command outcome",
        );
        asked
            .await
            .unwrap_or_else(|e| panic!("no outcome of the command: {e}"))
    }

    pub async fn shutdown(mut self) {
        self.stop_bridge().await;
        self.sim_stop.cancel();
        for f in self.fish.drain(..) {
            f.join().await;
        }
        for f in self.emulated.drain(..) {
            f.join().await;
        }
        let _ = self.client.close().await;
        let _ = self.bridge_session.close().await;
    }
}

/// The first JSON sample on `sub` for which `pred` holds, within `within`.
pub async fn wait_for<T: DeserializeOwned>(
    sub: &Sub,
    within: Duration,
    mut pred: impl FnMut(&T) -> bool,
) -> T {
    let deadline = Instant::now() + within;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, sub.recv_async()).await {
            Ok(Ok(sample)) => {
                let Ok(v) = serde_json::from_slice::<T>(&sample.payload().to_bytes()) else {
                    continue;
                };
                if pred(&v) {
                    return v;
                }
            }
            Ok(Err(e)) => panic!("subscriber on {} closed: {e}", sub.key_expr()),
            Err(_) => panic!("nothing matching on {} within {within:?}", sub.key_expr()),
        }
    }
}

/// Poll a simulated fish's status until `pred` holds, within `within`.
pub async fn wait_fish(
    fish: &SimFishHandle,
    within: Duration,
    what: &str,
    mut pred: impl FnMut(&shoal_sim::SimStatus) -> bool,
) -> shoal_sim::SimStatus {
    let mut w = fish.watch();
    let result = tokio::time::timeout(within, async {
        loop {
            if pred(&w.borrow_and_update()) {
                return w.borrow().clone();
            }
            if w.changed().await.is_err() {
                panic!("fish {} stopped", fish.id);
            }
        }
    })
    .await;
    match result {
        Ok(s) => s,
        Err(_) => panic!(
            "fish {}: not {what} within {within:?}: {:?}",
            fish.id,
            fish.status()
        ),
    }
}

/// The missions service, running on its own Zenoh session connected to the rig.
pub struct MissionsHandle {
    stop: CancellationToken,
    task: JoinHandle<()>,
    #[allow(dead_code)]
    session: Session,
}

impl MissionsHandle {
    pub async fn stop(self) {
        self.stop.cancel();
        let _ = self.task.await;
    }

    /// End the service as a crash would: its task is dropped mid-loop, so none
    /// of its shutdown path runs (its Zenoh endpoints go with it).
    pub async fn crash(self) {
        self.task.abort();
        let _ = self.task.await;
    }
}

impl Rig {
    /// Start the missions service (fleet = the rig's fish) beside the bridge.
    pub async fn start_missions(&self) -> MissionsHandle {
        self.start_missions_in(None).await
    }

    /// As [`Rig::start_missions`], keeping its journal in `state_dir`.
    pub async fn start_missions_in(&self, state_dir: Option<std::path::PathBuf>) -> MissionsHandle {
        self.start_missions_with(|c| c.state_dir = state_dir).await
    }

    /// As [`Rig::start_missions`], with its configuration altered (a tank).
    pub async fn start_missions_with(
        &self,
        alter: impl FnOnce(&mut shoal_missions::MissionsConfig),
    ) -> MissionsHandle {
        let mut config = shoal_missions::MissionsConfig::default();
        config.fleet = Some(self.links.iter().map(|l| l.id).collect());
        alter(&mut config);
        // The missions service shares the bridge's session (one process, as in
        // `shoal up`); the test talks to it from the client session.
        let session = self.bridge_session.clone();
        let stop = CancellationToken::new();
        let s = stop.clone();
        let sess = session.clone();
        let task = tokio::spawn(async move {
            shoal_missions::run(config, sess, s)
                .await
                .expect("missions service runs");
        });
        MissionsHandle {
            stop,
            task,
            session,
        }
    }

    /// Submit a mission through the missions service's queryable, as the gateway does.
    pub async fn submit(
        &self,
        fish: &[u8],
        mission: serde_json::Value,
    ) -> Result<Vec<shoal_proto::messages::Mission>, serde_json::Value> {
        let body = serde_json::json!({ "fish": fish, "mission": mission }).to_string();
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let replies = self
                .client
                .get(self.keys.missions_new())
                .payload(body.clone())
                .timeout(Duration::from_secs(5))
                .await
                .expect("get");
            if let Ok(reply) = replies.recv_async().await {
                return match reply.result() {
                    Ok(s) => Ok(serde_json::from_slice(&s.payload().to_bytes()).expect("missions")),
                    Err(e) => {
                        Err(serde_json::from_slice(&e.payload().to_bytes())
                            .expect("an error object"))
                    }
                };
            }
            assert!(
                Instant::now() < deadline,
                "the missions service never answered"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
// ---- twin service helpers (tests/twin_*.rs) ----

impl Rig {
    /// As [`Rig::start`], but every simulated fish has its physics and an
    /// overhead tracker publishing `observed` on the bridge's Zenoh session.
    pub async fn start_tracked(n: u8, channel: ChannelConfig, timing: LinkTiming) -> Rig {
        Self::start_tracked_with(n, channel, timing, shoal_sim::PhysicsConfig::default()).await
    }

    /// As [`Rig::start_tracked`], with the fish's physics (start pose, ...) given.
    pub async fn start_tracked_with(
        n: u8,
        channel: ChannelConfig,
        timing: LinkTiming,
        physics: shoal_sim::PhysicsConfig,
    ) -> Rig {
        Self::build(n, channel, timing, Some(physics), |_| {}).await
    }
}

/// A twin service running on a session of the rig, until stopped.
pub struct TwinService {
    stop: CancellationToken,
    task: Option<JoinHandle<()>>,
}

impl TwinService {
    pub fn start(config: shoal_twin_service::TwinConfig, session: Session) -> TwinService {
        let stop = CancellationToken::new();
        let token = stop.clone();
        let task = tokio::spawn(async move {
            shoal_twin_service::run(config, session, token)
                .await
                .expect("twin service runs");
        });
        TwinService {
            stop,
            task: Some(task),
        }
    }

    /// Stop it (as Ctrl-C would) and wait until it has finished.
    pub async fn stop(mut self) {
        self.stop.cancel();
        if let Some(t) = self.task.take() {
            let _ = t.await;
        }
    }
}

/// Everything arriving on `keys` of `session`, in arrival order, as (key, bytes):
/// one channel for all keys, filled by callbacks as the twin service's are.
pub async fn capture(
    session: &Session,
    keys: &[String],
) -> (
    Vec<zenoh::pubsub::Subscriber<()>>,
    tokio::sync::mpsc::UnboundedReceiver<(String, Vec<u8>)>,
) {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let mut subs = Vec::new();
    for key in keys {
        let tx = tx.clone();
        subs.push(
            session
                .declare_subscriber(key.clone())
                .callback(move |s| {
                    let _ = tx.send((
                        s.key_expr().as_str().to_string(),
                        s.payload().to_bytes().to_vec(),
                    ));
                })
                .await
                .expect("capture subscriber"),
        );
    }
    (subs, rx)
}
/// A Zenoh peer connected to a peer listening on `tcp/127.0.0.1:{port}`:
/// loopback, multicast and gossip off, listening nowhere. With `timestamping`,
/// Zenoh stamps every sample that reaches it (what the recorder's session does).
pub async fn peer_connected_to(port: u16, timestamping: bool) -> Session {
    let mut c = loopback_config(None, Some(port));
    if timestamping {
        c.insert_json5("timestamping/enabled", "true").unwrap();
    }
    zenoh::open(c).await.expect("zenoh session")
}

impl Rig {
    /// As [`Rig::start`], with the bridge's session listening on a port the
    /// caller knows (`Rig::port`), so a third session can join it.
    pub async fn start_listening(n: u8, channel: ChannelConfig, timing: LinkTiming) -> (Rig, u16) {
        let mut rig = Self::start(n, channel, timing).await;
        rig.stop_bridge().await;
        let _ = rig.client.close().await;
        let _ = rig.bridge_session.close().await;
        let port = free_port();
        rig.bridge_session = zenoh::open(loopback_config(Some(port), None))
            .await
            .expect("zenoh session");
        rig.client = peer_connected_to(port, false).await;
        rig.start_bridge(timing);
        (rig, port)
    }
}
/// Synthetic samples for the gateway read-path tests.
pub mod gateway_support;
pub mod tls;

impl Rig {
    /// Every mission the missions service knows, asked on its list queryable from
    /// the client session (retried while no queryable answers yet).
    pub async fn missions(&self) -> Vec<shoal_proto::messages::Mission> {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let replies = self
                .client
                .get(self.keys.missions_list())
                .timeout(Duration::from_secs(2))
                .await
                .expect("get");
            if let Ok(reply) = replies.recv_async().await {
                let s = reply.result().expect("the missions service lists");
                return serde_json::from_slice(&s.payload().to_bytes()).expect("missions");
            }
            assert!(
                Instant::now() < deadline,
                "the missions service never answered"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

// ---- the real firmware in the rig (tests/radio_link.rs, `emulated_*`) ----

/// Which firmware a rig's fish run: the Rust one (services/sim/src/firmware.rs
/// behind the radio channel emulator) or the real one (firmware/, the
/// ATmega328P ELF in simavr, its UART straight on the PTY).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FishKind {
    Rust,
    Emulated,
}

/// The firmware's ELF and simavr runner, as `make -C firmware` and
/// `make -C firmware sim` build them.
#[derive(Debug, Clone)]
pub struct FirmwareBuild {
    pub elf: std::path::PathBuf,
    pub runner: std::path::PathBuf,
}

/// Build the firmware and its runner (make is incremental: a no-op when they
/// are up to date), once per test process, and under a file lock so that test
/// processes running at once never run make in the same tree together.
/// `Err` says why it cannot be built (no avr-gcc, no simavr): only then may a
/// test skip.
pub fn firmware_build() -> Result<FirmwareBuild, String> {
    static BUILT: std::sync::OnceLock<Result<FirmwareBuild, String>> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../firmware")
                .canonicalize()
                .map_err(|e| format!("no firmware/ directory: {e}"))?;
            let build = dir.join("build");
            std::fs::create_dir_all(&build).map_err(|e| format!("{}: {e}", build.display()))?;
            let lock = std::fs::File::create(build.join(".test-build.lock"))
                .map_err(|e| format!("build lock: {e}"))?;
            lock.lock().map_err(|e| format!("build lock: {e}"))?;
            for target in [None, Some("sim")] {
                let mut make = std::process::Command::new("make");
                make.arg("-s").arg("-C").arg(&dir);
                if let Some(t) = target {
                    make.arg(t);
                }
                let out = make.output().map_err(|e| format!("cannot run make: {e}"))?;
                if !out.status.success() {
                    return Err(format!(
                        "`make -C firmware {}` failed ({}): {}",
                        target.unwrap_or(""),
                        out.status,
                        String::from_utf8_lossy(&out.stderr).trim()
                    ));
                }
            }
            let _ = lock.unlock();
            Ok(FirmwareBuild {
                elf: build.join("shoal_fish.elf"),
                runner: build.join(shoal_sim::emulated::RUNNER_NAME),
            })
        })
        .clone()
}

impl Rig {
    /// A rig of `kind`: `n` fish with physics and a tracker, two Zenoh
    /// sessions and the bridge. `None` (with a message printed) only if the
    /// fish are emulated and the firmware cannot be built on this machine.
    pub async fn start_kind(
        kind: FishKind,
        n: u8,
        timing: LinkTiming,
        alter: impl FnOnce(&mut Vec<FishLinkConfig>),
    ) -> Option<Rig> {
        match kind {
            FishKind::Rust => Some(
                Self::build(
                    n,
                    ChannelConfig::default(),
                    timing,
                    Some(shoal_sim::PhysicsConfig::default()),
                    alter,
                )
                .await,
            ),
            FishKind::Emulated => Self::start_emulated(n, timing, alter).await,
        }
    }

    /// `n` emulated Nanos (the real firmware in simavr, one runner each)
    /// with physics and a tracker, and the bridge serving their PTYs.
    pub async fn start_emulated(
        n: u8,
        timing: LinkTiming,
        alter: impl FnOnce(&mut Vec<FishLinkConfig>),
    ) -> Option<Rig> {
        init_logs();
        let build = match firmware_build() {
            Ok(b) => b,
            Err(why) => {
                eprintln!("SKIPPED: the firmware cannot be built here, so no emulated fish: {why}");
                return None;
            }
        };
        let dir = tempfile::tempdir().expect("temp dir");
        let sim_stop = CancellationToken::new();
        let (bridge_session, client) = zenoh_pair().await;
        let mut emu = shoal_sim::EmulatorConfig::new(&build.elf, dir.path().join("eeprom"));
        emu.runner = build.runner.clone();
        let mut emulated = Vec::new();
        let mut links = Vec::new();
        for i in 1..=n {
            let id = FishId::new(i).unwrap();
            let key = shoal_proto::FishKey::generate().expect("a random key");
            let port_link = dir.path().join(format!("fish-{i}"));
            let cfg = shoal_sim::EmulatedFishConfig {
                id,
                key: key.clone(),
                port_link: port_link.clone(),
                emulator: emu.clone(),
                seed: 1000 + u64::from(i),
            };
            let tracker = shoal_sim::Tracker {
                session: bridge_session.clone(),
                keys: Keys::default(),
                scene: None,
            };
            let handle = shoal_sim::emulated::spawn(
                cfg,
                shoal_sim::PhysicsConfig::default(),
                Some(tracker),
                sim_stop.child_token(),
            )
            .await
            .expect("an emulated fish starts");
            emulated.push(handle);
            links.push(FishLinkConfig {
                id,
                port: port_link.display().to_string(),
                baud: 9600,
                key,
            });
        }
        alter(&mut links);
        let mut rig = Rig {
            kind: FishKind::Emulated,
            fish: Vec::new(),
            emulated,
            links,
            client,
            bridge_session,
            keys: Keys::default(),
            sim_stop,
            bridge_stop: CancellationToken::new(),
            bridge: None,
            _dir: dir,
        };
        rig.start_bridge(timing);
        Some(rig)
    }

    pub fn emulated(&self, id: u8) -> &shoal_sim::EmulatedFishHandle {
        &self.emulated[usize::from(id - 1)]
    }

    /// The servo angle fish `id` commands now: the Rust firmware's output, or
    /// the pulse on the emulated Nano's servo pin.
    pub fn servo_now(&self, id: u8) -> f64 {
        match self.kind {
            FishKind::Rust => self.fish(id).status().firmware.servo_deg,
            FishKind::Emulated => self.emulated(id).status().servo_deg,
        }
    }

    /// The number of fish `id`'s current servo frame (Rust: its tick;
    /// emulated: servo periods seen).
    pub fn frame_now(&self, id: u8) -> u64 {
        match self.kind {
            FishKind::Rust => self.fish(id).status().firmware.tick,
            FishKind::Emulated => self.emulated(id).status().periods,
        }
    }

    /// Stop the fish (an emulated one's runner quits and saves its EEPROM),
    /// keeping the rig's directory and the bridge.
    pub async fn stop_fish(&mut self) {
        self.sim_stop.cancel();
        for f in self.fish.drain(..) {
            f.join().await;
        }
        for f in self.emulated.drain(..) {
            f.join().await;
        }
    }

    /// Where fish `id`'s body is now (its physics).
    pub fn pose(&self, id: u8) -> shoal_sim::TruePose {
        match self.kind {
            FishKind::Rust => self.fish(id).status().pose,
            FishKind::Emulated => self.emulated(id).status().pose,
        }
    }

    /// Every servo frame of fish `id` for `span`, as (frame number, angle):
    /// the Rust firmware's ticks, or the emulated Nano's 20 ms servo periods.
    pub fn trace_servo(&self, id: u8, span: Duration) -> JoinHandle<Vec<(u64, f64)>> {
        match self.kind {
            FishKind::Rust => trace(self.fish(id).watch(), span, |s| {
                (s.firmware.tick, s.firmware.servo_deg)
            }),
            FishKind::Emulated => trace(self.emulated(id).watch(), span, |s| {
                (s.periods, s.servo_deg)
            }),
        }
    }

    /// Wait until fish `id`'s servo angle satisfies `pred`.
    pub async fn wait_servo(
        &self,
        id: u8,
        within: Duration,
        what: &str,
        pred: impl Fn(f64) -> bool,
    ) {
        let deadline = Instant::now() + within;
        while !pred(self.servo_now(id)) {
            assert!(
                Instant::now() < deadline,
                "fish {id}: servo not {what} within {within:?} (at {} deg)",
                self.servo_now(id)
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// Open fish `id`'s own frame (a `radio/rx` sample: its COBS bytes without
    /// the delimiter) with its key, as a ground station would. The bridge's
    /// telemetry carries the fish's counters as totals since it first heard
    /// the fish; the frame has them as the fish counts (mod 256).
    pub fn open_fish_frame(&self, id: u8, encoded: &[u8]) -> Option<shoal_proto::wire::Frame> {
        let link = &self.links[usize::from(id - 1)];
        let mut opener = shoal_proto::wire::FrameOpener::new(
            link.key.clone(),
            link.id,
            shoal_proto::wire::Direction::ToGround,
        );
        opener.open_frame(encoded).ok().map(|a| a.frame)
    }

    /// The next telemetry report of fish `id` on `radio/rx` (`rx` subscribed
    /// there) that satisfies `pred`, decoded with the fish's key.
    pub async fn raw_report(
        &self,
        id: u8,
        rx: &Sub,
        within: Duration,
        mut pred: impl FnMut(&shoal_proto::wire::TelemetryReport) -> bool,
    ) -> shoal_proto::wire::TelemetryReport {
        let deadline = Instant::now() + within;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match tokio::time::timeout(left, rx.recv_async()).await {
                Ok(Ok(sample)) => {
                    let bytes = sample.payload().to_bytes();
                    if let Some(shoal_proto::wire::Message::Telemetry(t)) =
                        self.open_fish_frame(id, &bytes).map(|f| f.message)
                    {
                        if pred(&t) {
                            return t;
                        }
                    }
                }
                Ok(Err(e)) => panic!("radio/rx subscriber closed: {e}"),
                Err(_) => panic!("fish {id}: no matching telemetry frame within {within:?}"),
            }
        }
    }

    /// With the bridge stopped, be a second radio on fish `id`'s port for
    /// `span`: send `bytes` (garbage, forged or replayed frames), and return
    /// every frame the fish sent meanwhile, opened with its key.
    pub async fn on_the_port(
        &self,
        id: u8,
        bytes: &[u8],
        span: Duration,
    ) -> Vec<shoal_proto::wire::Message> {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        assert!(
            self.bridge.is_none(),
            "stop the bridge first: it holds the port"
        );
        let path = &self.links[usize::from(id - 1)].port;
        let mut port = tokio_serial::SerialStream::open(&tokio_serial::new(path, 9600))
            .unwrap_or_else(|e| panic!("open {path}: {e}"));
        // The tty kept what the fish sent while no one had the port open:
        // only what it sends from now on is of interest.
        tokio_serial::SerialPort::clear(&port, tokio_serial::ClearBuffer::Input)
            .expect("flush the port's input");
        port.write_all(bytes).await.expect("write to the port");
        let mut got = Vec::new();
        let mut buf = [0u8; 512];
        let end = Instant::now() + span;
        while let Ok(Ok(n)) = tokio::time::timeout(
            end.saturating_duration_since(Instant::now()),
            port.read(&mut buf),
        )
        .await
        {
            if n == 0 {
                break;
            }
            got.extend_from_slice(&buf[..n]);
        }
        got.split(|&b| b == 0)
            .filter(|f| !f.is_empty())
            .filter_map(|f| self.open_fish_frame(id, f))
            .map(|f| f.message)
            .collect()
    }
}

fn trace<S: Send + Sync + 'static>(
    mut watch: tokio::sync::watch::Receiver<S>,
    span: Duration,
    frame: impl Fn(&S) -> (u64, f64) + Send + 'static,
) -> JoinHandle<Vec<(u64, f64)>> {
    tokio::spawn(async move {
        let mut v: Vec<(u64, f64)> = Vec::new();
        let end = Instant::now() + span;
        while Instant::now() < end {
            match tokio::time::timeout(Duration::from_millis(100), watch.changed()).await {
                Ok(Ok(())) => {
                    let f = frame(&watch.borrow_and_update());
                    if v.last().map(|l| l.0) != Some(f.0) {
                        v.push(f);
                    }
                }
                // The fish stopped: nothing more to see.
                Ok(Err(_)) => break,
                Err(_) => {}
            }
        }
        v
    })
}
