//! The fish's firmware, as it runs on the Arduino Nano in the head: frame parser,
//! key and counter, gait generator at the servo frame rate, acks, heartbeat-loss
//! failsafe, telemetry. No clock and no I/O: it is driven by bytes from the UART
//! and by the servo frame tick, so it is tested step by step, and the simulated
//! fish runs it against real time.

use bytes::BytesMut;
use shoal_proto::wire::{
    AckCode, Direction, FrameOpener, FrameSealer, GaitKind, Hello, Message, RejectKind,
    TelemetryReport,
};
use shoal_proto::{FishId, FishKey, Gait};
use shoal_twin::gait::{GaitGenerator, SERVO_RATE_HZ};
use shoal_twin::ActiveBodyParams;
use tokio_util::codec::Decoder;

pub const FIRMWARE_VERSION: u16 = 1;

/// Tunables of the firmware.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareConfig {
    /// Servo frames per telemetry frame (50 Hz / 5 = 10 Hz telemetry).
    pub ticks_per_telemetry: u32,
    /// Silence after which the failsafe straightens the tail.
    pub failsafe_ms: u32,
    /// How long the failsafe takes to bring the tail back to straight.
    pub failsafe_ramp_s: f64,
    /// Battery voltage at boot (2S LiPo).
    pub battery_v: f64,
    /// Active-body geometry, for eq. (4) and the limits of a raw servo command.
    pub body: ActiveBodyParams,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        Self {
            ticks_per_telemetry: 5,
            failsafe_ms: 1000,
            failsafe_ramp_s: 0.5,
            battery_v: 8.2,
            body: ActiveBodyParams::default(),
        }
    }
}

/// What survives a reboot: the Nano's EEPROM.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Eeprom {
    /// Incremented at each boot; the epoch of the fish's sequence numbers.
    pub boot_count: u32,
}

/// What the firmware shows of itself, for tests and the console.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FirmwareStatus {
    pub tick: u64,
    pub servo_deg: f64,
    pub gait: Option<Gait>,
    pub failsafe: bool,
    /// Commands applied (a retried command counts once).
    pub commands_applied: u64,
    /// Commands acked again without being applied (retries).
    pub duplicates: u64,
    pub crc_errors: u64,
    pub mac_rejects: u64,
    pub replay_rejects: u64,
    pub malformed: u64,
}

pub struct Firmware {
    config: FirmwareConfig,
    opener: FrameOpener,
    sealer: FrameSealer,
    rx: BytesMut,
    gait: GaitGenerator,
    /// Servo tick at which the last valid frame arrived.
    last_heard_tick: Option<u64>,
    /// cmd_id of the last command applied: a repeat is a retry.
    last_cmd_id: Option<u8>,
    /// Samples commanded since the last telemetry frame, and the tick of the first.
    pending: Vec<i16>,
    pending_tick: u64,
    battery_v: f64,
    status: FirmwareStatus,
}

impl Firmware {
    /// Boot: bump the boot counter in EEPROM (the sequence epoch), tail straight,
    /// failsafe on until the ground is heard. Returns the firmware and the Hello
    /// frame it sends first.
    pub fn boot(
        fish: FishId,
        key: FishKey,
        eeprom: &mut Eeprom,
        config: FirmwareConfig,
    ) -> (Firmware, Vec<u8>) {
        eeprom.boot_count = eeprom.boot_count.saturating_add(1);
        let mut fw = Firmware {
            opener: FrameOpener::new(key.clone(), fish, Direction::ToFish),
            sealer: FrameSealer::new(key, fish, Direction::ToGround, eeprom.boot_count),
            rx: BytesMut::with_capacity(128),
            gait: GaitGenerator::new(config.body),
            last_heard_tick: None,
            last_cmd_id: None,
            pending: Vec::with_capacity(10),
            pending_tick: 0,
            battery_v: config.battery_v,
            status: FirmwareStatus {
                failsafe: true,
                gait: Some(Gait::Stop),
                ..Default::default()
            },
            config,
        };
        let hello = fw.hello();
        (fw, hello)
    }

    fn hello(&mut self) -> Vec<u8> {
        let msg = Message::Hello(Hello {
            firmware_version: FIRMWARE_VERSION,
            servo_rate_hz: SERVO_RATE_HZ as u8,
            telemetry_rate_hz: (SERVO_RATE_HZ / self.config.ticks_per_telemetry.max(1)) as u8,
            failsafe_ms: self.config.failsafe_ms.min(u32::from(u16::MAX)) as u16,
        });
        self.send(msg)
    }

    fn send(&mut self, msg: Message) -> Vec<u8> {
        // Every message the firmware builds fits a frame; an empty Vec is never sent.
        self.sealer.seal(msg).unwrap_or_default()
    }

    pub fn status(&self) -> &FirmwareStatus {
        &self.status
    }

    /// Epoch the sealer is on; persist it so the next boot starts above it.
    pub fn epoch(&self) -> u32 {
        self.sealer.epoch()
    }

    /// Bytes from the UART. Returns the bytes to send back (acks, a Hello when the
    /// link comes back after a failsafe).
    pub fn receive(&mut self, bytes: &[u8]) -> Vec<u8> {
        self.rx.extend_from_slice(bytes);
        let mut out = Vec::new();
        // The opener never errors (it reports rejections as items); the Err arm
        // is unreachable but handled by dropping the buffer.
        while let Ok(Some(inbound)) = self.opener.decode(&mut self.rx) {
            match inbound.verdict {
                Ok(accepted) => self.on_frame(accepted.frame.message, &mut out),
                // Authentic and fresh, but not something it can apply: it was
                // heard (the link is alive), and it is answered by its cmd_id.
                Err(e) if e.command_ack().is_some() => {
                    self.status.malformed += 1;
                    self.last_heard_tick = Some(self.gait.tick());
                    if let Some((cmd_id, code)) = e.command_ack() {
                        let ack = self.send(Message::Ack { cmd_id, code });
                        out.extend(ack);
                    }
                }
                Err(e) => match e.kind() {
                    RejectKind::Framing | RejectKind::Crc => self.status.crc_errors += 1,
                    RejectKind::Mac => self.status.mac_rejects += 1,
                    RejectKind::Replay => self.status.replay_rejects += 1,
                    RejectKind::Malformed => self.status.malformed += 1,
                },
            }
        }
        out
    }

    fn on_frame(&mut self, msg: Message, out: &mut Vec<u8>) {
        self.last_heard_tick = Some(self.gait.tick());
        if self.status.failsafe {
            self.status.failsafe = false;
            let hello = self.hello();
            out.extend(hello);
        }
        let Some(cmd_id) = msg.cmd_id() else {
            if !matches!(msg, Message::Heartbeat) {
                // Fish-bound frames that are not commands: nothing to do but say so.
                self.status.malformed += 1;
            }
            return;
        };
        let code = if self.last_cmd_id == Some(cmd_id) {
            // A retry of what was just applied: the first ack was lost.
            self.status.duplicates += 1;
            AckCode::Ok
        } else {
            match msg.commanded_gait() {
                Some(g)
                    if g.validate(shoal_twin::gait::max_servo_deg(&self.config.body))
                        .is_ok() =>
                {
                    self.gait.set(g);
                    self.last_cmd_id = Some(cmd_id);
                    self.status.commands_applied += 1;
                    self.status.gait = Some(g);
                    AckCode::Ok
                }
                Some(_) => AckCode::OutOfRange,
                None => AckCode::Unsupported,
            }
        };
        let ack = self.send(Message::Ack { cmd_id, code });
        out.extend(ack);
    }

    /// One servo frame (every 20 ms): command the servo, watch for silence, and
    /// every few frames report. Returns the servo angle commanded and the bytes to
    /// send (a telemetry frame, or nothing).
    pub fn tick(&mut self) -> (f64, Vec<u8>) {
        let tick = self.gait.tick();
        let failsafe_ticks = u64::from(self.config.failsafe_ms) * u64::from(SERVO_RATE_HZ) / 1000;
        let silent = self
            .last_heard_tick
            .is_none_or(|t| tick.saturating_sub(t) >= failsafe_ticks);
        if silent && !self.status.failsafe {
            self.status.failsafe = true;
            // last_cmd_id is kept: a retry of the last command that arrives now must
            // still not be applied twice. The ground numbers every new command anew.
            self.gait
                .set_with_blend(Gait::Stop, self.config.failsafe_ramp_s);
            self.status.gait = Some(Gait::Stop);
        }
        let servo = self.gait.next_servo_deg();
        self.drain_battery(servo);
        if self.pending.is_empty() {
            self.pending_tick = tick;
        }
        self.pending
            .push(shoal_proto::wire::message::decideg(servo));
        self.status.tick = tick + 1;
        self.status.servo_deg = servo;

        let mut out = Vec::new();
        if self.pending.len() >= self.config.ticks_per_telemetry.max(1) as usize {
            let report = TelemetryReport {
                tick: self.pending_tick as u16,
                gait: GaitKind::of(&self.gait.gait()),
                failsafe: self.status.failsafe,
                battery_40mv: (self.battery_v / 0.040).round().clamp(0.0, 255.0) as u8,
                crc_errors: self.status.crc_errors as u8,
                mac_rejects: self.status.mac_rejects as u8,
                replay_rejects: self.status.replay_rejects as u8,
                servo_decideg: std::mem::take(&mut self.pending),
            };
            out = self.send(Message::Telemetry(report));
        }
        (servo, out)
    }

    /// A crude 2S LiPo: 1 V over an hour of hard swimming, a tenth of that idle.
    fn drain_battery(&mut self, servo_deg: f64) {
        let load = 0.1 + 0.9 * (servo_deg.abs() / 40.0).min(1.0);
        self.battery_v -= load / (3600.0 * f64::from(SERVO_RATE_HZ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_proto::wire::{FrameOpener as Opener, WireGait};

    fn setup() -> (Firmware, FrameSealer, Opener) {
        let key = FishKey::from_bytes([4; 32]);
        let id = FishId::new(2).unwrap();
        let mut eeprom = Eeprom::default();
        let (fw, _hello) = Firmware::boot(id, key.clone(), &mut eeprom, FirmwareConfig::default());
        let ground = FrameSealer::new(key.clone(), id, Direction::ToFish, 1000);
        let opener = Opener::new(key, id, Direction::ToGround);
        (fw, ground, opener)
    }

    fn acks(opener: &mut Opener, bytes: Vec<u8>) -> Vec<Message> {
        let mut buf = BytesMut::from(&bytes[..]);
        let mut v = Vec::new();
        while let Some(i) = opener.decode(&mut buf).unwrap() {
            v.push(i.verdict.unwrap().frame.message);
        }
        v
    }

    /// An authenticated command the fish cannot apply is answered (Ack 2 for a
    /// gait kind it does not know, 3 for a payload it cannot read), applied
    /// never, and a replay of it is not answered again.
    #[test]
    fn commands_it_cannot_apply_are_acked_unsupported_or_malformed() {
        let (mut fw, _ground, mut opener) = setup();
        let key = FishKey::from_bytes([4; 32]);
        let id = FishId::new(2).unwrap();
        let frame = |seq: u64, type_code: u8, payload: &[u8]| {
            shoal_proto::wire::seal_raw(type_code, Direction::ToFish, id, seq, payload, &key)
        };
        let cases: [(u8, &[u8], AckCode); 5] = [
            (1, &[21, 7], AckCode::Unsupported), // gait kind 7
            (1, &[22, 2, 2, 0, 0, 0, 0, 0, 0], AckCode::Malformed), // turn direction 2
            (1, &[23, 1, 100], AckCode::Malformed), // short swim
            (1, &[24], AckCode::Malformed),      // no gait kind
            (2, &[25, 1], AckCode::Malformed),   // short servo
        ];
        let mut seq = 1u64 << 16;
        for (type_code, payload, code) in cases {
            seq += 1;
            let out = fw.receive(&frame(seq, type_code, payload));
            let got = acks(&mut opener, out);
            assert_eq!(
                got,
                vec![Message::Ack {
                    cmd_id: payload[0],
                    code
                }],
                "payload {payload:?}"
            );
        }
        assert_eq!(fw.status().commands_applied, 0);
        assert_eq!(fw.status().malformed, 5);
        // The same frame again is a replay: rejected, not answered.
        let out = fw.receive(&frame(seq, 2, &[25, 1]));
        assert!(out.is_empty(), "a replayed bad command was answered");
        assert_eq!(fw.status().replay_rejects, 1);
    }

    #[test]
    fn a_retried_command_is_acked_twice_and_applied_once() {
        let (mut fw, mut ground, mut opener) = setup();
        let cmd = Message::SetGait {
            cmd_id: 9,
            gait: WireGait::Swim {
                frequency_centihz: 100,
                amplitude_decideg: 300,
                bias_decideg: 0,
            },
        };
        let first = fw.receive(&ground.seal(cmd.clone()).unwrap());
        let retry = fw.receive(&ground.seal(cmd).unwrap());
        let got = [acks(&mut opener, first), acks(&mut opener, retry)].concat();
        let n_acks = got
            .iter()
            .filter(|m| {
                matches!(
                    m,
                    Message::Ack {
                        cmd_id: 9,
                        code: AckCode::Ok
                    }
                )
            })
            .count();
        assert_eq!(n_acks, 2);
        assert_eq!(fw.status().commands_applied, 1);
        assert_eq!(fw.status().duplicates, 1);
    }

    #[test]
    fn out_of_range_is_refused_not_clamped() {
        let (mut fw, mut ground, mut opener) = setup();
        let cmd = Message::SetGait {
            cmd_id: 1,
            gait: WireGait::Swim {
                frequency_centihz: 100,
                amplitude_decideg: 1200,
                bias_decideg: 0,
            },
        };
        let got = acks(&mut opener, fw.receive(&ground.seal(cmd).unwrap()));
        assert!(
            got.contains(&Message::Ack {
                cmd_id: 1,
                code: AckCode::OutOfRange
            }),
            "{got:?}"
        );
        assert_eq!(fw.status().commands_applied, 0);
    }

    #[test]
    fn failsafe_straightens_the_tail_smoothly_after_a_second_of_silence() {
        let (mut fw, mut ground, _) = setup();
        let cmd = Message::SetServo {
            cmd_id: 1,
            servo_decideg: 300,
        };
        fw.receive(&ground.seal(cmd).unwrap());
        let mut trace = Vec::new();
        for _ in 0..150 {
            trace.push(fw.tick().0);
        }
        // Heard at tick 0; held 30 deg; silent from there on.
        assert_eq!(trace[49], 30.0);
        assert!(fw.status().failsafe);
        let straight_at = trace.iter().rposition(|&s| s != 0.0).unwrap() + 1;
        assert!(straight_at <= 50 + 25 + 1, "straight at tick {straight_at}");
        // The ramp from 30 deg over 0.5 s: at most 1.5 * 30 / 25 = 1.8 deg a tick.
        for w in trace[45..].windows(2) {
            assert!((w[1] - w[0]).abs() < 2.0, "a jump in {w:?}");
        }
    }

    #[test]
    fn telemetry_carries_every_commanded_sample() {
        let (mut fw, _, mut opener) = setup();
        let mut sent = Vec::new();
        let mut reported = Vec::new();
        for _ in 0..20 {
            let (servo, bytes) = fw.tick();
            sent.push(shoal_proto::wire::message::decideg(servo));
            for m in acks(&mut opener, bytes) {
                if let Message::Telemetry(t) = m {
                    reported.extend(t.servo_decideg);
                }
            }
        }
        assert_eq!(sent, reported);
    }
}
