//! Small turns from rest, in open water, on the calibrated twin and on the
//! simulator's perturbed fish (`services/sim/src/physics.rs`: 5 % more surge
//! drag, 4 % more cross-flow drag, a 4 % stiffer tail): how far each turned
//! when its controller said done, over the second after, and at rest. Where a
//! turn's error comes from the controller and where from the stack around it
//! (the campaign measures on the sim's truth through the real stack):
//! `cargo run --release -p shoal-pilot --example small_turns`.
use shoal_pilot::predict::{self, FlightSetup, FlightStart};
use shoal_pilot::Pose;
use shoal_proto::messages::MissionRequest;
use shoal_twin::{FishParams, TurnDirection};

fn main() {
    let mut sim = FishParams::default();
    sim.hydro.surge_drag_coefficient *= 1.05;
    sim.hydro.crossflow_drag_coefficient *= 1.04;
    sim.tail.youngs_modulus_pa *= 1.04;
    let setup = FlightSetup {
        walls: None,
        ..Default::default()
    };
    let start = Pose {
        x_m: 1.0,
        y_m: 0.5,
        heading_deg: 0.0,
    };
    for (name, params) in [("twin", FishParams::default()), ("sim", sim)] {
        for angle_deg in [20.0, 25.0, 30.0, 35.0, 40.0, 50.0, 60.0] {
            for direction in [TurnDirection::Left, TurnDirection::Right] {
                let from = FlightStart::at_rest(&params, start).expect("valid parameters");
                let request = MissionRequest::Turn {
                    direction,
                    angle_deg,
                };
                let mut headings: Vec<(f64, f64)> = Vec::new();
                let f = predict::fly(&from, request, &setup, |t, s| {
                    headings.push((t, s.heading_unwrapped_deg))
                });
                let end = f.end_s.unwrap_or(f64::NAN);
                let sign = direction.sign();
                let at_end = headings
                    .iter()
                    .find(|h| h.0 >= end)
                    .map_or(f64::NAN, |h| h.1);
                let after: Vec<f64> = headings
                    .iter()
                    .filter(|h| (end..=end + 1.0).contains(&h.0))
                    .map(|h| h.1)
                    .collect();
                let mean_after = after.iter().sum::<f64>() / after.len().max(1) as f64;
                println!(
                    "{name} {direction:?} {angle_deg}: {:?} at {end:.1} s; turned {:.1} deg then, \
                     {:.1} over the next second, {:.1} at rest",
                    f.end,
                    sign * at_end,
                    sign * mean_after,
                    sign * f.twin.state().heading_unwrapped_deg
                );
            }
        }
    }
}
