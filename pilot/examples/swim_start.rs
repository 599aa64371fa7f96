//! How far a swim from rest turns the fish with its first strokes: the twin at
//! rest heading 0 deg swims (no bias) and after 1, 2, 3 and 5 s this prints its
//! heading averaged over the last stroke and the direction it has travelled.
//! `cargo run --release -p shoal-pilot --example swim_start`
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, Twin};

fn main() {
    let p = FishParams::default();
    for f in [0.5, 1.0, 1.5, 2.0] {
        for a in [20.0, 40.0] {
            let mut twin = Twin::new(p.clone()).unwrap();
            let mut g = GaitGenerator::new(p.active_body);
            g.set(Gait::Swim {
                frequency_hz: f,
                amplitude_deg: a,
                bias_deg: 0.0,
            });
            let mut heads = Vec::new();
            let mut line = format!("{f:3.1} Hz {a:2.0} deg:");
            for i in 1..=250 {
                let s = twin.step(g.next_servo_deg(), 0.02);
                heads.push(s.heading_unwrapped_deg);
                if [50, 100, 150, 250].contains(&i) {
                    let stroke = (50.0 / f) as usize;
                    let mean = heads[heads.len().saturating_sub(stroke)..]
                        .iter()
                        .sum::<f64>()
                        / stroke.min(heads.len()) as f64;
                    let course = s.y_m.atan2(s.x_m).to_degrees();
                    line += &format!(
                        "  {}s: mean {mean:6.1} course {course:6.1} at {:.2} m",
                        i / 50,
                        s.x_m.hypot(s.y_m)
                    );
                }
            }
            println!("{line}");
        }
    }
}
