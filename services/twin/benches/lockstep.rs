//! What the twin service's per-fish work costs per 50 Hz servo sample: the
//! lockstep open loop in open water, with the tank's walls, and with walls and
//! the estimator taking a 30 Hz tracker's poses. Fish per core at 50 Hz is
//! 1e9 / (50 * ns per sample). And the now-casts of one report: the twin
//! carried from its last sample to the report's arrival and to the two
//! 25 Hz ticks before the next (`nowcast_per_report`).

use criterion::{criterion_group, criterion_main, Criterion};
use shoal_proto::messages::ServoBatch;
use shoal_proto::FishId;
use shoal_twin::gait::{Gait, GaitGenerator};
use shoal_twin::{FishParams, Walls};
use shoal_twin_service::estimator::EstimatorOptions;
use shoal_twin_service::lockstep::{Lockstep, LockstepOptions, Pose};

fn bench(c: &mut Criterion) {
    let id = FishId::new(1).unwrap();
    let mut g = GaitGenerator::new(FishParams::default().active_body);
    g.set(Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        // A circle of ~0.4 m radius: the fish stays mid-tank, off the walls.
        bias_deg: 25.0,
    });
    let servo: Vec<f64> = (0..50_000).map(|_| g.next_servo_deg()).collect();
    for (name, walls, estimator) in [
        ("lockstep_open_loop", None, None),
        ("lockstep_walls", Some(Walls::default()), None),
        (
            "lockstep_walls_estimator",
            Some(Walls::default()),
            Some(EstimatorOptions::default()),
        ),
    ] {
        let nowcast = walls.is_some() && estimator.is_some();
        let options = LockstepOptions {
            walls,
            estimator,
            ..LockstepOptions::default()
        };
        let start = Pose {
            x_m: 1.0,
            y_m: 0.3,
            heading_deg: 0.0,
        };
        let mut l = Lockstep::with_options(id, FishParams::default(), start, options).unwrap();
        let mut tick = 0u64;
        let batch = |l: &mut Lockstep, tick: &mut u64| {
            let i = (*tick as usize * 5) % (servo.len() - 5);
            let b = ServoBatch {
                fish: id,
                first_tick: *tick * 5,
                period_s: 0.02,
                servo_deg: servo[i..i + 5].to_vec(),
                gap_ticks: 0,
            };
            *tick += 1;
            l.on_servo(&b).unwrap().len()
        };
        for _ in 0..100 {
            batch(&mut l, &mut tick);
        }
        // One 10 Hz batch of 5 samples, and 3 tracker poses per batch (30 Hz).
        c.bench_function(&format!("{name}_per_5_samples"), |b| {
            b.iter(|| {
                let n = batch(&mut l, &mut tick);
                if estimator.is_some() {
                    for _ in 0..3 {
                        let t_s = l.twin().state().t_s;
                        let innovation = [0.001 * t_s.sin(), 0.0, 0.2];
                        l.assimilate(innovation, t_s);
                    }
                }
                std::hint::black_box(n)
            })
        });
        if nowcast {
            // The gait the fish acked, so the projection phase-locks to it.
            l.on_telemetry(&telemetry(id, tick * 5));
            batch(&mut l, &mut tick);
            c.bench_function("nowcast_per_report", |b| {
                b.iter(|| {
                    let mut p = l.predictor();
                    let mut last = None;
                    for ahead_s in [0.034, 0.074, 0.114] {
                        last = Some(p.state_at(ahead_s));
                    }
                    std::hint::black_box(last)
                })
            });
        }
    }
}

fn telemetry(fish: FishId, tick: u64) -> shoal_proto::messages::Telemetry {
    let gait = Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 25.0,
    };
    shoal_proto::messages::Telemetry {
        fish,
        received_s: 0.0,
        tick,
        gait: shoal_proto::wire::GaitKind::of(&gait),
        acked_gait: Some(gait),
        failsafe: false,
        battery_v: 8.0,
        fish_crc_errors: 0,
        fish_mac_rejects: 0,
        fish_replay_rejects: 0,
        servo_deg: vec![],
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
