//! Codec throughput: sealing and opening the frames a fish link carries most.
//! `cargo bench -p shoal-proto --bench codec`

use bytes::BytesMut;
use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use shoal_proto::wire::{
    Direction, FrameOpener, FrameSealer, GaitKind, Message, TelemetryReport, WireGait,
};
use shoal_proto::{FishId, FishKey};
use tokio_util::codec::Decoder;

fn telemetry() -> Message {
    Message::Telemetry(TelemetryReport {
        tick: 1234,
        gait: GaitKind::Swim,
        failsafe: false,
        battery_40mv: 205,
        crc_errors: 1,
        mac_rejects: 0,
        replay_rejects: 0,
        servo_decideg: vec![100, 112, 121, 127, 130],
    })
}

fn bench(c: &mut Criterion) {
    let key = FishKey::from_bytes([7; 32]);
    let fish = FishId::new(1).unwrap();
    let messages = [
        ("telemetry", telemetry()),
        ("heartbeat", Message::Heartbeat),
        (
            "set_gait",
            Message::SetGait {
                cmd_id: 3,
                gait: WireGait::Swim {
                    frequency_centihz: 200,
                    amplitude_decideg: 400,
                    bias_decideg: 0,
                },
            },
        ),
    ];
    let mut g = c.benchmark_group("codec");
    for (name, msg) in messages {
        let mut sealer = FrameSealer::new(key.clone(), fish, Direction::ToGround, 1);
        let len = sealer.seal(msg.clone()).unwrap().len() as u64;
        g.throughput(Throughput::Bytes(len));
        g.bench_function(format!("seal/{name}"), |b| {
            let mut out = Vec::with_capacity(64);
            b.iter(|| {
                out.clear();
                sealer.seal_into(msg.clone(), &mut out).unwrap();
            })
        });
        // Opening: a stream of 100 consecutive frames through the Decoder.
        let mut stream = Vec::new();
        for _ in 0..100 {
            sealer.seal_into(msg.clone(), &mut stream).unwrap();
        }
        g.throughput(Throughput::Bytes(stream.len() as u64));
        g.bench_function(format!("open_100/{name}"), |b| {
            b.iter_batched(
                || {
                    (
                        FrameOpener::new(key.clone(), fish, Direction::ToGround),
                        BytesMut::from(&stream[..]),
                    )
                },
                |(mut opener, mut buf)| {
                    let mut n = 0;
                    while let Some(i) = opener.decode(&mut buf).unwrap() {
                        n += i.verdict.is_ok() as usize;
                    }
                    assert_eq!(n, 100);
                },
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
