//! What the fence makes of common missions from a grid of poses in the 2 m x
//! 1 m tank, from rest and from motion (after 2 s of a 2 Hz / 40 deg swim,
//! and 1.5 s into the glide after it): how many fit, are cut short, or are
//! refused with a mission to do instead (the advice) or without one, and
//! whether the advice, flown, fits as advised and touches a wall on the way
//! (a way back may brush it); with the time the verdicts took. `cargo run --release -p shoal-pilot --example fence_survey`.
use shoal_pilot::fence::{room_short_at_rest_m, ROOM_AHEAD_M};
use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::{judge, Pose};
use shoal_proto::messages::{FenceVerdict, MissionRequest};
use shoal_proto::Tank;
use shoal_twin::{FishParams, Gait, TurnDirection};

#[derive(Default)]
struct Count {
    fits: u32,
    cut: u32,
    advised: u32,
    /// Of the advice, how much is to be taken once the fish has coasted on
    /// (judged from where the twin predicts it then).
    advice_later: u32,
    advice_fits: u32,
    advice_touches: u32,
    /// Predicted seconds touching a wall: of what fits (or is cut short) as
    /// asked, and of the advice, flown.
    contact_s: f64,
    advice_contact_s: f64,
    /// Advice that leaves the fish at rest facing a wall with less than
    /// `ROOM_AHEAD_M` to turn back in.
    advice_no_room: u32,
    dead_end: u32,
}

fn main() {
    let tank = Tank::default();
    let setup = FlightSetup::default();
    let missions: Vec<(String, MissionRequest)> = [20.0, 45.0, 90.0, 180.0]
        .iter()
        .flat_map(|&a| {
            [(TurnDirection::Left, "L"), (TurnDirection::Right, "R")].map(|(d, n)| {
                (
                    format!("turn {n}{a:.0}"),
                    MissionRequest::Turn {
                        direction: d,
                        angle_deg: a,
                    },
                )
            })
        })
        .chain([
            (
                "swim 2Hz/40 10s".to_string(),
                MissionRequest::Swim {
                    frequency_hz: 2.0,
                    amplitude_deg: 40.0,
                    bias_deg: 0.0,
                    duration_s: Some(10.0),
                    distance_m: None,
                },
            ),
            (
                "goto mid".to_string(),
                MissionRequest::Goto { x_m: 1.0, y_m: 0.5 },
            ),
            (
                "goto (0.4, 0.7)".to_string(),
                MissionRequest::Goto { x_m: 0.4, y_m: 0.7 },
            ),
            (
                "goto (1.7, 0.2)".to_string(),
                MissionRequest::Goto { x_m: 1.7, y_m: 0.2 },
            ),
        ])
        .collect();
    let swim = Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 0.0,
    };
    let programs: [(&str, Vec<(Gait, f64)>); 3] = [
        ("at rest", vec![]),
        ("swimming", vec![(swim, 2.0)]),
        ("gliding", vec![(swim, 2.0), (Gait::Stop, 1.5)]),
    ];
    let mut counts = std::collections::BTreeMap::<String, Count>::new();
    let (mut verdicts, mut seconds, mut starts) = (0u32, 0.0, 0u32);
    for (state, program) in &programs {
        for x in [0.3, 0.6, 1.0, 1.4, 1.7] {
            for y in [0.15, 0.3, 0.5, 0.7, 0.85] {
                for h in [0.0, 90.0, 180.0, -90.0] {
                    let pose = Pose {
                        x_m: x,
                        y_m: y,
                        heading_deg: h,
                    };
                    let from = FlightStart::after(&FishParams::default(), pose, program).unwrap();
                    // A swim that took the fish out of the tank is no start.
                    let s = from.twin.state();
                    if !(0.05..tank.length_m - 0.05).contains(&s.x_m)
                        || !(0.05..tank.width_m - 0.05).contains(&s.y_m)
                    {
                        continue;
                    }
                    starts += 1;
                    for (name, m) in &missions {
                        let t0 = std::time::Instant::now();
                        let (v, asked) = judge(&from, *m, &tank, &setup);
                        seconds += t0.elapsed().as_secs_f64();
                        verdicts += 1;
                        let c = counts.entry(format!("{state:9} {name}")).or_default();
                        match v {
                            FenceVerdict::Fits => {
                                c.fits += 1;
                                c.contact_s += asked.contact_s;
                            }
                            FenceVerdict::CutShort { .. } => {
                                c.cut += 1;
                                c.contact_s += asked.contact_s;
                            }
                            FenceVerdict::Refused {
                                instead: Some(instead),
                                instead_after_s,
                                ..
                            } => {
                                c.advised += 1;
                                let then = match instead_after_s {
                                    Some(after_s) => {
                                        c.advice_later += 1;
                                        from.later(after_s, &setup)
                                    }
                                    None => from.clone(),
                                };
                                let (again, flight) = judge(&then, instead, &tank, &setup);
                                if !matches!(again, FenceVerdict::Refused { .. }) {
                                    c.advice_fits += 1;
                                }
                                if flight.first_contact.is_some() {
                                    c.advice_touches += 1;
                                }
                                c.advice_contact_s += flight.contact_s;
                                if room_short_at_rest_m(&flight) > 0.0 {
                                    c.advice_no_room += 1;
                                }
                            }
                            FenceVerdict::Refused { instead: None, .. } => c.dead_end += 1,
                        }
                    }
                }
            }
        }
    }
    println!("{starts} starts in the tank; per mission and start state:");
    println!(
        "state     mission           fits  cut  refused: advised (advice fits, touches)  without advice; predicted contact"
    );
    let mut total = Count::default();
    for (name, c) in &counts {
        println!(
            "{name:27} {:5} {:4} {:9} ({:3}, {:3}) {:17}  contact {:5.1} s, advice {:5.1} s",
            c.fits,
            c.cut,
            c.advised,
            c.advice_fits,
            c.advice_touches,
            c.dead_end,
            c.contact_s,
            c.advice_contact_s
        );
        total.fits += c.fits;
        total.cut += c.cut;
        total.advised += c.advised;
        total.advice_later += c.advice_later;
        total.advice_fits += c.advice_fits;
        total.advice_touches += c.advice_touches;
        total.dead_end += c.dead_end;
        total.contact_s += c.contact_s;
        total.advice_contact_s += c.advice_contact_s;
        total.advice_no_room += c.advice_no_room;
    }
    println!(
        "all: {} fit, {} cut short, {} refused with advice ({} of it to take once the fish has coasted on; {} fits as advised, {} predicted to touch a wall), {} refused without; {verdicts} verdicts in {seconds:.1} s ({:.1} ms each)",
        total.fits,
        total.cut,
        total.advised,
        total.advice_later,
        total.advice_fits,
        total.advice_touches,
        total.dead_end,
        1e3 * seconds / f64::from(verdicts)
    );
    println!(
        "predicted wall contact: {:.1} s over the missions that fit or are cut short, {:.1} s over the advice",
        total.contact_s, total.advice_contact_s
    );
    println!(
        "advice that leaves the fish at rest facing a wall with less than {ROOM_AHEAD_M} m of room: {}",
        total.advice_no_room
    );
}
