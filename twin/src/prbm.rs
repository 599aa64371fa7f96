//! The 3R pseudo-rigid-body model (Fig. 5): four rigid links of lengths
//! gamma_0..gamma_3 L joined by three torsion springs.
//!
//! - eq. (9): forward kinematics, P_n = P_{n-1} + gamma_n L (cos, sin)(sum_{i<=n} theta_i),
//!   P_{-1} = origin, theta_0 = 0 (link 0 is clamped along X);
//! - eq. (12): the paper's springs, k_n = pi gamma_n^2 EI / L;
//! - Su 2009: K_i = k_i EI / L with k = 3.51, 2.99, 2.58, for gamma = 0.10,
//!   0.35, 0.40, 0.15, load independent.
//!
//! [`solve_static`] finds the equilibrium of the chain under point loads (fixed
//! direction or follower), which `experiments::beam` uses for the cantilever
//! benchmarks against the exact elastica.

use crate::params::StiffnessModel;

/// Su's stiffness coefficients k_1..k_3 (for gamma = 0.10, 0.35, 0.40, 0.15).
pub const SU_2009_K: [f64; 3] = [3.51, 2.99, 2.58];
/// Su's radius factors.
pub const SU_2009_GAMMA: [f64; 4] = [0.10, 0.35, 0.40, 0.15];

/// Torsion spring constants K_1..K_3 (N m/rad) for uniform EI over length L.
pub fn spring_constants(model: StiffnessModel, gamma: &[f64; 4], ei: [f64; 3], l: f64) -> [f64; 3] {
    let mut k = [0.0; 3];
    for j in 0..3 {
        k[j] = match model {
            StiffnessModel::Su2009 => SU_2009_K[j] * ei[j] / l,
            StiffnessModel::Paper => std::f64::consts::PI * gamma[j + 1] * gamma[j + 1] * ei[j] / l,
        };
    }
    k
}

/// Eq. (9): the link end points P_0..P_3 for joint angles theta_1..theta_3.
pub fn forward(gamma: &[f64; 4], l: f64, theta: [f64; 3]) -> [[f64; 2]; 4] {
    let mut p = [[gamma[0] * l, 0.0]; 4];
    let mut a = 0.0;
    for n in 1..4 {
        a += theta[n - 1];
        let (s, c) = a.sin_cos();
        p[n] = [
            p[n - 1][0] + gamma[n] * l * c,
            p[n - 1][1] + gamma[n] * l * s,
        ];
    }
    p
}

/// A point load on link `link` (0..=3) at `offset` along it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLoad {
    pub link: usize,
    pub offset: f64,
    /// Force (fixed direction, frame of the clamp) or, if `follower`, the
    /// components (tangential, normal) in the frame of the deformed link.
    pub force: [f64; 2],
    pub follower: bool,
    /// A pure moment (N m) on the link.
    pub moment: f64,
}

/// Joint torques (the right-hand side of eq. 10) of `loads` at `theta`, with
/// lever arms from the deformed chain.
pub fn joint_torques(gamma: &[f64; 4], l: f64, theta: [f64; 3], loads: &[PointLoad]) -> [f64; 3] {
    let p = forward(gamma, l, theta);
    let ang = [
        0.0,
        theta[0],
        theta[0] + theta[1],
        theta[0] + theta[1] + theta[2],
    ];
    let mut tau = [0.0; 3];
    for ld in loads {
        let (s, c) = ang[ld.link].sin_cos();
        let start = if ld.link == 0 {
            [0.0, 0.0]
        } else {
            p[ld.link - 1]
        };
        let at = [start[0] + ld.offset * c, start[1] + ld.offset * s];
        let f = if ld.follower {
            [
                ld.force[0] * c - ld.force[1] * s,
                ld.force[0] * s + ld.force[1] * c,
            ]
        } else {
            ld.force
        };
        for j in 1..=ld.link.min(3) {
            let piv = p[j - 1];
            tau[j - 1] += (at[0] - piv[0]) * f[1] - (at[1] - piv[1]) * f[0] + ld.moment;
        }
    }
    tau
}

/// Solve K theta = tau(theta) by Newton's method (finite-difference Jacobian)
/// with load continuation, from straight. Returns theta_1..theta_3.
pub fn solve_static(gamma: &[f64; 4], l: f64, k: [f64; 3], loads: &[PointLoad]) -> [f64; 3] {
    let mut theta = [0.0; 3];
    let steps = 20;
    let mut scaled = loads.to_vec();
    for step in 1..=steps {
        let lam = step as f64 / steps as f64;
        for (s, o) in scaled.iter_mut().zip(loads) {
            s.force = [o.force[0] * lam, o.force[1] * lam];
            s.moment = o.moment * lam;
        }
        for _ in 0..30 {
            let res = |t: [f64; 3]| {
                let tau = joint_torques(gamma, l, t, &scaled);
                [
                    k[0] * t[0] - tau[0],
                    k[1] * t[1] - tau[1],
                    k[2] * t[2] - tau[2],
                ]
            };
            let r0 = res(theta);
            let norm = r0.iter().map(|x| x.abs()).sum::<f64>();
            if norm < 1e-14 * (k[0] + k[1] + k[2]) {
                break;
            }
            let mut jac = [[0.0; 3]; 3];
            for c in 0..3 {
                let mut t = theta;
                let h = 1e-7;
                t[c] += h;
                let r = res(t);
                for row in 0..3 {
                    jac[row][c] = (r[row] - r0[row]) / h;
                }
            }
            let d = crate::linalg::solve3(jac, [-r0[0], -r0[1], -r0[2]]);
            for c in 0..3 {
                theta[c] += d[c];
            }
        }
    }
    theta
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_9_straight_and_bent() {
        let g = SU_2009_GAMMA;
        let p = forward(&g, 1.0, [0.0; 3]);
        assert!((p[3][0] - 1.0).abs() < 1e-12 && p[3][1] == 0.0);
        let p = forward(&g, 1.0, [std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
        assert!((p[3][0] - 0.1).abs() < 1e-12 && (p[3][1] - 0.9).abs() < 1e-12);
    }

    #[test]
    fn eq_12_is_7_to_36_times_softer_than_su() {
        let su = spring_constants(StiffnessModel::Su2009, &SU_2009_GAMMA, [1.0; 3], 1.0);
        let pa = spring_constants(StiffnessModel::Paper, &SU_2009_GAMMA, [1.0; 3], 1.0);
        let r: Vec<f64> = (0..3).map(|j| su[j] / pa[j]).collect();
        // 3.51 / (pi 0.35^2) = 9.12, 2.99 / (pi 0.4^2) = 5.95, 2.58 / (pi 0.15^2) = 36.5
        assert!(
            (r[0] - 9.12).abs() < 0.01 && (r[1] - 5.95).abs() < 0.01 && (r[2] - 36.5).abs() < 0.1,
            "{r:?}"
        );
    }
}
