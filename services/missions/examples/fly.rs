//! Fly a mission in closed loop against the calibrated twin and print the track:
//! `cargo run -p shoal-missions --example fly -- turn 90` or `-- goto 1.2 0.7`.
use shoal_missions::control::{ControlParams, Controller, Pose, Step};
use shoal_proto::messages::MissionRequest;
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, TurnDirection, Twin};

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
    let p = FishParams::default();
    let mut twin = Twin::new(p.clone()).unwrap();
    twin.set_pose(0.3, 0.5, 0.0);
    let mut g = GaitGenerator::new(p.active_body);
    let mut ctl = Controller::new(req, ControlParams::default());
    g.set(ctl.first_gait());
    ctl.started_with(ctl.first_gait());
    for n in 1..=5000u64 {
        let s = twin.step(g.next_servo_deg(), 0.02).clone();
        let t = n as f64 * 0.02;
        if n % 25 == 0 {
            println!(
                "t={t:5.2} x={:.2} y={:.2} h={:7.1} v={:.2}",
                s.x_m, s.y_m, s.heading_unwrapped_deg, s.speed_m_s
            );
        }
        if n % 2 == 0 {
            match ctl.step(
                t,
                Some(Pose {
                    x_m: s.x_m,
                    y_m: s.y_m,
                    heading_deg: s.heading_deg,
                }),
            ) {
                Step::Run(Some(gait)) => {
                    println!("t={t:5.2} -> {gait:?}");
                    g.set(gait)
                }
                Step::Run(None) => {}
                end => {
                    println!(
                        "t={t:5.2} {end:?} at x={:.2} y={:.2} h={:.1}",
                        s.x_m, s.y_m, s.heading_unwrapped_deg
                    );
                    return;
                }
            }
        }
    }
}
