//! Gotos from a grid of rest poses (6 x 3 positions x 4 headings) to five
//! points inside the 2 m x 1 m tank, on the calibrated twin with its walls:
//! how many the fence lets through, how many of those the controller does
//! not finish in the flight's 60 s, and where the ones it finishes end (the
//! distance to the point and the speed when the mission ends, and where the
//! fish comes to rest after it). The same 360 gotos flown in open water (no
//! walls, no fence) judge the controller alone. A wider test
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
    let open_water = FlightSetup {
        walls: None,
        ..FlightSetup::default()
    };
    let (mut arrival_m, mut speed_m_s, mut rest_m) = (Vec::new(), Vec::new(), Vec::new());
    let mut open = OpenWater::default();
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
                    open.fly(&from, goto, &open_water);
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
                    let rest = flight.twin.state();
                    rest_m.push((rest.x_m - x_m).hypot(rest.y_m - y_m));
                }
            }
        }
    }
    println!(
        "{asked} gotos, {fits} fit, {not_done} of them not done in 60 s, {off} ended over 0.1 m off; \
         arrival p50/p90 {:.3}/{:.3} m at p50/p90 {:.3}/{:.3} m/s, at rest p50/p90 {:.3}/{:.3} m",
        percentile(&mut arrival_m.clone(), 0.5),
        percentile(&mut arrival_m, 0.9),
        percentile(&mut speed_m_s.clone(), 0.5),
        percentile(&mut speed_m_s, 0.9),
        percentile(&mut rest_m.clone(), 0.5),
        percentile(&mut rest_m, 0.9),
    );
    open.print("open water");
    // Short gotos, the hard ones (a fish that starts near its point has no
    // room to line up or slow down): from rest in the middle heading +x, to
    // points 0.2, 0.35 and 0.5 m away at every 30 deg of bearing.
    let mut short = OpenWater::default();
    let middle = FlightStart::at_rest(
        &FishParams::default(),
        Pose {
            x_m: 1.0,
            y_m: 0.5,
            heading_deg: 0.0,
        },
    )
    .unwrap();
    for r in [0.2, 0.35, 0.5] {
        for k in 0..12 {
            let b = (k as f64 * 30.0).to_radians();
            let goto = MissionRequest::Goto {
                x_m: 1.0 + r * b.cos(),
                y_m: 0.5 + r * b.sin(),
            };
            short.fly(&middle, goto, &open_water);
        }
    }
    short.print("short (36 from the middle)");
}

/// The controller alone: every goto of the grid in open water.
#[derive(Default)]
struct OpenWater {
    not_done: usize,
    arrival_m: Vec<f64>,
    speed_m_s: Vec<f64>,
    rest_m: Vec<f64>,
    time_s: Vec<f64>,
}

impl OpenWater {
    fn fly(&mut self, from: &FlightStart, goto: MissionRequest, setup: &FlightSetup) {
        let MissionRequest::Goto { x_m, y_m } = goto else {
            return;
        };
        let flight = fly(from, goto, setup, |_, _| {});
        let Some(end_s) = flight.end_s else {
            self.not_done += 1;
            return;
        };
        let at_end = flight.point_at(end_s).unwrap();
        self.arrival_m
            .push((at_end.x_m - x_m).hypot(at_end.y_m - y_m));
        self.speed_m_s.push(at_end.speed_m_s);
        self.time_s.push(end_s);
        let rest = flight.twin.state();
        self.rest_m.push((rest.x_m - x_m).hypot(rest.y_m - y_m));
    }

    fn print(&self, name: &str) {
        let p = |v: &[f64], q: f64| percentile(&mut v.to_vec(), q);
        println!(
            "{name}: {} done, {} not done in 60 s; arrival p50/p90 {:.3}/{:.3} m at \
             p50/p90 {:.3}/{:.3} m/s, at rest p50/p90 {:.3}/{:.3} m, time p50/p90 {:.1}/{:.1} s",
            self.arrival_m.len(),
            self.not_done,
            p(&self.arrival_m, 0.5),
            p(&self.arrival_m, 0.9),
            p(&self.speed_m_s, 0.5),
            p(&self.speed_m_s, 0.9),
            p(&self.rest_m, 0.5),
            p(&self.rest_m, 0.9),
            p(&self.time_s, 0.5),
            p(&self.time_s, 0.9),
        );
    }
}
