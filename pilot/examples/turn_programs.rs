//! Which open-loop programs turn a fish at rest by a given angle with the
//! least excursion (how far O' ever gets from where it started, coast to
//! rest included): beat cycles of the turn gait, then the tail held bent
//! (at most 39 servo deg: the fish's limit is ~39.9, Phi = 80 deg)
//! (which brakes it, and yaws it) or straight.
//! `cargo run --release -p shoal-pilot --example turn_programs`
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, TurnDirection, Twin};

fn main() {
    let p = FishParams::default();
    let mut rows = Vec::new();
    for beat_angle_deg in [40.0, 60.0, 80.0] {
        for beat_s in [0.05, 0.167] {
            for restore_s in [0.3, 0.541, 1.0, 2.0] {
                for cycles in [0usize, 1, 2, 3, 4, 5] {
                    for (hold_deg, hold_s) in [
                        (0.0, 0.0),
                        (20.0, 2.0),
                        (30.0, 2.0),
                        (39.0, 1.0),
                        (39.0, 2.0),
                        (39.0, 3.0),
                        (39.0, 4.0),
                        (-39.0, 2.0),
                    ] {
                        if cycles == 0 && hold_s == 0.0 {
                            continue;
                        }
                        let gait = Gait::Turn {
                            direction: TurnDirection::Left,
                            beat_angle_deg,
                            beat_s,
                            restore_s,
                        };
                        let run_s = cycles as f64 * (beat_s + restore_s);
                        let mut twin = Twin::new(p.clone()).unwrap();
                        let mut g = GaitGenerator::new(p.active_body);
                        g.set(gait);
                        let dt = 0.02;
                        let (mut t, mut held, mut stopped) = (0.0, false, false);
                        let mut excursion: f64 = 0.0;
                        loop {
                            if !held && t >= run_s {
                                held = true;
                                if hold_s > 0.0 {
                                    g.set(Gait::Servo {
                                        servo_deg: hold_deg,
                                    });
                                } else {
                                    g.set(Gait::Stop);
                                    stopped = true;
                                }
                            }
                            if held && !stopped && t >= run_s + hold_s {
                                g.set(Gait::Stop);
                                stopped = true;
                            }
                            let s = twin.step(g.next_servo_deg(), dt);
                            t += dt;
                            excursion = excursion.max(s.x_m.hypot(s.y_m));
                            if stopped
                                && t > run_s + hold_s + 1.0
                                && s.speed_m_s < 0.02
                                && s.yaw_rate_deg_s.abs() < 1.0
                            {
                                break;
                            }
                            if t > 90.0 {
                                break;
                            }
                        }
                        let s = twin.state();
                        rows.push((format!("{beat_angle_deg}/{beat_s}/{restore_s} x{cycles} hold {hold_deg} {hold_s}s"), s.heading_unwrapped_deg, excursion, s.x_m, s.y_m, t));
                    }
                }
            }
        }
    }
    for (lo, hi) in [
        (15.0, 25.0),
        (25.0, 35.0),
        (40.0, 50.0),
        (55.0, 65.0),
        (70.0, 80.0),
        (85.0, 95.0),
        (100.0, 110.0),
        (115.0, 125.0),
        (130.0, 140.0),
        (145.0, 155.0),
        (160.0, 170.0),
        (175.0, 185.0),
    ] {
        let mut m: Vec<_> = rows.iter().filter(|r| r.1 >= lo && r.1 <= hi).collect();
        m.sort_by(|a, b| a.2.total_cmp(&b.2));
        println!("turned {lo}-{hi} deg: {} programs", m.len());
        for r in m.iter().take(2) {
            println!(
                "   {:40} turned {:6.1} excursion {:.3} m, rest ({:+.2}, {:+.2}) in {:.1} s",
                r.0, r.1, r.2, r.3, r.4, r.5
            );
        }
    }
}
