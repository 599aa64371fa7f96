//! The simulated fish's body in the water, its servo, the tank's walls, and the
//! overhead camera that sees it.
//!
//! - **Body**: a `shoal_twin::Twin` with *perturbed* parameters (so the twin
//!   service tracks a fish it does not equal): drag and tail stiffness a few per
//!   cent off the twin's defaults.
//! - **Servo** ([`ServoError`]): the horn does not land exactly where it was
//!   commanded, as a hobby servo's does not. It has a per-fish calibration offset
//!   (the horn's zero is not the pulse's zero), a position error per command that
//!   holds while the command holds (the potentiometer's and the loop's error are
//!   static, not white), and a deadband: a command that differs from the one
//!   being held by less than the deadband does not move the horn. White noise on
//!   every 50 Hz frame, what this module did before, is not what a servo does,
//!   and it is not harmless: a tail jittering +-0.2 deg at 50 Hz is a tiny fast
//!   flap, and flapping makes thrust (an idle fish crept ~0.8 m in 2 minutes; see
//!   the test `white_servo_noise_makes_an_idle_fish_swim`). With a static error
//!   an idle fish holds a slightly bent tail and stays put.
//! - **Walls** ([`Walls`]): the twin crate's rigid walls
//!   (`shoal_twin::walls`), resolved after every step, the same model the twin
//!   service and the mission predictor use. A fish that touches no wall is not
//!   touched at all: bit for bit the fish without walls.
//! - **Other fish** ([`Pond`]): fish that share a pond meet each other's
//!   bodies (`shoal_twin::fish_contact`): each leaves its outline in the pond
//!   after every step and is pushed out of the others' there, before the
//!   walls (the walls are rigid, the fish give way).
//! - **Camera**: the tracker reports the true pose with noise.
//!
//! Randomness: the servo and the camera draw from two streams seeded from the
//! fish's seed, so the fish's motion for a seed does not depend on when the
//! camera happened to look.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use shoal_twin::fish_contact::{self, Neighbour};
use shoal_twin::{FishParams, Twin, Walls};

/// How the servo's horn differs from the commanded angle (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoError {
    /// Standard deviation of the fish's calibration offset (drawn once per fish
    /// from its seed), degrees.
    pub offset_sd_deg: f64,
    /// Standard deviation of the position error of each new command, held while
    /// the command holds, degrees.
    pub command_sd_deg: f64,
    /// A command within this of the command being held does not move the horn.
    /// A hobby servo's deadband is 1-4 us of pulse; at ~10 us per degree of horn,
    /// 1.5 us is 0.15 deg.
    pub deadband_deg: f64,
}

impl Default for ServoError {
    fn default() -> Self {
        Self {
            offset_sd_deg: 0.3,
            command_sd_deg: 0.2,
            deadband_deg: 0.15,
        }
    }
}

/// How the simulated fish differs from the twin's model, where it swims, and
/// how it is seen.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsConfig {
    /// The fish's true parameters.
    pub params: FishParams,
    /// The servo's errors.
    pub servo: ServoError,
    /// The tank's walls and how the body meets them; None: an unbounded plane
    /// (for comparisons).
    pub walls: Option<Walls>,
    /// Where the fish starts (matches the twin service's default start pose).
    pub start_x_m: f64,
    pub start_y_m: f64,
    pub start_heading_deg: f64,
    /// Overhead tracker: rate and noise (standard deviations).
    pub tracker_rate_hz: f64,
    pub position_noise_m: f64,
    pub heading_noise_deg: f64,
    /// The other fish in the same water; None: this fish swims alone.
    pub pond: Option<Pond>,
}

/// The water several fish share: each fish's outline after its latest step,
/// for the others to meet. Cheap to clone (one shared map); the fish's tasks
/// (one per PTY) and the virtual fleet's fish all step against it.
#[derive(Debug, Clone, Default)]
pub struct Pond(Arc<Mutex<PondFish>>);

#[derive(Debug, Default)]
struct PondFish {
    next_place: u64,
    bodies: BTreeMap<u64, Neighbour>,
}

impl PartialEq for Pond {
    /// The same pond, not two ponds that happen to hold the same fish.
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl Pond {
    fn lock(&self) -> MutexGuard<'_, PondFish> {
        // A fish task that panicked holding the lock left a whole map behind:
        // the others go on with it.
        self.0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// A place for a new fish, in the order the fish come in.
    fn enter(&self, body: &Twin) -> u64 {
        let mut pond = self.lock();
        let place = pond.next_place;
        pond.next_place += 1;
        pond.bodies.insert(place, Neighbour::of(body));
        place
    }

    fn leave(&self, place: u64) {
        self.lock().bodies.remove(&place);
    }

    /// How many fish are in the water.
    pub fn len(&self) -> usize {
        self.lock().bodies.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Push `body` (at `place`) out of the other fish; leave its outline.
    /// Whether it touched one.
    fn meet(&self, place: u64, body: &mut Twin) -> bool {
        let mut pond = self.lock();
        let others = pond
            .bodies
            .iter()
            .filter(|(p, _)| **p != place)
            .map(|(_, n)| n);
        let mine = Neighbour::of(body);
        let touched =
            fish_contact::resolve_from(body, &mine, others, fish_contact::SKIN_ON_SKIN).is_some();
        // Untouched, the body is as its snapshot says.
        let now = if touched { Neighbour::of(body) } else { mine };
        pond.bodies.insert(place, now);
        touched
    }
}

impl Default for PhysicsConfig {
    /// The twin's calibrated fish with 5% more surge drag, 4% more cross-flow
    /// drag, a 4% stiffer tail (silicone modulus), the servo errors of
    /// [`ServoError::default`]; the 2 m x 1 m tank; a camera at 30 Hz with 2 mm
    /// and 1 deg noise.
    fn default() -> Self {
        let mut params = FishParams::default();
        params.hydro.surge_drag_coefficient *= 1.05;
        params.hydro.crossflow_drag_coefficient *= 1.04;
        params.tail.youngs_modulus_pa *= 1.04;
        Self {
            params,
            servo: ServoError::default(),
            walls: Some(Walls::default()),
            start_x_m: 0.3,
            start_y_m: 0.5,
            start_heading_deg: 0.0,
            tracker_rate_hz: 30.0,
            position_noise_m: 0.002,
            heading_noise_deg: 1.0,
            pond: None,
        }
    }
}

impl PhysicsConfig {
    /// Refuse values the physics cannot run with, naming the value.
    pub fn validate(&self) -> Result<(), String> {
        let s = &self.servo;
        for (name, v) in [
            ("servo offset_sd_deg", s.offset_sd_deg),
            ("servo command_sd_deg", s.command_sd_deg),
            ("servo deadband_deg", s.deadband_deg),
        ] {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return Err(format!("{name} {v} is out of range: 0..=10 deg"));
            }
        }
        for (name, v) in [
            ("start_x_m", self.start_x_m),
            ("start_y_m", self.start_y_m),
            ("start_heading_deg", self.start_heading_deg),
        ] {
            if !v.is_finite() {
                return Err(format!("{name} {v} is not a number"));
            }
        }
        if let Some(t) = &self.walls {
            t.validate()?;
            if !t.contains(self.start_x_m, self.start_y_m) {
                return Err(format!(
                    "start ({}, {}) m is outside the {} x {} m tank",
                    self.start_x_m, self.start_y_m, t.length_m, t.width_m
                ));
            }
        }
        if !(self.tracker_rate_hz.is_finite() && self.tracker_rate_hz > 0.0) {
            return Err(format!(
                "tracker_rate_hz {} must be positive",
                self.tracker_rate_hz
            ));
        }
        for (name, v) in [
            ("position_noise_m", self.position_noise_m),
            ("heading_noise_deg", self.heading_noise_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} {v} must be a non-negative number"));
            }
        }
        Ok(())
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
    /// Whether a wall touched the fish in the last step.
    pub wall_contact: bool,
    /// Whether another fish touched it in the last step.
    pub fish_contact: bool,
}

impl TruePose {
    /// As `sim/truth` publishes it: stamped `t_s` on the fleet's clock, with
    /// the servo tick it was taken at.
    pub fn as_sim_truth(
        &self,
        fish: shoal_proto::FishId,
        t_s: f64,
        tick: Option<u64>,
    ) -> shoal_proto::messages::SimTruth {
        shoal_proto::messages::SimTruth {
            fish,
            t_s,
            sim_t_s: self.t_s,
            tick,
            x_m: self.x_m,
            y_m: self.y_m,
            heading_deg: self.heading_deg,
            speed_m_s: self.speed_m_s,
            wall_contact: self.wall_contact,
            fish_contact: self.fish_contact,
        }
    }
}

/// The horn's state: the command it holds and its error there.
#[derive(Debug, Clone, Copy)]
struct ServoHold {
    offset_deg: f64,
    held_cmd_deg: f64,
    error_deg: f64,
}

pub struct Physics {
    twin: Twin,
    /// The body's time when the simulation started (after settling the servo).
    t0_s: f64,
    config: PhysicsConfig,
    servo: ServoHold,
    servo_rng: StdRng,
    camera_rng: StdRng,
    wall_contact: bool,
    fish_contact: bool,
    /// The pond this fish swims in with others, and its place there.
    pond: Option<(Pond, u64)>,
}

/// A standard normal deviate (Box-Muller; rand 0.8 has no normal distribution
/// without rand_distr).
fn normal(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Servo frames (50 Hz) the body settles on its servo's held position before
/// it is put in the tank: 5 s, long after the servo and the tail are still.
const SETTLE_FRAMES: usize = 250;

impl Physics {
    pub fn new(config: PhysicsConfig, seed: u64) -> Result<Self, String> {
        config.validate()?;
        let mut twin = Twin::new(config.params.clone()).map_err(|e| e.to_string())?;
        twin.set_pose(config.start_x_m, config.start_y_m, config.start_heading_deg);
        let mut servo_rng = StdRng::seed_from_u64(seed ^ SERVO_SEED_SALT);
        let camera_rng = StdRng::seed_from_u64(seed ^ CAMERA_SEED_SALT);
        let servo = ServoHold {
            offset_deg: config.servo.offset_sd_deg * normal(&mut servo_rng),
            held_cmd_deg: 0.0,
            error_deg: config.servo.command_sd_deg * normal(&mut servo_rng),
        };
        // The fish goes into the water with its servo powered and holding its
        // position (offset and error), the tail bent to it and at rest: the
        // horn's jump from 0 at power-up is a flick of the tail, and a flick is a
        // stroke (a 0.6 deg one sends the fish ~1 cm). Settle the body on the
        // held horn angle, then put it at the start at rest.
        let horn = servo.held_cmd_deg + servo.offset_deg + servo.error_deg;
        let mut t0_s = 0.0;
        if horn != 0.0 {
            for _ in 0..SETTLE_FRAMES {
                twin.step(horn, 0.02);
            }
            twin.set_body_velocity([0.0; 3]);
            twin.set_pose(config.start_x_m, config.start_y_m, config.start_heading_deg);
            t0_s = twin.state().t_s;
        }
        let mut p = Self {
            twin,
            t0_s,
            servo,
            servo_rng,
            camera_rng,
            wall_contact: false,
            fish_contact: false,
            pond: None,
            config,
        };
        // A start pose whose tail is through a wall (O' is inside, validated):
        // the wall pushes the fish in, as putting it in the tank would.
        if p.resolve_walls() {
            let s = p.twin.state();
            tracing::warn!(
                x_m = s.x_m,
                y_m = s.y_m,
                "the start pose put part of the fish through a wall; moved it inside"
            );
        }
        if let Some(pond) = p.config.pond.clone() {
            let place = pond.enter(&p.twin);
            p.pond = Some((pond, place));
        }
        Ok(p)
    }

    /// One servo frame of `dt_s` with the servo commanded to `servo_deg`: the
    /// horn moves (or not, within the deadband) to the command plus its error,
    /// the body swims, and the walls push back.
    pub fn step(&mut self, servo_deg: f64, dt_s: f64) {
        let e = &self.config.servo;
        if (servo_deg - self.servo.held_cmd_deg).abs() > e.deadband_deg {
            self.servo.held_cmd_deg = servo_deg;
            self.servo.error_deg = e.command_sd_deg * normal(&mut self.servo_rng);
        }
        let horn = self.servo.held_cmd_deg + self.servo.offset_deg + self.servo.error_deg;
        self.twin.step(horn, dt_s);
        self.fish_contact = match &self.pond {
            Some((pond, place)) => pond.meet(*place, &mut self.twin),
            None => false,
        };
        self.wall_contact = self.resolve_walls();
    }

    pub fn pose(&self) -> TruePose {
        let s = self.twin.state();
        TruePose {
            x_m: s.x_m,
            y_m: s.y_m,
            heading_deg: s.heading_deg,
            speed_m_s: s.speed_m_s,
            t_s: s.t_s - self.t0_s,
            wall_contact: self.wall_contact,
            fish_contact: self.fish_contact,
        }
    }

    /// The fish's body as the physics has it (midline, velocities, ...).
    pub fn body(&self) -> &Twin {
        &self.twin
    }

    /// What the camera sees: the true pose with noise (heading wrapped).
    pub fn observe(&mut self) -> (f64, f64, f64) {
        let p = self.pose();
        let rng = &mut self.camera_rng;
        let x = p.x_m + self.config.position_noise_m * normal(rng);
        let y = p.y_m + self.config.position_noise_m * normal(rng);
        let mut h = p.heading_deg + self.config.heading_noise_deg * normal(rng);
        h = h.rem_euclid(360.0);
        if h > 180.0 {
            h -= 360.0;
        }
        (x, y, h)
    }

    pub fn config(&self) -> &PhysicsConfig {
        &self.config
    }

    /// Keep the fish inside the tank (`shoal_twin::walls`). Returns whether
    /// any wall touched the fish; when none did, nothing was changed.
    fn resolve_walls(&mut self) -> bool {
        match &self.config.walls {
            Some(walls) => walls.resolve(&mut self.twin).is_some(),
            None => false,
        }
    }
}

impl Drop for Physics {
    /// A fish taken out of the water leaves the pond.
    fn drop(&mut self) {
        if let Some((pond, place)) = &self.pond {
            pond.leave(*place);
        }
    }
}

/// Separate the servo's and the camera's random streams from each other and
/// from the channel's for the same seed.
const SERVO_SEED_SALT: u64 = 0x0f15_0b0d_1e5e_ed01;
const CAMERA_SEED_SALT: u64 = 0xca3e_7a00_0b5e_ed02;

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_twin::gait::GaitGenerator;
    use shoal_twin::Gait;

    fn swim_gait(frequency_hz: f64, amplitude_deg: f64) -> GaitGenerator {
        let mut g = GaitGenerator::new(shoal_twin::ActiveBodyParams::default());
        g.set(Gait::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg: 0.0,
        });
        g
    }

    /// 5 s at 2 Hz, 40 deg from rest, one servo sample at a time.
    fn swim_5s(physics: &mut dyn FnMut(f64)) {
        let mut g = swim_gait(2.0, 40.0);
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

    /// The fish's outline is inside the tank: every midline point, and the
    /// head's and active body's width around theirs.
    fn assert_inside(fish: &Physics, what: &str) {
        let walls = fish.config.walls.unwrap();
        let s = fish.body().state();
        let (gap, q) = walls.clearance(fish.body());
        assert!(
            gap >= -1e-9,
            "{what}: outline point {q:?} is {gap} m from the wall at t = {:.2} s",
            s.t_s
        );
        for q in &s.midline_m {
            assert!(walls.contains(q[0], q[1]), "{what}: midline {q:?} outside");
        }
    }

    /// Distance of the fish's outline from the wall with inward normal `n`.
    fn gap_to(fish: &Physics, n: [f64; 2]) -> f64 {
        let g = fish.config.walls.unwrap().gaps_m(fish.body());
        match n {
            [1.0, _] => g[0],
            [-1.0, _] => g[1],
            [_, 1.0] => g[2],
            _ => g[3],
        }
    }

    fn speed(fish: &Physics) -> f64 {
        let v = fish.body().rigid_body().velocity;
        v[0].hypot(v[1])
    }

    /// The idle-drift cause, measured: the old servo model (white noise of
    /// 0.2 deg on every 50 Hz frame, here fed from outside into a servo with no
    /// errors of its own) makes an idle fish swim; the same fish with a servo
    /// held still does not move at all.
    #[test]
    fn white_servo_noise_makes_an_idle_fish_swim() {
        let config = PhysicsConfig {
            servo: ServoError {
                offset_sd_deg: 0.0,
                command_sd_deg: 0.0,
                deadband_deg: 0.0,
            },
            walls: None,
            ..PhysicsConfig::default()
        };
        let mut drift = Vec::new();
        for noise_deg in [0.0, 0.2] {
            let mut fish = Physics::new(config.clone(), 1).unwrap();
            let mut rng = StdRng::seed_from_u64(11);
            for _ in 0..300 * 50 {
                fish.step(noise_deg * normal(&mut rng), 0.02);
            }
            let p = fish.pose();
            let d = (p.x_m - 0.3).hypot(p.y_m - 0.5);
            println!(
                "white servo noise {noise_deg} deg per frame, 300 s idle: moved {d:.4} m \
                 (dx {:.4}, dy {:.4}), heading {:.2} deg, speed {:.4} m/s",
                p.x_m - 0.3,
                p.y_m - 0.5,
                p.heading_deg,
                p.speed_m_s
            );
            drift.push(d);
        }
        assert_eq!(drift[0], 0.0, "a servo held at 0 moves nothing");
        assert!(
            drift[1] > 0.3,
            "jitter is a flap, and flaps make thrust: {drift:?}"
        );
    }

    /// An idle fish (the default perturbed fish, its firmware holding the servo
    /// at 0, the servo's offset and error) moves less than 1 cm in 5 minutes.
    #[test]
    fn an_idle_fish_stays_put_for_five_minutes() {
        use crate::firmware::{Eeprom, Firmware, FirmwareConfig};
        for seed in [1, 2, 3] {
            let mut fish = Physics::new(PhysicsConfig::default(), seed).unwrap();
            let mut eeprom = Eeprom::default();
            let (mut fw, _hello) = Firmware::boot(
                shoal_proto::FishId::new(1).unwrap(),
                shoal_proto::FishKey::from_bytes([4; 32]),
                &mut eeprom,
                FirmwareConfig::default(),
            );
            let p0 = fish.pose();
            let mut max_d: f64 = 0.0;
            for _ in 0..300 * 50 {
                let (servo, _) = fw.tick();
                assert_eq!(servo, 0.0, "the firmware holds the tail straight");
                fish.step(servo, 0.02);
                let p = fish.pose();
                max_d = max_d.max((p.x_m - p0.x_m).hypot(p.y_m - p0.y_m));
            }
            let p = fish.pose();
            println!(
                "seed {seed}: servo offset {:.3} deg, error {:.3} deg; 300 s idle: moved at most \
                 {:.2e} m, heading change {:.2e} deg",
                fish.servo.offset_deg,
                fish.servo.error_deg,
                max_d,
                p.heading_deg - p0.heading_deg
            );
            assert!(max_d < 0.01, "seed {seed}: the idle fish moved {max_d} m");
            assert!(fish.servo.offset_deg != 0.0, "the servo is still perturbed");
        }
    }

    /// The servo's deadband: a command changing by less than it does not move
    /// the horn; one changing by more does, to the command plus a fresh error.
    #[test]
    fn the_servo_holds_within_its_deadband() {
        let mut fish = Physics::new(PhysicsConfig::default(), 5).unwrap();
        let before = fish.servo;
        fish.step(0.1, 0.02);
        assert_eq!(fish.servo.held_cmd_deg, before.held_cmd_deg);
        assert_eq!(fish.servo.error_deg, before.error_deg);
        fish.step(1.0, 0.02);
        assert_eq!(fish.servo.held_cmd_deg, 1.0);
        assert_ne!(fish.servo.error_deg, before.error_deg);
        // The same seed, the same servo: deterministic.
        let again = Physics::new(PhysicsConfig::default(), 5).unwrap();
        assert_eq!(again.servo.offset_deg, before.offset_deg);
    }

    /// A fish in the middle of the tank never feels the walls: bit for bit the
    /// fish on an unbounded plane.
    #[test]
    fn a_fish_in_the_middle_never_feels_the_walls() {
        let mut walled = Physics::new(
            PhysicsConfig {
                start_x_m: 0.6,
                ..PhysicsConfig::default()
            },
            3,
        )
        .unwrap();
        let mut open = Physics::new(
            PhysicsConfig {
                start_x_m: 0.6,
                walls: None,
                ..PhysicsConfig::default()
            },
            3,
        )
        .unwrap();
        let mut g = swim_gait(2.0, 40.0);
        for _ in 0..250 {
            let s = g.next_servo_deg();
            walled.step(s, 0.02);
            open.step(s, 0.02);
            assert!(!walled.pose().wall_contact);
        }
        assert!(walled.pose().x_m > 0.9, "it swam");
        assert_eq!(walled.body(), open.body(), "bit-identical");
    }

    /// Swim at full speed (3 Hz, 60 deg: the prototype's 2.15 BL/s) from
    /// `start` until the first contact with a wall and `strokes_s` more, then
    /// stop (the firmware's 0.5 s blend) and glide `glide_s`, checking the
    /// outline every frame. Returns the pose at the first contact.
    fn swim_into_wall(fish: &mut Physics, strokes_s: f64, glide_s: f64, what: &str) -> TruePose {
        let mut g = swim_gait(3.0, 60.0);
        let mut first = None;
        let mut after = 0.0;
        for _ in 0..20 * 50 {
            fish.step(g.next_servo_deg(), 0.02);
            assert_inside(fish, what);
            if first.is_none() && fish.pose().wall_contact {
                first = Some(fish.pose());
            }
            if first.is_some() {
                after += 0.02;
                if after >= strokes_s {
                    break;
                }
            }
        }
        let first = first.unwrap_or_else(|| panic!("{what}: never reached the wall"));
        g.set_with_blend(Gait::Stop, 0.5);
        for _ in 0..(glide_s * 50.0) as usize {
            fish.step(g.next_servo_deg(), 0.02);
            assert_inside(fish, what);
        }
        first
    }

    fn fish_at(x: f64, y: f64, heading_deg: f64, seed: u64) -> Physics {
        Physics::new(
            PhysicsConfig {
                start_x_m: x,
                start_y_m: y,
                start_heading_deg: heading_deg,
                ..PhysicsConfig::default()
            },
            seed,
        )
        .unwrap()
    }

    /// The same fish with a perfect servo: its tail exactly straight, so the
    /// body is symmetric about its axis (for the clean cases of the contact law).
    fn straight_fish_at(x: f64, y: f64, heading_deg: f64) -> Physics {
        Physics::new(
            PhysicsConfig {
                start_x_m: x,
                start_y_m: y,
                start_heading_deg: heading_deg,
                servo: ServoError {
                    offset_sd_deg: 0.0,
                    command_sd_deg: 0.0,
                    deadband_deg: 0.0,
                },
                ..PhysicsConfig::default()
            },
            1,
        )
        .unwrap()
    }

    /// A fish gliding straight at a wall at 0.5 m/s, tail straight and still
    /// (a fish that stopped swimming and coasts), heading square to it: it
    /// stops dead at the wall (the contact removes the nose's inward velocity,
    /// restitution 0), does not bounce, is not turned (the push is on its axis),
    /// and lies at rest against it.
    #[test]
    fn a_fish_gliding_square_into_each_wall_stops_dead_against_it() {
        let t = Walls::default();
        // (start x, y, heading, inward normal of the wall ahead)
        let cases = [
            (t.length_m - 0.5, 0.5, 0.0, [-1.0, 0.0]),
            (0.5, 0.5, 180.0, [1.0, 0.0]),
            (1.0, t.width_m - 0.5, 90.0, [0.0, -1.0]),
            (1.0, 0.5, -90.0, [0.0, 1.0]),
        ];
        for (x, y, h, n) in cases {
            let what = format!("gliding heading {h} from ({x}, {y})");
            let mut fish = straight_fish_at(x, y, h);
            fish.twin.set_body_velocity([0.5, 0.0, 0.0]);
            let hold = fish.servo.held_cmd_deg;
            let mut hit = None;
            let mut away: f64 = 0.0;
            for _ in 0..5 * 50 {
                fish.step(hold, 0.02);
                assert_inside(&fish, &what);
                let p = fish.pose();
                if let Some(h) = &hit {
                    let h: &TruePose = h;
                    // how far O' went back from the wall since the hit
                    away = away.max((p.x_m - h.x_m) * n[0] + (p.y_m - h.y_m) * n[1]);
                } else if p.wall_contact {
                    hit = Some(p);
                }
            }
            let hit = hit.unwrap_or_else(|| panic!("{what}: never reached the wall"));
            let gap = gap_to(&fish, n);
            let v = speed(&fish);
            let p = fish.pose();
            println!(
                "{what}: hit at {:.3} m/s; then back from the wall at most {away:.6} m; after 5 s \
                 gap {gap:.6} m, speed {v:.6} m/s, heading {:.4}",
                fish_speed_at_hit(&hit),
                p.heading_deg
            );
            assert!(gap < 1e-3, "{what}: against the wall: gap {gap}");
            assert!(away < 1e-3, "{what}: no bounce: {away} m");
            assert!(v < 1e-3, "{what}: at rest: {v} m/s");
            let turn = (p.heading_deg - h + 540.0).rem_euclid(360.0) - 180.0;
            assert!(turn.abs() < 0.1, "{what}: not turned: {turn} deg");
        }
    }

    /// The smoothed speed at the hit (the glide's speed, ~0.5 s average).
    fn fish_speed_at_hit(p: &TruePose) -> f64 {
        p.speed_m_s
    }

    /// Full speed (3 Hz, 60 deg) straight at each wall, and 3 s more of
    /// swimming at it after it hits, then stop and glide 30 s: no point of the
    /// body ever goes through. The head swings +-25 deg at this gait, so it
    /// meets the wall at an angle: the fish pivots about its nose, its tail
    /// beats against the wall, and it turns away and swims off (as a real one
    /// does; it cannot push through).
    #[test]
    fn a_fish_swimming_into_each_wall_at_full_speed_stays_in() {
        let t = Walls::default();
        let cases = [
            (t.length_m - 0.6, 0.5, 0.0, [-1.0, 0.0]),
            (0.6, 0.5, 180.0, [1.0, 0.0]),
            (1.0, t.width_m - 0.6, 90.0, [0.0, -1.0]),
            (1.0, 0.6, -90.0, [0.0, 1.0]),
        ];
        for (x, y, h, n) in cases {
            let what = format!("swimming heading {h} from ({x}, {y})");
            let mut fish = fish_at(x, y, h, 2);
            let hit = swim_into_wall(&mut fish, 3.0, 30.0, &what);
            let p = fish.pose();
            let gap = gap_to(&fish, n);
            println!(
                "{what}: hit at {:.2} m/s heading {:.1}; 30 s after stopping at ({:.3}, {:.3}) \
                 heading {:.1}, gap {gap:.4} m, speed {:.5} m/s",
                hit.speed_m_s,
                hit.heading_deg,
                p.x_m,
                p.y_m,
                p.heading_deg,
                speed(&fish)
            );
            assert!(hit.speed_m_s > 0.4, "{what}: it hit at full speed");
        }
    }

    /// At 45 deg into a corner, gliding: the nose meets both walls, the fish
    /// stops in the corner. Swimming at full speed into it: nothing goes
    /// through either wall.
    #[test]
    fn a_fish_swimming_into_a_corner_stays_in() {
        let t = Walls::default();
        // (swim start, glide start (the nose ~0.16 m from the corner: a glide
        // from 0.5 m/s goes ~0.25 m), heading, the two walls' inward normals)
        for ((x, y), (gx, gy), h, nx, ny) in [
            (
                (t.length_m - 0.5, t.width_m - 0.5),
                (t.length_m - 0.2, t.width_m - 0.2),
                45.0,
                [-1.0, 0.0],
                [0.0, -1.0],
            ),
            ((0.5, 0.5), (0.2, 0.2), -135.0, [1.0, 0.0], [0.0, 1.0]),
        ] {
            let what = format!("gliding into the corner heading {h}");
            let mut fish = straight_fish_at(gx, gy, h);
            fish.twin.set_body_velocity([0.5, 0.0, 0.0]);
            let hold = fish.servo.held_cmd_deg;
            for _ in 0..5 * 50 {
                fish.step(hold, 0.02);
                assert_inside(&fish, &what);
            }
            let (gx, gy) = (gap_to(&fish, nx), gap_to(&fish, ny));
            println!(
                "{what}: after 5 s gaps {gx:.5} / {gy:.5} m, speed {:.6}",
                speed(&fish)
            );
            assert!(gx < 2e-3 && gy < 2e-3, "{what}: in the corner: {gx} {gy}");
            assert!(speed(&fish) < 1e-3, "{what}: at rest");

            let what = format!("swimming into the corner heading {h}");
            let mut fish = fish_at(x, y, h, 4);
            let hit = swim_into_wall(&mut fish, 3.0, 30.0, &what);
            let p = fish.pose();
            println!(
                "{what}: hit at ({:.3}, {:.3}) {:.2} m/s; 30 s after stopping at ({:.3}, {:.3}) \
                 gaps {:.4} / {:.4} m, speed {:.5}",
                hit.x_m,
                hit.y_m,
                hit.speed_m_s,
                p.x_m,
                p.y_m,
                gap_to(&fish, nx),
                gap_to(&fish, ny),
                speed(&fish)
            );
        }
    }

    /// Hitting the top wall at 30 deg at full speed, the fish is turned along
    /// it (the wall's push at the nose, ahead of the centre of mass, yaws it)
    /// and slides along it instead of stopping.
    #[test]
    fn a_fish_hitting_a_wall_at_an_angle_slides_along_it() {
        let t = Walls::default();
        let mut fish = fish_at(0.25, t.width_m - 0.35, 30.0, 6);
        let mut g = swim_gait(3.0, 60.0);
        let mut first_contact = None;
        let mut headings = Vec::new();
        let mut contact_frames = 0;
        for i in 0..150 {
            fish.step(g.next_servo_deg(), 0.02);
            assert_inside(&fish, "30 deg");
            let p = fish.pose();
            if p.wall_contact {
                contact_frames += 1;
                if first_contact.is_none() {
                    first_contact = Some((i, p));
                }
            }
            if i >= 100 {
                headings.push(p.heading_deg);
            }
        }
        let (i0, p0) = first_contact.expect("it reached the wall");
        let p = fish.pose();
        // Over the last second (3 whole beats), the head's swing averages out.
        let mean_heading = headings.iter().sum::<f64>() / headings.len() as f64;
        let gap = gap_to(&fish, [0.0, -1.0]);
        println!(
            "30 deg: first contact at {:.2} s at ({:.3}, {:.3}); at 3 s ({:.3}, {:.3}), mean \
             heading over the last second {mean_heading:.1} deg, speed {:.3} m/s, gap {gap:.4} m, \
             {contact_frames} frames in contact",
            i0 as f64 * 0.02,
            p0.x_m,
            p0.y_m,
            p.x_m,
            p.y_m,
            p.speed_m_s,
        );
        assert!(
            p.x_m > p0.x_m + 0.3,
            "it slid along the wall: {} -> {}",
            p0.x_m,
            p.x_m
        );
        assert!(
            mean_heading.abs() < 15.0,
            "turned along the wall: {mean_heading}"
        );
        assert!(gap < 0.1, "still by the wall");
        assert!(p.speed_m_s > 0.2, "sliding, not stopped: {}", p.speed_m_s);
    }

    #[test]
    fn bad_values_are_refused_by_name() {
        let bad = |c: PhysicsConfig| Physics::new(c, 1).err().unwrap();
        let e = bad(PhysicsConfig {
            walls: Some(Walls::new(f64::NAN, 1.0)),
            ..PhysicsConfig::default()
        });
        assert!(e.contains("length_m NaN"), "{e}");
        let e = bad(PhysicsConfig {
            start_x_m: 2.5,
            ..PhysicsConfig::default()
        });
        assert!(e.contains("(2.5, 0.5)"), "{e}");
        let e = bad(PhysicsConfig {
            servo: ServoError {
                deadband_deg: -1.0,
                ..ServoError::default()
            },
            ..PhysicsConfig::default()
        });
        assert!(e.contains("deadband_deg -1"), "{e}");
        let e = bad(PhysicsConfig {
            walls: Some(Walls {
                contact: shoal_twin::WallContact {
                    friction: 5.0,
                    restitution: 0.0,
                },
                ..Walls::default()
            }),
            ..PhysicsConfig::default()
        });
        assert!(e.contains("friction 5"), "{e}");
    }
}
