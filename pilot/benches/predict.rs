//! What a prediction costs: a mission flown with its controller in closed loop
//! on the twin in the tank's walls, coast to rest included, and the fence's
//! verdict (a cut-short swim is a binary search of a dozen flights), and
//! the planner's.

use criterion::{criterion_group, criterion_main, Criterion};
use shoal_pilot::plan::{plan_among, plan_mission, Library};
use shoal_pilot::predict::{fly, FlightSetup, FlightStart};
use shoal_pilot::{judge, Pose};
use shoal_proto::messages::{MissionRequest, Reservation};
use shoal_proto::{FishId, Tank};
use shoal_twin::{FishParams, Gait, TurnDirection};

fn start(x_m: f64, y_m: f64, heading_deg: f64) -> FlightStart {
    FlightStart::at_rest(
        &FishParams::default(),
        Pose {
            x_m,
            y_m,
            heading_deg,
        },
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let setup = FlightSetup::default();
    let open_water = FlightSetup {
        walls: None,
        ..setup
    };
    // 10 s of swimming in open water, then the coast to rest (~25 s more).
    let swim = MissionRequest::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 0.0,
        duration_s: Some(10.0),
        distance_m: None,
    };
    let mid = start(1.0, 0.5, 0.0);
    c.bench_function("fly_swim_10s_open_water", |b| {
        b.iter(|| std::hint::black_box(fly(&mid, swim, &open_water, |_, _| {}).path.len()))
    });
    // A 45 deg turn in the tank (walls resolved every step), to rest.
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 45.0,
    };
    c.bench_function("fly_turn_45_in_tank", |b| {
        b.iter(|| std::hint::black_box(fly(&mid, turn, &setup, |_, _| {}).path.len()))
    });
    // The dashboard's default swim from the start pose: cut short.
    let at_start = start(0.3, 0.5, 0.0);
    let tank = Tank::default();
    c.bench_function("judge_default_swim_cut_short", |b| {
        b.iter(|| std::hint::black_box(judge(&at_start, swim, &tank, &setup).0))
    });
    // A refusal with advice: a 90 deg turn at rest 0.3 m from the wall it
    // faces does not fit, and every candidate way back is flown to pick
    // the one that touches the walls least.
    let facing_wall = start(1.58, 0.5, 0.0);
    let turn_90 = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 90.0,
    };
    c.bench_function("judge_refused_with_advice", |b| {
        b.iter(|| std::hint::black_box(judge(&facing_wall, turn_90, &tank, &setup).0))
    });
    // A refusal with deferred advice: gliding at 0.12 m/s towards the end
    // wall with the tail still, nothing fits now; the coast is flown on and
    // the candidates flown from 1 s later (the fence's unit test's fish).
    let swim_2hz = Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 0.0,
    };
    let gliding = FlightStart::after(
        &FishParams::default(),
        Pose {
            x_m: 0.6,
            y_m: 0.5,
            heading_deg: 0.0,
        },
        &[(swim_2hz, 2.0), (Gait::Stop, 1.5)],
    )
    .unwrap();
    let goto_mid = MissionRequest::Goto { x_m: 1.0, y_m: 0.5 };
    c.bench_function("judge_refused_with_advice_for_later", |b| {
        b.iter(|| std::hint::black_box(judge(&gliding, goto_mid, &tank, &setup).0))
    });
    // The planner (issue 29): its primitives, flown once per fish model;
    // a braked turn that fits at once; a turn-around the lattice chains
    // (plan_tests' fish at (0.3, 0.2) m); a goto aimed to rest on its point.
    c.bench_function("plan_library", |b| {
        b.iter(|| std::hint::black_box(Library::new(&FishParams::default(), &setup).unwrap()))
    });
    let library = Library::new(&FishParams::default(), &setup).unwrap();
    let right_45 = MissionRequest::Turn {
        direction: TurnDirection::Right,
        angle_deg: 45.0,
    };
    c.bench_function("plan_turn_45_braked", |b| {
        b.iter(|| {
            std::hint::black_box(plan_mission(&mid, right_45, &tank, &setup, Some(&library)).0)
        })
    });
    let near_wall = start(0.3, 0.2, 0.0);
    let around = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 180.0,
    };
    c.bench_function("plan_turn_180_from_the_lattice", |b| {
        b.iter(|| {
            std::hint::black_box(plan_mission(&near_wall, around, &tank, &setup, Some(&library)).0)
        })
    });
    c.bench_function("plan_goto_to_rest_on_the_point", |b| {
        b.iter(|| {
            std::hint::black_box(plan_mission(&at_start, goto_mid, &tank, &setup, Some(&library)).0)
        })
    });
    // Sharing the tank: a fleet swim planned jointly, fish after fish, each
    // clear of the plans before it (as the missions service asks the twins):
    // 3 fish in lanes of the 2 x 1 m tank, 10 facing each other in 4 x 2 m.
    let swim = MissionRequest::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 30.0,
        bias_deg: 0.0,
        duration_s: Some(5.0),
        distance_m: None,
    };
    let three: Vec<FlightStart> = [0.25, 0.5, 0.75]
        .iter()
        .map(|&y| start(0.3, y, 0.0))
        .collect();
    c.bench_function("plan_fleet_swim_3_fish", |b| {
        b.iter(|| std::hint::black_box(plan_fleet(&three, swim, &tank, &setup)))
    });
    let big = Tank {
        length_m: 4.0,
        width_m: 2.0,
        ..Tank::default()
    };
    let big_setup = FlightSetup {
        walls: Some(shoal_twin::Walls::new(4.0, 2.0)),
        ..FlightSetup::default()
    };
    let ten: Vec<FlightStart> = [0.2, 0.6, 1.0, 1.4, 1.8]
        .iter()
        .flat_map(|&y| [start(0.6, y, 0.0), start(3.4, y, 180.0)])
        .collect();
    c.bench_function("plan_fleet_swim_10_fish_4x2", |b| {
        b.iter(|| std::hint::black_box(plan_fleet(&ten, swim, &big, &big_setup)))
    });
}

/// Plan `mission` for every fish in turn, each clear of those before it.
fn plan_fleet(
    fish: &[FlightStart],
    mission: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
) -> usize {
    let mut avoid: Vec<Reservation> = Vec::new();
    let mut accepted = 0;
    for (n, f) in fish.iter().enumerate() {
        let (_, _, plan) = plan_among(f, mission, tank, setup, None, &avoid);
        if let Some(plan) = plan {
            accepted += 1;
            let id = FishId::new(n as u8 + 1).unwrap();
            avoid.push(Reservation::of_path(id, &plan.path, 0.0));
        }
    }
    accepted
}

criterion_group!(benches, bench);
criterion_main!(benches);
