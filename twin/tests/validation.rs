//! Validation of the twin against the paper and against exact beam theory.
//! Every test asserts numbers; the tolerances and the paper's values are in the
//! messages and in twin/README.md.

use shoal_twin::experiments::{self, BeamLoad};
use shoal_twin::gait::{Gait, GaitGenerator, TurnDirection};
use shoal_twin::{reel, FishParams, Mode, StiffnessModel, Twin};

// ---------------------------------------------------------------- the elastica

/// Exact large deflection of a uniform cantilever under a fixed-direction tip
/// force perpendicular to the unloaded beam, non-dimensional load a = PL^2/EI:
/// theta'' = -a cos(theta), theta(0) = 0, theta'(1) = 0. Shooting on theta'(0)
/// with RK4 and bisection. Returns (x/L, y/L, tip angle rad).
fn elastica_tip_force(a: f64) -> (f64, f64, f64) {
    let n = 4000;
    let integrate = |k0: f64| {
        let h = 1.0 / n as f64;
        // state: theta, theta', x, y
        let f = |s: [f64; 4]| [s[1], -a * s[0].cos(), s[0].cos(), s[0].sin()];
        let mut s = [0.0, k0, 0.0, 0.0];
        for _ in 0..n {
            let k1 = f(s);
            let k2 = f(std::array::from_fn(|i| s[i] + 0.5 * h * k1[i]));
            let k3 = f(std::array::from_fn(|i| s[i] + 0.5 * h * k2[i]));
            let k4 = f(std::array::from_fn(|i| s[i] + h * k3[i]));
            s = std::array::from_fn(|i| {
                s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            });
        }
        s
    };
    // theta'(0) = a x_tip lies in (0, a]; theta'(1)(k0) changes sign once there.
    let (mut lo, mut hi) = (0.0, a);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if integrate(mid)[1] > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let s = integrate(0.5 * (lo + hi));
    (s[2], s[3], s[0])
}

#[test]
fn elastica_solver_matches_bisshopp_drucker() {
    // Bisshopp & Drucker (1945): PL^2/EI = 1 gives v/L = 0.30172, 1 - u/L = 0.05643.
    let (x, y, _) = elastica_tip_force(1.0);
    assert!((y - 0.30172).abs() < 5e-5, "v/L = {y}");
    assert!((1.0 - x - 0.05643).abs() < 5e-5, "u/L = {}", 1.0 - x);
}

#[test]
fn su_3r_prbm_within_2_5_percent_of_the_exact_tip_for_tip_forces_0_5_to_10() {
    for &a in &[0.5, 1.0, 2.0, 3.0, 5.0, 7.5, 10.0] {
        let (xe, ye, _) = elastica_tip_force(a);
        let r = experiments::beam(BeamLoad::TipForce, a, StiffnessModel::Su2009);
        let exact = (xe * xe + ye * ye).sqrt();
        let err = ((r.tip_x_over_l - xe).powi(2) + (r.tip_y_over_l - ye).powi(2)).sqrt();
        let dev_y = (r.tip_y_over_l - ye).abs() / ye;
        // tip position error relative to the exact tip deflection (distance from
        // the clamp) and the vertical deflection on its own
        assert!(
            err / exact < 0.025,
            "a = {a}: PRBM ({:.4}, {:.4}) vs exact ({xe:.4}, {ye:.4})",
            r.tip_x_over_l,
            r.tip_y_over_l
        );
        assert!(
            dev_y < 0.025,
            "a = {a}: v/L {:.4} vs {ye:.4}",
            r.tip_y_over_l
        );
    }
}

#[test]
fn eq_12_springs_are_far_too_soft() {
    // Documented: at PL^2/EI = 1 the exact v/L is 0.30; eq. (12) bends the
    // PRBM much further (springs 6-36x softer than Su's).
    let (_, ye, _) = elastica_tip_force(1.0);
    let su = experiments::beam(BeamLoad::TipForce, 1.0, StiffnessModel::Su2009);
    let pa = experiments::beam(BeamLoad::TipForce, 1.0, StiffnessModel::Paper);
    assert!((su.tip_y_over_l - ye).abs() / ye < 0.025);
    assert!(
        pa.tip_y_over_l / ye > 2.0,
        "eq. 12: v/L = {} vs exact {ye}",
        pa.tip_y_over_l
    );
    // and the tip angle: exact ~ 26.6 deg here; eq. (12) gives several times that
    assert!(
        pa.tip_angle_deg > 2.0 * su.tip_angle_deg,
        "{} vs {}",
        pa.tip_angle_deg,
        su.tip_angle_deg
    );
}

#[test]
fn tip_moment_bends_into_an_arc() {
    // ML/EI = 1: the exact tip is at (sin 1, 1 - cos 1) = (0.8415, 0.4597), angle 57.3 deg.
    let r = experiments::beam(BeamLoad::TipMoment, 1.0, StiffnessModel::Su2009);
    assert!(
        (r.tip_x_over_l - 0.8415).abs() < 0.02 && (r.tip_y_over_l - 0.4597).abs() < 0.02,
        "{r:?}"
    );
    // the PRBM's moment response: tip angle sum M/K_i = M L/EI * (1/3.51 + 1/2.99 + 1/2.58)
    let want = (1.0 / 3.51 + 1.0 / 2.99 + 1.0 / 2.58f64).to_degrees();
    assert!((r.tip_angle_deg - want).abs() < 1e-6, "{r:?}");
}

// ---------------------------------------------------------------- the paper

#[test]
fn servo_is_about_half_of_phi_fig_7() {
    let b = FishParams::default().active_body;
    let a = reel::servo_deg_from_phi_deg(&b, 30.0);
    assert!((a / 30.0 - 0.5).abs() < 0.01, "alpha = {a}");
}

fn calibrated() -> FishParams {
    FishParams::default()
}

#[test]
fn calibrated_speed_at_3_hz_60_deg_is_2_15_bl_s() {
    let r = experiments::swim(&calibrated(), 3.0, 60.0, 12.0, Mode::Dynamic);
    assert!((r.speed_bl_s - 2.15).abs() < 0.215, "{r:?}");
    // Re = U BL / nu: paper 2.1e5, within 10%.
    assert!((r.reynolds - 2.1e5).abs() < 2.1e4, "{r:?}");
    // St = f A / U with A the single amplitude (the paper's convention; README):
    // paper 0.39, within 15%. The wake-width convention is exactly twice it.
    assert!((r.strouhal - 0.39).abs() < 0.15 * 0.39, "{r:?}");
    assert!((r.strouhal_peak_to_peak - 2.0 * r.strouhal).abs() < 1e-12);
    // The trailing edge swings further than the tail base alone (~0.09 m pp).
    assert!(
        r.tail_amplitude_pp_m > 0.12 && r.tail_amplitude_pp_m < 0.22,
        "{r:?}"
    );
}

#[test]
fn froude_efficiency_at_3_hz_60_deg_is_the_papers_elongated_body_estimate() {
    let r = experiments::swim(&calibrated(), 3.0, 60.0, 12.0, Mode::Dynamic);
    // The paper's 0.86 is (1 + U/V) / 2 with a body wave of one body length per
    // cycle (V = 3 Hz x 0.31 m = 0.93 m/s at U = 0.667 m/s gives 0.8585). The
    // twin measures V on its own midline: a tailward wave, faster than the fish.
    assert!(
        r.body_wave_speed_m_s > r.speed_m_s && r.body_wave_speed_m_s < 2.0,
        "{r:?}"
    );
    let eta = 0.5 * (1.0 + r.speed_m_s / r.body_wave_speed_m_s);
    assert!((r.froude_efficiency - eta).abs() < 1e-12, "{r:?}");
    assert!((r.froude_efficiency - 0.86).abs() < 0.12 * 0.86, "{r:?}");
    // The large-amplitude energy balance at the trailing edge is the twin's own
    // figure: positive, and well below the small-amplitude estimate (README).
    assert!(
        r.froude_efficiency_wake > 0.15 && r.froude_efficiency_wake < r.froude_efficiency,
        "{r:?}"
    );
}

#[test]
fn the_live_state_reports_what_the_steady_state_analysis_finds() {
    let p = calibrated();
    let r = experiments::swim(&p, 3.0, 60.0, 12.0, Mode::Dynamic);
    let mut twin = Twin::new(p.clone()).unwrap();
    let mut g = GaitGenerator::new(p.active_body);
    g.set_with_blend(
        Gait::Swim {
            frequency_hz: 3.0,
            amplitude_deg: 60.0,
            bias_deg: 0.0,
        },
        0.0,
    );
    for _ in 0..600 {
        twin.step(g.next_servo_deg(), 0.02);
    }
    let s = twin.state();
    // One cycle against 18: the same to a few per cent.
    let near = |a: f64, b: f64, tol: f64| (a - b).abs() < tol * b.abs();
    assert!(near(s.flapping_frequency_hz, 3.0, 0.1), "{s:?}");
    assert!(
        near(s.tail_amplitude_pp_m, r.tail_amplitude_pp_m, 0.05),
        "{s:?} {r:?}"
    );
    assert!(
        near(s.body_wave_speed_m_s, r.body_wave_speed_m_s, 0.05),
        "{s:?} {r:?}"
    );
    assert!(near(s.strouhal, r.strouhal, 0.1), "{s:?} {r:?}");
    assert!(
        near(s.froude_efficiency, r.froude_efficiency, 0.05),
        "{s:?} {r:?}"
    );
}

#[test]
fn speed_linear_below_2_5_hz_and_flat_above_at_60_deg() {
    let p = calibrated();
    let v: Vec<f64> = [1.0, 1.5, 2.0, 2.5, 3.5]
        .iter()
        .map(|&f| experiments::swim(&p, f, 60.0, 10.0, Mode::Dynamic).speed_bl_s)
        .collect();
    // below 2.5 Hz: speed per Hz roughly constant (within a factor 1.6)
    let slopes = [
        (v[1] - v[0]) / 0.5,
        (v[2] - v[1]) / 0.5,
        (v[3] - v[2]) / 0.5,
    ];
    let (lo, hi) = slopes
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(hi / lo < 1.6, "slopes {slopes:?} from {v:?}");
    // above 2.5 Hz the servo saturates (350 deg/s): speed grows at less than half
    // its rate below.
    let below = (v[3] - v[0]) / 1.5;
    let above = (v[4] - v[3]) / 1.0;
    assert!(
        above > 0.0 && above < below / 2.0,
        "slope above 2.5 Hz {above} vs {below} below; {v:?}"
    );
}

#[test]
fn left_turn_increases_heading_and_turns_like_fig_15() {
    let p = calibrated();
    let l = experiments::turn(&p, TurnDirection::Left, 3);
    let r = experiments::turn(&p, TurnDirection::Right, 3);
    // Sign convention: Left = positive Phi = counter-clockwise (heading up).
    assert!(
        l.heading_change_deg > 0.0 && r.heading_change_deg < 0.0,
        "{l:?} {r:?}"
    );
    assert!(
        (l.heading_change_deg + r.heading_change_deg).abs() < 1e-6 * l.heading_change_deg.abs()
    );
    // Paper: 45 deg at the end of a 167 ms beat (269 deg/s); within 15%.
    assert!(
        (l.beat_heading_change_deg - 45.0).abs() < 0.15 * 45.0,
        "{l:?}"
    );
    assert!(
        (l.beat_yaw_rate_deg_s - 269.0).abs() < 0.15 * 269.0,
        "{l:?}"
    );
    // Paper: 38 deg per 708 ms cycle (54 deg/s); within 15%.
    assert!(
        (l.cycle_heading_change_deg - 38.0).abs() < 0.15 * 38.0,
        "{l:?}"
    );
    assert!((l.mean_yaw_rate_deg_s - 54.0).abs() < 0.15 * 54.0, "{l:?}");
    assert!(l.peak_yaw_rate_deg_s > l.beat_yaw_rate_deg_s, "{l:?}");
}

// ---------------------------------------------------------------- the twin

fn servo_stream(n: usize) -> Vec<f64> {
    let p = FishParams::default();
    let mut g = GaitGenerator::new(p.active_body);
    g.set(Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 50.0,
        bias_deg: 5.0,
    });
    let mut v: Vec<f64> = (0..n / 2).map(|_| g.next_servo_deg()).collect();
    g.set(Gait::paper_turn(TurnDirection::Left));
    v.extend((0..n - n / 2).map(|_| g.next_servo_deg()));
    v
}

#[test]
fn same_servo_stream_gives_bit_identical_states_in_both_modes() {
    for mode in [Mode::Dynamic, Mode::QuasiStatic] {
        let mut p = FishParams::default();
        p.model.mode = mode;
        let s = servo_stream(400);
        let run = || {
            let mut t = Twin::new(p.clone()).unwrap();
            for &x in &s {
                t.step(x, 0.02);
            }
            serde_json::to_string(t.state()).unwrap()
        };
        assert_eq!(run(), run());
    }
}

#[test]
fn a_deserialised_twin_resumes_bit_for_bit() {
    let s = servo_stream(300);
    let mut a = Twin::new(FishParams::default()).unwrap();
    for &x in &s[..150] {
        a.step(x, 0.02);
    }
    let saved = serde_json::to_string(&a).unwrap();
    let mut b: Twin = serde_json::from_str(&saved).unwrap();
    assert_eq!(a, b);
    for &x in &s[150..] {
        a.step(x, 0.02);
        b.step(x, 0.02);
    }
    let (sa, sb) = (a.state(), b.state());
    assert_eq!(sa.x_m.to_bits(), sb.x_m.to_bits());
    assert_eq!(
        sa.heading_unwrapped_deg.to_bits(),
        sb.heading_unwrapped_deg.to_bits()
    );
    assert_eq!(
        serde_json::to_string(sa).unwrap(),
        serde_json::to_string(sb).unwrap()
    );
}

/// RMS over a cycle of the difference of theta_2 between dynamic and
/// quasi-static, relative to the RMS of the quasi-static theta_2 (head fixed).
fn dyn_vs_qs(f: f64) -> f64 {
    let mut series = Vec::new();
    for mode in [Mode::Dynamic, Mode::QuasiStatic] {
        let mut p = FishParams::default();
        p.model.mode = mode;
        p.model.head_fixed = true;
        let mut t = Twin::new(p.clone()).unwrap();
        let mut g = GaitGenerator::new(p.active_body);
        g.set_with_blend(
            Gait::Swim {
                frequency_hz: f,
                amplitude_deg: 40.0,
                bias_deg: 0.0,
            },
            0.0,
        );
        let per = (50.0 / f).round() as usize;
        let mut v = Vec::new();
        for i in 0..4 * per {
            let st = t.step(g.next_servo_deg(), 0.02);
            if i >= 3 * per {
                v.push(st.theta_deg[1]);
            }
        }
        series.push(v);
    }
    let d: f64 = series[0]
        .iter()
        .zip(&series[1])
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    let q: f64 = series[1].iter().map(|b| b * b).sum();
    (d / q).sqrt()
}

#[test]
fn dynamic_mode_approaches_quasi_static_as_frequency_falls() {
    let lo = dyn_vs_qs(0.5);
    let mid = dyn_vs_qs(1.0);
    let hi = dyn_vs_qs(3.0);
    assert!(
        lo < hi && mid < hi,
        "relative rms difference: 0.5 Hz {lo}, 1 Hz {mid}, 3 Hz {hi}"
    );
    assert!(mid < 0.35, "relative rms difference at 1 Hz {mid}");
}

#[test]
fn twin_state_has_the_published_fields() {
    let mut t = Twin::new(FishParams::default()).unwrap();
    for &x in &servo_stream(100) {
        t.step(x, 0.02);
    }
    let v: serde_json::Value = serde_json::to_value(t.state()).unwrap();
    for k in [
        "t_s",
        "x_m",
        "y_m",
        "heading_deg",
        "speed_m_s",
        "speed_bl_s",
        "yaw_rate_deg_s",
        "servo_cmd_deg",
        "servo_deg",
        "phi_deg",
        "theta_deg",
        "midline_m",
        "strouhal",
        "strouhal_peak_to_peak",
        "reynolds",
        "body_wave_speed_m_s",
        "froude_efficiency",
        "froude_efficiency_wake",
        "tail_amplitude_pp_m",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    // nose, O', 5 joints, P0..P3
    assert_eq!(t.state().midline_m.len(), 1 + 1 + 5 + 4);
    assert!((t.state().t_s - 2.0).abs() < 1e-9);
}

#[test]
fn paper_configuration_runs_the_fig_9_kinematics() {
    // The paper's own model (eq. 12, quasi-static, undeformed lever arms, eq. 16-17
    // velocities) at 1 Hz, 30 deg, head fixed: an S shape (the tail lags the body).
    let m = experiments::midline(&FishParams::paper(), 1.0, 30.0, 8);
    assert_eq!(m.len(), 8);
    for ph in &m {
        assert_eq!(ph.points_m.len(), 1 + 5 + 4);
        assert!(ph
            .points_m
            .iter()
            .all(|p| p[0].is_finite() && p[1].is_finite()));
    }
    let c = experiments::midline(&FishParams::default(), 1.0, 30.0, 8);
    // the calibrated tail tip stays within ~0.19 m of O' and behind the body end
    for ph in &c {
        let tip = ph.points_m.last().unwrap();
        let end = ph.points_m[5];
        assert!(tip[0] > end[0], "{ph:?}");
    }
    // Fig. 9(b): the smooth tail runs from the tail base O through every PRBM
    // point to the trailing edge, and is no shorter than the chain of links
    // (a curve through points is at least as long as its chords) nor much
    // longer (the tail is 110 mm; its links are inextensible).
    for ph in c.iter().chain(&m) {
        let tail = &ph.points_m[5..];
        let sp = &ph.tail_spline_m;
        assert_eq!(sp.len(), 4 * 8 + 1);
        for (k, p) in tail.iter().enumerate() {
            let q = sp[k * 8];
            assert!((q[0] - p[0]).abs() < 1e-12 && (q[1] - p[1]).abs() < 1e-12);
        }
        let len = |pts: &[[f64; 2]]| -> f64 {
            pts.windows(2)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum()
        };
        let (chain, smooth) = (len(tail), len(sp));
        assert!((chain - 0.110).abs() < 1e-9, "links {chain}");
        assert!(
            smooth >= chain - 1e-12 && smooth < 1.03 * chain,
            "{smooth} vs {chain}"
        );
    }
}

#[test]
fn an_idle_twin_keeps_no_cycle_samples_in_its_state() {
    // The per-cycle figures keep the samples of the current cycle, and the cycle
    // is part of every checkpoint: once the tail stops, none may pile up.
    let p = FishParams::default();
    let mut twin = Twin::new(p.clone()).unwrap();
    let mut g = GaitGenerator::new(p.active_body);
    g.set(Gait::Swim {
        frequency_hz: 3.0,
        amplitude_deg: 60.0,
        bias_deg: 0.0,
    });
    let samples = |t: &Twin| {
        serde_json::to_value(t).unwrap()["cycle"]
            .as_array()
            .map_or(0, Vec::len)
    };
    for _ in 0..150 {
        twin.step(g.next_servo_deg(), 0.02);
    }
    let swimming = samples(&twin);
    assert!(
        (1..=20).contains(&swimming),
        "{swimming} samples in a 3 Hz cycle"
    );
    g.set(Gait::Stop);
    for _ in 0..250 {
        twin.step(g.next_servo_deg(), 0.02);
    }
    assert_eq!(samples(&twin), 0);
    assert_eq!(twin.state().flapping_frequency_hz, 0.0);
}
