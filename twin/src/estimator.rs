//! The twin's error-state Kalman filter: the tracker's poses correct the twin's
//! pose and body velocities, with the twin itself as the process model.
//!
//! The state is the twin (stepped by the servo stream as always); the filter
//! carries only the covariance P of the twin's *error*
//! `[dx, dy, dpsi, du, dv, dr]` (tank-frame position of O', heading in rad,
//! body-frame surge, sway and yaw rate). Between observations P grows by the
//! linearised kinematics of the twin's pose (position error grows with the
//! velocity error rotated into the tank frame, and with the heading error times
//! the speed) plus process noise for what the model gets wrong (drag, tail
//! stiffness, the servo's own errors: the sim's fish is a few per cent off the
//! twin). An observation of (x, y, heading) is an innovation against the twin
//! at the observation's time; its Mahalanobis distance is gated by a
//! chi-square test (3 degrees of freedom, 99.9 %: a blob the camera took for
//! the fish 5 cm off does not teleport the twin), and an accepted one moves the
//! twin by K nu: its pose with [`shoal_twin::Twin::nudge`], its velocities with
//! [`shoal_twin::Twin::set_body_velocity`].
//!
//! Pure and deterministic: the same servo stream and the same recorded
//! innovations give the same twin, bit for bit (what `shoal replay --twin`
//! relies on; the service records each innovation it applies).

use crate::Twin;
use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Tunables of the filter. Part of the checkpoint, so a replay uses the same.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorOptions {
    /// The tracker's noise (standard deviations): the simulated camera's are
    /// 2 mm and 1 deg; a real tracker states its own (docs/tracking.md).
    pub position_sd_m: f64,
    pub heading_sd_deg: f64,
    /// Process noise densities: how fast the model's error grows, per
    /// square-root second, in position, heading, surge, sway and yaw rate.
    pub q_position_m: f64,
    pub q_heading_deg: f64,
    pub q_surge_m_s: f64,
    pub q_sway_m_s: f64,
    pub q_yaw_rate_deg_s: f64,
    /// Innovations beyond this squared Mahalanobis distance are outliers
    /// (chi-square, 3 degrees of freedom: 16.27 is 99.9 %).
    pub gate_chi2: f64,
    /// After this many observations in a row gated out, the filter is the one
    /// that is wrong (a twin that went its own way, a fish moved by hand): its
    /// covariance goes back to the start's, so the next observation is taken.
    pub reacquire_after: u32,
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        Self {
            position_sd_m: 0.002,
            heading_sd_deg: 1.0,
            q_position_m: 0.002,
            q_heading_deg: 1.0,
            q_surge_m_s: 0.01,
            q_sway_m_s: 0.01,
            q_yaw_rate_deg_s: 5.0,
            gate_chi2: 16.27,
            reacquire_after: 15,
        }
    }
}

impl EstimatorOptions {
    /// Refuse values the filter cannot run with, naming the value.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("position_sd_m", self.position_sd_m),
            ("heading_sd_deg", self.heading_sd_deg),
            ("q_position_m", self.q_position_m),
            ("q_heading_deg", self.q_heading_deg),
            ("q_surge_m_s", self.q_surge_m_s),
            ("q_sway_m_s", self.q_sway_m_s),
            ("q_yaw_rate_deg_s", self.q_yaw_rate_deg_s),
            ("gate_chi2", self.gate_chi2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("estimator {name} = {v} must be a positive number"));
            }
        }
        Ok(())
    }
}

/// What one observation did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Update {
    /// Applied: the twin moved by this error-state correction.
    Accepted { correction: [f64; 6], chi2: f64 },
    /// Gated out: its squared Mahalanobis distance.
    Rejected { chi2: f64 },
}

/// The filter's covariance and counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Estimator {
    pub options: EstimatorOptions,
    /// Error covariance, row-major, in m, rad, m/s, rad/s.
    p: [[f64; 6]; 6],
    pub accepted: u64,
    pub rejected: u64,
    /// Gated out in a row since the last accepted one.
    #[serde(default)]
    pub rejected_in_a_row: u32,
}

/// Where the covariance starts: a twin placed by hand or by a first sighting
/// is ~1 cm and a few degrees off, and at rest to within a few mm/s.
const P0_SD: [f64; 6] = [0.01, 0.01, 0.05, 0.01, 0.01, 0.05];

/// The covariance of a filter that lost its fish: metres and a radian of
/// pose, so the next pose is taken all but as it is. Its velocities stay
/// about as known as at the start: a pose says nothing of them at once, and
/// a wide velocity covariance (it was 0.3 m/s) turned the next few poses'
/// noise, 2 mm over 33 ms, into speeds of tenths of m/s. Seen in scenarios
/// with 0.5 % radio byte loss: after a filled telemetry gap the filter gated
/// out 15 poses, reacquired and swung the twin by up to 0.23 m, again and
/// again (twin p95 0.045 m mean, 0.23 m worst over 40 seeds; with these
/// 0.027 and 0.034 m).
const REACQUIRE_SD: [f64; 6] = [1.0, 1.0, 1.0, 0.02, 0.02, 0.2];

impl Estimator {
    pub fn new(options: EstimatorOptions) -> Self {
        let mut p = [[0.0; 6]; 6];
        for (i, sd) in P0_SD.iter().enumerate() {
            p[i][i] = sd * sd;
        }
        Self {
            options,
            p,
            accepted: 0,
            rejected: 0,
            rejected_in_a_row: 0,
        }
    }

    /// Forget what the filter believed: a covariance far wider than any tank
    /// (the next observation is then all but taken as it is).
    fn reacquire(&mut self) {
        self.p = [[0.0; 6]; 6];
        for (i, sd) in REACQUIRE_SD.iter().enumerate() {
            self.p[i][i] = sd * sd;
        }
        self.rejected_in_a_row = 0;
    }

    fn p(&self) -> Matrix6<f64> {
        Matrix6::from_fn(|i, j| self.p[i][j])
    }

    fn set_p(&mut self, m: &Matrix6<f64>) {
        // Symmetric by construction; kept exactly symmetric against rounding.
        for i in 0..6 {
            for j in 0..6 {
                self.p[i][j] = 0.5 * (m[(i, j)] + m[(j, i)]);
            }
        }
    }

    /// Grow the covariance over one step of `dt_s` of `twin` (after the step).
    pub fn propagate(&mut self, twin: &Twin, dt_s: f64) {
        let s = twin.state();
        let (sn, cs) = s.heading_unwrapped_deg.to_radians().sin_cos();
        let (u, v) = (s.surge_m_s, s.sway_m_s);
        let mut f = Matrix6::<f64>::identity();
        // d(position)/d(heading, surge, sway).
        f[(0, 2)] = (-u * sn - v * cs) * dt_s;
        f[(0, 3)] = cs * dt_s;
        f[(0, 4)] = -sn * dt_s;
        f[(1, 2)] = (u * cs - v * sn) * dt_s;
        f[(1, 3)] = sn * dt_s;
        f[(1, 4)] = cs * dt_s;
        // d(heading)/d(yaw rate).
        f[(2, 5)] = dt_s;
        let o = &self.options;
        let q = [
            o.q_position_m,
            o.q_position_m,
            o.q_heading_deg.to_radians(),
            o.q_surge_m_s,
            o.q_sway_m_s,
            o.q_yaw_rate_deg_s.to_radians(),
        ];
        let qm = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| q[i] * q[i] * dt_s));
        let p = f * self.p() * f.transpose() + qm;
        self.set_p(&p);
    }

    /// Take an observation's innovation (observed minus twin: x, y in m, heading
    /// in degrees, wrapped) and, if it passes the gate, correct `twin`.
    pub fn update(&mut self, twin: &mut Twin, innovation: [f64; 3]) -> Update {
        let o = &self.options;
        let nu = Vector3::new(innovation[0], innovation[1], innovation[2].to_radians());
        let mut h = Matrix3x6::<f64>::zeros();
        h[(0, 0)] = 1.0;
        h[(1, 1)] = 1.0;
        h[(2, 2)] = 1.0;
        let r = Matrix3::from_diagonal(&Vector3::new(
            o.position_sd_m * o.position_sd_m,
            o.position_sd_m * o.position_sd_m,
            o.heading_sd_deg.to_radians().powi(2),
        ));
        let p = self.p();
        let s = h * p * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            self.rejected += 1;
            self.reacquire();
            return Update::Rejected {
                chi2: f64::INFINITY,
            };
        };
        let chi2 = (nu.transpose() * s_inv * nu)[(0, 0)];
        if !(chi2 <= o.gate_chi2) {
            self.rejected += 1;
            self.rejected_in_a_row += 1;
            if self.rejected_in_a_row >= o.reacquire_after {
                tracing::info!(
                    "estimator: {} observations in a row gated out (last chi2 {chi2:.0}); reacquiring",
                    self.rejected_in_a_row
                );
                self.reacquire();
            }
            return Update::Rejected { chi2 };
        }
        self.rejected_in_a_row = 0;
        let k = p * h.transpose() * s_inv;
        let dx = k * nu;
        // Joseph form: stays positive definite under rounding.
        let i_kh = Matrix6::<f64>::identity() - k * h;
        let p = i_kh * p * i_kh.transpose() + k * r * k.transpose();
        self.set_p(&p);
        twin.nudge(dx[0], dx[1], dx[2].to_degrees());
        let nu_body = twin.rigid_body().velocity;
        twin.set_body_velocity([nu_body[0] + dx[3], nu_body[1] + dx[4], nu_body[2] + dx[5]]);
        self.accepted += 1;
        Update::Accepted {
            correction: [dx[0], dx[1], dx[2], dx[3], dx[4], dx[5]],
            chi2,
        }
    }

    /// Standard deviations of x, y (m) and heading (deg).
    pub fn sd(&self) -> [f64; 3] {
        [
            self.p[0][0].max(0.0).sqrt(),
            self.p[1][1].max(0.0).sqrt(),
            self.p[2][2].max(0.0).sqrt().to_degrees(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FishParams;

    #[test]
    fn an_offset_twin_is_pulled_onto_the_observations_and_an_outlier_is_gated() {
        let mut twin = Twin::new(FishParams::default()).unwrap();
        twin.set_pose(1.0, 0.5, 0.0);
        let mut est = Estimator::new(EstimatorOptions::default());
        // The fish is truly 3 cm further on: 30 observations at 30 Hz.
        for _ in 0..30 {
            for _ in 0..2 {
                twin.step(0.0, 0.02);
                est.propagate(&twin, 0.02);
            }
            let s = twin.state().clone();
            let u = est.update(&mut twin, [1.03 - s.x_m, 0.5 - s.y_m, -s.heading_deg]);
            assert!(matches!(u, Update::Accepted { .. }), "{u:?}");
        }
        let s = twin.state();
        assert!((s.x_m - 1.03).abs() < 0.002, "x = {}", s.x_m);
        let [sx, sy, sh] = est.sd();
        assert!(sx < 0.002 && sy < 0.002 && sh < 1.0, "{sx} {sy} {sh}");
        // A blob 10 cm off is refused, and nothing moves.
        let before = twin.state().clone();
        let u = est.update(&mut twin, [0.1, 0.0, 0.0]);
        assert!(
            matches!(u, Update::Rejected { chi2 } if chi2 > 100.0),
            "{u:?}"
        );
        assert_eq!(twin.state(), &before);
        assert_eq!((est.accepted, est.rejected), (30, 1));
        // A fish moved by hand 10 cm: gated 14 times, then reacquired.
        for i in 1..=20 {
            let x = twin.state().x_m;
            let u = est.update(&mut twin, [1.13 - x, 0.0, 0.0]);
            assert_eq!(matches!(u, Update::Accepted { .. }), i >= 15, "{i}: {u:?}");
        }
        assert!(
            (twin.state().x_m - 1.13).abs() < 0.005,
            "{}",
            twin.state().x_m
        );
    }

    #[test]
    fn bad_options_are_named() {
        let e = EstimatorOptions {
            gate_chi2: 0.0,
            ..EstimatorOptions::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("gate_chi2 = 0"), "{e}");
    }
}
