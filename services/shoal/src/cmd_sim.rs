//! `shoal sim`: simulated fish on PTYs, and their fleet file.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::bail;
use shoal_sim::{Burst, ChannelConfig, EmulatorConfig, FirmwareConfig, SimConfig, Tank};
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

const DEFAULT_LATENCY_MS: u64 = 5;
const DEFAULT_BAUD: u32 = 9600;

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// How many fish (ids 1..=N).
    #[arg(long = "fish", default_value_t = 1)]
    pub count: u8,
    /// Where to write the fleet file (ids, ports, fresh keys; mode 0600).
    #[arg(long, value_name = "PATH")]
    pub fleet_file: PathBuf,
    /// Directory for the port links [default: a fresh one under the temp dir].
    #[arg(long, value_name = "DIR")]
    pub port_dir: Option<PathBuf>,
    /// Probability that the radio loses a byte (0..=1).
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Probability that the radio flips a bit (0..=1).
    #[arg(long, default_value_t = 0.0)]
    pub flip: f64,
    /// Air latency, milliseconds.
    #[arg(long, default_value_t = DEFAULT_LATENCY_MS)]
    pub latency_ms: u64,
    /// Radio UART rate.
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
    /// Give each direction its own line (the APC220 is half duplex: both
    /// directions share one frequency, and take turns on it).
    #[arg(long)]
    pub full_duplex: bool,
    /// Bursts of loss: mean seconds between bursts (enables bursts).
    #[arg(long, value_name = "S")]
    pub burst_every_s: Option<f64>,
    /// Bursts of loss: mean burst length, seconds.
    #[arg(long, value_name = "S", default_value_t = 0.2)]
    pub burst_length_s: f64,
    /// Tank length along x, m: the simulated world's walls (x = 0 and this).
    /// Give the missions service the same tank (`[tank]` in the config file
    /// sets both).
    #[arg(long, default_value_t = 2.0)]
    pub tank_length_m: f64,
    /// Tank width along y, m (walls at y = 0 and this).
    #[arg(long, default_value_t = 1.0)]
    pub tank_width_m: f64,
    /// Seed for the channel's, the servos' and the cameras' randomness
    /// [default: random].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run this firmware ELF (firmware/build/shoal_fish.elf) on emulated
    /// Nanos in simavr instead of the Rust firmware: one runner per fish,
    /// provisioned from the fleet file, its PTY behind the fish's port. No
    /// channel emulator then (--loss, --flip, --burst-every-s, --full-duplex,
    /// --latency-ms, --baud are the Rust fish's).
    #[arg(long, value_name = "PATH.elf")]
    pub firmware: Option<PathBuf>,
    /// The simavr runner [default: shoal-simavr beside the ELF].
    #[arg(long, value_name = "PATH", requires = "firmware")]
    pub runner: Option<PathBuf>,
    /// Where the emulated fish keep their EEPROM files (boot counter, replay
    /// window; mode 0600, they hold the key) [default: the port directory].
    #[arg(long, value_name = "DIR", requires = "firmware")]
    pub state_dir: Option<PathBuf>,
    /// Film the tank with one overhead camera into this YUV4MPEG2 file or
    /// FIFO (`mkfifo` it first) for `shoal track`, instead of each fish
    /// publishing its own noisy `observed`.
    #[arg(long, value_name = "PATH")]
    pub camera: Option<PathBuf>,
    /// The camera's frame rate.
    #[arg(long, default_value_t = 25, requires = "camera")]
    pub camera_rate_hz: u32,
    /// Write the camera's calibration points (the tank's corners, mid-edges
    /// and middle, where this camera sees them) for `shoal track --calibration`.
    #[arg(long, value_name = "FILE", requires = "camera")]
    pub camera_calibration: Option<PathBuf>,
    /// Where the fish's overhead-camera trackers publish `observed`.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn probability(flag: &str, v: f64) -> anyhow::Result<f64> {
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        bail!("--{flag} {v} is out of range: a probability must be within 0..=1")
    }
}

pub async fn run(args: SimArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    if args.count == 0 || args.count > 250 {
        bail!(
            "--fish {} is out of range: it must be within 1..=250",
            args.count
        );
    }
    if ![1200, 2400, 4800, 9600, 19200, 38400, 57600].contains(&args.baud) {
        bail!(
            "--baud {} is not a rate the APC220 speaks (1200 ... 57600)",
            args.baud
        );
    }
    let burst = match args.burst_every_s {
        Some(every) if every > 0.0 && args.burst_length_s > 0.0 => Some(Burst {
            mean_good_s: every,
            mean_bad_s: args.burst_length_s,
            loss: 0.9,
        }),
        Some(every) => bail!(
            "--burst-every-s {every} and --burst-length-s {} must be positive",
            args.burst_length_s
        ),
        None => None,
    };
    let channel = ChannelConfig {
        baud: args.baud,
        latency: Duration::from_millis(args.latency_ms),
        loss: probability("loss", args.loss)?,
        flip: probability("flip", args.flip)?,
        burst,
        half_duplex: !args.full_duplex,
        ..ChannelConfig::default()
    };
    for (flag, v) in [
        ("--tank-length-m", args.tank_length_m),
        ("--tank-width-m", args.tank_width_m),
    ] {
        if !(v.is_finite() && (0.5..=100.0).contains(&v)) {
            bail!("{flag} {v} is out of range: 0.5..=100 m (a fish is 0.31 m long)");
        }
    }
    let tank = Tank {
        length_m: args.tank_length_m,
        width_m: args.tank_width_m,
        ..Tank::default()
    };
    if let Err(e) = shoal_sim::walls_of(&tank).validate() {
        bail!("--tank-length-m / --tank-width-m: {e}");
    }
    let port_dir = args
        .port_dir
        .unwrap_or_else(|| std::env::temp_dir().join(format!("shoal-sim-{}", std::process::id())));
    let emulator = match &args.firmware {
        None => None,
        Some(elf) => {
            // The emulated UART is the fish's radio port itself: refuse the
            // channel emulator's flags rather than ignore them.
            for (flag, given) in [
                ("--loss", args.loss != 0.0),
                ("--flip", args.flip != 0.0),
                ("--latency-ms", args.latency_ms != DEFAULT_LATENCY_MS),
                ("--baud", args.baud != DEFAULT_BAUD),
                ("--full-duplex", args.full_duplex),
                ("--burst-every-s", args.burst_every_s.is_some()),
            ] {
                if given {
                    bail!(
                        "{flag} needs the Rust fish's radio channel emulator; with --firmware \
                         the bridge talks to the emulated Nano's UART directly (9600 baud)"
                    );
                }
            }
            let mut emu = EmulatorConfig::new(
                elf,
                args.state_dir.clone().unwrap_or_else(|| port_dir.clone()),
            );
            if let Some(r) = &args.runner {
                emu.runner = r.clone();
            }
            emu.check()?;
            Some(emu)
        }
    };
    let config = SimConfig {
        count: args.count,
        fleet_file: args.fleet_file.clone(),
        port_dir,
        channel,
        firmware: FirmwareConfig::default(),
        emulator,
        tank,
        camera: match &args.camera {
            None => None,
            Some(path) => {
                if !(1..=120).contains(&args.camera_rate_hz) {
                    bail!(
                        "--camera-rate-hz {} is out of range: 1..=120",
                        args.camera_rate_hz
                    );
                }
                let tank_m = [tank.length_m, tank.width_m];
                let camera = shoal_sim::world_camera::mounted(tank_m);
                if let Some(out) = &args.camera_calibration {
                    let cal = shoal_track::camera::calibration_of(&camera, tank_m);
                    std::fs::write(out, shoal_track::camera::calibration_toml(&cal))
                        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", out.display()))?;
                }
                Some(shoal_sim::world_camera::WorldCameraConfig {
                    path: path.clone(),
                    rate_hz: args.camera_rate_hz,
                    camera,
                    tank_m,
                    seed: args.seed.unwrap_or(1),
                })
            }
        },
        seed: args.seed.unwrap_or_else(rand_seed),
    };
    println!("fleet file {} (mode 0600)", args.fleet_file.display());
    let session = args.zenoh.open().await?;
    shoal_sim::run(config, session.clone(), shutdown).await?;
    let _ = session.close().await;
    Ok(())
}

fn rand_seed() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(1)
}
