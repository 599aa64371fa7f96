//! Property tests of the radio wire format: the decoder survives anything, a
//! corrupted frame is never accepted, every message round-trips.

use bytes::BytesMut;
use proptest::prelude::*;
use shoal_proto::wire::{
    AckCode, Direction, FrameError, FrameOpener, FrameSealer, GaitKind, Hello, Message,
    TelemetryReport, WireGait,
};
use shoal_proto::{FishId, FishKey, TurnDirection};
use tokio_util::codec::Decoder;

fn key(b: u8) -> FishKey {
    FishKey::from_bytes([b; 32])
}

fn fish() -> FishId {
    FishId::new(7).unwrap()
}

fn arb_message() -> impl Strategy<Value = Message> {
    let gait = prop_oneof![
        Just(WireGait::Stop),
        (any::<u16>(), any::<u16>(), any::<i16>()).prop_map(|(f, a, b)| WireGait::Swim {
            frequency_centihz: f,
            amplitude_decideg: a,
            bias_decideg: b
        }),
        (any::<bool>(), any::<u16>(), any::<u16>(), any::<u16>()).prop_map(|(l, a, b, r)| {
            WireGait::Turn {
                direction: if l {
                    TurnDirection::Left
                } else {
                    TurnDirection::Right
                },
                beat_decideg: a,
                beat_ms: b,
                restore_ms: r,
            }
        }),
    ];
    let ack = prop_oneof![
        Just(AckCode::Ok),
        Just(AckCode::OutOfRange),
        Just(AckCode::Unsupported),
        Just(AckCode::Malformed)
    ];
    let kind = prop_oneof![
        Just(GaitKind::Stop),
        Just(GaitKind::Swim),
        Just(GaitKind::Turn),
        Just(GaitKind::Servo)
    ];
    // Servo traces: either smooth (delta-coded) or arbitrary (absolute).
    let servo = prop_oneof![
        (any::<i16>(), prop::collection::vec(-127i16..=127, 0..10)).prop_map(|(start, d)| {
            let mut v = vec![start / 2];
            for x in d {
                let next = v.last().unwrap().saturating_add(x);
                v.push(next);
            }
            v
        }),
        prop::collection::vec(any::<i16>(), 0..=10),
    ];
    let telemetry = (any::<u16>(), kind, any::<bool>(), any::<[u8; 4]>(), servo).prop_map(
        |(tick, gait, fs, b, s)| {
            Message::Telemetry(TelemetryReport {
                tick,
                gait,
                failsafe: fs,
                battery_40mv: b[0],
                crc_errors: b[1],
                mac_rejects: b[2],
                replay_rejects: b[3],
                servo_decideg: s,
            })
        },
    );
    prop_oneof![
        Just(Message::Heartbeat),
        (any::<u8>(), gait).prop_map(|(cmd_id, gait)| Message::SetGait { cmd_id, gait }),
        (any::<u8>(), any::<i16>()).prop_map(|(cmd_id, s)| Message::SetServo {
            cmd_id,
            servo_decideg: s
        }),
        (any::<u8>(), ack).prop_map(|(cmd_id, code)| Message::Ack { cmd_id, code }),
        telemetry,
        (any::<u16>(), any::<u8>(), any::<u8>(), any::<u16>()).prop_map(|(v, s, t, f)| {
            Message::Hello(Hello {
                firmware_version: v,
                servo_rate_hz: s,
                telemetry_rate_hz: t,
                failsafe_ms: f,
            })
        }),
    ]
}

/// Feed bytes to a fresh ground-side opener; all verdicts.
fn decode_all(bytes: &[u8], k: &FishKey) -> Vec<Result<Message, FrameError>> {
    let mut opener = FrameOpener::new(k.clone(), fish(), Direction::ToGround);
    let mut buf = BytesMut::from(bytes);
    let mut out = Vec::new();
    while let Some(inb) = opener.decode(&mut buf).unwrap() {
        out.push(inb.verdict.map(|a| a.frame.message));
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn any_bytes_never_panic_the_decoder(chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..80), 0..8)) {
        let mut opener = FrameOpener::new(key(1), fish(), Direction::ToGround);
        let mut buf = BytesMut::new();
        for c in chunks {
            buf.extend_from_slice(&c);
            while let Some(inb) = opener.decode(&mut buf).unwrap() {
                // Random bytes are never accepted (the MAC alone makes that 2^-48).
                prop_assert!(inb.verdict.is_err());
            }
        }
    }

    #[test]
    fn every_message_round_trips(msg in arb_message(), epoch in any::<u32>()) {
        let k = key(9);
        let mut sealer = FrameSealer::new(k.clone(), fish(), Direction::ToGround, epoch);
        let wire = sealer.seal(msg.clone()).unwrap();
        prop_assert!(wire.len() <= 64, "frame of {} bytes exceeds the 64-byte budget", wire.len());
        prop_assert_eq!(*wire.last().unwrap(), 0u8);
        prop_assert_eq!(wire.iter().filter(|&&b| b == 0).count(), 1);
        let got = decode_all(&wire, &k);
        prop_assert_eq!(got, vec![Ok(msg)]);
    }

    #[test]
    fn every_single_bit_flip_is_rejected(msg in arb_message()) {
        let k = key(3);
        let mut sealer = FrameSealer::new(k.clone(), fish(), Direction::ToGround, 1);
        let wire = sealer.seal(msg).unwrap();
        for bit in 0..wire.len() * 8 {
            let mut bad = wire.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            for verdict in decode_all(&bad, &k) {
                prop_assert!(verdict.is_err(), "bit {} flipped and the frame was accepted", bit);
            }
        }
    }

    #[test]
    fn garbage_before_a_frame_does_not_lose_it(noise in prop::collection::vec(any::<u8>(), 0..200), msg in arb_message()) {
        let k = key(5);
        let mut sealer = FrameSealer::new(k.clone(), fish(), Direction::ToGround, 1);
        let mut bytes = noise;
        bytes.push(0); // the line goes idle once before the frame
        bytes.extend(sealer.seal(msg.clone()).unwrap());
        let got = decode_all(&bytes, &k);
        prop_assert_eq!(got.last().cloned(), Some(Ok(msg)));
    }
}

#[test]
fn wrong_key_replay_direction_and_fish_are_rejected_by_name() {
    let k = key(1);
    let mut sealer = FrameSealer::new(k.clone(), fish(), Direction::ToGround, 1);
    let frame = sealer.seal(Message::Heartbeat).unwrap();

    assert_eq!(decode_all(&frame, &key(2)), vec![Err(FrameError::Mac)]);

    // The same frame twice: the second is a replay.
    let twice = [frame.clone(), frame.clone()].concat();
    let got = decode_all(&twice, &k);
    assert!(got[0].is_ok());
    assert!(matches!(got[1], Err(FrameError::Replay { .. })), "{got:?}");

    // A frame sent to the fish is not accepted on the ground.
    let mut to_fish = FrameSealer::new(k.clone(), fish(), Direction::ToFish, 1);
    let f = to_fish.seal(Message::Heartbeat).unwrap();
    assert_eq!(
        decode_all(&f, &k),
        vec![Err(FrameError::Direction(Direction::ToFish))]
    );

    // Fish 8's frame on fish 7's link.
    let mut other = FrameSealer::new(k.clone(), FishId::new(8).unwrap(), Direction::ToGround, 1);
    let f = other.seal(Message::Heartbeat).unwrap();
    assert!(matches!(
        decode_all(&f, &k)[..],
        [Err(FrameError::WrongFish { got: 8, .. })]
    ));
}

#[test]
fn lost_frames_show_as_sequence_gaps() {
    let k = key(1);
    let mut sealer = FrameSealer::new(k.clone(), fish(), Direction::ToGround, 1);
    let a = sealer.seal(Message::Heartbeat).unwrap();
    let _lost1 = sealer.seal(Message::Heartbeat).unwrap();
    let _lost2 = sealer.seal(Message::Heartbeat).unwrap();
    let d = sealer.seal(Message::Heartbeat).unwrap();
    let mut opener = FrameOpener::new(k, fish(), Direction::ToGround);
    let mut buf = BytesMut::from(&[a, d].concat()[..]);
    let first = opener.decode(&mut buf).unwrap().unwrap().verdict.unwrap();
    let second = opener.decode(&mut buf).unwrap().unwrap().verdict.unwrap();
    assert_eq!((first.missed, second.missed), (0, 2));
}

#[test]
fn an_overlong_run_of_noise_is_reported_once_and_resynchronised() {
    let k = key(1);
    let mut sealer = FrameSealer::new(k.clone(), fish(), Direction::ToGround, 1);
    let mut opener = FrameOpener::new(k, fish(), Direction::ToGround);
    let mut buf = BytesMut::new();
    let mut verdicts = Vec::new();
    for _ in 0..10 {
        buf.extend_from_slice(&[0x55; 50]);
        while let Some(i) = opener.decode(&mut buf).unwrap() {
            verdicts.push(i.verdict);
        }
    }
    buf.extend_from_slice(&[0]);
    buf.extend_from_slice(&sealer.seal(Message::Heartbeat).unwrap());
    while let Some(i) = opener.decode(&mut buf).unwrap() {
        verdicts.push(i.verdict);
    }
    assert_eq!(verdicts.len(), 2, "{verdicts:?}");
    assert!(matches!(verdicts[0], Err(FrameError::TooLong(_))));
    assert!(verdicts[1].is_ok());
}

#[test]
fn default_telemetry_frame_fits_the_link_budget() {
    // 5 servo samples of a swim, delta-coded: the frame docs/protocol.md budgets.
    let mut sealer = FrameSealer::new(key(1), fish(), Direction::ToGround, 1);
    let t = TelemetryReport {
        servo_decideg: vec![100, 112, 121, 127, 130],
        ..Default::default()
    };
    let wire = sealer.seal(Message::Telemetry(t)).unwrap();
    assert_eq!(wire.len(), 31);
    let hb = sealer.seal(Message::Heartbeat).unwrap();
    assert_eq!(hb.len(), 18);
}

/// A single servo sample delta-coded (the first sample absolute, no deltas
/// after it: two bytes) is a valid report, as an independent firmware may send it.
#[test]
fn a_single_sample_delta_report_is_read() {
    use shoal_proto::wire::seal_raw;
    let k = key(3);
    // tick 7, state 0 (stop, delta-coded), battery 200, counters 0, sample -15.
    let payload = [7, 0, 0, 200, 0, 0, 0, 0xF1, 0xFF];
    let bytes = seal_raw(4, Direction::ToGround, fish(), 1 << 16, &payload, &k);
    let mut opener = FrameOpener::new(k, fish(), Direction::ToGround);
    let mut buf = BytesMut::from(&bytes[..]);
    let inbound = opener.decode(&mut buf).unwrap().unwrap();
    match inbound.verdict.expect("accepted").frame.message {
        Message::Telemetry(t) => assert_eq!(t.servo_decideg, vec![-15]),
        m => panic!("not telemetry: {m:?}"),
    }
}
