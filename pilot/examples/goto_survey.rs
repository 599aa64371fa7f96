//! Gotos from rest and from motion, to points 0.1 m inside the walls of the
//! 2 m x 1 m tank, flown in closed loop on the calibrated twin with its
//! walls: the fence's verdict, where the mission ended (distance to the point,
//! speed) and where the fish came to rest. What the goto controller and the
//! fence are tuned on (issue 12.4):
//! `cargo run --release -p shoal-pilot --example goto_survey`.
use shoal_pilot::predict::{fly, FlightSetup, FlightStart};
use shoal_pilot::{judge, Pose};
use shoal_proto::messages::{FenceVerdict, MissionRequest};
use shoal_proto::stats::percentile;
use shoal_proto::Tank;
use shoal_twin::{FishParams, Gait, TurnDirection};

fn main() {
    let tank = Tank::default();
    let setup = FlightSetup::default();
    let swim = Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 0.0,
    };
    // Start states: (name, pose the program starts from, program).
    let starts: Vec<(&str, Pose, Vec<(Gait, f64)>)> = vec![
        ("rest at start pose", pose(0.3, 0.5, 0.0), vec![]),
        ("rest mid, facing -x", pose(1.0, 0.5, 180.0), vec![]),
        ("rest facing wall", pose(1.8, 0.5, 0.0), vec![]),
        ("rest in corner", pose(0.2, 0.15, -135.0), vec![]),
        ("swimming 2 Hz", pose(0.4, 0.5, 0.0), vec![(swim, 2.0)]),
        (
            "gliding",
            pose(0.4, 0.4, 20.0),
            vec![(swim, 2.0), (Gait::Stop, 1.5)],
        ),
        (
            "mid-turn",
            pose(1.0, 0.5, 90.0),
            vec![(Gait::paper_turn(TurnDirection::Left), 1.0)],
        ),
    ];
    let targets = [
        (0.1, 0.1),
        (1.9, 0.9),
        (1.0, 0.5),
        (0.5, 0.8),
        (1.6, 0.2),
        (0.1, 0.9),
        (1.9, 0.1),
    ];
    let (mut arrive, mut speed, mut rest) = (Vec::new(), Vec::new(), Vec::new());
    let (mut refused, mut failed, mut n) = (0, 0, 0);
    for (name, p0, program) in &starts {
        let from = FlightStart::after(&FishParams::default(), *p0, program).unwrap();
        let s = from.twin.state();
        for &(x_m, y_m) in &targets {
            n += 1;
            let req = MissionRequest::Goto { x_m, y_m };
            let (verdict, _) = judge(&from, req, &tank, &setup);
            let f = fly(&from, req, &setup, |_, _| {});
            let end_t = f.end_s.unwrap_or(f64::NAN);
            let at_end = f.point_at(end_t).unwrap();
            let d_end = (at_end.x_m - x_m).hypot(at_end.y_m - y_m);
            let e = f.end_point();
            let d_rest = (e.x_m - x_m).hypot(e.y_m - y_m);
            let ok = matches!(f.end, shoal_pilot::Step::Done(_));
            if ok {
                arrive.push(d_end);
                speed.push(at_end.speed_m_s);
                rest.push(d_rest);
            } else {
                failed += 1;
            }
            let v = match &verdict {
                FenceVerdict::Fits => "fits".to_string(),
                FenceVerdict::Refused { reason, .. } => {
                    refused += 1;
                    format!("REFUSED {reason}")
                }
                other => format!("{other:?}"),
            };
            println!(
                "{name:22} ({:.2},{:.2} v {:.2}) -> ({x_m:.1},{y_m:.1}): {} end {end_t:5.1} s {d_end:.3} m at {:.3} m/s; rest {d_rest:.3} m after {:.0} s, least clearance {:.3}; {v}",
                s.x_m, s.y_m, s.speed_m_s,
                if ok { "done" } else { "NOT DONE" },
                at_end.speed_m_s, e.t_s, f.least_clearance_m
            );
        }
    }
    println!(
        "{n} gotos: {refused} refused, {failed} not done; arrival p50/p90 {:.3}/{:.3} m at p50/p90 {:.3}/{:.3} m/s; at rest p50/p90 {:.3}/{:.3} m",
        percentile(&mut arrive.clone(), 0.5),
        percentile(&mut arrive, 0.9),
        percentile(&mut speed.clone(), 0.5),
        percentile(&mut speed, 0.9),
        percentile(&mut rest.clone(), 0.5),
        percentile(&mut rest, 0.9),
    );
}

fn pose(x_m: f64, y_m: f64, heading_deg: f64) -> Pose {
    Pose {
        x_m,
        y_m,
        heading_deg,
    }
}
