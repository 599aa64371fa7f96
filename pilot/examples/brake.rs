//! What braking buys on the calibrated twin: after 8 s at 2 Hz / 40 deg, the
//! tail stopped, or held bent, or counter-beaten for 1-3 s, then stopped; how
//! far the fish then travels and how much it turns. Measured: a held 60 deg
//! bend for 3 s cuts the 10 s glide from 0.72 m to 0.43 m but turns the fish
//! ~65 deg; counter-beats are strokes and swim on. The fence does not brake.
//! (60 and 80 servo deg are beyond the fish's reach, ~39.9 deg: the twin
//! bends on regardless and the firmware refuses them; see `turn_programs`.)
//! `cargo run --release -p shoal-pilot --example brake`
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, Twin};

fn main() {
    let p = FishParams::default();
    // brake kinds: (name, f(t) -> Option<Gait>)
    let kinds: Vec<(&str, Box<dyn Fn(usize) -> Gait>)> = vec![
        ("stop", Box::new(|_| Gait::Stop)),
        ("hold60", Box::new(|_| Gait::Servo { servo_deg: 60.0 })),
        (
            "alt60 1s",
            Box::new(|i| Gait::Servo {
                servo_deg: if (i / 50) % 2 == 0 { 60.0 } else { -60.0 },
            }),
        ),
        (
            "alt60 0.5s",
            Box::new(|i| Gait::Servo {
                servo_deg: if (i / 25) % 2 == 0 { 60.0 } else { -60.0 },
            }),
        ),
        (
            "alt80 1s",
            Box::new(|i| Gait::Servo {
                servo_deg: if (i / 50) % 2 == 0 { 80.0 } else { -80.0 },
            }),
        ),
        (
            "swim0.3Hz60",
            Box::new(|_| Gait::Swim {
                frequency_hz: 0.3,
                amplitude_deg: 60.0,
                bias_deg: 0.0,
            }),
        ),
        (
            "swim0.5Hz60",
            Box::new(|_| Gait::Swim {
                frequency_hz: 0.5,
                amplitude_deg: 60.0,
                bias_deg: 0.0,
            }),
        ),
    ];
    for (name, k) in &kinds {
        for brake_s in [1.0, 2.0, 3.0] {
            let mut twin = Twin::new(p.clone()).unwrap();
            let mut g = GaitGenerator::new(p.active_body);
            g.set(Gait::Swim {
                frequency_hz: 2.0,
                amplitude_deg: 40.0,
                bias_deg: 0.0,
            });
            for _ in 0..400 {
                twin.step(g.next_servo_deg(), 0.02);
            }
            let s0 = twin.state().clone();
            let mut last: Option<Gait> = None;
            let mut at = [0.0; 3];
            let nb = (brake_s * 50.0) as usize;
            for i in 0..3000usize {
                let want = if i < nb { k(i) } else { Gait::Stop };
                if last != Some(want) {
                    g.set(want);
                    last = Some(want);
                }
                let s = twin.step(g.next_servo_deg(), 0.02);
                for (j, n) in [100usize, 250, 500].iter().enumerate() {
                    if i + 1 == *n {
                        at[j] = (s.x_m - s0.x_m).hypot(s.y_m - s0.y_m);
                    }
                }
            }
            let s = twin.state();
            println!("{name:12} {brake_s} s: v0 {:.3}: after 2/5/10 s {:.3} {:.3} {:.3} m, at 60 s {:.3} m, heading {:.1} -> {:.1}",
            s0.speed_m_s, at[0], at[1], at[2], (s.x_m - s0.x_m).hypot(s.y_m - s0.y_m), s0.heading_unwrapped_deg, s.heading_unwrapped_deg);
        }
    }
}
