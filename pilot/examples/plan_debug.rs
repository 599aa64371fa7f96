//! The planner's library of motion primitives for the default fish (where
//! each leaves the fish at rest, how long it takes, how far it strays), and
//! what the planner makes of a few asks from the middle of the tank.
//! `cargo run --release -p shoal-pilot --example plan_debug`
use shoal_pilot::plan::plan_mission;
use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::Pose;
use shoal_proto::messages::MissionRequest;
use shoal_proto::Tank;
use shoal_twin::{FishParams, TurnDirection};

fn main() {
    let p = FishParams::default();
    let setup = FlightSetup::default();
    let tank = Tank::default();
    let library = shoal_pilot::plan::Library::new(&p, &setup).unwrap();
    for q in &library.primitives {
        let ex = q
            .path
            .iter()
            .map(|(x, y, _)| x.hypot(*y))
            .fold(0.0, f64::max);
        eprintln!(
            "{:?}: end ({:+.2}, {:+.2}, {:+.0}) in {:.1} s, excursion {:.2}",
            q.kind, q.end.0, q.end.1, q.end.2, q.duration_s, ex
        );
    }
    for (x, y, h, ask) in [
        (0.3, 0.5, 0.0, MissionRequest::Goto { x_m: 1.0, y_m: 0.5 }),
        (1.0, 0.5, 0.0, MissionRequest::Goto { x_m: 0.5, y_m: 0.3 }),
        (1.0, 0.5, 0.0, MissionRequest::Goto { x_m: 1.5, y_m: 0.7 }),
        (
            1.0,
            0.5,
            90.0,
            MissionRequest::Goto {
                x_m: 1.0,
                y_m: 0.87,
            },
        ),
        (
            1.0,
            0.5,
            0.0,
            MissionRequest::Turn {
                direction: TurnDirection::Left,
                angle_deg: 180.0,
            },
        ),
        (
            1.0,
            0.5,
            0.0,
            MissionRequest::Turn {
                direction: TurnDirection::Right,
                angle_deg: 45.0,
            },
        ),
    ] {
        let start = FlightStart::at_rest(
            &p,
            Pose {
                x_m: x,
                y_m: y,
                heading_deg: h,
            },
        )
        .unwrap();
        eprintln!("from ({x}, {y}) {h}: {ask:?}");
        let library = shoal_pilot::plan::Library::new(&p, &setup).unwrap();
        let (v, _, plan) = plan_mission(&start, ask, &tank, &setup, Some(&library));
        eprintln!(" -> {v:?} {:?}", plan.map(|p| (p.why, p.steps)));
    }
}
