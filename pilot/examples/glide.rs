//! How far the calibrated twin glides after its tail stops (or is held bent:
//! BRAKE=20,40 servo degrees), by swim gait, after 2, 5, 10 and 60 s. Its drag
//! is quadratic, so a glide never quite ends: from 0.05 m/s the twin still
//! covers 0.3 m in 10 s. `cargo run --release -p shoal-pilot --example glide`
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, Twin};

fn main() {
    let p = FishParams::default();
    let brakes: Vec<f64> = std::env::var("BRAKE")
        .ok()
        .map(|b| b.split(',').filter_map(|v| v.parse().ok()).collect())
        .unwrap_or_else(|| vec![0.0]);
    for brake in brakes {
        for f in [1.0, 1.5, 2.0] {
            for a in [20.0, 30.0, 40.0] {
                let mut twin = Twin::new(p.clone()).unwrap();
                let mut g = GaitGenerator::new(p.active_body);
                g.set(Gait::Swim {
                    frequency_hz: f,
                    amplitude_deg: a,
                    bias_deg: 0.0,
                });
                for _ in 0..400 {
                    twin.step(g.next_servo_deg(), 0.02);
                }
                let s0 = twin.state().clone();
                g.set(if brake == 0.0 {
                    Gait::Stop
                } else {
                    Gait::Servo { servo_deg: brake }
                });
                let mut t_half = None;
                let mut at = [0.0f64; 3];
                for i in 0..3000 {
                    let s = twin.step(g.next_servo_deg(), 0.02);
                    for (k, n) in [100, 250, 500].iter().enumerate() {
                        if i + 1 == *n {
                            at[k] = (s.x_m - s0.x_m).hypot(s.y_m - s0.y_m);
                        }
                    }
                    if t_half.is_none() && s.speed_m_s < 0.5 * s0.speed_m_s {
                        t_half = Some(i as f64 * 0.02);
                    }
                }
                let s = twin.state();
                let glide = (s.x_m - s0.x_m).hypot(s.y_m - s0.y_m);
                println!(
                "glide after 2/5/10 s: {:.3} {:.3} {:.3} m; brake {brake}: h {:.1} -> {:.1}; {f:.1} Hz {a:2.0} deg: speed {:.3} m/s, glide {glide:.3} m = speed x {:.2} s, half speed after {:.2} s, left {:.4} m/s",
                at[0], at[1], at[2],
                s0.heading_unwrapped_deg, s.heading_unwrapped_deg,
                s0.speed_m_s,
                glide / s0.speed_m_s,
                t_half.unwrap_or(f64::NAN),
                s.speed_m_s
            );
            }
        }
    }
}
