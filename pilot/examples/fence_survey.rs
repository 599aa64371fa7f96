//! What the fence makes of common missions from a grid of poses in the 2 m x
//! 1 m tank, from rest: `cargo run --release -p shoal-pilot --example fence_survey`.
use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::{judge, Pose};
use shoal_proto::messages::{FenceVerdict, MissionRequest};
use shoal_proto::Tank;
use shoal_twin::{FishParams, TurnDirection};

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
        ])
        .collect();
    let mut counts = std::collections::BTreeMap::<String, [u32; 3]>::new();
    for x in [0.3, 0.6, 1.0, 1.4, 1.7] {
        for y in [0.15, 0.3, 0.5, 0.7, 0.85] {
            for h in [0.0, 90.0, 180.0, -90.0] {
                let start = FlightStart::at_rest(
                    &FishParams::default(),
                    Pose {
                        x_m: x,
                        y_m: y,
                        heading_deg: h,
                    },
                )
                .unwrap();
                for (name, m) in &missions {
                    let (v, _) = judge(&start, *m, &tank, &setup);
                    let c = counts.entry(name.clone()).or_default();
                    match v {
                        FenceVerdict::Fits => c[0] += 1,
                        FenceVerdict::CutShort { .. } => c[1] += 1,
                        FenceVerdict::Refused { .. } => c[2] += 1,
                    }
                }
            }
        }
    }
    println!("mission           fits  cut  refused  (of 100 poses at rest)");
    for (name, [f, c, r]) in counts {
        println!("{name:16} {f:5} {c:4} {r:8}");
    }
}
