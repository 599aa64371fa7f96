//! The campaign's real-time engine: simulated fish on PTYs, the bridge,
//! the twin service and the missions service on a private Zenoh session, in
//! one process, on the wall clock (`shoal bench missions --real-time`).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use shoal_bridge::BridgeConfig;
use shoal_kit::{self as kit, QueryError, Retry};
use shoal_missions::MissionsConfig;
use shoal_proto::messages::{MissionRequest, MissionSubmit};
use shoal_proto::{FishId, Keys};
use shoal_sim::{ChannelConfig, FirmwareConfig, SimConfig};
use shoal_twin_service::TwinConfig;
use tokio::task::JoinSet;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

use super::{finish_report, operate, print_report, watched_keys, Answer, Campaign, Engine, Seen};
use crate::cmd_bench::private_session;

/// The campaign through the real stack, in real time.
pub async fn missions_real_time(
    campaign: Campaign,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    let (n, seconds, seed) = (campaign.fish, campaign.seconds, campaign.seed);
    campaign.validate(20)?;
    let session = private_session().await?;
    let keys = Keys::default();
    let tank = campaign.tank;
    let run_dir = std::env::temp_dir().join(format!("shoal-bench-missions-{}", std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let stop = shutdown.child_token();
    let sim = SimConfig {
        count: n,
        fleet_file: run_dir.join("fleet.toml"),
        port_dir: run_dir.join("ports"),
        channel: ChannelConfig::default(),
        firmware: FirmwareConfig::default(),
        emulator: None,
        tank,
        camera: None,
        seed,
    };
    let fish = shoal_sim::start(&sim, Some(&session), &stop).await?;
    let links = shoal_bridge::load_fleet_file(&sim.fleet_file)?;
    let ids: Vec<FishId> = links.iter().map(|l| l.id).collect();
    let mut tasks: JoinSet<anyhow::Result<()>> = JoinSet::new();
    let (s, st) = (session.clone(), stop.clone());
    tasks.spawn(async move { Ok(shoal_bridge::run(BridgeConfig::new(links), s, st).await?) });
    let recorder = match &campaign.record {
        Some(dir) => Some(
            shoal_recorder::start(shoal_recorder::RecorderConfig::new(dir), session.clone())
                .await
                .with_context(|| format!("recording into {}", dir.display()))?,
        ),
        None => None,
    };
    let mut twin = TwinConfig::default();
    if let Some(p) = campaign.twin_params {
        twin.params = p;
    }
    twin.options.walls = Some(shoal_sim::walls_of(&tank));
    let (s, st) = (session.clone(), stop.clone());
    tasks.spawn(async move { Ok(shoal_twin_service::run(twin, s, st).await?) });
    let config = MissionsConfig {
        fleet: Some(ids.clone()),
        keys: keys.clone(),
        tank,
        ..MissionsConfig::default()
    };
    let (s, st) = (session.clone(), stop.clone());
    tasks.spawn(async move { Ok(shoal_missions::run(config, s, st).await?) });

    // Watch the truth, the twins and the missions.
    let seen = Arc::new(Mutex::new(Seen::default()));
    let mut subs = Vec::new();
    for key in watched_keys(&keys) {
        let seen = Arc::clone(&seen);
        let keys = keys.clone();
        let sub = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let mut s = seen.lock().unwrap_or_else(|p| p.into_inner());
                s.on_sample(&keys, sample.key_expr().as_str(), &bytes);
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing {key}: {e}"))?;
        subs.push(sub);
    }

    // Let the links come up and the twins start.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let mut engine = RealStack {
        session: session.clone(),
        keys: keys.clone(),
        seen: Arc::clone(&seen),
        start: Instant::now(),
    };
    let (report, op) = operate(
        &mut engine,
        &ids,
        &tank,
        campaign.mix,
        seconds,
        seed,
        &shutdown,
    )
    .await?;
    if let Some(r) = recorder {
        let status = r.stop().await?;
        eprintln!(
            "recorded {} messages into {}",
            status.messages_written,
            campaign
                .record
                .as_deref()
                .unwrap_or(std::path::Path::new(""))
                .display()
        );
    }
    stop.cancel();
    while let Some(r) = tasks.join_next().await {
        if let Ok(Err(e)) = r {
            tracing::error!("while stopping: {e:#}");
        }
    }
    for f in fish {
        f.join().await;
    }
    drop(subs);
    let _ = session.close().await;
    let _ = std::fs::remove_dir_all(&run_dir);

    let s = seen.lock().unwrap_or_else(|p| p.into_inner());
    let report = finish_report(&s, &tank, report, op);
    print_report(&report, &tank, s.residuals.len())
}

/// The real stack as the operator's engine: a private Zenoh session, the
/// wall clock.
struct RealStack {
    session: zenoh::Session,
    keys: Keys,
    seen: Arc<Mutex<Seen>>,
    start: Instant,
}

impl Engine for RealStack {
    fn elapsed(&self) -> Duration {
        self.start.elapsed()
    }

    async fn sleep(&mut self, d: Duration) {
        tokio::time::sleep(d).await;
    }

    async fn ask(&mut self, fish: FishId, mission: MissionRequest) -> anyhow::Result<Answer> {
        let submit = MissionSubmit {
            fish: vec![fish],
            mission,
        };
        let payload = serde_json::to_vec(&submit)?;
        let key = self.keys.missions_new();
        let asked = kit::query(
            &self.session,
            &key,
            Some(&payload),
            Duration::from_secs(5),
            Retry::Once,
        );
        Ok(match asked.await {
            Ok(bytes) => Answer::Created(serde_json::from_slice(&bytes).unwrap_or_default()),
            Err(QueryError::Refused { refusal, .. }) => Answer::Refused(
                refusal.error,
                refusal
                    .instead
                    .and_then(|i| serde_json::from_value(i).ok())
                    .map(|mission| (mission, refusal.instead_after_s)),
            ),
            Err(QueryError::UnreadableRefusal { text, .. }) => Answer::Refused(text, None),
            Err(QueryError::Unanswered { .. }) => Answer::Unanswered,
            Err(e) => anyhow::bail!("querying the missions service: {e}"),
        })
    }

    async fn estop_and_reset(&mut self) {
        let _ = self
            .session
            .put(self.keys.estop(), r#"{"reason":"campaign"}"#)
            .await;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let reset = self.keys.missions_estop_reset();
        let within = Duration::from_secs(2);
        if let Err(e) = kit::query(&self.session, &reset, None, within, Retry::Once).await {
            tracing::warn!("the e-stop was not reset: {e}");
        }
    }

    fn running(&self, fish: FishId) -> Option<&'static str> {
        self.seen
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .running(fish)
    }
}
