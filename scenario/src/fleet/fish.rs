//! One simulated fish in virtual time: the sim's firmware logic, its
//! perturbed physics in the tank's walls, and the radio channel between it
//! and the ground, exactly as `shoal sim` runs them behind a PTY, but driven
//! by the fleet's one clock instead of tokio's.

use std::time::Duration;

use shoal_proto::clock::Clock;
use shoal_proto::{FishId, FishKey};
use shoal_sim::channel::{Air, Channel, Direction};
use shoal_sim::firmware::{Eeprom, Firmware, FirmwareConfig};
use shoal_sim::physics::Physics;
use shoal_sim::{ChannelConfig, PhysicsConfig};
use tokio::time::Instant;

/// The servo frame: the firmware's tick and the physics' step.
pub const SERVO_PERIOD: Duration = Duration::from_millis(20);

pub struct SimFish {
    pub id: FishId,
    key: FishKey,
    firmware_config: FirmwareConfig,
    eeprom: Eeprom,
    pub firmware: Firmware,
    pub physics: Physics,
    /// Fish -> ground and ground -> fish, on one shared frequency.
    pub up: Channel,
    pub down: Channel,
    pub air: Air,
    /// The fish's radio is silent (an outage): nothing sent or received.
    pub silenced: bool,
    /// The camera does not see this fish (a dropout).
    pub unseen: bool,
    pub next_tick: Duration,
    pub next_frame: Duration,
    pub frame_period: Duration,
}

fn instant(clock: &Clock, t: Duration) -> Instant {
    Instant::from_std(clock.at(t).mono)
}

impl SimFish {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: FishId,
        key: FishKey,
        physics: PhysicsConfig,
        channel: ChannelConfig,
        seed: u64,
        clock: &Clock,
        phase: Duration,
    ) -> Result<SimFish, String> {
        let frame_period =
            Duration::from_secs_f64(1.0 / physics.tracker_rate_hz.clamp(0.1, 1000.0));
        let physics = Physics::new(physics, seed)?;
        let mut eeprom = Eeprom::default();
        let firmware_config = FirmwareConfig::default();
        let (firmware, hello) =
            Firmware::boot(id, key.clone(), &mut eeprom, firmware_config.clone());
        let mut fish = SimFish {
            id,
            key,
            firmware_config,
            eeprom,
            firmware,
            physics,
            up: Channel::new(channel, Direction::Up, seed),
            down: Channel::new(channel, Direction::Down, seed ^ 0x5eed),
            air: Air::default(),
            silenced: false,
            unseen: false,
            next_tick: phase,
            next_frame: phase + Duration::from_millis(3),
            frame_period,
        };
        fish.send_up(&hello, clock.elapsed(), clock);
        Ok(fish)
    }

    /// The fish reboots: RAM state lost, EEPROM (boot counter) kept; it
    /// says hello.
    pub fn reboot(&mut self, t: Duration, clock: &Clock) {
        let (fw, hello) = Firmware::boot(
            self.id,
            self.key.clone(),
            &mut self.eeprom,
            self.firmware_config.clone(),
        );
        self.firmware = fw;
        self.send_up(&hello, t, clock);
    }

    pub fn boots(&self) -> u32 {
        self.eeprom.boot_count
    }

    pub fn set_channel(&mut self, c: ChannelConfig) {
        self.up.set_config(c);
        self.down.set_config(c);
    }

    /// Bytes the fish transmits (lost while its radio is silent).
    pub fn send_up(&mut self, bytes: &[u8], t: Duration, clock: &Clock) {
        if !self.silenced && !bytes.is_empty() {
            self.up.push(&mut self.air, instant(clock, t), bytes);
        }
    }

    /// Bytes the ground's radio transmits towards the fish.
    pub fn send_down(&mut self, bytes: &[u8], t: Duration, clock: &Clock) {
        if !self.silenced {
            self.down.push(&mut self.air, instant(clock, t), bytes);
        }
    }

    /// One servo frame: the firmware ticks, the body swims; the frame's
    /// telemetry (if any) goes on the air.
    pub fn tick(&mut self, t: Duration, clock: &Clock) {
        let (servo, bytes) = self.firmware.tick();
        self.physics.step(servo, SERVO_PERIOD.as_secs_f64());
        self.send_up(&bytes, t, clock);
        self.next_tick += SERVO_PERIOD;
    }

    /// The ground's bytes that have reached the fish by `t`: the firmware
    /// reads them and answers.
    pub fn hear(&mut self, t: Duration, clock: &Clock) {
        let bytes = self.down.take_arrived(instant(clock, t));
        if bytes.is_empty() {
            return;
        }
        let reply = self.firmware.receive(&bytes);
        self.send_up(&reply, t, clock);
    }

    /// The fish's bytes that have reached the ground by `t`.
    pub fn landed(&mut self, t: Duration, clock: &Clock) -> Vec<u8> {
        self.up.take_arrived(instant(clock, t))
    }

    /// When the next byte lands either way, as time since the start.
    pub fn next_arrivals(&self, clock: &Clock) -> (Option<Duration>, Option<Duration>) {
        let of = |i: Instant| clock.offset_of(i.into_std());
        (
            self.down.next_arrival().map(of),
            self.up.next_arrival().map(of),
        )
    }
}
