//! Fly a mission in closed loop against the calibrated twin in the 2 m x 1 m
//! tank and print the track and the fence's verdict:
//! `cargo run -p shoal-pilot --example fly -- turn 90` or `-- goto 1.2 0.7`.
use shoal_pilot::predict::{self, FlightSetup, FlightStart};
use shoal_pilot::Pose;
use shoal_proto::messages::MissionRequest;
use shoal_twin::{FishParams, TurnDirection};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize| {
        args.get(i)
            .and_then(|a| a.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    let req = match args.first().map(String::as_str) {
        Some("goto") => MissionRequest::Goto {
            x_m: num(1),
            y_m: num(2),
        },
        _ => MissionRequest::Turn {
            direction: TurnDirection::Left,
            angle_deg: num(1).max(1.0),
        },
    };
    // The start pose: SHOAL_FLY_FROM="x y heading", default the start pose.
    let from: Vec<f64> = std::env::var("SHOAL_FLY_FROM")
        .unwrap_or_else(|_| "0.3 0.5 0".into())
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    let start = Pose {
        x_m: from.first().copied().unwrap_or(0.3),
        y_m: from.get(1).copied().unwrap_or(0.5),
        heading_deg: from.get(2).copied().unwrap_or(0.0),
    };
    let from = FlightStart::at_rest(&FishParams::default(), start).expect("the calibrated twin");
    let setup = FlightSetup::default();
    let mut n = 0u64;
    let flight = predict::fly(&from, req, &setup, |t, s| {
        n += 1;
        if n.is_multiple_of(25) {
            println!(
                "t={t:5.2} x={:.2} y={:.2} h={:7.1} v={:.2}",
                s.x_m, s.y_m, s.heading_unwrapped_deg, s.speed_m_s
            );
        }
    });
    let s = flight.twin.state();
    println!(
        "{:?} at {:?} s; at rest at x={:.2} y={:.2} h={:.1}",
        flight.end, flight.end_s, s.x_m, s.y_m, s.heading_unwrapped_deg
    );
    let (verdict, _) = shoal_pilot::judge(&from, req, &shoal_proto::Tank::default(), &setup);
    println!("fence: {verdict:?}");
}
