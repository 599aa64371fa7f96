//! Play a scenario and print one fish's twin against its truth, camera
//! frame by camera frame, between two times: for looking into a twin that
//! parts from the fish.

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .expect("usage: twin_watch SCENARIO.toml SEED FISH FROM_S TO_S");
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let fish: u8 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let from: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(0.0);
    let to: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(5.0);
    let s =
        shoal_scenario::file::read(std::path::Path::new(&path)).unwrap_or_else(|e| panic!("{e}"));
    let played = shoal_scenario::play::play(&s, seed, false).unwrap_or_else(|e| panic!("{e}"));
    let id = shoal_proto::FishId::new(fish).unwrap();
    let m = &played.measure.fish[&id];
    for e in &m.twin_errors {
        let t = e.t.as_secs_f64();
        if t >= from && t <= to {
            let truth = m.truth_at(e.t).unwrap();
            println!(
                "{t:7.3} s truth ({:.3}, {:.3}) {:6.1} deg  twin off {:.3} m {:5.1} deg",
                truth.x_m, truth.y_m, truth.heading_deg, e.position_m, e.heading_deg
            );
        }
    }
}
