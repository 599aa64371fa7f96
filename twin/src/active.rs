//! Step 3 of DESIGN §4: the wire-driven active body.
//!
//! All geometry here is in the paper's frame X'O'Y' (Fig. 1): origin at the
//! centre of the plate between head and active body, X' along the unbent active
//! body towards the tail, Y' towards the side the tail swings to for positive
//! Phi (the fish's left, port; see `gait.rs`).
//!
//! - eq. (5): joint i at sum_{j<=i} (H + h0) (cos, sin)(j Phi / N);
//! - eq. (13): the tail base O is joint N;
//! - eq. (14)-(15): the tail frame XOY is rotated by Phi and placed at O;
//! - eq. (16)-(17): the paper's lateral velocity of the tail midline.

/// Largest number of vertebrae the fixed-size arrays hold.
pub const MAX_VERTEBRAE: usize = 16;

/// The bent active body at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveShape {
    /// Number of vertebrae N.
    pub n: usize,
    /// Joint positions, eq. (5); `joints[0]` is the origin O', `joints[n]` is O.
    pub joints: [[f64; 2]; MAX_VERTEBRAE + 1],
    /// Joint velocities (d/dt of eq. 5).
    pub joint_vel: [[f64; 2]; MAX_VERTEBRAE + 1],
    /// (cos, sin) of the direction angle i Phi / N of vertebra i (1-based);
    /// `seg_cs[n]` is (cos, sin) Phi. Kept from the rotation recurrence that
    /// builds the joints, so users need no trigonometry of their own.
    pub seg_cs: [[f64; 2]; MAX_VERTEBRAE + 1],
    /// d^2 O / dPhi^2 (for the tail base acceleration).
    pub base_d2: [f64; 2],
    /// dO / dPhi.
    pub base_d1: [f64; 2],
}

/// Eq. (5) and (13), with first and second derivatives in Phi.
pub fn shape(body: &crate::params::ActiveBodyParams, phi_rad: f64, phi_dot: f64) -> ActiveShape {
    let n = body.vertebrae as usize;
    let nf = n as f64;
    let seg = body.vertebra_length_m + body.gap_m;
    let mut s = ActiveShape {
        n,
        joints: [[0.0; 2]; MAX_VERTEBRAE + 1],
        joint_vel: [[0.0; 2]; MAX_VERTEBRAE + 1],
        seg_cs: [[1.0, 0.0]; MAX_VERTEBRAE + 1],
        base_d2: [0.0; 2],
        base_d1: [0.0; 2],
    };
    let (ds, dc) = (phi_rad / nf).sin_cos();
    // (c, s) = (cos, sin)(j Phi / N) by rotation, one sin_cos for the whole chain.
    let (mut c, mut sn) = (1.0, 0.0);
    let (mut x, mut y, mut vx, mut vy) = (0.0, 0.0, 0.0, 0.0);
    let (mut d1x, mut d1y, mut d2x, mut d2y) = (0.0, 0.0, 0.0, 0.0);
    for j in 1..=n {
        let nc = c * dc - sn * ds;
        sn = sn * dc + c * ds;
        c = nc;
        let jf = j as f64 / nf;
        x += seg * c;
        y += seg * sn;
        d1x -= seg * jf * sn;
        d1y += seg * jf * c;
        d2x -= seg * jf * jf * c;
        d2y -= seg * jf * jf * sn;
        vx = d1x * phi_dot;
        vy = d1y * phi_dot;
        s.joints[j] = [x, y];
        s.joint_vel[j] = [vx, vy];
        s.seg_cs[j] = [c, sn];
    }
    let _ = (vx, vy);
    s.base_d1 = [d1x, d1y];
    s.base_d2 = [d2x, d2y];
    s
}

/// Eq. (14)-(15): a point of the tail frame XOY in X'O'Y'.
pub fn tail_to_body(shape: &ActiveShape, phi_rad: f64, p: [f64; 2]) -> [f64; 2] {
    let (s, c) = phi_rad.sin_cos();
    let o = shape.joints[shape.n];
    [o[0] + c * p[0] - s * p[1], o[1] + s * p[0] + c * p[1]]
}

/// Eq. (16): the paper's lateral velocity of the tail base,
/// v_oy = (1 / cos Phi) dO_y/dt (for N vertebrae; the paper writes N = 5).
pub fn paper_base_velocity(shape: &ActiveShape, phi_rad: f64, phi_dot: f64) -> f64 {
    shape.base_d1[1] * phi_dot / phi_rad.cos()
}

/// Eq. (17): v_py = (O_y + x sin Phi) / O_y v_oy, a rod pivoted where the tail's
/// line crosses the X' axis. The 0/0 at Phi = 0 is replaced by its limit.
pub fn paper_tail_velocity(shape: &ActiveShape, phi_rad: f64, v_oy: f64, x_m: f64) -> f64 {
    let oy = shape.joints[shape.n][1];
    let ratio = if phi_rad.abs() > 1e-9 {
        phi_rad.sin() / oy
    } else {
        // O_y ~ Phi sum_i (H+h0) i / N, sin Phi ~ Phi.
        1.0 / shape.base_d1[1]
    };
    (1.0 + x_m * ratio) * v_oy
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ActiveBodyParams;

    #[test]
    fn fig_6_joint_positions_by_hand() {
        // Phi = 30 deg, N = 5: joint angles 6, 12, 18, 24, 30 deg, links 15.4 mm.
        let b = ActiveBodyParams::default();
        let s = shape(&b, 30f64.to_radians(), 0.0);
        // By hand: 15.4 * (cos 6 + cos 12 + cos 18 + cos 24 + cos 30)
        //        = 15.4 * (0.994522 + 0.978148 + 0.951057 + 0.913545 + 0.866025) = 72.4308 mm
        //          15.4 * (0.104528 + 0.207912 + 0.309017 + 0.406737 + 0.5)      = 23.5342 mm
        assert!(
            (s.joints[5][0] - 0.0724308).abs() < 1e-6,
            "{:?}",
            s.joints[5]
        );
        assert!(
            (s.joints[5][1] - 0.0235342).abs() < 1e-6,
            "{:?}",
            s.joints[5]
        );
        // joint 1: (15.4 cos 6, 15.4 sin 6) = (15.316, 1.610) mm
        assert!((s.joints[1][0] - 0.015316).abs() < 2e-6);
        assert!((s.joints[1][1] - 0.001610).abs() < 2e-6);
        // straight: 77 mm along X'
        let z = shape(&b, 0.0, 0.0);
        assert!((z.joints[5][0] - 0.077).abs() < 1e-12 && z.joints[5][1] == 0.0);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let b = ActiveBodyParams::default();
        let (phi, h) = (0.4, 1e-6);
        let a = shape(&b, phi - h, 0.0);
        let c = shape(&b, phi + h, 0.0);
        let m = shape(&b, phi, 2.0);
        for k in 0..2 {
            let d1 = (c.joints[5][k] - a.joints[5][k]) / (2.0 * h);
            assert!((d1 - m.base_d1[k]).abs() < 1e-8);
            assert!((m.joint_vel[5][k] - 2.0 * d1).abs() < 1e-8);
            let d2 = (c.base_d1[k] - a.base_d1[k]) / (2.0 * h);
            assert!((d2 - m.base_d2[k]).abs() < 1e-8);
        }
    }

    #[test]
    fn eq_17_is_continuous_through_straight() {
        let b = ActiveBodyParams::default();
        let s0 = shape(&b, 1e-12, 1.0);
        let s1 = shape(&b, 1e-4, 1.0);
        let v0 = paper_tail_velocity(&s0, 1e-12, paper_base_velocity(&s0, 1e-12, 1.0), 0.11);
        let v1 = paper_tail_velocity(&s1, 1e-4, paper_base_velocity(&s1, 1e-4, 1.0), 0.11);
        assert!((v0 - v1).abs() < 1e-6 * v0.abs(), "{v0} {v1}");
        // At Phi = 0 the tail rotates about a pivot 3 (H+h0) = 46.2 mm ahead of O:
        // v(x) = (1 + x / 46.2 mm) v_oy, v_oy = 46.2 mm * Phi_dot.
        assert!((v0 - (0.0462 + 0.11)).abs() < 1e-9, "{v0}");
    }
}
