//! Gotos from a grid of rest poses (6 x 3 positions x 4 headings) to five
//! points inside the 2 m x 1 m tank, on the calibrated twin with its walls:
//! how many the fence lets through, how many of those the controller does
//! not finish in the flight's 60 s, and where the ones it finishes end (the
//! distance to the point and the speed when the mission ends). A wider test
//! of a goto controller than `goto_survey` (which has moving starts, but
//! only seven): `cargo run --release -p shoal-pilot --example goto_grid
//! [-- --list]` (`--list`: every goto's verdict, one per line, to diff two
//! controllers).
use shoal_pilot::predict::{fly, FlightSetup, FlightStart};
use shoal_pilot::{judge, Pose};
use shoal_proto::messages::{FenceVerdict, MissionRequest};
use shoal_proto::stats::percentile;
use shoal_proto::Tank;
use shoal_twin::FishParams;

fn main() {
    let list = std::env::args().any(|a| a == "--list");
    let tank = Tank::default();
    let setup = FlightSetup::default();
    let (mut arrival_m, mut speed_m_s) = (Vec::new(), Vec::new());
    let (mut asked, mut fits, mut not_done, mut off) = (0, 0, 0, 0);
    for x in [0.2, 0.5, 0.8, 1.1, 1.4, 1.8] {
        for y in [0.2, 0.5, 0.8] {
            for heading_deg in [0.0, 90.0, 180.0, 270.0] {
                let pose = Pose {
                    x_m: x,
                    y_m: y,
                    heading_deg,
                };
                let from = FlightStart::at_rest(&FishParams::default(), pose).unwrap();
                for (x_m, y_m) in [(1.0, 0.5), (0.5, 0.3), (1.5, 0.7), (0.3, 0.8), (1.7, 0.2)] {
                    asked += 1;
                    let goto = MissionRequest::Goto { x_m, y_m };
                    let (verdict, _) = judge(&from, goto, &tank, &setup);
                    if list {
                        let said = match &verdict {
                            FenceVerdict::Fits => "fits".to_string(),
                            FenceVerdict::Refused { reason, .. } => reason.clone(),
                            other => format!("{other:?}"),
                        };
                        println!("({x}, {y}) heading {heading_deg} -> ({x_m}, {y_m}): {said}");
                    }
                    if verdict != FenceVerdict::Fits {
                        continue;
                    }
                    fits += 1;
                    let flight = fly(&from, goto, &setup, |_, _| {});
                    let Some(end_s) = flight.end_s else {
                        not_done += 1;
                        continue;
                    };
                    let at_end = flight.point_at(end_s).unwrap();
                    let d = (at_end.x_m - x_m).hypot(at_end.y_m - y_m);
                    if d > 0.1 {
                        off += 1;
                    }
                    arrival_m.push(d);
                    speed_m_s.push(at_end.speed_m_s);
                }
            }
        }
    }
    println!(
        "{asked} gotos, {fits} fit, {not_done} of them not done in 60 s, {off} ended over 0.1 m off; \
         arrival p50/p90 {:.3}/{:.3} m at p50/p90 {:.3}/{:.3} m/s",
        percentile(&mut arrival_m.clone(), 0.5),
        percentile(&mut arrival_m, 0.9),
        percentile(&mut speed_m_s.clone(), 0.5),
        percentile(&mut speed_m_s, 0.9)
    );
}
