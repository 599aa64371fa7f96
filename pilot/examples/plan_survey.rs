//! What the planner makes of turns and gotos from a grid of poses at least
//! 0.3 m from every wall of the 2 m x 1 m tank (O' and the whole outline),
//! at rest, swimming (2 s of a 2 Hz / 40 deg swim) and gliding (1.5 s into
//! the glide after it): how many are planned, how well the twin predicts
//! the plan meets the ask (a turn's heading, where a goto's fish comes to
//! rest), its wall contact, and what planning cost.
//! `cargo run --release -p shoal-pilot --example plan_survey [-- --fence]`
//! (`--fence`: the fence alone, as before the planner: the one program
//! the controller would run).
use shoal_pilot::plan::plan_mission;
use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::Pose;
use shoal_proto::messages::{FenceVerdict, MissionRequest};
use shoal_proto::Tank;
use shoal_twin::{FishParams, Gait, TurnDirection, Walls};

fn main() {
    let fence_only = std::env::args().any(|a| a == "--fence");
    let tank = Tank::default();
    let setup = FlightSetup::default();
    let walls = Walls::default();
    let p = FishParams::default();
    let t = std::time::Instant::now();
    let library = shoal_pilot::plan::Library::new(&p, &setup).unwrap();
    println!(
        "library: {} primitives in {:.0} ms",
        library.primitives.len(),
        t.elapsed().as_secs_f64() * 1e3
    );
    let swim = Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 0.0,
    };
    let states: [(&str, Vec<(Gait, f64)>); 3] = [
        ("rest", vec![]),
        ("swimming", vec![(swim, 2.0)]),
        ("gliding", vec![(swim, 2.0), (Gait::Stop, 1.5)]),
    ];
    let mut asks = Vec::new();
    for a in [45.0, 90.0, 180.0] {
        for d in [TurnDirection::Left, TurnDirection::Right] {
            asks.push(MissionRequest::Turn {
                direction: d,
                angle_deg: a,
            });
        }
    }
    for (x, y) in [
        (1.0, 0.5),
        (0.5, 0.3),
        (1.5, 0.7),
        (0.13, 0.5),
        (1.87, 0.13),
        (1.0, 0.87),
    ] {
        asks.push(MissionRequest::Goto { x_m: x, y_m: y });
    }
    let (mut total, mut planned, mut met_turn, mut met_goto, mut touched) = (0, 0, 0, 0, 0);
    let (mut turns, mut gotos) = (0, 0);
    let mut times = Vec::new();
    let mut goto_err = Vec::new();
    let mut turn_err = Vec::new();
    let mut whys = std::collections::BTreeMap::<String, u32>::new();
    let mut refused = std::collections::BTreeMap::<String, u32>::new();
    for (name, program) in &states {
        for x in [0.45, 0.7, 1.0, 1.3, 1.55] {
            for y in [0.4, 0.5, 0.6] {
                for h in [0.0, 45.0, 90.0, 135.0, 180.0, -90.0, -45.0, -135.0] {
                    let pose = Pose {
                        x_m: x,
                        y_m: y,
                        heading_deg: h,
                    };
                    let start = FlightStart::after(&p, pose, program).unwrap();
                    let gaps = walls.gaps_m(&start.twin);
                    if gaps.iter().any(|g| *g < 0.3) {
                        continue;
                    }
                    let s = start.twin.state();
                    let h0 = start.mean_heading_deg.unwrap_or(s.heading_unwrapped_deg);
                    for ask in &asks {
                        total += 1;
                        let t = std::time::Instant::now();
                        let (v, f, plan) = if fence_only {
                            let (v, f) = shoal_pilot::judge(&start, *ask, &tank, &setup);
                            let end = f.end_point();
                            let plan = shoal_proto::messages::Plan {
                                steps: vec![],
                                path: vec![],
                                end,
                                steps_end_s: end.t_s,
                                candidates: 1,
                                why: "the fence alone".into(),
                            };
                            (v, f, Some(plan))
                        } else {
                            plan_mission(&start, *ask, &tank, &setup, Some(&library))
                        };
                        times.push(t.elapsed().as_secs_f64() * 1e3);
                        let Some(plan) = plan.filter(|_| matches!(v, FenceVerdict::Fits)) else {
                            let k = match ask {
                                MissionRequest::Goto { x_m, y_m } => {
                                    format!("{name} goto ({x_m}, {y_m})")
                                }
                                MissionRequest::Turn { angle_deg, .. } => {
                                    format!("{name} turn {angle_deg}")
                                }
                                _ => format!("{name} {}", ask.kind()),
                            };
                            *refused.entry(k).or_default() += 1;
                            continue;
                        };
                        planned += 1;
                        *whys
                            .entry(
                                plan.why
                                    .split(':')
                                    .next()
                                    .unwrap()
                                    .chars()
                                    .take(40)
                                    .collect(),
                            )
                            .or_default() += 1;
                        if f.contact_s > 0.0 {
                            touched += 1;
                        }
                        let e = f.end_point();
                        match *ask {
                            MissionRequest::Turn {
                                direction,
                                angle_deg,
                            } => {
                                turns += 1;
                                // Either way round: a left 180 ends where a right 180 does.
                                let err = shoal_pilot::control::wrap_deg(
                                    e.mean_heading_deg - h0 - direction.sign() * angle_deg,
                                )
                                .abs();
                                turn_err.push(err);
                                if err <= 10.0 {
                                    met_turn += 1;
                                }
                            }
                            MissionRequest::Goto { x_m, y_m } => {
                                gotos += 1;
                                let err = (e.x_m - x_m).hypot(e.y_m - y_m);
                                goto_err.push(err);
                                if err <= 0.06 {
                                    met_goto += 1;
                                }
                            }
                            _ => {}
                        }
                    }
                }
            }
        }
    }
    let pct = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "asks {total}: planned {planned} ({:.1} %), touching a wall {touched}",
        100.0 * planned as f64 / total as f64
    );
    println!(
        "turns planned {turns}: within 10 deg {met_turn}, error p50 {:.1} p90 {:.1} deg",
        pct(&mut turn_err, 0.5),
        pct(&mut turn_err, 0.9)
    );
    println!(
        "gotos planned {gotos}: at rest within 0.06 m {met_goto}, error p50 {:.3} p90 {:.3} m",
        pct(&mut goto_err, 0.5),
        pct(&mut goto_err, 0.9)
    );
    println!(
        "planning ms: p50 {:.1} p90 {:.1} p99 {:.1} max {:.1}",
        pct(&mut times, 0.5),
        pct(&mut times, 0.9),
        pct(&mut times, 0.99),
        pct(&mut times, 1.0)
    );
    println!("plans chosen: {whys:?}");
    println!("refused: {refused:?}");
}
