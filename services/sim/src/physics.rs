//! The simulated fish's body in the water, and the overhead camera that sees it.
//!
//! The body is a `shoal_twin::Twin` with *perturbed* parameters (so the twin
//! service tracks a fish it does not equal): drag and tail stiffness a few per
//! cent off the twin's defaults, and servo noise (the horn does not land exactly
//! where it was commanded). It is stepped by every servo angle the firmware
//! commands, plus that noise. The tracker reports its pose with camera noise.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use shoal_twin::{FishParams, Twin};

/// How the simulated fish differs from the twin's model, and how it is seen.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsConfig {
    /// The fish's true parameters.
    pub params: FishParams,
    /// Standard deviation of the servo's error, degrees, per servo frame.
    pub servo_noise_deg: f64,
    /// Where the fish starts (matches the twin service's default start pose).
    pub start_x_m: f64,
    pub start_y_m: f64,
    pub start_heading_deg: f64,
    /// Overhead tracker: rate and noise (standard deviations).
    pub tracker_rate_hz: f64,
    pub position_noise_m: f64,
    pub heading_noise_deg: f64,
}

impl Default for PhysicsConfig {
    /// The twin's calibrated fish with 5% more surge drag, 4% more cross-flow
    /// drag, a 4% stiffer tail (silicone modulus), 0.2 deg servo noise; a camera
    /// at 30 Hz with 2 mm and 1 deg noise.
    fn default() -> Self {
        let mut params = FishParams::default();
        params.hydro.surge_drag_coefficient *= 1.05;
        params.hydro.crossflow_drag_coefficient *= 1.04;
        params.tail.youngs_modulus_pa *= 1.04;
        Self {
            params,
            servo_noise_deg: 0.2,
            start_x_m: 0.3,
            start_y_m: 0.5,
            start_heading_deg: 0.0,
            tracker_rate_hz: 30.0,
            position_noise_m: 0.002,
            heading_noise_deg: 1.0,
        }
    }
}

/// The fish's true pose (what the tracker sees without noise).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TruePose {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    pub speed_m_s: f64,
    /// Seconds of physics simulated.
    pub t_s: f64,
}

pub struct Physics {
    twin: Twin,
    config: PhysicsConfig,
    rng: StdRng,
}

/// A standard normal deviate (Box-Muller; rand 0.8 has no normal distribution
/// without rand_distr).
fn normal(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Physics {
    pub fn new(config: PhysicsConfig, seed: u64) -> Result<Self, String> {
        let mut twin = Twin::new(config.params.clone()).map_err(|e| e.to_string())?;
        twin.set_pose(config.start_x_m, config.start_y_m, config.start_heading_deg);
        Ok(Self {
            twin,
            rng: StdRng::seed_from_u64(seed ^ PHYSICS_SEED_SALT),
            config,
        })
    }

    /// One servo frame of `dt_s` with the servo commanded to `servo_deg`.
    pub fn step(&mut self, servo_deg: f64, dt_s: f64) {
        let noise = self.config.servo_noise_deg * normal(&mut self.rng);
        self.twin.step(servo_deg + noise, dt_s);
    }

    pub fn pose(&self) -> TruePose {
        let s = self.twin.state();
        TruePose {
            x_m: s.x_m,
            y_m: s.y_m,
            heading_deg: s.heading_deg,
            speed_m_s: s.speed_m_s,
            t_s: s.t_s,
        }
    }

    /// What the camera sees: the true pose with noise (heading wrapped).
    pub fn observe(&mut self) -> (f64, f64, f64) {
        let p = self.pose();
        let x = p.x_m + self.config.position_noise_m * normal(&mut self.rng);
        let y = p.y_m + self.config.position_noise_m * normal(&mut self.rng);
        let mut h = p.heading_deg + self.config.heading_noise_deg * normal(&mut self.rng);
        h = h.rem_euclid(360.0);
        if h > 180.0 {
            h -= 360.0;
        }
        (x, y, h)
    }

    pub fn config(&self) -> &PhysicsConfig {
        &self.config
    }
}

/// Separates the physics' random stream from the channel's for the same seed.
const PHYSICS_SEED_SALT: u64 = 0x0f15_0b0d_1e5e_ed01;

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_twin::gait::GaitGenerator;
    use shoal_twin::Gait;

    /// 5 s at 2 Hz, 40 deg from rest, one servo sample at a time.
    fn swim_5s(physics: &mut dyn FnMut(f64)) {
        let mut g = GaitGenerator::new(shoal_twin::ActiveBodyParams::default());
        g.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        });
        for _ in 0..250 {
            physics(g.next_servo_deg());
        }
    }

    #[test]
    fn the_simulated_fish_is_not_the_twin() {
        let mut fish = Physics::new(PhysicsConfig::default(), 7).unwrap();
        swim_5s(&mut |s| fish.step(s, 0.02));
        let mut twin = Twin::new(FishParams::default()).unwrap();
        twin.set_pose(0.3, 0.5, 0.0);
        swim_5s(&mut |s| {
            twin.step(s, 0.02);
        });
        let d_fish = fish.pose().x_m - 0.3;
        let d_twin = twin.state().x_m - 0.3;
        let ratio = d_fish / d_twin;
        println!("fish {d_fish:.4} m, twin {d_twin:.4} m, ratio {ratio:.4}");
        // 5% more surge drag alone costs ~2%; a 4% stiffer tail ~2% more.
        assert!(
            (0.93..0.99).contains(&ratio),
            "the fish swims a few % slower than the twin: {ratio}"
        );
    }
}
