//! Net heading change of one beat+restore cycle from rest, by beat angle and beat
//! time, on the calibrated twin: what the turn controller's corrections rely on.
//! `cargo run -p shoal-pilot --example turn_gain`
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, TurnDirection, Twin};

fn main() {
    let p = FishParams::default();
    for beat_s in [0.167, 0.3, 0.5] {
        for a in [10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0] {
            let mut twin = Twin::new(p.clone()).unwrap();
            let mut g = GaitGenerator::new(p.active_body);
            g.set_with_blend(
                Gait::Turn {
                    direction: TurnDirection::Left,
                    beat_angle_deg: a,
                    beat_s,
                    restore_s: 0.541,
                },
                0.0,
            );
            let cycle = ((beat_s + 0.541) * 50.0) as usize;
            let mut hs = Vec::new();
            for i in 0..(cycle + 150) {
                if i == cycle {
                    g.set_with_blend(Gait::Stop, 0.0);
                }
                hs.push(twin.step(g.next_servo_deg(), 0.02).heading_unwrapped_deg);
            }
            let end = hs[cycle];
            let fin = *hs.last().unwrap();
            let max = hs.iter().cloned().fold(f64::MIN, f64::max);
            println!("beat {beat_s:.3} s  angle {a:4.0}: at cycle end {end:6.1}  settled {fin:6.1}  max {max:6.1}");
        }
    }
}
