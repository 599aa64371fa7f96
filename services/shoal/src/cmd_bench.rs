//! `shoal bench`: measurements that need the real stack running, in one process.
//!
//! - `shoal bench missions --fish 3 --seconds 120 --seed S`: a campaign of
//!   random missions on the virtual fleet, or through the real stack with
//!   `--real-time` (bench_missions/).
//! - `shoal bench link --seconds S`: one simulated fish swimming, the real bridge
//!   on its PTY; reports the bytes per second each way on the radio at default
//!   rates, against the 960 B/s a 9600-baud UART carries.

use std::time::Duration;

use anyhow::Context;
use shoal_bridge::{BridgeConfig, FishLinkConfig};
use shoal_proto::{FishId, Keys, Topic};
use shoal_sim::{ChannelConfig, FirmwareConfig, SimFishConfig};
use tokio_util::sync::CancellationToken;

#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Radio link utilisation of one fish at default rates.
    Link {
        /// How long to measure.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
    },
    /// N swimming simulated fish with bridge, twin service and missions: CPU per
    /// service, twin cost per servo sample, command latency (Zenoh cmd -> first
    /// byte on the fish's PTY).
    Fleet {
        #[arg(long, default_value_t = 10)]
        fish: u8,
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Give the twin service a state directory (checkpoints to disk every
        /// second), to measure what that costs the loop.
        #[arg(long, value_name = "DIR")]
        twin_state_dir: Option<std::path::PathBuf>,
    },
    /// A seeded campaign of random operator missions on simulated fish:
    /// outcomes, turn and goto errors, time at the walls, twin error against
    /// the true pose (bench_missions/). On the virtual fleet (virtual time,
    /// the same report for a seed) unless --real-time.
    Missions {
        #[arg(long, default_value_t = 3)]
        fish: u8,
        #[arg(long, default_value_t = 120.0)]
        seconds: f64,
        #[arg(long, default_value_t = 1, conflicts_with = "seeds")]
        seed: u64,
        /// One campaign per seed (`1..100`, `1,5,9`), each report a JSON line
        /// in the seeds' order (virtual fleet only).
        #[arg(long, conflicts_with = "real_time")]
        seeds: Option<String>,
        /// Campaigns at once with --seeds (default: the machine's cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Through the real stack (fish on PTYs, bridge, twin and missions
        /// services on Zenoh) in wall-clock time, as before virtual time.
        #[arg(long)]
        real_time: bool,
        /// The twins' parameters (TOML or JSON, as `shoal twin --params`;
        /// e.g. from `shoal calibrate`). Default: the twin's defaults.
        #[arg(long, value_name = "FILE")]
        twin_params: Option<std::path::PathBuf>,
        /// Record the campaign into MCAP files in this directory (for
        /// `shoal calibrate`, `shoal replay`).
        #[arg(long, value_name = "DIR")]
        record: Option<std::path::PathBuf>,
        /// Which operator: `standard` (asks idle fish) or `harsh` (asks
        /// swimming fish too, a third of its turns are 180 deg
        /// turn-arounds, half its gotos go 0.1 m from a wall).
        #[arg(long, value_enum, default_value_t = crate::bench_missions::Mix::Standard)]
        mix: crate::bench_missions::Mix,
        /// Tank length along x, m (the fish start 0.3 m from its x = 0 wall,
        /// spread across its width).
        #[arg(long, default_value_t = 2.0)]
        tank_length_m: f64,
        /// Tank width along y, m.
        #[arg(long, default_value_t = 1.0)]
        tank_width_m: f64,
    },
    /// Gateway: GET /api/fish/{id}/twin throughput and latency (cmd_bench_http.rs).
    Http {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Keep-alive connections issuing requests back to back.
        #[arg(long, default_value_t = 32)]
        connections: usize,
        #[arg(long, default_value_t = 3)]
        fish: u8,
        /// Load with wrk (Debian's `wrk`, at this path) instead of the built-in client.
        #[arg(long, value_name = "PATH")]
        wrk: Option<std::path::PathBuf>,
    },
    /// Gateway: WebSocket fan-out of twin states to many clients (cmd_bench_http.rs).
    Ws {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        #[arg(long, default_value_t = 20)]
        clients: usize,
        #[arg(long, default_value_t = 3)]
        fish: u8,
        /// Twin states per second per fish.
        #[arg(long, default_value_t = 50.0)]
        rate_hz: f64,
    },
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub command: BenchCommand,
}

/// An in-process Zenoh session that talks to nobody else.
pub async fn private_session() -> anyhow::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", r#""peer""#),
        ("listen/endpoints", "[]"),
        ("scouting/multicast/enabled", "false"),
    ] {
        c.insert_json5(k, v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k}: {e}"))?;
    }
    zenoh::open(c)
        .await
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))
}

pub async fn run(args: BenchArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    match args.command {
        BenchCommand::Link { seconds } => link(seconds, shutdown).await,
        BenchCommand::Fleet {
            fish,
            seconds,
            twin_state_dir,
        } => crate::bench_fleet::fleet(fish, seconds, twin_state_dir, shutdown).await,
        BenchCommand::Missions {
            fish,
            seconds,
            seed,
            seeds,
            jobs,
            real_time,
            twin_params,
            record,
            mix,
            tank_length_m,
            tank_width_m,
        } => {
            let tank = crate::cmd_missions::tank(tank_length_m, tank_width_m, 0.03)?;
            let campaign = crate::bench_missions::Campaign {
                fish,
                seconds,
                seed,
                mix,
                tank,
                twin_params: twin_params
                    .as_ref()
                    .map(crate::cmd_twin::load_params)
                    .transpose()?,
                record,
            };
            match (real_time, seeds) {
                (true, _) => crate::bench_missions::missions_real_time(campaign, shutdown).await,
                (false, Some(seeds)) => {
                    let seeds =
                        shoal_scenario::suite::parse_seeds(&seeds).map_err(anyhow::Error::msg)?;
                    let jobs = jobs.unwrap_or_else(|| {
                        std::thread::available_parallelism().map_or(1, |n| n.get())
                    });
                    tokio::task::block_in_place(|| {
                        crate::bench_missions::missions_virtual_seeds(
                            campaign, &seeds, jobs, shutdown,
                        )
                    })
                }
                (false, None) => crate::bench_missions::missions_virtual(campaign, shutdown).await,
            }
        }
        BenchCommand::Http {
            seconds,
            connections,
            fish,
            wrk,
        } => crate::cmd_bench_http::http(seconds, connections, fish, wrk, shutdown).await,
        BenchCommand::Ws {
            seconds,
            clients,
            fish,
            rate_hz,
        } => crate::cmd_bench_http::ws(seconds, clients, fish, rate_hz, shutdown).await,
    }
}

async fn link(seconds: f64, shutdown: CancellationToken) -> anyhow::Result<()> {
    anyhow::ensure!(
        seconds > 0.0 && seconds.is_finite(),
        "--seconds {seconds} must be a positive number"
    );
    let dir = std::env::temp_dir().join(format!("shoal-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let id = FishId::new(1)?;
    let key = shoal_proto::FishKey::generate()?;
    let port = dir.join("fish-1");
    let stop = shutdown.child_token();
    let fish = shoal_sim::fish::spawn(
        SimFishConfig {
            id,
            key: key.clone(),
            port_link: port.clone(),
            channel: ChannelConfig::default(),
            firmware: FirmwareConfig::default(),
            seed: 1,
        },
        stop.clone(),
    )?;
    let session = private_session().await?;
    let config = BridgeConfig::new(vec![FishLinkConfig {
        id,
        port: port.display().to_string(),
        baud: 9600,
        key,
    }]);
    let bridge = tokio::spawn(shoal_bridge::run(config, session.clone(), stop.clone()));

    // Let the link come up, start a swim, then measure.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let cmd = Keys::default().fish(id, Topic::Cmd);
    session
        .put(
            cmd,
            r#"{"kind":"swim","frequency_hz":2.0,"amplitude_deg":40.0}"#,
        )
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let start = fish.status();
    let t0 = tokio::time::Instant::now();
    tokio::select! {
        _ = tokio::time::sleep(Duration::from_secs_f64(seconds)) => {}
        _ = shutdown.cancelled() => {}
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let end = fish.status();
    stop.cancel();
    let _ = bridge.await;
    fish.join().await;
    let _ = std::fs::remove_dir_all(&dir);

    let down = (end.downlink.bytes_in - start.downlink.bytes_in) as f64 / elapsed;
    let up = (end.uplink.bytes_in - start.uplink.bytes_in) as f64 / elapsed;
    let capacity = 960.0;
    // The air both directions share: bytes plus the turnarounds between them.
    let air = (end.air_busy_s - start.air_busy_s) / elapsed;
    let turns = (end.air_turnarounds - start.air_turnarounds) as f64 / elapsed;
    println!("radio link, one fish swimming, default rates, {elapsed:.1} s:");
    println!(
        "  ground -> fish: {down:7.1} B/s  {:5.1}% of {capacity} B/s",
        100.0 * down / capacity
    );
    println!(
        "  fish -> ground: {up:7.1} B/s  {:5.1}% of {capacity} B/s",
        100.0 * up / capacity
    );
    println!(
        "  both (half duplex air): {:5.1}% of the bytes it carries, {:5.1}% of the time \
         with {turns:.1} turnarounds/s",
        100.0 * (down + up) / capacity,
        100.0 * air
    );
    println!(
        "{}",
        serde_json::json!({
            "seconds": elapsed,
            "ground_to_fish_bytes_per_s": down,
            "fish_to_ground_bytes_per_s": up,
            "ground_to_fish_utilisation": down / capacity,
            "fish_to_ground_utilisation": up / capacity,
            "half_duplex_utilisation": (down + up) / capacity,
            "air_busy_fraction": air,
            "turnarounds_per_s": turns,
        })
    );
    Ok(())
}
