//! The tail design procedure of Section II, Steps 1-3.
//!
//! - Step 1: a Lighthill body curve, eq. (11), h(x, t) = (c1 x + c2 x^2) sin(k x - w t)
//!   over the tail (x from the tail base), is matched by the 3R PRBM: the inverse
//!   kinematics of eq. (9) puts each link end P_n on the curve (circle-curve
//!   intersection), giving theta_1..theta_3 at each of `phases` instants.
//!   The paper writes sin(k x + w t), a wave running towards the head; a fish
//!   needs it to run tailwards, so the sign of w t is flipped here.
//! - Step 2: the load of eq. (6) on that curve, L = m (h_tt + 2U h_xt + U^2 h_xx),
//!   gives the joint torques of eq. (10) (undeformed lever arms, M(t) = 0:
//!   the base moment cannot act on the links beyond a joint); k_j is the least
//!   squares fit of tau_j = k_j theta_j over the phases.
//! - Step 3: EI from eq. (12), EI = k L_c / (pi gamma^2), and from Su 2009,
//!   EI = k L_c / k_su; then I = EI / E and the thickness t of an elliptic
//!   section of height S_c(x_j): I = pi S t^3 / 64.

use serde::{Deserialize, Serialize};

use crate::params::TailParams;
use crate::prbm::SU_2009_K;

/// Inputs of the design procedure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DesignInput {
    /// c1 of eq. (11): linear amplitude envelope (dimensionless).
    pub c1: f64,
    /// c2 of eq. (11): quadratic amplitude envelope (1/m).
    pub c2_per_m: f64,
    /// Body wave length lambda (k = 2 pi / lambda).
    pub wavelength_m: f64,
    /// omega / 2 pi.
    pub frequency_hz: f64,
    /// Cruising speed U of eq. (6).
    pub speed_m_s: f64,
    /// Tail geometry (length, height profile S_c, E, gamma).
    pub tail: TailParams,
    pub fluid_density_kg_m3: f64,
    /// tau of eq. (6).
    pub added_mass_tau: f64,
    /// Instants over one period used for the fit.
    pub phases: u32,
}

impl Default for DesignInput {
    fn default() -> Self {
        Self {
            c1: 0.1,
            c2_per_m: 2.5,
            wavelength_m: 0.31,
            frequency_hz: 1.0,
            speed_m_s: 0.17,
            tail: TailParams::default(),
            fluid_density_kg_m3: 998.0,
            added_mass_tau: 1.0,
            phases: 16,
        }
    }
}

/// The designed tail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignResult {
    /// Arc length of joints 1..3 from the tail base.
    pub joint_x_m: [f64; 3],
    /// Step 1: theta_1..3 (deg) at each phase (phase k / phases of a period).
    pub theta_deg: Vec<[f64; 3]>,
    /// Step 2: fitted spring constants (N m/rad). Negative means the curve cannot
    /// be produced passively by that joint at this speed and frequency.
    pub k_n_m_per_rad: [f64; 3],
    /// How well a linear spring at each joint reproduces the curve's torques over
    /// the cycle: RMS(tau - k theta) / RMS(tau). 0 is a perfect passive tail; near
    /// 1 the torque is out of phase with the bending (the curve needs an actuated
    /// or damped joint there, which a silicone tail cannot be).
    pub fit_residual: [f64; 3],
    /// Step 3 with eq. (12) and with Su 2009.
    pub ei_paper_n_m2: [f64; 3],
    pub ei_su2009_n_m2: [f64; 3],
    pub thickness_paper_m: [f64; 3],
    pub thickness_su2009_m: [f64; 3],
}

struct Curve {
    c1: f64,
    c2: f64,
    k: f64,
    w: f64,
}

impl Curve {
    fn h(&self, x: f64, t: f64) -> f64 {
        (self.c1 * x + self.c2 * x * x) * (self.k * x - self.w * t).sin()
    }
    /// (h_tt, h_xt, h_xx)
    fn derivs(&self, x: f64, t: f64) -> (f64, f64, f64) {
        let a = self.c1 * x + self.c2 * x * x;
        let a1 = self.c1 + 2.0 * self.c2 * x;
        let a2 = 2.0 * self.c2;
        let (s, c) = (self.k * x - self.w * t).sin_cos();
        let htt = -self.w * self.w * a * s;
        let hxt = -self.w * (a1 * c - a * self.k * s);
        let hxx = a2 * s + 2.0 * a1 * self.k * c - a * self.k * self.k * s;
        (htt, hxt, hxx)
    }
}

/// Run Steps 1-3.
pub fn design(input: &DesignInput) -> DesignResult {
    let t = &input.tail;
    let l = t.length_m;
    let g = t.gamma;
    let cv = Curve {
        c1: input.c1,
        c2: input.c2_per_m,
        k: std::f64::consts::TAU / input.wavelength_m,
        w: std::f64::consts::TAU * input.frequency_hz,
    };
    let xj = [1, 2, 3].map(|j| t.joint_position_m(j));
    let phases = input.phases.max(1);
    let mut thetas = Vec::new();
    let mut torques: Vec<[f64; 3]> = Vec::new();
    let (mut num, mut den) = ([0.0; 3], [0.0; 3]);
    for p in 0..phases {
        let time = f64::from(p) / f64::from(phases) / input.frequency_hz;
        // Step 1: inverse kinematics of eq. (9) on the curve.
        let mut prev = [0.0, 0.0];
        let mut x_prev = 0.0;
        let mut ang = [0.0; 4];
        for n in 0..4 {
            let r = g[n] * l;
            // the curve point at distance r from prev, beyond x_prev (bisection on x)
            let dist = |x: f64| {
                let dx = x - prev[0];
                let dy = cv.h(x, time) - prev[1];
                (dx * dx + dy * dy).sqrt() - r
            };
            let (mut lo, mut hi) = (x_prev, x_prev + r);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if dist(mid) > 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let x = 0.5 * (lo + hi);
            let pt = [x, cv.h(x, time)];
            ang[n] = (pt[1] - prev[1]).atan2(pt[0] - prev[0]);
            prev = pt;
            x_prev = x;
        }
        let th = [ang[1] - ang[0], ang[2] - ang[1], ang[3] - ang[2]];
        thetas.push(th.map(f64::to_degrees));
        // Step 2: eq. (10) torques of the reaction -L on the tail.
        let n = 400;
        let dx = l / n as f64;
        let mut tau = [0.0; 3];
        for i in 0..n {
            let x = (i as f64 + 0.5) * dx;
            let s = t.height_m(x);
            let m = 0.25
                * std::f64::consts::PI
                * s
                * s
                * input.fluid_density_kg_m3
                * input.added_mass_tau;
            let (htt, hxt, hxx) = cv.derivs(x, time);
            let u = input.speed_m_s;
            let load = m * (htt + 2.0 * u * hxt + u * u * hxx);
            for j in 0..3 {
                if x > xj[j] {
                    tau[j] -= load * (x - xj[j]) * dx;
                }
            }
        }
        for j in 0..3 {
            num[j] += tau[j] * th[j];
            den[j] += th[j] * th[j];
        }
        torques.push(tau);
    }
    let k = [0, 1, 2].map(|j| if den[j] > 0.0 { num[j] / den[j] } else { 0.0 });
    let fit_residual = [0, 1, 2].map(|j| {
        let (mut miss, mut all) = (0.0, 0.0);
        for (tau, th) in torques.iter().zip(&thetas) {
            let r = tau[j] - k[j] * th[j].to_radians();
            miss += r * r;
            all += tau[j] * tau[j];
        }
        if all > 0.0 {
            (miss / all).sqrt()
        } else {
            0.0
        }
    });
    let ei_paper = [0, 1, 2].map(|j| k[j] * l / (std::f64::consts::PI * g[j + 1] * g[j + 1]));
    let ei_su = [0, 1, 2].map(|j| k[j] * l / SU_2009_K[j]);
    let thick = |ei: [f64; 3]| {
        [0, 1, 2].map(|j| {
            let i = ei[j].abs() / t.youngs_modulus_pa;
            (64.0 * i / (std::f64::consts::PI * t.height_m(xj[j]))).cbrt()
        })
    };
    DesignResult {
        joint_x_m: xj,
        theta_deg: thetas,
        k_n_m_per_rad: k,
        fit_residual,
        ei_paper_n_m2: ei_paper,
        ei_su2009_n_m2: ei_su,
        thickness_paper_m: thick(ei_paper),
        thickness_su2009_m: thick(ei_su),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ik_lands_on_the_curve_and_design_is_consistent() {
        let r = design(&DesignInput::default());
        assert_eq!(r.theta_deg.len(), 16);
        // a straight line h = c1 x sin(..) at k = 0 gives theta = 0: check with a
        // flat curve
        let flat = design(&DesignInput {
            c2_per_m: 0.0,
            wavelength_m: 1e9,
            ..DesignInput::default()
        });
        for th in &flat.theta_deg {
            assert!(th.iter().all(|x| x.abs() < 1e-6), "{th:?}");
        }
        // eq. (12) asks for a stiffer beam than Su for the same springs (its
        // k/EI is smaller): EI_paper / EI_su = k_su / (pi gamma^2) = 9.1, 6.0, 36.5
        for j in 0..3 {
            let ratio = r.ei_paper_n_m2[j] / r.ei_su2009_n_m2[j];
            let want = SU_2009_K[j] / (std::f64::consts::PI * r_gamma(j).powi(2));
            assert!((ratio - want).abs() < 1e-9 * want, "{ratio} {want}");
        }
        assert!(
            r.thickness_su2009_m
                .iter()
                .all(|t| t.is_finite() && *t > 0.0),
            "{r:?}"
        );
    }

    #[test]
    fn a_standing_wave_in_still_water_is_a_perfect_passive_tail() {
        // U = 0 and k -> 0: h = a(x) sin(-w t), so the load m h_tt and every
        // joint's bending are in phase all cycle: tau = k theta exactly, with
        // k > 0 (the water's inertia bends the tail the way it is driven).
        let r = design(&DesignInput {
            wavelength_m: 1e9,
            speed_m_s: 0.0,
            c1: 0.05,
            c2_per_m: 1.0,
            ..DesignInput::default()
        });
        for j in 0..3 {
            assert!(r.k_n_m_per_rad[j] > 0.0, "{r:?}");
            assert!(r.fit_residual[j] < 0.02, "{r:?}");
        }
    }

    #[test]
    fn the_default_body_wave_can_be_made_by_springs_and_reports_how_well() {
        let r = design(&DesignInput::default());
        for j in 0..3 {
            assert!(
                r.fit_residual[j].is_finite() && (0.0..=1.0).contains(&r.fit_residual[j]),
                "{r:?}"
            );
        }
        // A travelling wave puts the torque partly out of phase with the
        // bending: not a perfect spring load, unlike the standing wave.
        assert!(r.fit_residual.iter().any(|&x| x > 0.05), "{r:?}");
    }

    fn r_gamma(j: usize) -> f64 {
        TailParams::default().gamma[j + 1]
    }
}
