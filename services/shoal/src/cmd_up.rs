//! `shoal up`: the whole system in one process, the README's run command.
//!
//! One in-process Zenoh session (listening on loopback only, or nowhere, unless
//! asked; multicast scouting off, so nobody on the network can publish `cmd`
//! around the REST API's tokens), N simulated fish on PTYs with their fleet file
//! in a private temp dir, the bridge, the twin service, the missions service, the
//! gateway with a fresh random operator token, and the recorder if asked. Ctrl-C
//! stops everything cleanly.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use shoal_bridge::{load_fleet_file, BridgeConfig};
use shoal_gateway::{GatewayConfig, Token};
use shoal_missions::MissionsConfig;
use shoal_proto::Keys;
use shoal_recorder::RecorderConfig;
use shoal_sim::{ChannelConfig, EmulatorConfig, FirmwareConfig, SimConfig};
use shoal_twin_service::TwinConfig;
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

#[derive(Debug, clap::Args)]
pub struct UpArgs {
    /// Simulated fish to start (ids 1..=N).
    #[arg(long, default_value_t = 3)]
    pub sim: u8,
    /// Where the dashboard and REST API listen.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,
    /// Record everything to MCAP files in this directory.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Zenoh endpoint for other processes (Python, `shoal replay`, a second
    /// gateway); loopback by default.
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447")]
    pub zenoh_listen: Vec<String>,
    /// Do not listen for Zenoh sessions at all.
    #[arg(long, conflicts_with = "zenoh_listen")]
    pub no_zenoh_listen: bool,
    /// Probability that the simulated radios lose a byte.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Run this firmware ELF (firmware/build/shoal_fish.elf) on emulated
    /// Nanos in simavr in place of the Rust firmware (one runner per fish;
    /// no channel emulator, so not with --loss).
    #[arg(long, value_name = "PATH.elf", conflicts_with = "loss")]
    pub firmware: Option<PathBuf>,
    /// The simavr runner [default: shoal-simavr beside the ELF].
    #[arg(long, value_name = "PATH", requires = "firmware")]
    pub runner: Option<PathBuf>,
    /// Tank length along x, m: the simulated world's walls, the twins'
    /// walls and the missions' geofence (one tank, as `[tank]` in a config file).
    #[arg(long, default_value_t = 2.0)]
    pub tank_length_m: f64,
    /// Tank width along y, m.
    #[arg(long, default_value_t = 1.0)]
    pub tank_width_m: f64,
    /// Geofence margin inside the walls, m.
    #[arg(long, default_value_t = 0.03)]
    pub tank_margin_m: f64,
    /// The twins' parameters (TOML or JSON, e.g. from `shoal calibrate`).
    #[arg(long, value_name = "FILE")]
    pub twin_params: Option<PathBuf>,
    /// Camera in the loop: the simulated world films the tank with one
    /// overhead camera (1280 x 720, 25 fps) and `shoal track` finds the fish
    /// in the frames; `observed` comes only from it (docs/tracking.md).
    #[arg(long, conflicts_with = "firmware")]
    pub camera: bool,
    #[command(flatten)]
    pub tls: crate::cmd_gateway::TlsArgs,
}

pub async fn run(args: UpArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=250).contains(&args.sim),
        "--sim {} is out of range: it must be within 1..=250",
        args.sim
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.loss),
        "--loss {} is out of range: a probability is within 0..=1",
        args.loss
    );
    let tank =
        crate::cmd_missions::tank(args.tank_length_m, args.tank_width_m, args.tank_margin_m)?;
    let twin_params = args
        .twin_params
        .as_ref()
        .map(crate::cmd_twin::load_params)
        .transpose()?;

    if let Some(elf) = &args.firmware {
        // Before anything starts: a missing ELF or runner is named, with how
        // to build it.
        let mut emu = EmulatorConfig::new(elf, std::env::temp_dir());
        if let Some(r) = &args.runner {
            emu.runner = r.clone();
        }
        emu.check()?;
    }

    // The session: loopback (or nothing), never the network, unless asked.
    let mut c = zenoh::Config::default();
    let listen = if args.no_zenoh_listen {
        Vec::new()
    } else {
        args.zenoh_listen.clone()
    };
    for (k, v) in [
        ("mode", r#""peer""#.to_string()),
        ("listen/endpoints", serde_json::to_string(&listen)?),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        (
            "timestamping/enabled",
            r#"{"router": true, "peer": true, "client": true}"#.into(),
        ),
    ] {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k}: {e}"))?;
    }
    let session = zenoh::open(c)
        .await
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))?;

    // Simulated fish and their fleet file, in a directory only we can read.
    let run_dir = std::env::temp_dir().join(format!("shoal-up-{}", std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    std::fs::set_permissions(
        &run_dir,
        std::os::unix::fs::PermissionsExt::from_mode(0o700),
    )?;
    // The emulated fish's EEPROM files live (and go) with the run directory.
    let emulator = match &args.firmware {
        None => None,
        Some(elf) => {
            let mut emu = EmulatorConfig::new(elf, run_dir.join("eeprom"));
            if let Some(r) = &args.runner {
                emu.runner = r.clone();
            }
            Some(emu)
        }
    };
    let sim = SimConfig {
        count: args.sim,
        fleet_file: run_dir.join("fleet.toml"),
        port_dir: run_dir.join("ports"),
        channel: ChannelConfig {
            loss: args.loss,
            ..ChannelConfig::default()
        },
        firmware: FirmwareConfig::default(),
        emulator,
        // The simulated world's walls are the missions service's tank.
        tank,
        camera: args
            .camera
            .then(|| shoal_sim::world_camera::WorldCameraConfig {
                path: run_dir.join("camera.y4m"),
                rate_hz: 25,
                camera: shoal_sim::world_camera::mounted([tank.length_m, tank.width_m]),
                tank_m: [tank.length_m, tank.width_m],
                seed: 1,
            }),
        seed: 1,
    };
    if let Some(c) = &sim.camera {
        anyhow::ensure!(
            usize::from(args.sim) <= shoal_track::PALETTE.len(),
            "--camera with --sim {}: one camera tells at most {} fish apart (one marker colour each)",
            args.sim,
            shoal_track::PALETTE.len()
        );
        // A FIFO: frames go from the camera to the tracker, none kept.
        nix::unistd::mkfifo(
            &c.path,
            nix::sys::stat::Mode::S_IRUSR | nix::sys::stat::Mode::S_IWUSR,
        )
        .with_context(|| format!("mkfifo {}", c.path.display()))?;
    }
    let fish = shoal_sim::start(&sim, Some(&session), &shutdown).await?;
    let links = load_fleet_file(&sim.fleet_file)?;
    let ids: Vec<_> = links.iter().map(|l| l.id).collect();

    let token = Token::random();
    let scheme = if args.tls.files().is_some() {
        "https"
    } else {
        "http"
    };
    let url = format!("{scheme}://{}/#token={}", args.http, token.expose());
    let keys = Keys::default();
    let mut tasks: JoinSet<anyhow::Result<()>> = JoinSet::new();
    let s = session.clone();
    let stop = shutdown.clone();
    tasks.spawn(async move { Ok(shoal_bridge::run(BridgeConfig::new(links), s, stop).await?) });
    let s = session.clone();
    let stop = shutdown.clone();
    let mut twin = TwinConfig::default();
    if let Some(p) = twin_params {
        twin.params = p;
    }
    // The twins are held in the walls the simulated fish swim in.
    twin.options.walls = Some(shoal_sim::walls_of(&sim.tank));
    for id in &ids {
        let (x_m, y_m) = shoal_sim::start_position(id.get(), args.sim, &sim.tank);
        twin.start_poses.insert(
            *id,
            shoal_twin_service::lockstep::Pose {
                x_m,
                y_m,
                heading_deg: 0.0,
            },
        );
    }
    tasks.spawn(async move { Ok(shoal_twin_service::run(twin, s, stop).await?) });
    let missions = MissionsConfig {
        fleet: Some(ids.clone()),
        keys: keys.clone(),
        tank,
        ..MissionsConfig::default()
    };
    let s = session.clone();
    let stop = shutdown.clone();
    tasks.spawn(async move { Ok(shoal_missions::run(missions, s, stop).await?) });
    let mut gateway = GatewayConfig::new(args.http, token);
    gateway.tls = args.tls.files();
    let s = session.clone();
    let stop = shutdown.clone();
    tasks.spawn(async move { Ok(shoal_gateway::run(gateway, s, stop).await?) });
    if let Some(c) = &sim.camera {
        let (camera, fit) =
            shoal_track::camera::fit(&shoal_track::camera::calibration_of(&c.camera, c.tank_m))?;
        let config = shoal_track::service::TrackServiceConfig {
            input: c.path.clone(),
            camera,
            fish: ids
                .iter()
                .map(|&id| shoal_track::FishMarkers {
                    id,
                    colour: shoal_sim::world_camera::colour_of(id).1,
                })
                .collect(),
            tracker: shoal_track::TrackerConfig::default(),
            keys: keys.clone(),
            calibration_rms_mm: Some(fit.rms_mm),
        };
        let s = session.clone();
        let stop = shutdown.clone();
        tasks.spawn(async move {
            let status = shoal_track::service::run(config, s, stop.clone()).await?;
            match status.ended {
                Some(why) if !stop.is_cancelled() => {
                    anyhow::bail!("the camera's tracker stopped: {why}")
                }
                _ => Ok(()),
            }
        });
    }
    if let Some(dir) = &args.record {
        let config = RecorderConfig::new(dir.clone());
        let s = session.clone();
        let stop = shutdown.clone();
        tasks.spawn(async move {
            shoal_recorder::run(config, s, stop).await?;
            Ok(())
        });
    }

    for f in &fish {
        println!(
            "fish {} on {} ({})",
            f.id(),
            f.port_link().display(),
            f.describe()
        );
    }
    if !listen.is_empty() {
        println!("zenoh: {}", listen.join(", "));
    }
    if let Some(dir) = &args.record {
        println!("recording to {}", dir.display());
    }
    if let Some(c) = &sim.camera {
        println!("camera in the loop: {} -> shoal track", c.path.display());
    }
    println!("dashboard: {url}");

    // Run until Ctrl-C, or until a service fails (then stop the rest).
    let mut result = Ok(());
    tokio::select! {
        _ = shutdown.cancelled() => {}
        Some(r) = tasks.join_next() => {
            result = match r {
                Ok(Ok(())) => Ok(()),
                Ok(Err(e)) => Err(e),
                Err(e) => Err(anyhow::anyhow!("a service panicked: {e}")),
            };
            shutdown.cancel();
        }
    }
    while let Some(r) = tasks.join_next().await {
        if let Ok(Err(e)) = r {
            tracing::error!("while stopping: {e:#}");
        }
    }
    for f in fish {
        f.join().await;
    }
    let _ = session.close().await;
    let _ = std::fs::remove_dir_all(&run_dir);
    result
}
