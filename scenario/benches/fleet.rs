//! The virtual fleet's speed: seconds of fleet per second of compute, one
//! thread. `cargo bench -p shoal-scenario --bench fleet`.
//!
//! - `swim_1s/N`: N fish (as `shoal up` places them) swimming at 2 Hz in
//!   one fleet mission, one second of fleet: physics, firmware, radio,
//!   bridge link core, twins, missions executor, camera model and the
//!   measurements. The fence's prediction of the swim is made once, before.
//! - `scenario/...`: an example scenario played whole, as `shoal test`
//!   plays it (its fence predictions and advice included).

use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use shoal_proto::messages::MissionRequest;
use shoal_proto::FishId;
use shoal_scenario::fleet::{Fleet, FleetSetup};

fn swimming_fleet(n: u8) -> Fleet {
    let mut fleet = Fleet::new(FleetSetup::like_shoal_up(n, 1), false).unwrap();
    fleet.run_for(Duration::from_secs(1));
    let swim: MissionRequest = serde_json::from_value(serde_json::json!({
        "kind": "swim", "frequency_hz": 2.0, "amplitude_deg": 20.0
    }))
    .unwrap();
    let ids: Vec<FishId> = fleet.fish_ids();
    fleet.ask(ids, swim);
    fleet.run_for(Duration::from_secs(1));
    fleet
}

fn swim(c: &mut Criterion) {
    let mut g = c.benchmark_group("swim_1s");
    g.sample_size(10);
    for n in [1u8, 3, 10, 30] {
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            b.iter_batched(
                || swimming_fleet(n),
                |mut fleet| {
                    fleet.run_for(Duration::from_secs(1));
                    fleet
                },
                criterion::BatchSize::LargeInput,
            )
        });
    }
    g.finish();
}

fn scenarios(c: &mut Criterion) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut g = c.benchmark_group("scenario");
    g.sample_size(10);
    for name in ["swim_then_turn", "fleet_lanes", "estop_latches"] {
        let s = shoal_scenario::file::read(&dir.join(format!("{name}.toml"))).unwrap();
        g.bench_function(name, |b| {
            b.iter(|| shoal_scenario::play::play(&s, 1, false).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, swim, scenarios);
criterion_main!(benches);
