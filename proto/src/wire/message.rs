//! Messages and their payload layouts. All integers little-endian. Angles travel
//! in tenths of a degree, frequencies in hundredths of a hertz, durations in
//! milliseconds: integers a Nano handles without floating point on the radio path.
//!
//! | type | name      | way        | payload |
//! |------|-----------|------------|---------|
//! | 0    | Heartbeat | to fish    | empty |
//! | 1    | SetGait   | to fish    | cmd_id u8, kind u8, then: stop: -; swim: freq_centihz u16, amp_decideg u16, bias_decideg i16; turn: direction u8 (0 left, 1 right), beat_decideg u16, beat_ms u16, restore_ms u16 |
//! | 2    | SetServo  | to fish    | cmd_id u8, servo_decideg i16 |
//! | 3    | Ack       | to ground  | cmd_id u8, code u8 (0 ok, 1 out of range, 2 unsupported, 3 malformed) |
//! | 4    | Telemetry | to ground  | tick u16, state u8, battery_40mv u8, crc_errors u8, mac_rejects u8, replay_rejects u8, servo samples |
//! | 5    | Hello     | to ground  | firmware_version u16, servo_rate_hz u8, telemetry_rate_hz u8, failsafe_ms u16 |
//!
//! Telemetry `state`: bits 0-2 gait kind (0 stop, 1 swim, 2 turn, 3 servo), bit 3
//! failsafe active, bit 4 servo samples absolute; bits 5-7 zero. Servo samples, the
//! angles the fish commanded since the last report, oldest first, `tick` being the
//! servo tick of the first: by default delta-coded (first sample i16, each next one
//! an i8 difference), absolute (i16 each) when some difference does not fit an i8.
//! The count follows from the payload length. At most [`MAX_SERVO_SAMPLES`].

use crate::gait::{Gait, TurnDirection};
use serde::{Deserialize, Serialize};

use super::FrameError;

/// Most servo samples in one telemetry frame (5 is the default, at 50 Hz / 10 Hz).
pub const MAX_SERVO_SAMPLES: usize = 10;

const T_HEARTBEAT: u8 = 0;
const T_SET_GAIT: u8 = 1;
const T_SET_SERVO: u8 = 2;
const T_ACK: u8 = 3;
const T_TELEMETRY: u8 = 4;
const T_HELLO: u8 = 5;

/// Everything a frame can carry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Message {
    /// "The ground is there": resets the fish's failsafe timer.
    Heartbeat,
    /// Run a gait. Acked with the same `cmd_id`; a repeated `cmd_id` is a retry,
    /// acked again but applied once.
    SetGait { cmd_id: u8, gait: WireGait },
    /// Hold a raw servo angle (tests, manual control). Acked like SetGait.
    SetServo { cmd_id: u8, servo_decideg: i16 },
    /// The fish's answer to a command.
    Ack { cmd_id: u8, code: AckCode },
    /// What the fish did since the last report.
    Telemetry(TelemetryReport),
    /// Sent by a fish after boot and at each link (re)start.
    Hello(Hello),
}

/// A gait in the radio's integer units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireGait {
    Stop,
    Swim {
        frequency_centihz: u16,
        amplitude_decideg: u16,
        bias_decideg: i16,
    },
    Turn {
        direction: TurnDirection,
        beat_decideg: u16,
        beat_ms: u16,
        restore_ms: u16,
    },
}

/// The fish's verdict on a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum AckCode {
    Ok,
    /// A parameter is beyond what the fish accepts.
    OutOfRange,
    /// The firmware does not know this command.
    Unsupported,
    /// The payload could not be read.
    Malformed,
}

/// Which waveform the fish runs (telemetry `state` bits 0-2).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum GaitKind {
    Stop,
    Swim,
    Turn,
    Servo,
}

/// A telemetry frame's content.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TelemetryReport {
    /// Low 16 bits of the fish's servo tick of the first sample (50 Hz ticks since boot).
    pub tick: u16,
    pub gait: GaitKind,
    /// The heartbeat-loss failsafe has taken over.
    pub failsafe: bool,
    /// Battery voltage in units of 40 mV (0-10.2 V).
    pub battery_40mv: u8,
    /// Frames the fish dropped for a bad CRC or framing, wrapping.
    pub crc_errors: u8,
    /// Frames the fish dropped for a bad MAC, wrapping.
    pub mac_rejects: u8,
    /// Frames the fish dropped as replays (old sequence number), wrapping.
    pub replay_rejects: u8,
    /// Servo angles commanded, tenths of a degree, oldest first.
    pub servo_decideg: Vec<i16>,
}

impl Default for GaitKind {
    fn default() -> Self {
        GaitKind::Stop
    }
}

/// A fish introducing itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hello {
    pub firmware_version: u16,
    pub servo_rate_hz: u8,
    pub telemetry_rate_hz: u8,
    pub failsafe_ms: u16,
}

impl GaitKind {
    pub fn of(gait: &Gait) -> GaitKind {
        match gait {
            Gait::Stop => GaitKind::Stop,
            Gait::Swim { .. } => GaitKind::Swim,
            Gait::Turn { .. } => GaitKind::Turn,
            Gait::Servo { .. } => GaitKind::Servo,
        }
    }

    fn bits(self) -> u8 {
        match self {
            GaitKind::Stop => 0,
            GaitKind::Swim => 1,
            GaitKind::Turn => 2,
            GaitKind::Servo => 3,
        }
    }

    fn from_bits(b: u8) -> Option<GaitKind> {
        Some(match b {
            0 => GaitKind::Stop,
            1 => GaitKind::Swim,
            2 => GaitKind::Turn,
            3 => GaitKind::Servo,
            _ => return None,
        })
    }
}

impl AckCode {
    fn byte(self) -> u8 {
        match self {
            AckCode::Ok => 0,
            AckCode::OutOfRange => 1,
            AckCode::Unsupported => 2,
            AckCode::Malformed => 3,
        }
    }

    fn from_byte(b: u8) -> Option<AckCode> {
        Some(match b {
            0 => AckCode::Ok,
            1 => AckCode::OutOfRange,
            2 => AckCode::Unsupported,
            3 => AckCode::Malformed,
            _ => return None,
        })
    }
}

/// Degrees to the radio's tenths, rounded, saturating at the i16 range.
pub fn decideg(deg: f64) -> i16 {
    (deg * 10.0)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

/// The radio's tenths of a degree to degrees.
pub fn deg(decideg: i16) -> f64 {
    f64::from(decideg) / 10.0
}

fn unsigned(x: f64, scale: f64) -> u16 {
    (x * scale).round().clamp(0.0, f64::from(u16::MAX)) as u16
}

impl WireGait {
    /// The radio form of a gait; None for [`Gait::Servo`], which travels as
    /// [`Message::SetServo`]. Rounds to the radio's units.
    pub fn from_gait(gait: &Gait) -> Option<WireGait> {
        Some(match *gait {
            Gait::Stop => WireGait::Stop,
            Gait::Swim {
                frequency_hz,
                amplitude_deg,
                bias_deg,
            } => WireGait::Swim {
                frequency_centihz: unsigned(frequency_hz, 100.0),
                amplitude_decideg: unsigned(amplitude_deg, 10.0),
                bias_decideg: decideg(bias_deg),
            },
            Gait::Turn {
                direction,
                beat_angle_deg,
                beat_s,
                restore_s,
            } => WireGait::Turn {
                direction,
                beat_decideg: unsigned(beat_angle_deg, 10.0),
                beat_ms: unsigned(beat_s, 1000.0),
                restore_ms: unsigned(restore_s, 1000.0),
            },
            Gait::Servo { .. } => return None,
        })
    }

    /// The gait the fish runs for this radio form.
    pub fn to_gait(self) -> Gait {
        match self {
            WireGait::Stop => Gait::Stop,
            WireGait::Swim {
                frequency_centihz,
                amplitude_decideg,
                bias_decideg,
            } => Gait::Swim {
                frequency_hz: f64::from(frequency_centihz) / 100.0,
                amplitude_deg: f64::from(amplitude_decideg) / 10.0,
                bias_deg: deg(bias_decideg),
            },
            WireGait::Turn {
                direction,
                beat_decideg,
                beat_ms,
                restore_ms,
            } => Gait::Turn {
                direction,
                beat_angle_deg: f64::from(beat_decideg) / 10.0,
                beat_s: f64::from(beat_ms) / 1000.0,
                restore_s: f64::from(restore_ms) / 1000.0,
            },
        }
    }
}

impl Message {
    /// The command that makes a fish run `gait`.
    pub fn command(cmd_id: u8, gait: &Gait) -> Message {
        match (gait, WireGait::from_gait(gait)) {
            (_, Some(gait)) => Message::SetGait { cmd_id, gait },
            (Gait::Servo { servo_deg }, None) => Message::SetServo {
                cmd_id,
                servo_decideg: decideg(*servo_deg),
            },
            // from_gait is None only for Servo.
            (_, None) => Message::SetGait {
                cmd_id,
                gait: WireGait::Stop,
            },
        }
    }

    /// The gait a command asks for, as the fish will run it (after rounding).
    pub fn commanded_gait(&self) -> Option<Gait> {
        match self {
            Message::SetGait { gait, .. } => Some(gait.to_gait()),
            Message::SetServo { servo_decideg, .. } => Some(Gait::Servo {
                servo_deg: deg(*servo_decideg),
            }),
            _ => None,
        }
    }

    /// The command id, for commands.
    pub fn cmd_id(&self) -> Option<u8> {
        match self {
            Message::SetGait { cmd_id, .. } | Message::SetServo { cmd_id, .. } => Some(*cmd_id),
            _ => None,
        }
    }

    pub fn type_code(&self) -> u8 {
        match self {
            Message::Heartbeat => T_HEARTBEAT,
            Message::SetGait { .. } => T_SET_GAIT,
            Message::SetServo { .. } => T_SET_SERVO,
            Message::Ack { .. } => T_ACK,
            Message::Telemetry(_) => T_TELEMETRY,
            Message::Hello(_) => T_HELLO,
        }
    }

    /// A short name for logs and counters.
    pub fn name(&self) -> &'static str {
        match self {
            Message::Heartbeat => "heartbeat",
            Message::SetGait { .. } => "set_gait",
            Message::SetServo { .. } => "set_servo",
            Message::Ack { .. } => "ack",
            Message::Telemetry(_) => "telemetry",
            Message::Hello(_) => "hello",
        }
    }

    /// Append the payload. Fails only for a telemetry report with too many samples.
    pub fn encode_payload(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        match self {
            Message::Heartbeat => {}
            Message::SetGait { cmd_id, gait } => {
                out.push(*cmd_id);
                match *gait {
                    WireGait::Stop => out.push(0),
                    WireGait::Swim {
                        frequency_centihz,
                        amplitude_decideg,
                        bias_decideg,
                    } => {
                        out.push(1);
                        out.extend_from_slice(&frequency_centihz.to_le_bytes());
                        out.extend_from_slice(&amplitude_decideg.to_le_bytes());
                        out.extend_from_slice(&bias_decideg.to_le_bytes());
                    }
                    WireGait::Turn {
                        direction,
                        beat_decideg,
                        beat_ms,
                        restore_ms,
                    } => {
                        out.push(2);
                        out.push(match direction {
                            TurnDirection::Left => 0,
                            TurnDirection::Right => 1,
                        });
                        out.extend_from_slice(&beat_decideg.to_le_bytes());
                        out.extend_from_slice(&beat_ms.to_le_bytes());
                        out.extend_from_slice(&restore_ms.to_le_bytes());
                    }
                }
            }
            Message::SetServo {
                cmd_id,
                servo_decideg,
            } => {
                out.push(*cmd_id);
                out.extend_from_slice(&servo_decideg.to_le_bytes());
            }
            Message::Ack { cmd_id, code } => {
                out.push(*cmd_id);
                out.push(code.byte());
            }
            Message::Telemetry(t) => t.encode(out)?,
            Message::Hello(h) => {
                out.extend_from_slice(&h.firmware_version.to_le_bytes());
                out.push(h.servo_rate_hz);
                out.push(h.telemetry_rate_hz);
                out.extend_from_slice(&h.failsafe_ms.to_le_bytes());
            }
        }
        Ok(())
    }

    /// Read a payload of message type `type_code`. Strict: every byte must be
    /// accounted for.
    pub fn decode(type_code: u8, p: &[u8]) -> Result<Message, FrameError> {
        let bad = |reason: &'static str| FrameError::Payload { type_code, reason };
        let u16_at = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
        let exact = |n: usize| {
            if p.len() == n {
                Ok(())
            } else {
                Err(bad("wrong payload length"))
            }
        };
        match type_code {
            T_HEARTBEAT => exact(0).map(|_| Message::Heartbeat),
            T_SET_GAIT => {
                if p.is_empty() {
                    return Err(bad("wrong payload length"));
                }
                let cmd_id = p[0];
                // From here the command is known by its id: it is answered.
                let bad = |code: AckCode, reason: &'static str| FrameError::Command {
                    type_code,
                    cmd_id,
                    code,
                    reason,
                    seq: 0, // set by the frame opener, which knows it
                };
                let exact = |n: usize| {
                    if p.len() == n {
                        Ok(())
                    } else {
                        Err(bad(AckCode::Malformed, "wrong payload length"))
                    }
                };
                if p.len() < 2 {
                    return Err(bad(AckCode::Malformed, "wrong payload length"));
                }
                let gait = match p[1] {
                    0 => {
                        exact(2)?;
                        WireGait::Stop
                    }
                    1 => {
                        exact(8)?;
                        WireGait::Swim {
                            frequency_centihz: u16_at(2),
                            amplitude_decideg: u16_at(4),
                            bias_decideg: u16_at(6) as i16,
                        }
                    }
                    2 => {
                        exact(9)?;
                        let direction = match p[2] {
                            0 => TurnDirection::Left,
                            1 => TurnDirection::Right,
                            _ => {
                                return Err(bad(
                                    AckCode::Malformed,
                                    "turn direction is neither 0 (left) nor 1 (right)",
                                ))
                            }
                        };
                        WireGait::Turn {
                            direction,
                            beat_decideg: u16_at(3),
                            beat_ms: u16_at(5),
                            restore_ms: u16_at(7),
                        }
                    }
                    _ => return Err(bad(AckCode::Unsupported, "unknown gait kind")),
                };
                Ok(Message::SetGait { cmd_id, gait })
            }
            T_SET_SERVO => {
                if p.len() != 3 {
                    return Err(match p.first() {
                        Some(&cmd_id) => FrameError::Command {
                            type_code,
                            cmd_id,
                            code: AckCode::Malformed,
                            reason: "wrong payload length",
                            seq: 0,
                        },
                        None => bad("wrong payload length"),
                    });
                }
                Ok(Message::SetServo {
                    cmd_id: p[0],
                    servo_decideg: u16_at(1) as i16,
                })
            }
            T_ACK => {
                exact(2)?;
                let code = AckCode::from_byte(p[1]).ok_or(bad("unknown ack code"))?;
                Ok(Message::Ack { cmd_id: p[0], code })
            }
            T_TELEMETRY => TelemetryReport::decode(p)
                .map(Message::Telemetry)
                .map_err(bad),
            T_HELLO => {
                exact(6)?;
                Ok(Message::Hello(Hello {
                    firmware_version: u16_at(0),
                    servo_rate_hz: p[2],
                    telemetry_rate_hz: p[3],
                    failsafe_ms: u16_at(4),
                }))
            }
            _ => Err(FrameError::UnknownType(type_code)),
        }
    }
}

const STATE_FAILSAFE: u8 = 1 << 3;
const STATE_ABSOLUTE: u8 = 1 << 4;
const STATE_RESERVED: u8 = 0b1110_0000;
const TELEMETRY_FIXED_LEN: usize = 7;

impl TelemetryReport {
    /// Battery voltage in volts.
    pub fn battery_v(&self) -> f64 {
        f64::from(self.battery_40mv) * 0.040
    }

    fn encode(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        let s = &self.servo_decideg;
        if s.len() > MAX_SERVO_SAMPLES {
            return Err(FrameError::Payload {
                type_code: T_TELEMETRY,
                reason: "more than 10 servo samples",
            });
        }
        let deltas_fit = s
            .windows(2)
            .all(|w| i8::try_from(i32::from(w[1]) - i32::from(w[0])).is_ok());
        // A single sample is written absolute: delta coding gains nothing there.
        let absolute = !deltas_fit || s.len() == 1;
        let mut state = self.gait.bits();
        if self.failsafe {
            state |= STATE_FAILSAFE;
        }
        if absolute {
            state |= STATE_ABSOLUTE;
        }
        out.extend_from_slice(&self.tick.to_le_bytes());
        out.extend_from_slice(&[
            state,
            self.battery_40mv,
            self.crc_errors,
            self.mac_rejects,
            self.replay_rejects,
        ]);
        if absolute {
            for v in s {
                out.extend_from_slice(&v.to_le_bytes());
            }
        } else if let Some(first) = s.first() {
            out.extend_from_slice(&first.to_le_bytes());
            for w in s.windows(2) {
                // Checked above: every difference fits an i8.
                out.push((i32::from(w[1]) - i32::from(w[0])) as i8 as u8);
            }
        }
        Ok(())
    }

    fn decode(p: &[u8]) -> Result<TelemetryReport, &'static str> {
        if p.len() < TELEMETRY_FIXED_LEN {
            return Err("wrong payload length");
        }
        let state = p[2];
        if state & STATE_RESERVED != 0 {
            return Err("reserved state bits set");
        }
        let gait = GaitKind::from_bits(state & 0b111).ok_or("unknown gait kind")?;
        let samples = &p[TELEMETRY_FIXED_LEN..];
        let servo_decideg = if state & STATE_ABSOLUTE != 0 {
            if samples.len() % 2 != 0 || samples.len() / 2 > MAX_SERVO_SAMPLES {
                return Err("bad servo sample length");
            }
            samples
                .chunks_exact(2)
                .map(|c| i16::from_le_bytes([c[0], c[1]]))
                .collect()
        } else if samples.is_empty() {
            Vec::new()
        } else {
            // The first sample absolute (2 bytes), then one byte per further
            // sample: a single sample delta-coded is 2 bytes, and valid.
            if samples.len() < 2 || samples.len() - 1 > MAX_SERVO_SAMPLES {
                return Err("bad servo sample length");
            }
            let mut v = Vec::with_capacity(samples.len() - 1);
            let mut cur = i16::from_le_bytes([samples[0], samples[1]]);
            v.push(cur);
            for &d in &samples[2..] {
                cur = cur
                    .checked_add(i16::from(d as i8))
                    .ok_or("servo delta overflows")?;
                v.push(cur);
            }
            v
        };
        Ok(TelemetryReport {
            tick: u16::from_le_bytes([p[0], p[1]]),
            gait,
            failsafe: state & STATE_FAILSAFE != 0,
            battery_40mv: p[3],
            crc_errors: p[4],
            mac_rejects: p[5],
            replay_rejects: p[6],
            servo_decideg,
        })
    }
}
