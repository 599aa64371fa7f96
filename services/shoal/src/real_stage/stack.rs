//! The real stack a scenario plays on: the simulated fish behind PTYs, and
//! the bridge, twin service, missions service and gateway as `shoal up`
//! runs them, each a task with its own stop token so a fault can restart
//! one as a process restarts (what it kept on disk is read back).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use shoal_bridge::{BridgeConfig, FishLinkConfig};
use shoal_gateway::{AppState, GatewayConfig, Token};
use shoal_missions::MissionsConfig;
use shoal_proto::fleet::DEFAULT_BAUD;
use shoal_proto::{FishId, FishKey, Keys};
use shoal_scenario::{FleetSetup, Service};
use shoal_sim::{FirmwareConfig, SimFishConfig, SimFishHandle, Tracker};
use shoal_twin_service::TwinConfig;
use tokio::net::TcpListener;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

/// One running service: its stop token and its task.
struct Running {
    stop: CancellationToken,
    task: JoinHandle<()>,
}

/// How long a stopping service may take before it is left behind.
const STOP_WAIT: Duration = Duration::from_secs(5);

pub struct Stack {
    pub session: zenoh::Session,
    pub keys: Keys,
    pub fish: BTreeMap<FishId, SimFishHandle>,
    /// The gateway's address and its operator token.
    pub http: std::net::SocketAddr,
    pub token: Token,
    bridge: BridgeConfig,
    twin: TwinConfig,
    missions: MissionsConfig,
    running: BTreeMap<&'static str, Running>,
    gateway: Option<Running>,
    stop: CancellationToken,
    run_dir: PathBuf,
}

fn name(s: Service) -> &'static str {
    match s {
        Service::Bridge => "bridge",
        Service::Twin => "twin",
        Service::Missions => "missions",
    }
}

impl Stack {
    /// Put the scenario's fish in the water (on PTYs under `run_dir`) and
    /// start the services on `session`; the gateway listens on `http`.
    pub async fn start(
        setup: &FleetSetup,
        session: zenoh::Session,
        http: std::net::SocketAddr,
        run_dir: &Path,
    ) -> anyhow::Result<Stack> {
        let keys = Keys::default();
        let stop = CancellationToken::new();
        let walls = shoal_sim::walls_of(&setup.tank);
        let pond = shoal_sim::Pond::default();
        let ports = run_dir.join("ports");
        std::fs::create_dir_all(&ports).with_context(|| format!("creating {}", ports.display()))?;
        let mut fish = BTreeMap::new();
        let mut links = Vec::new();
        let mut twin = setup.twin_config();
        twin.state_dir = Some(run_dir.join("twin"));
        for f in &setup.fish {
            let physics = f.true_physics(walls, &pond);
            let key = FishKey::generate().context("a fish key")?;
            let port_link = ports.join(format!("fish-{}", f.id));
            let config = SimFishConfig {
                id: f.id,
                key: key.clone(),
                port_link: port_link.clone(),
                channel: setup.channel,
                firmware: FirmwareConfig::default(),
                seed: setup.seed.wrapping_add(u64::from(f.id.get())),
            };
            let tracker = Tracker {
                session: session.clone(),
                keys: keys.clone(),
                scene: None,
            };
            let handle = shoal_sim::fish::spawn_with_tracker(
                config,
                physics,
                Some(tracker),
                stop.child_token(),
            )
            .with_context(|| format!("starting fish {} on {}", f.id, port_link.display()))?;
            fish.insert(f.id, handle);
            links.push(FishLinkConfig {
                id: f.id,
                port: port_link.display().to_string(),
                baud: DEFAULT_BAUD,
                key,
            });
        }
        let missions = MissionsConfig {
            fleet: Some(fish.keys().copied().collect()),
            keys: keys.clone(),
            tank: setup.tank,
            fence: setup.fence,
            state_dir: Some(run_dir.join("missions")),
            ..MissionsConfig::default()
        };
        let token = Token::random();
        let listener = TcpListener::bind(http)
            .await
            .with_context(|| format!("the gateway cannot listen on {http}"))?;
        let http = listener.local_addr().unwrap_or(http);
        let mut stack = Stack {
            session,
            keys,
            fish,
            http,
            token: token.clone(),
            bridge: BridgeConfig::new(links),
            twin,
            missions,
            running: BTreeMap::new(),
            gateway: None,
            stop,
            run_dir: run_dir.to_path_buf(),
        };
        for s in [Service::Bridge, Service::Twin, Service::Missions] {
            stack.spawn(s);
        }
        let gateway = GatewayConfig::new(http, token);
        let g_stop = stack.stop.child_token();
        let state = AppState::connect(gateway, stack.session.clone(), g_stop.clone())
            .await
            .context("starting the gateway")?;
        let st = g_stop.clone();
        let task = tokio::spawn(async move {
            if let Err(e) = shoal_gateway::serve(state, listener, st).await {
                tracing::error!("the gateway stopped: {e}");
            }
        });
        stack.gateway = Some(Running { stop: g_stop, task });
        Ok(stack)
    }

    fn spawn(&mut self, service: Service) {
        let stop = self.stop.child_token();
        let (session, st) = (self.session.clone(), stop.clone());
        let task = match service {
            Service::Bridge => {
                let c = self.bridge.clone();
                tokio::spawn(async move {
                    if let Err(e) = shoal_bridge::run(c, session, st).await {
                        tracing::error!("the bridge stopped: {e}");
                    }
                })
            }
            Service::Twin => {
                let c = self.twin.clone();
                tokio::spawn(async move {
                    if let Err(e) = shoal_twin_service::run(c, session, st).await {
                        tracing::error!("the twin service stopped: {e}");
                    }
                })
            }
            Service::Missions => {
                let c = self.missions.clone();
                tokio::spawn(async move {
                    if let Err(e) = shoal_missions::run(c, session, st).await {
                        tracing::error!("the missions service stopped: {e}");
                    }
                })
            }
        };
        self.running.insert(name(service), Running { stop, task });
    }

    /// The service restarts, as its process would: stopped, then started
    /// afresh from its config and what it keeps on disk.
    pub async fn restart(&mut self, service: Service) {
        if let Some(r) = self.running.remove(name(service)) {
            stop(r, name(service)).await;
        }
        self.spawn(service);
    }

    /// Stop everything and remove the run's files.
    pub async fn shut_down(mut self) {
        if let Some(g) = self.gateway.take() {
            stop(g, "gateway").await;
        }
        for (n, r) in std::mem::take(&mut self.running) {
            stop(r, n).await;
        }
        self.stop.cancel();
        for (_, f) in std::mem::take(&mut self.fish) {
            let _ = tokio::time::timeout(STOP_WAIT, f.join()).await;
        }
        let _ = self.session.close().await;
        let _ = std::fs::remove_dir_all(&self.run_dir);
    }
}

async fn stop(r: Running, name: &str) {
    r.stop.cancel();
    if tokio::time::timeout(STOP_WAIT, r.task).await.is_err() {
        tracing::warn!("the {name} service did not stop within {STOP_WAIT:?}");
    }
}
