use shoal_twin::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let f: f64 = args[1].parse().unwrap();
    let a: f64 = args[2].parse().unwrap();
    let mut p = FishParams::default();
    if args[3].contains("qs") {
        p.model.mode = Mode::QuasiStatic;
    }
    if args[3].contains("fix") {
        p.model.head_fixed = true;
    }
    if args[3].contains("dt1") {
        p.model.internal_dt_s = 0.001;
    }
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
    let n: usize = args[4].parse().unwrap();
    for i in 0..n {
        let s = g.next_servo_deg();
        let st = t.step(s, 0.02);
        if i % (n / 40).max(1) == 0 {
            println!("t {:.2} x {:.3} y {:.3} hd {:.1} u {:.3} v {:.3} phi {:.1} th {:.1?} r {:.1} thrust {:.3}", st.t_s, st.x_m, st.y_m, st.heading_deg, st.surge_m_s, st.sway_m_s, st.phi_deg, st.theta_deg, st.yaw_rate_deg_s, st.thrust_n);
        }
    }
}
