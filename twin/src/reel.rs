//! Eq. (4): the reel turns the servo by alpha and winds the wires, which bend the
//! active body by Phi:
//!
//! alpha = 180 / (pi r) * N d sin(Phi / 2N)     (alpha in degrees, Phi in radians)
//!
//! The quadratic term of eq. (2) is dropped, as in the paper (eq. 3).

use crate::params::ActiveBodyParams;

/// Servo angle (deg) that bends the active body by `phi_deg` (eq. 4).
pub fn servo_deg_from_phi_deg(body: &ActiveBodyParams, phi_deg: f64) -> f64 {
    let n = f64::from(body.vertebrae);
    let phi = phi_deg.to_radians();
    (n * body.wire_spacing_m * (phi / (2.0 * n)).sin() / body.reel_radius_m).to_degrees()
}

/// Active-body bending angle Phi (deg) for a servo angle `servo_deg`: the inverse
/// of eq. (4). Servo angles beyond what the wires can reach are clamped to the
/// geometric limit (|sin| <= 1), which no real servo command comes near.
pub fn phi_deg_from_servo_deg(body: &ActiveBodyParams, servo_deg: f64) -> f64 {
    let n = f64::from(body.vertebrae);
    let s = servo_deg.to_radians() * body.reel_radius_m / (n * body.wire_spacing_m);
    (2.0 * n * s.clamp(-1.0, 1.0).asin()).to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn servo_is_about_half_of_phi_at_30_deg_as_in_fig_7() {
        let body = ActiveBodyParams::default();
        let alpha = servo_deg_from_phi_deg(&body, 30.0);
        // 180/(pi*24) * 5*24 * sin(3 deg) = 286.48 * 0.052336 = 14.993 deg
        assert!((alpha - 14.993).abs() < 1e-3, "alpha = {alpha}");
        assert!((alpha / 30.0 - 0.5).abs() < 0.01);
    }

    #[test]
    fn inverse_round_trips_over_the_whole_range() {
        let body = ActiveBodyParams::default();
        for i in -80..=80 {
            let phi = f64::from(i);
            let back = phi_deg_from_servo_deg(&body, servo_deg_from_phi_deg(&body, phi));
            assert!((back - phi).abs() < 1e-9, "{phi} -> {back}");
        }
    }
}
