//! shoal-sim: simulated fish that stand in for hardware.
//!
//! A simulated fish is the firmware's behaviour ([`firmware`]) running in real
//! time behind a radio channel emulator ([`channel`]) and a pseudo-terminal
//! ([`pty`]), so the bridge drives it through tokio-serial exactly as it drives a
//! real fish on `/dev/ttyUSB0`.
//!
//! # Layout
//! - [`firmware`]: the Nano's logic, no clock, no I/O: parser, key and counter,
//!   gait generator (shoal-twin's, the one the twin also uses), acks, failsafe,
//!   telemetry.
//! - [`channel`]: the APC220 link: pacing, latency, loss, bit flips, bursts.
//! - [`pty`]: the PTY and its stable port link; unplug and replug.
//! - [`physics`]: the fish's body in the water (a shoal-twin with perturbed
//!   parameters and a servo's static errors and deadband), the tank's rigid
//!   walls (contact impulses after every twin step), and the overhead camera
//!   (`observed`, 30 Hz, with noise; `sim/truth` beside it, without).
//! - [`fish`]: one fish's task tying them together, with a control handle.
//! - [`emulated`]: the other kind of fish: the real firmware (`firmware/`,
//!   the ATmega328P ELF) in simavr, one runner process per fish, its PTY
//!   behind the same port link and its servo pulses stepping the same
//!   physics and camera (`shoal sim --firmware`, `shoal up --firmware`). No
//!   channel emulator sits between the bridge and the emulated UART.
//! - [`run`]: `shoal sim`: N fish of either kind, a fleet file, until shutdown.
//!
//! # Known limitations
//! - The walls treat the compliant tail as rigid where it touches (a tail
//!   beating against a wall pushes the whole fish off instead of bending), and
//!   the fish's outline is its midline widened to the head's width along the
//!   head and active body (see [`physics`]).
//! - The channel is half duplex like the APC220 (the directions take turns on
//!   one frequency, 2 ms to turn round, an assumption), but the radios never
//!   collide: each listens before it talks. A real pair can garble two frames
//!   sent at once.

mod camera;
pub mod channel;
pub mod emulated;
pub mod firmware;
pub mod fish;
pub mod physics;
pub mod pty;
pub mod world_camera;

use std::path::{Path, PathBuf};

use shoal_proto::fleet::{FleetEntry, FleetFile, DEFAULT_BAUD};
use shoal_proto::{FishId, FishKey};
use tokio_util::sync::CancellationToken;

pub use channel::{Burst, ChannelConfig};
pub use emulated::{
    EmulatedControl, EmulatedFishConfig, EmulatedFishHandle, EmulatedStatus, EmulatorConfig,
    EmulatorError,
};
pub use firmware::FirmwareConfig;
pub use fish::{Control, SimFishConfig, SimFishHandle, SimStatus, Tracker};
pub use physics::{PhysicsConfig, Pond, ServoError, TruePose};
pub use shoal_proto::Tank;

/// `shoal sim`: how many fish, where to put their ports and the fleet file.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Fish ids 1..=count.
    pub count: u8,
    /// Where to write the fleet file (mode 0600).
    pub fleet_file: PathBuf,
    /// Directory for the fish's port links.
    pub port_dir: PathBuf,
    pub channel: ChannelConfig,
    pub firmware: FirmwareConfig,
    /// Run the real firmware in simavr instead of the Rust firmware (then
    /// `channel` and `firmware` do not apply: no channel emulator sits between
    /// the bridge and the emulated UART).
    pub emulator: Option<EmulatorConfig>,
    /// The tank's walls every fish swims in.
    pub tank: Tank,
    /// One overhead camera filming the whole tank into frames for `shoal
    /// track` ([`world_camera`]); then the fish publish no noisy `observed`
    /// of their own, only `sim/truth`.
    pub camera: Option<world_camera::WorldCameraConfig>,
    pub seed: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Emulator(#[from] EmulatorError),
    #[error("fish count {0} is out of range: it must be within 1..=250")]
    Count(u8),
    #[error("{0}")]
    Tank(String),
    #[error("could not create port directory {path}: {source}")]
    PortDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("could not create the port of fish {id} at {path}: {source}")]
    Port {
        id: FishId,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("no key for fish {id}: {source}")]
    Key { id: FishId, source: std::io::Error },
    #[error("could not write fleet file {path}: {source}")]
    FleetFile {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The walls of `tank` (its geofence margin is the missions' business, not
/// the water's).
pub fn walls_of(tank: &Tank) -> shoal_twin::Walls {
    shoal_twin::Walls::new(tank.length_m, tank.width_m)
}

/// Where fish `n` of `count` starts: spread across the width of the tank at
/// x = 0.3 m, heading along +x, so a fleet does not start on one spot.
/// `shoal up` gives the twin service the same poses.
pub fn start_position(n: u8, count: u8, tank: &Tank) -> (f64, f64) {
    (0.3, tank.width_m * f64::from(n) / (f64::from(count) + 1.0))
}

/// One fish of a fleet started by [`start`]: the Rust firmware behind the
/// channel emulator, or the real firmware in simavr. The same port link and
/// fleet entry either way.
pub enum FishHandle {
    Rust(SimFishHandle),
    Emulated(EmulatedFishHandle),
}

impl FishHandle {
    pub fn id(&self) -> FishId {
        match self {
            FishHandle::Rust(h) => h.id,
            FishHandle::Emulated(h) => h.id,
        }
    }

    /// The stable port path the fleet file names.
    pub fn port_link(&self) -> &Path {
        match self {
            FishHandle::Rust(h) => &h.port_link,
            FishHandle::Emulated(h) => &h.port_link,
        }
    }

    /// What runs this fish, for the console.
    pub fn describe(&self) -> String {
        match self {
            FishHandle::Rust(_) => "Rust firmware".into(),
            FishHandle::Emulated(h) => format!("emulated Nano, runner pid {}", h.pid),
        }
    }

    /// Wait until the fish has stopped (after the shutdown token fired); an
    /// emulated fish's runner has then exited.
    pub async fn join(self) {
        match self {
            FishHandle::Rust(h) => h.join().await,
            FishHandle::Emulated(h) => h.join().await,
        }
    }
}

/// Start `config.count` simulated fish and write their fleet file. The fish run
/// until `shutdown`; join the handles to wait for them.
/// With `session`, each fish's tracker publishes its observed pose there.
/// With `config.emulator`, every fish is the real firmware in simavr. If one
/// fish cannot start, the ones already started are stopped again (their
/// runners too) before the error returns.
pub async fn start(
    config: &SimConfig,
    session: Option<&zenoh::Session>,
    shutdown: &CancellationToken,
) -> Result<Vec<FishHandle>, SimError> {
    if config.count == 0 || config.count > FishId::MAX {
        return Err(SimError::Count(config.count));
    }
    config.tank.validate().map_err(SimError::Tank)?;
    walls_of(&config.tank).validate().map_err(SimError::Tank)?;
    if let Some(emu) = &config.emulator {
        emu.check()?;
    }
    std::fs::create_dir_all(&config.port_dir).map_err(|source| SimError::PortDir {
        path: config.port_dir.clone(),
        source,
    })?;
    let fleet_stop = shutdown.child_token();
    let mut handles = Vec::new();
    let mut fleet = FleetFile { fish: Vec::new() };
    // The world's camera, if asked for: the fish leave their state in the
    // scene, the camera films it (and ends with the fleet).
    let scene = config
        .camera
        .as_ref()
        .map(|_| world_camera::Scene::default());
    let started = start_each(
        config,
        session,
        scene.as_ref(),
        &fleet_stop,
        &mut handles,
        &mut fleet,
    )
    .await;
    let started = started.and_then(|()| match (&config.camera, &scene) {
        (Some(c), Some(scene)) => world_camera::spawn(c.clone(), scene.clone(), fleet_stop.clone())
            .map(|_| ())
            .map_err(|e| SimError::Tank(format!("cannot start the simulated camera: {e}"))),
        _ => Ok(()),
    });
    let written = started.and_then(|()| {
        fleet
            .write(&config.fleet_file)
            .map_err(|source| SimError::FleetFile {
                path: config.fleet_file.clone(),
                source,
            })
    });
    if let Err(e) = written {
        fleet_stop.cancel();
        for h in handles {
            h.join().await;
        }
        return Err(e);
    }
    Ok(handles)
}

async fn start_each(
    config: &SimConfig,
    session: Option<&zenoh::Session>,
    scene: Option<&world_camera::Scene>,
    stop: &CancellationToken,
    handles: &mut Vec<FishHandle>,
    fleet: &mut FleetFile,
) -> Result<(), SimError> {
    // One water for the whole fleet: the fish meet each other's bodies.
    let pond = physics::Pond::default();
    for n in 1..=config.count {
        let id = FishId::new(n).map_err(|_| SimError::Count(config.count))?;
        let port_link = config.port_dir.join(format!("fish-{n}"));
        let key = FishKey::generate().map_err(|source| SimError::Key { id, source })?;
        let seed = config.seed.wrapping_add(u64::from(n));
        let tracker = session.map(|s| Tracker {
            session: s.clone(),
            keys: shoal_proto::Keys::default(),
            scene: scene.cloned(),
        });
        let (start_x_m, start_y_m) = start_position(n, config.count, &config.tank);
        let physics = PhysicsConfig {
            start_x_m,
            start_y_m,
            walls: Some(walls_of(&config.tank)),
            pond: Some(pond.clone()),
            ..PhysicsConfig::default()
        };
        let handle = match &config.emulator {
            None => {
                let fish = SimFishConfig {
                    id,
                    key: key.clone(),
                    port_link: port_link.clone(),
                    channel: config.channel,
                    firmware: config.firmware.clone(),
                    seed,
                };
                FishHandle::Rust(
                    fish::spawn_with_tracker(fish, physics, tracker, stop.child_token()).map_err(
                        |source| SimError::Port {
                            id,
                            path: port_link.clone(),
                            source,
                        },
                    )?,
                )
            }
            Some(emu) => {
                let fish = EmulatedFishConfig {
                    id,
                    key: key.clone(),
                    port_link: port_link.clone(),
                    emulator: emu.clone(),
                    seed,
                };
                FishHandle::Emulated(
                    emulated::spawn(fish, physics, tracker, stop.child_token()).await?,
                )
            }
        };
        handles.push(handle);
        fleet.fish.push(FleetEntry {
            id,
            port: port_link.display().to_string(),
            baud: DEFAULT_BAUD,
            key,
        });
    }
    Ok(())
}

/// `shoal sim` as a service: start the fish, run until shutdown, clean up.
pub async fn run(
    config: SimConfig,
    session: zenoh::Session,
    shutdown: CancellationToken,
) -> Result<(), SimError> {
    let handles = start(&config, Some(&session), &shutdown).await?;
    for h in &handles {
        println!(
            "fish {} on {} ({})",
            h.id(),
            h.port_link().display(),
            h.describe()
        );
    }
    shutdown.cancelled().await;
    for h in handles {
        h.join().await;
    }
    let _ = std::fs::remove_dir(&config.port_dir);
    Ok(())
}
