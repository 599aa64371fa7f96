//! Fly a mission in closed loop against the calibrated twin and print the track:
//! `cargo run -p shoal-missions --example fly -- turn 90` or `-- goto 1.2 0.7`.
use shoal_missions::control::{ControlParams, Pose};
use shoal_missions::predict;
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
    let start = Pose {
        x_m: 0.3,
        y_m: 0.5,
        heading_deg: 0.0,
    };
    let mut n = 0u64;
    let flight = predict::fly(
        req,
        start,
        ControlParams::default(),
        &FishParams::default(),
        100.0,
        |t, s| {
            n += 1;
            if n.is_multiple_of(25) {
                println!(
                    "t={t:5.2} x={:.2} y={:.2} h={:7.1} v={:.2}",
                    s.x_m, s.y_m, s.heading_unwrapped_deg, s.speed_m_s
                );
            }
        },
    )
    .expect("the calibrated twin");
    let s = flight.twin.state();
    println!(
        "t={:5.2} {:?}; at rest at x={:.2} y={:.2} h={:.1}",
        flight.t_s, flight.end, s.x_m, s.y_m, s.heading_unwrapped_deg
    );
}
