//! `shoal bench fleet`: the whole stack under a fleet's load, in one process.
//!
//! Each service runs on its own tokio runtime with named threads, so the CPU
//! time of each (from /proc/self/task/*/schedstat, nanoseconds on CPU) is its
//! own; Zenoh's threads and the bench driver are counted together as "zenoh".
//! The simulated fish (firmware, physics, tracker) run on a runtime of their own
//! and are reported apart: they stand in for hardware, they are not the stack.

use std::collections::BTreeMap;
use std::time::Duration;

use anyhow::Context;
use shoal_bridge::{BridgeConfig, FishLinkConfig};
use shoal_proto::stats::percentile;
use shoal_proto::{FishId, Keys, Topic};
use shoal_sim::{
    ChannelConfig, FirmwareConfig, PhysicsConfig, SimFishConfig, SimFishHandle, Tracker,
};
use tokio::runtime::Runtime;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

use crate::cmd_bench::private_session;

/// Thread name prefixes; "twin-checkpoints" is the twin service's disk writer
/// (off its loop, so reported apart).
const GROUPS: [&str; 5] = [
    "shoal-sim",
    "shoal-bridge",
    "shoal-twin",
    "shoal-missions",
    "twin-checkpoint", // the writer thread "twin-checkpoints", cut to 15 by the kernel
];

fn runtime(name: &str, threads: usize) -> anyhow::Result<Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(threads)
        .thread_name(name)
        .enable_all()
        .build()
        .with_context(|| format!("starting the {name} runtime"))
}

/// CPU seconds so far per thread group (by thread name prefix).
fn cpu_by_group() -> BTreeMap<String, f64> {
    let mut out: BTreeMap<String, f64> = BTreeMap::new();
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return out;
    };
    for t in tasks.flatten() {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        let ns: f64 = std::fs::read_to_string(t.path().join("schedstat"))
            .ok()
            .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
            .unwrap_or(0.0);
        let group = GROUPS
            .iter()
            .find(|g| comm.trim().starts_with(**g))
            .copied()
            .unwrap_or("zenoh+driver");
        *out.entry(group.to_string()).or_default() += ns / 1e9;
    }
    out
}

pub async fn fleet(
    n: u8,
    seconds: f64,
    twin_state_dir: Option<std::path::PathBuf>,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=250).contains(&n),
        "--fish {n} is out of range: 1..=250"
    );
    anyhow::ensure!(
        seconds >= 2.0 && seconds.is_finite(),
        "--seconds {seconds} must be at least 2"
    );
    let dir = std::env::temp_dir().join(format!("shoal-bench-fleet-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let session = private_session().await?;
    let keys = Keys::default();
    let stop = shutdown.child_token();

    let sim_rt = runtime("shoal-sim", 1)?;
    let bridge_rt = runtime("shoal-bridge", 1)?;
    let twin_rt = runtime("shoal-twin", 1)?;
    let missions_rt = runtime("shoal-missions", 1)?;

    let mut fish: Vec<SimFishHandle> = Vec::new();
    let mut links = Vec::new();
    {
        let _in_sim = sim_rt.enter();
        for i in 1..=n {
            let id = FishId::new(i)?;
            let key = shoal_proto::FishKey::generate()?;
            let port = dir.join(format!("fish-{i}"));
            let cfg = SimFishConfig {
                id,
                key: key.clone(),
                port_link: port.clone(),
                channel: ChannelConfig::default(),
                firmware: FirmwareConfig::default(),
                seed: u64::from(i),
            };
            let tracker = Tracker {
                session: session.clone(),
                keys: keys.clone(),
                scene: None,
            };
            fish.push(shoal_sim::fish::spawn_with_tracker(
                cfg,
                PhysicsConfig::default(),
                Some(tracker),
                stop.clone(),
            )?);
            links.push(FishLinkConfig {
                id,
                port: port.display().to_string(),
                baud: 9600,
                key,
            });
        }
    }
    let bridge = bridge_rt.spawn(shoal_bridge::run(
        BridgeConfig::new(links),
        session.clone(),
        stop.clone(),
    ));
    let twin_config = shoal_twin_service::TwinConfig {
        state_dir: twin_state_dir,
        ..Default::default()
    };
    let twin = twin_rt.spawn(shoal_twin_service::run(
        twin_config,
        session.clone(),
        stop.clone(),
    ));
    let missions = missions_rt.spawn(shoal_missions::run(
        shoal_missions::MissionsConfig::default(),
        session.clone(),
        stop.clone(),
    ));

    // Links up, every fish swimming.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let swim = |amp: f64| format!(r#"{{"kind":"swim","frequency_hz":2.0,"amplitude_deg":{amp}}}"#);
    for f in &fish {
        let _ = session.put(keys.fish(f.id, Topic::Cmd), swim(30.0)).await;
    }
    tokio::time::sleep(Duration::from_secs(1)).await;

    let cpu0 = cpu_by_group();
    let t0 = Instant::now();
    let mut latencies_ms = Vec::new();
    let mut missed = 0u32;
    let mut k = 0usize;
    while t0.elapsed().as_secs_f64() < seconds && !shutdown.is_cancelled() {
        let f = &fish[k % fish.len()];
        let amp = if (k / fish.len()) % 2 == 0 {
            32.0
        } else {
            30.0
        };
        k += 1;
        let mut watch = f.watch();
        let sent = Instant::now();
        let _ = session.put(keys.fish(f.id, Topic::Cmd), swim(amp)).await;
        let arrived = tokio::time::timeout(Duration::from_secs(1), async {
            loop {
                if let Some(at) = watch
                    .borrow_and_update()
                    .last_command_bytes_at
                    .filter(|at| *at >= sent)
                {
                    return at;
                }
                if watch.changed().await.is_err() {
                    return sent;
                }
            }
        })
        .await;
        match arrived {
            Ok(at) => latencies_ms.push(at.duration_since(sent).as_secs_f64() * 1e3),
            Err(_) => missed += 1,
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let cpu1 = cpu_by_group();

    stop.cancel();
    let _ = bridge.await;
    let _ = twin.await;
    let _ = missions.await;
    for f in fish {
        f.join().await;
    }
    // Every task has finished; the runtimes' threads wind down in the background
    // (a runtime cannot be shut down blocking from inside another one).
    for rt in [sim_rt, bridge_rt, twin_rt, missions_rt] {
        rt.shutdown_background();
    }
    let _ = session.close().await;
    let _ = std::fs::remove_dir_all(&dir);

    latencies_ms.sort_by(f64::total_cmp);
    let cpu: BTreeMap<String, f64> = cpu1
        .iter()
        .map(|(g, c)| {
            (
                g.clone(),
                (c - cpu0.get(g).copied().unwrap_or(0.0)) / elapsed,
            )
        })
        .collect();
    let stack: f64 = cpu
        .iter()
        .filter(|(g, _)| g.as_str() != "shoal-sim")
        .map(|(_, c)| c)
        .sum();
    let samples_per_s = f64::from(n) * 50.0;
    let twin_us_per_sample = cpu.get("shoal-twin").copied().unwrap_or(0.0) / samples_per_s * 1e6;
    println!(
        "{n} fish swimming, {elapsed:.1} s, {} commands ({missed} not seen at the port):",
        latencies_ms.len()
    );
    for (g, c) in &cpu {
        println!("  cpu {g:16} {:6.1}% of a core", 100.0 * c);
    }
    println!(
        "  cpu stack (all but sim)  {:6.1}% of a core",
        100.0 * stack
    );
    println!("  twin service per servo sample: {twin_us_per_sample:.1} us ({samples_per_s:.0} samples/s)");
    println!(
        "  cmd latency, Zenoh put -> first byte on the PTY: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        percentile(&mut latencies_ms, 0.5),
        percentile(&mut latencies_ms, 0.99),
        latencies_ms.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "{}",
        serde_json::json!({
            "fish": n,
            "seconds": elapsed,
            "cpu_cores": cpu,
            "stack_cpu_cores": stack,
            "twin_us_per_sample": twin_us_per_sample,
            "cmd_latency_ms": {
                "p50": percentile(&mut latencies_ms, 0.5),
                "p99": percentile(&mut latencies_ms, 0.99),
                "max": latencies_ms.last(),
                "count": latencies_ms.len(),
                "missed": missed,
            },
        })
    );
    Ok(())
}
