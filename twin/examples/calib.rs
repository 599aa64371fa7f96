use shoal_twin::experiments::*;
use shoal_twin::*;
fn main() {
    let p: FishParams = std::env::var("P")
        .ok()
        .map(|s| serde_json::from_str(&s).unwrap())
        .unwrap_or_default();
    let what = std::env::args().nth(1).unwrap_or("all".into());
    if what.contains("swim") || what == "all" {
        let r = swim(&p, 3.0, 60.0, 12.0, p.model.mode);
        println!("3Hz60: {r:?}");
    }
    if what.contains("freq") || what == "all" {
        for f in [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5] {
            let r = swim(&p, f, 60.0, 12.0, p.model.mode);
            println!(
                "f {f} A60 bl {:.3} St {:.2} pp {:.3} eta {:.2}",
                r.speed_bl_s, r.strouhal, r.tail_amplitude_pp_m, r.froude_efficiency
            );
        }
    }
    if what.contains("turn") || what == "all" {
        println!("{:?}", turn(&p, TurnDirection::Left, 3));
    }
}
