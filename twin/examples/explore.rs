use shoal_twin::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let f: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(3.0);
    let a: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(60.0);
    let qs = args.get(3).map(|s| s == "qs").unwrap_or(false);
    let mut p = FishParams::default();
    if qs {
        p.model.mode = Mode::QuasiStatic;
    }
    if let Ok(v) = std::env::var("TK") {
        let k: f64 = v.parse().unwrap();
        p.tail.base_thickness_m *= k;
        p.tail.tip_thickness_m *= k;
    }
    if let Ok(v) = std::env::var("CD") {
        p.hydro.surge_drag_coefficient = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("CL") {
        p.hydro.crossflow_drag_coefficient = v.parse().unwrap();
    }
    println!(
        "K = {:?}, tail mass {:.4}",
        Twin::new(p.clone()).unwrap().spring_constants_n_m(),
        p.tail.mass_kg()
    );
    let mut t = Twin::new(p.clone()).unwrap();
    let mut g = GaitGenerator::new(p.active_body);
    g.set_with_blend(
        Gait::Swim {
            frequency_hz: f,
            amplitude_deg: a,
            bias_deg: 0.0,
        },
        0.0,
    );
    for i in 0..(50 * 12) {
        let s = g.next_servo_deg();
        let st = t.step(s, 0.02);
        if i % 25 == 0 || i > 50 * 12 - 10 {
            println!("t {:.2} x {:.3} y {:.3} hd {:.1} u {:.3} spd {:.3} bl {:.2} phi {:.1} th {:.1?} St {:.2} pp {:.3} eta {:.2} r {:.1}", st.t_s, st.x_m, st.y_m, st.heading_deg, st.surge_m_s, st.speed_m_s, st.speed_bl_s, st.phi_deg, st.theta_deg, st.strouhal, st.tail_amplitude_pp_m, st.froude_efficiency, st.yaw_rate_deg_s);
        }
    }
}
