//! Play a scenario (first argument, seed second) and print what happened and
//! each fish's true pose once a second: for looking into a failing test.
use std::time::Duration;

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("usage: trace SCENARIO.toml [SEED]");
    let s =
        shoal_scenario::file::read(std::path::Path::new(&path)).unwrap_or_else(|e| panic!("{e}"));
    let seed = args.next().and_then(|a| a.parse().ok()).unwrap_or(s.seed);
    let played = shoal_scenario::play::play(&s, seed, false).unwrap_or_else(|e| panic!("{e}"));
    for l in &played.timeline {
        println!("{l}");
    }
    for (id, m) in &played.measure.fish {
        for t in 0..=s.duration.as_secs() {
            if let Some(p) = m.truth_at(Duration::from_secs(t)) {
                let twin_err = m
                    .twin_errors
                    .iter()
                    .filter(|e| e.t.as_secs() == t)
                    .map(|e| e.position_m)
                    .fold(0.0, f64::max);
                println!(
                    "fish {id} {t:4} s ({:.3}, {:.3}) m {:6.1} deg {:.3} m/s  twin off by up to {twin_err:.3} m",
                    p.x_m, p.y_m, p.heading_deg, p.speed_m_s
                );
            }
        }
    }
}
