//! The calibration of the twin's default parameters against the paper, as a
//! scan: for each candidate (tail thickness factor, yaw damping, silicone
//! damping, servo rate limit) it finds the surge drag coefficient that swims
//! 2.15 BL/s at 3 Hz, 60 deg (secant method), then prints what the paper
//! reports: St (0.39), Froude efficiency (0.86), Fig. 14's flattening above
//! 2.5 Hz, and the turn (45 deg per beat, 38 deg per cycle).
//!
//! `cargo run --release -p shoal-twin --example calibrate` scans around the
//! defaults; override any axis with a comma list, e.g.
//! `THICKNESS=0.9,1.0,1.1 YAW_DAMPING=0,0.01 cargo run --release -p shoal-twin --example calibrate`.
use shoal_twin::{experiments, FishParams, Mode, TurnDirection};

fn axis(name: &str, default: f64) -> Vec<f64> {
    match std::env::var(name) {
        Ok(v) => v
            .split(',')
            .map(|x| {
                x.trim()
                    .parse()
                    .unwrap_or_else(|_| panic!("{name}: {x:?} is not a number"))
            })
            .collect(),
        Err(_) => vec![default],
    }
}

fn speed(p: &FishParams, f: f64) -> f64 {
    experiments::swim(p, f, 60.0, 12.0, Mode::Dynamic).speed_bl_s
}

/// The surge drag coefficient that swims 2.15 BL/s at 3 Hz, 60 deg.
fn calibrate_drag(p: &mut FishParams) {
    let miss = |p: &mut FishParams, cd: f64| {
        p.hydro.surge_drag_coefficient = cd;
        speed(p, 3.0) - 2.15
    };
    let (mut c0, mut c1) = (2.0, 3.0);
    let (mut m0, mut m1) = (miss(p, c0), miss(p, c1));
    for _ in 0..8 {
        if m1.abs() < 0.002 || (m1 - m0).abs() < 1e-12 {
            break;
        }
        let c2 = (c1 - m1 * (c1 - c0) / (m1 - m0)).clamp(0.05, 20.0);
        (c0, m0) = (c1, m1);
        c1 = c2;
        m1 = miss(p, c1);
    }
    p.hydro.surge_drag_coefficient = c1;
}

fn main() {
    let d = FishParams::default();
    println!(
        "thickness yaw_damping structural_damping_s rate_limit | surge_cd tail_kg | \
         BL/s St eta eta_wake V | 1 2 2.5 3.5 Hz | above/below | beat cycle"
    );
    for tk in axis("THICKNESS", 1.0) {
        for yd in axis("YAW_DAMPING", d.hydro.yaw_damping_n_m_s) {
            for td in axis("STRUCTURAL_DAMPING", d.hydro.structural_damping_s) {
                for rl in axis("RATE_LIMIT", d.servo.rate_limit_deg_s) {
                    let mut p = d.clone();
                    p.tail.base_thickness_m *= tk;
                    p.tail.tip_thickness_m *= tk;
                    p.hydro.yaw_damping_n_m_s = yd;
                    p.hydro.structural_damping_s = td;
                    p.servo.rate_limit_deg_s = rl;
                    calibrate_drag(&mut p);
                    let r = experiments::swim(&p, 3.0, 60.0, 12.0, Mode::Dynamic);
                    let v: Vec<f64> = [1.0, 2.0, 2.5, 3.5].iter().map(|&f| speed(&p, f)).collect();
                    let ratio = (v[3] - v[2]) / ((v[2] - v[0]) / 1.5);
                    let t = experiments::turn(&p, TurnDirection::Left, 3);
                    println!(
                        "{tk:.2} {yd:.3} {td:.3} {rl:.0} | {:.2} {:.3} | {:.2} {:.3} {:.3} {:.3} {:.2} | \
                         {:.2} {:.2} {:.2} {:.2} | {ratio:.2} | {:.1} {:.1}",
                        p.hydro.surge_drag_coefficient,
                        p.tail.mass_kg(),
                        r.speed_bl_s,
                        r.strouhal,
                        r.froude_efficiency,
                        r.froude_efficiency_wake,
                        r.body_wave_speed_m_s,
                        v[0],
                        v[1],
                        v[2],
                        v[3],
                        t.beat_heading_change_deg,
                        t.cycle_heading_change_deg
                    );
                }
            }
        }
    }
}
