//! One simulated fish: the firmware against real time, behind a radio channel
//! emulator and a PTY. The bridge cannot tell it from a fish on `/dev/ttyUSB0`.

use std::path::PathBuf;
use std::time::Duration;

use shoal_proto::{FishId, FishKey};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;

use crate::camera::Camera;
use crate::channel::{Air, Channel, ChannelConfig, ChannelStats, Direction};
use crate::firmware::{Eeprom, Firmware, FirmwareConfig, FirmwareStatus};
use crate::physics::{Physics, PhysicsConfig, TruePose};
use crate::pty::Pty;

/// Where the simulated fish's overhead-camera tracker publishes its poses
/// (`{root}/fish/{id}/observed`, with the camera's noise) and, beside them at
/// the same rate, the fish's true pose (`{root}/fish/{id}/sim/truth`, none).
#[derive(Clone)]
pub struct Tracker {
    pub session: zenoh::Session,
    pub keys: shoal_proto::Keys,
    /// With the world's camera (`shoal sim --camera`): the fish leaves its
    /// body here after every step for the camera to film, and publishes no
    /// `observed` of its own (`shoal track` does, from the frames).
    pub scene: Option<crate::world_camera::Scene>,
}

#[derive(Debug, Clone)]
pub struct SimFishConfig {
    pub id: FishId,
    pub key: FishKey,
    /// The stable port path (a symlink to the PTY) the bridge opens.
    pub port_link: PathBuf,
    /// Ground -> fish and fish -> ground impairments (the same both ways).
    pub channel: ChannelConfig,
    pub firmware: FirmwareConfig,
    /// Seeds the channel's randomness, so a run can be repeated.
    pub seed: u64,
}

/// Things a test (or an operator at the console) can do to a simulated fish.
#[derive(Debug, Clone)]
pub enum Control {
    /// The radio's USB adapter vanishes: the PTY closes and the port link goes.
    Unplug,
    /// It comes back (a new PTY behind the same link).
    Replug,
    /// The fish reboots: RAM state lost, EEPROM (boot counter) kept.
    Reboot,
    /// Change the channel's impairments.
    SetChannel(ChannelConfig),
    /// The fish's radio goes silent (nothing sent or received) or comes back.
    Silence(bool),
    /// The overhead camera loses sight of the fish (a dropout): no
    /// `observed` is published while on; `sim/truth` goes on.
    Unseen(bool),
    /// Someone else transmits these bytes on the fish's radio channel: towards
    /// the ground (`to_ground`) or towards the fish. Attacks and noise in tests.
    Inject { to_ground: bool, bytes: Vec<u8> },
}

/// What a simulated fish shows of itself.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimStatus {
    /// When the last read longer than a heartbeat arrived from the port: the
    /// moment a command's first bytes reached the fish's serial port.
    pub last_command_bytes_at: Option<Instant>,
    pub firmware: FirmwareStatus,
    pub plugged: bool,
    pub silenced: bool,
    /// The PTY behind the link, while plugged.
    pub pty: Option<PathBuf>,
    /// Fish -> ground channel.
    pub uplink: ChannelStats,
    /// Ground -> fish channel.
    pub downlink: ChannelStats,
    /// Time the shared (half-duplex) air carried bytes or turned around, in all,
    /// and how often it turned around.
    pub air_busy_s: f64,
    pub air_turnarounds: u64,
    pub boots: u32,
    /// The fish's true pose in the tank (its physics), what the tracker sees
    /// before noise.
    pub pose: TruePose,
    /// Its true midline (head to tail tip, m, tank frame), for how close
    /// fish come to each other.
    pub midline_m: Vec<[f64; 2]>,
}

/// A heartbeat frame on the wire (docs/protocol.md); commands are longer.
const HEARTBEAT_WIRE_BYTES: usize = 18;

pub struct SimFishHandle {
    pub id: FishId,
    pub port_link: PathBuf,
    control: mpsc::UnboundedSender<Control>,
    status: watch::Receiver<SimStatus>,
    task: JoinHandle<()>,
}

impl SimFishHandle {
    pub fn control(&self, c: Control) {
        // The task only ends at shutdown; a control sent then has nothing to act on.
        let _ = self.control.send(c);
    }

    pub fn status(&self) -> SimStatus {
        self.status.borrow().clone()
    }

    pub fn watch(&self) -> watch::Receiver<SimStatus> {
        self.status.clone()
    }

    /// Wait until the task has finished (after the shutdown token fired).
    pub async fn join(self) {
        let _ = self.task.await;
    }
}

/// Start a simulated fish with the default physics and no tracker. The port
/// exists when this returns.
pub fn spawn(config: SimFishConfig, shutdown: CancellationToken) -> std::io::Result<SimFishHandle> {
    spawn_with_tracker(config, PhysicsConfig::default(), None, shutdown)
}

/// Start a simulated fish with its `physics`, and an overhead tracker publishing
/// its observed pose when `tracker` is given. The port exists when this returns.
pub fn spawn_with_tracker(
    config: SimFishConfig,
    physics: PhysicsConfig,
    tracker: Option<Tracker>,
    shutdown: CancellationToken,
) -> std::io::Result<SimFishHandle> {
    let physics = Physics::new(physics, config.seed)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    let pty = Pty::open(&config.port_link)?;
    let (control, control_rx) = mpsc::unbounded_channel();
    let (status_tx, status) = watch::channel(SimStatus::default());
    let handle_link = config.port_link.clone();
    let id = config.id;
    let task = tokio::spawn(run(
        config, physics, tracker, pty, control_rx, status_tx, shutdown,
    ));
    Ok(SimFishHandle {
        id,
        port_link: handle_link,
        control,
        status,
        task,
    })
}

async fn read_port(pty: Option<&Pty>, buf: &mut [u8]) -> std::io::Result<usize> {
    match pty {
        Some(p) => p.read(buf).await,
        None => std::future::pending().await,
    }
}

async fn arrival(at: Option<Instant>) {
    match at {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

#[allow(clippy::too_many_arguments)]
async fn run(
    config: SimFishConfig,
    mut physics: Physics,
    tracker: Option<Tracker>,
    pty: Pty,
    mut control: mpsc::UnboundedReceiver<Control>,
    status: watch::Sender<SimStatus>,
    shutdown: CancellationToken,
) {
    let mut eeprom = Eeprom::default();
    let (mut firmware, hello) = Firmware::boot(
        config.id,
        config.key.clone(),
        &mut eeprom,
        config.firmware.clone(),
    );
    let mut up = Channel::new(config.channel, Direction::Up, config.seed);
    let mut down = Channel::new(config.channel, Direction::Down, config.seed ^ 0x5eed);
    // The one frequency both directions share (half duplex).
    let mut air = Air::default();
    let mut pty = Some(pty);
    let mut silenced = false;
    up.push(&mut air, Instant::now(), &hello);

    let mut ticker = tokio::time::interval(Duration::from_millis(20));
    // A late tick is caught up, so the fish's servo ticks keep to real time.
    ticker.set_missed_tick_behavior(MissedTickBehavior::Burst);
    let mut buf = [0u8; 512];

    let mut camera = Camera::new(
        tracker.as_ref(),
        config.id,
        physics.config().tracker_rate_hz,
    )
    .await;

    loop {
        let next_down = down.next_arrival();
        let next_up = up.next_arrival();
        tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = ticker.tick() => {
                let (servo, bytes) = firmware.tick();
                physics.step(servo, 0.02);
                camera.sample(&physics);
                if !silenced {
                    up.push(&mut air, Instant::now(), &bytes);
                }
                status.send_modify(|s| {
                    s.pose = physics.pose();
                    s.midline_m.clone_from(&physics.body().state().midline_m);
                    s.firmware = firmware.status().clone();
                    s.uplink = up.stats();
                    s.downlink = down.stats();
                    s.air_busy_s = air.busy().as_secs_f64();
                    s.air_turnarounds = air.turnarounds();
                });
            }
            r = read_port(pty.as_ref(), &mut buf) => match r {
                Ok(n) if n > 0 => {
                    let now = Instant::now();
                    if !silenced {
                        down.push(&mut air, now, &buf[..n]);
                    }
                    // Anything longer than a heartbeat is a command: note when it
                    // reached the port (for end-to-end latency measurements).
                    if n > HEARTBEAT_WIRE_BYTES {
                        status.send_modify(|s| s.last_command_bytes_at = Some(now));
                    }
                }
                // EOF or an error on the master: nothing to read until replugged.
                _ => {
                    tracing::warn!(fish = %config.id, "pty read failed; treating the port as unplugged");
                    if let Some(p) = pty.take() { p.close(); }
                }
            },
            _ = arrival(next_down) => {
                let bytes = down.take_arrived(Instant::now());
                let reply = firmware.receive(&bytes);
                up.push(&mut air, Instant::now(), &reply);
            }
            _ = arrival(next_up) => {
                let bytes = up.take_arrived(Instant::now());
                if let Some(p) = &pty {
                    p.write_now(&bytes);
                }
            }
            _ = camera.frame() => {
                let tick = firmware.status().tick.checked_sub(1);
                camera.publish(&mut physics, tick).await
            }
            Some(c) = control.recv() => {
                match c {
                    Control::Unplug => {
                        if let Some(p) = pty.take() { p.close(); }
                        up.clear();
                        down.clear();
                        air.clear();
                    }
                    Control::Replug => {
                        if pty.is_none() {
                            match Pty::open(&config.port_link) {
                                Ok(p) => pty = Some(p),
                                Err(e) => tracing::error!(fish = %config.id, error = %e, "could not replug the pty"),
                            }
                        }
                    }
                    Control::Reboot => {
                        let (fw, hello) = Firmware::boot(config.id, config.key.clone(), &mut eeprom, config.firmware.clone());
                        firmware = fw;
                        up.push(&mut air, Instant::now(), &hello);
                    }
                    Control::SetChannel(c) => {
                        up.set_config(c);
                        down.set_config(c);
                    }
                    Control::Silence(on) => silenced = on,
                    Control::Unseen(on) => camera.unseen = on,
                    Control::Inject { to_ground: true, bytes } => up.push(&mut air, Instant::now(), &bytes),
                    Control::Inject { to_ground: false, bytes } => down.push(&mut air, Instant::now(), &bytes),
                }
                status.send_modify(|s| {
                    s.plugged = pty.is_some();
                    s.silenced = silenced;
                    s.pty = pty.as_ref().map(|p| p.slave_path().to_path_buf());
                    s.boots = eeprom.boot_count;
                });
            }
        }
        if status.borrow().plugged != pty.is_some() || status.borrow().boots != eeprom.boot_count {
            status.send_modify(|s| {
                s.plugged = pty.is_some();
                s.pty = pty.as_ref().map(|p| p.slave_path().to_path_buf());
                s.boots = eeprom.boot_count;
            });
        }
    }
    if let Some(p) = pty.take() {
        p.close();
    }
}
