//! ns per `Twin::step` (one 20 ms servo sample at the firmware's 50 Hz) in each
//! mode, swimming at 3 Hz, 60 deg in steady state. Fish per core at 50 Hz is
//! 1e9 / (50 * ns_per_step).

use criterion::{criterion_group, criterion_main, Criterion};
use shoal_twin::gait::{Gait, GaitGenerator};
use shoal_twin::{FishParams, Mode, Twin};

fn bench(c: &mut Criterion) {
    for (name, mode) in [
        ("step_dynamic", Mode::Dynamic),
        ("step_quasi_static", Mode::QuasiStatic),
    ] {
        let mut p = FishParams::default();
        p.model.mode = mode;
        let mut twin = Twin::new(p.clone()).unwrap();
        let mut g = GaitGenerator::new(p.active_body);
        g.set(Gait::Swim {
            frequency_hz: 3.0,
            amplitude_deg: 60.0,
            bias_deg: 0.0,
        });
        // a precomputed servo stream, so the bench measures the twin only
        let servo: Vec<f64> = (0..5000).map(|_| g.next_servo_deg()).collect();
        for &s in &servo[..250] {
            twin.step(s, 0.02);
        }
        let mut i = 0;
        c.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % servo.len();
                std::hint::black_box(twin.step(servo[i], 0.02).x_m)
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
