//! Step 1 of DESIGN §4: the servo. The commanded angle is held between samples
//! (zero-order hold); the horn follows it through a first-order lag applied
//! twice (critically damped), its speed capped by the rate limit. The rate limit
//! is what flattens speed above ~2.5 Hz at large amplitude (Fig. 14).
//!
//! Why twice: with one lag the horn's speed jumps at every 50 Hz command step,
//! so the tail base would see infinite accelerations, and the added-mass load of
//! eq. (6), proportional to acceleration, would be dominated by the 50 Hz
//! staircase. A real horn has inertia; the second lag stands for it.

use serde::{Deserialize, Serialize};

use crate::params::ServoParams;

/// The horn's angle and speed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Servo {
    /// Output of the first lag (the servo's internal set point).
    pub setpoint_deg: f64,
    /// Actual horn angle (deg).
    pub angle_deg: f64,
    /// Actual horn speed (deg/s) over the last substep.
    pub rate_deg_s: f64,
}

impl Servo {
    /// Advance by `h_s` towards `cmd_deg`.
    pub fn advance(&mut self, p: &ServoParams, cmd_deg: f64, h_s: f64) {
        self.advance_with_decay(p, cmd_deg, h_s, Self::decay(p, h_s));
    }

    /// The lag's factor e^{-h/T} over a substep `h_s`: the same for every
    /// substep of a step, so a caller taking many can compute it once.
    pub fn decay(p: &ServoParams, h_s: f64) -> f64 {
        let t = p.lag_time_constant_s;
        if t > 0.0 {
            (-h_s / t).exp()
        } else {
            0.0
        }
    }

    /// [`Servo::advance`] with `decay` = [`Servo::decay`]`(p, h_s)`.
    pub fn advance_with_decay(&mut self, p: &ServoParams, cmd_deg: f64, h_s: f64, decay: f64) {
        let t = p.lag_time_constant_s;
        let sp0 = self.setpoint_deg;
        self.setpoint_deg = cmd_deg + (sp0 - cmd_deg) * decay;
        // Second lag driven by the (linearly interpolated) set point, exact for a ramp.
        let wanted = if t > 0.0 {
            let slope = (self.setpoint_deg - sp0) / h_s;
            let e0 = self.angle_deg - sp0;
            // x' = (sp(t) - x)/T with sp(t) = sp0 + slope t: x(h) = sp(h) - slope T + (e0 + slope T) e^{-h/T}
            self.setpoint_deg - slope * t + (e0 + slope * t) * decay - self.angle_deg
        } else {
            cmd_deg - self.angle_deg
        };
        let cap = p.rate_limit_deg_s * h_s;
        let moved = wanted.clamp(-cap, cap);
        self.angle_deg += moved;
        self.rate_deg_s = moved / h_s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn critically_damped_lag_then_rate_limit() {
        let p = ServoParams {
            rate_limit_deg_s: 100.0,
            lag_time_constant_s: 0.01,
        };
        let mut s = Servo::default();
        // A small step: two cascaded lags, 1 - (1 + t/T) e^{-t/T} = 26.4% after T
        // (0.2% off: within a substep the set point is taken as a ramp).
        for _ in 0..10 {
            s.advance(&p, 0.1, 0.001);
        }
        let want = 0.1 * (1.0 - 2.0 * (-1.0f64).exp());
        assert!(
            (s.angle_deg - want).abs() < 2e-3 * want,
            "{} {want}",
            s.angle_deg
        );
        // A big step: slews at the rate limit.
        let mut s = Servo::default();
        for _ in 0..150 {
            s.advance(&p, 30.0, 0.001);
        }
        assert!((s.angle_deg - 15.0).abs() < 1e-9, "{}", s.angle_deg);
        assert!((s.rate_deg_s - 100.0).abs() < 1e-9);
    }

    #[test]
    fn speed_is_continuous_across_command_steps() {
        let p = ServoParams::default();
        let mut s = Servo::default();
        let mut prev = 0.0;
        for i in 0..200 {
            let cmd = if i < 20 { 0.0 } else { 2.0 };
            s.advance(&p, cmd, 0.001);
            assert!((s.rate_deg_s - prev).abs() < 25.0, "jump at {i}");
            prev = s.rate_deg_s;
        }
    }
}
