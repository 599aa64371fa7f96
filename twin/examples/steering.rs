//! Steady turning radius of a biased swim, by frequency, amplitude and bias, on
//! the calibrated twin: what the missions service's goto steering relies on.
//! `cargo run --release -p shoal-twin --example steering`
use shoal_twin::{FishParams, Gait, GaitGenerator, Twin};

fn main() {
    let p = FishParams::default();
    println!("frequency_hz amplitude_deg bias_deg speed_m_s yaw_rate_deg_s radius_m");
    for (f, a, bias) in [
        (1.5, 40.0, 10.0),
        (1.5, 40.0, 25.0),
        (1.5, 40.0, 40.0),
        (1.5, 30.0, 40.0),
        (1.5, 20.0, 25.0),
        (1.5, 20.0, 40.0),
        (1.5, 20.0, 60.0),
        (1.5, 10.0, 40.0),
    ] {
        let mut twin = Twin::new(p.clone()).unwrap();
        let mut g = GaitGenerator::new(p.active_body);
        g.set_with_blend(
            Gait::Swim {
                frequency_hz: f,
                amplitude_deg: a,
                bias_deg: bias,
            },
            0.0,
        );
        // 5 s to settle, then 10 s of steady turning at the 50 Hz servo rate.
        for _ in 0..250 {
            twin.step(g.next_servo_deg(), 0.02);
        }
        let h0 = twin.state().heading_unwrapped_deg;
        for _ in 0..500 {
            twin.step(g.next_servo_deg(), 0.02);
        }
        let s = twin.state();
        let rate = (s.heading_unwrapped_deg - h0) / 10.0;
        let radius = s.speed_m_s / rate.to_radians();
        println!(
            "{f:12} {a:13} {bias:8} {:9.3} {rate:14.1} {radius:8.2}",
            s.speed_m_s
        );
    }
}
