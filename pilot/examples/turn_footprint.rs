//! The footprint of turning on the calibrated twin: for beat angle, beat and
//! restore times, how far one turn cycle turns the fish and how far it then
//! travels (to rest). `cargo run --release -p shoal-pilot --example turn_footprint`
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, TurnDirection, Twin};

fn main() {
    let p = FishParams::default();
    println!("beat_deg beat_s restore_s cycles: turned_deg travel_to_rest_m (heading at rest)");
    for beat_s in [0.167, 0.4, 0.8] {
        for restore_s in [0.2, 0.541, 1.5] {
            for a in [30.0, 60.0, 80.0] {
                for cycles in [1usize, 3] {
                    let mut twin = Twin::new(p.clone()).unwrap();
                    let mut g = GaitGenerator::new(p.active_body);
                    g.set_with_blend(
                        Gait::Turn {
                            direction: TurnDirection::Left,
                            beat_angle_deg: a,
                            beat_s,
                            restore_s,
                        },
                        0.0,
                    );
                    let n = ((beat_s + restore_s) * 50.0).round() as usize * cycles;
                    let mut far: f64 = 0.0;
                    for i in 0..(n + 3000) {
                        if i == n {
                            g.set_with_blend(Gait::Stop, 0.0);
                        }
                        let s = twin.step(g.next_servo_deg(), 0.02);
                        far = far.max(s.x_m.hypot(s.y_m));
                    }
                    let s = twin.state();
                    println!(
                        "{a:4.0} {beat_s:.3} {restore_s:.3} {cycles}: {:7.1} deg  {:.3} m (max {:.3})",
                        s.heading_unwrapped_deg,
                        s.x_m.hypot(s.y_m),
                        far
                    );
                }
            }
        }
    }
}
