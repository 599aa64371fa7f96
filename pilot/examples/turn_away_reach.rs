//! How little a fish at rest can move towards the wall it faces while it
//! turns away: from rest heading +x, the furthest any point of its outline
//! goes forward (towards a wall square ahead) over the turn and the coast to
//! rest, against how far its heading turned. The turn controller's own turns,
//! then 216 open-loop beat programs (beat angle, beat and restore times,
//! 2-5 cycles), and the best program for each heading change. Measured
//! (2026-12-24): no program turns 90 deg with less than ~0.22 m of forward
//! reach, so a fish at rest closer than that to a wall it faces cannot turn
//! away without touching it; the fence's ways back need ~0.3 m
//! (`--example wall_room`, `fence::ROOM_AHEAD_M`).
//! `cargo run --release -p shoal-pilot --example turn_away_reach`
use shoal_pilot::control::{ControlParams, Controller, Pose, Step};
use shoal_proto::messages::MissionRequest;
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, TurnDirection, Twin, Walls};

/// Open water, with the fish in the middle of a tank so large that its
/// walls only measure the outline's reach.
const MIDDLE_M: f64 = 50.0;
const DT_S: f64 = 0.02;

fn main() {
    let p = FishParams::default();
    println!("turn controller from rest: asked, turned (deg at rest), forward reach (m)");
    for angle_deg in [45.0, 90.0, 135.0, 180.0] {
        let mut ctl = Controller::new(
            MissionRequest::Turn {
                direction: TurnDirection::Left,
                angle_deg,
            },
            ControlParams::default(),
        );
        let first = ctl.first_gait();
        ctl.started_with(first);
        let (turned, reach) = fly(&p, first, |t, pose| ctl.step(t, Some(pose)));
        println!("  {angle_deg:5.0} {turned:7.1} {reach:6.3}");
    }
    let mut programs = Vec::new();
    for beat_angle_deg in [60.0, 70.0, 80.0] {
        for beat_s in [0.05, 0.1, 0.167] {
            for restore_s in [0.4, 0.541, 0.8, 1.2, 2.0, 3.0] {
                for cycles in [2.0, 3.0, 4.0, 5.0] {
                    let gait = Gait::Turn {
                        direction: TurnDirection::Left,
                        beat_angle_deg,
                        beat_s,
                        restore_s,
                    };
                    let run_s = cycles * (beat_s + restore_s);
                    let (turned, reach) = fly(&p, gait, |t, _| {
                        if t < run_s {
                            Step::Run(None)
                        } else {
                            Step::Done(Gait::Stop)
                        }
                    });
                    let name = format!(
                        "{beat_angle_deg} deg in {beat_s} s, restore {restore_s} s, x{cycles}"
                    );
                    programs.push((name, turned, reach));
                }
            }
        }
    }
    println!("open-loop beat programs: least forward reach that turns at least ...");
    for at_least in [45.0, 90.0, 135.0, 180.0] {
        let best = programs
            .iter()
            .filter(|(_, turned, _)| *turned >= at_least)
            .min_by(|a, b| a.2.total_cmp(&b.2));
        match best {
            Some((name, turned, reach)) => {
                println!("  {at_least:5.0} deg: {reach:.3} m ({name}: {turned:.1} deg)")
            }
            None => println!("  {at_least:5.0} deg: none of them"),
        }
    }
}

/// From rest heading +x, `first` at once, then `drive` every other servo
/// frame until it is done, then the tail straight until the fish is at rest
/// (at most 60 s). Returns the heading turned at rest (deg) and the outline's
/// furthest reach forward (m).
fn fly(p: &FishParams, first: Gait, mut drive: impl FnMut(f64, Pose) -> Step) -> (f64, f64) {
    let walls = Walls::new(2.0 * MIDDLE_M, 2.0 * MIDDLE_M);
    let mut twin = Twin::new(p.clone()).expect("the calibrated twin");
    twin.set_pose(MIDDLE_M, MIDDLE_M, 0.0);
    // The gap to the wall at x = 2 MIDDLE_M, the one the fish faces.
    let ahead = |twin: &Twin| walls.gaps_m(twin)[1];
    let start_gap = ahead(&twin);
    let mut least_gap = start_gap;
    let mut gen = GaitGenerator::new(p.active_body);
    gen.set(first);
    let (mut t, mut n, mut done_at) = (0.0, 0u64, None::<f64>);
    while t < 120.0 {
        let s = twin.step(gen.next_servo_deg(), DT_S).clone();
        t += DT_S;
        n += 1;
        least_gap = least_gap.min(ahead(&twin));
        match done_at {
            None if n.is_multiple_of(2) => {
                let pose = Pose {
                    x_m: s.x_m,
                    y_m: s.y_m,
                    heading_deg: s.heading_deg,
                };
                match drive(t, pose) {
                    Step::Run(Some(g)) => gen.set(g),
                    Step::Run(None) => {}
                    Step::Done(g) => {
                        gen.set(g);
                        done_at = Some(t);
                    }
                    Step::Fail(why) => panic!("the controller failed: {why}"),
                }
            }
            None => {}
            Some(t0) => {
                let at_rest = s.speed_m_s < 0.005 && s.yaw_rate_deg_s.abs() < 1.0;
                if (t - t0 > 2.0 && at_rest) || t - t0 > 60.0 {
                    break;
                }
            }
        }
    }
    (twin.state().heading_unwrapped_deg, start_gap - least_gap)
}
