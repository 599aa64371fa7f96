//! The twin: DESIGN §4 steps 1-6, stepped by one commanded servo angle at a time.
//!
//! Frames: the tank frame (x, y, z up, heading counter-clockwise from +x); the
//! body frame of the rigid head (origin O' at the head / active body plate, x
//! forward, y to the fish's left); the paper frame X'O'Y' of `active.rs` (X'
//! towards the tail, Y' = y), so body (x, y) = paper (-X', Y').
//!
//! Swimming (step 5) follows Lighthill's large-amplitude elongated-body theory:
//! the fish and the fluid it carries along (added mass m(s) = 0.25 pi S^2 rho tau
//! per unit length, lateral) form one system whose momentum (surge, sway, yaw)
//!   h = sum_i G_i^T (mass_i + m_i ds n_i n_i^T) (G_i nu + r_dot_i)
//! changes only through what the trailing edge sheds into the wake,
//!   F_te = -m_te [w U n + 1/2 w^2 t]   (w = V.n, U = -V.t, t towards the tail),
//! cross-flow drag on every section, surge drag and yaw damping. It is integrated
//! in the body frame with Kirchhoff's equations, and the body velocity
//! nu = (u, v, r) recovered from h each substep, so recoil (the head yawing
//! against the tail) comes out of momentum conservation.

use serde::{Deserialize, Serialize};

use crate::active;
use crate::cycle::{self, CycleFigures, CycleSample};
use crate::params::{FishParams, Mode, ParamsError};
use crate::reel;
use crate::servo::Servo;
use crate::tail::{self, TailModel, TailState};

/// A rigid section of the head, precomputed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
struct HeadNode {
    x_m: f64,
    mass_kg: f64,
    added_mass_kg: f64,
    drag_kg_m: f64,
}

impl HeadNode {
    /// The node as a section of the fish: on the body axis, normal to it, rigid.
    #[inline(always)]
    fn node(&self) -> Node {
        Node {
            r: [self.x_m, 0.0],
            rd: [0.0, 0.0],
            n: [0.0, 1.0],
            mass: self.mass_kg,
            added: self.added_mass_kg,
            drag: self.drag_kg_m,
        }
    }
}

/// What the twin publishes. SI units, angles in degrees, units in the names.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TwinState {
    /// Time since the twin started: the sum of the step periods it was given.
    pub t_s: f64,
    /// Position of O' (the head / active body plate) in the tank frame.
    pub x_m: f64,
    pub y_m: f64,
    /// Heading of the head, wrapped to (-180, 180], counter-clockwise from +x.
    pub heading_deg: f64,
    /// The same, unwrapped (continuous through +-180).
    pub heading_unwrapped_deg: f64,
    /// Instantaneous body-frame velocities of O'.
    pub surge_m_s: f64,
    pub sway_m_s: f64,
    /// Forward speed averaged over ~0.5 s (exponential moving average of surge).
    pub speed_m_s: f64,
    pub speed_bl_s: f64,
    pub yaw_rate_deg_s: f64,
    /// The last servo angle commanded, and where the horn actually is.
    pub servo_cmd_deg: f64,
    pub servo_deg: f64,
    /// Active body bending angle Phi (inverse of eq. 4 on the actual servo angle).
    pub phi_deg: f64,
    /// PRBM joint angles theta_1..theta_3.
    pub theta_deg: [f64; 3],
    /// Midline in the tank frame: nose, O', the N active-body joints (eq. 5),
    /// then the tail PRBM points P_0..P_3 (eq. 9), P_3 being the trailing edge.
    pub midline_m: Vec<[f64; 2]>,
    /// Flapping frequency measured from the last full cycle of Phi.
    pub flapping_frequency_hz: f64,
    /// Peak-to-peak lateral excursion of the trailing edge over the last cycle,
    /// across that cycle's mean path (`cycle.rs`).
    pub tail_amplitude_pp_m: f64,
    /// St = f A / U with A the single (half peak-to-peak) amplitude: the paper's
    /// convention (its 0.39 at 0.667 m/s and 3 Hz is A = 87 mm, which is less than
    /// any peak-to-peak excursion a 60 deg flap can give; see twin/README.md).
    pub strouhal: f64,
    /// St = f A_pp / U, the wake-width convention (Triantafyllou): twice `strouhal`.
    #[serde(default)]
    pub strouhal_peak_to_peak: f64,
    /// Re = U BL / nu.
    pub reynolds: f64,
    /// Phase speed V of the body wave from the tail base O to the trailing edge,
    /// along the swimming path (first harmonic of the lateral excursions over the
    /// last cycle of Phi). Positive: the wave runs towards the tail.
    #[serde(default)]
    pub body_wave_speed_m_s: f64,
    /// Froude efficiency of Lighthill's (small-amplitude) elongated-body theory,
    /// (1 + U/V) / 2, with the body wave speed V measured on the twin's own
    /// midline: the estimate the paper's 0.86 is (it matches its U at V = f BL).
    pub froude_efficiency: f64,
    /// Froude efficiency from the large-amplitude energy balance at the trailing
    /// edge: thrust power / (thrust power + wake energy flux), smoothed over 0.5 s.
    /// Lower than `froude_efficiency` because the twin's large-amplitude trailing
    /// edge sheds lateral momentum the small-amplitude theory neglects.
    #[serde(default)]
    pub froude_efficiency_wake: f64,
    /// Instantaneous reactive force of the trailing edge along the body axis.
    pub thrust_n: f64,
    /// Running integrals of the trailing-edge thrust (N s) and of the wake energy
    /// flux 1/2 m w^2 U (J), so a caller can average the Froude efficiency over
    /// any window exactly: eta = T U / (T U + E).
    pub thrust_impulse_n_s: f64,
    pub wake_energy_j: f64,
}

/// One point of the fish's midline as something outside the fish (a wall)
/// meets it: where it is, and how it moves because the fish changes shape.
/// See [`Twin::body_points`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPoint {
    /// In the body frame of the head: origin O', x forward, y to the fish's left.
    pub body_m: [f64; 2],
    /// The point's velocity in the body frame from the change of shape alone
    /// (bending of the active body, tail joints); the rigid motion (u, v, r) of
    /// the head adds `(u - r y, v + r x)`.
    pub shape_velocity_m_s: [f64; 2],
    /// In the tank frame (the same point as in [`TwinState::midline_m`]).
    pub tank_m: [f64; 2],
}

/// The rigid-body part of the twin's mechanics at this instant: what an
/// external impulse acts on. See [`Twin::rigid_body`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    /// Body velocity of O' (surge m/s, sway m/s, yaw rate rad/s) that the next
    /// substep moves with: recovered from the momentum of fish + entrained fluid
    /// at the present shape (`TwinState::surge_m_s` etc. are from the start of
    /// the last substep, one substep older).
    pub velocity: [f64; 3],
    /// Generalised mass matrix of the fish and the fluid it carries along (kg,
    /// kg m, kg m^2), body frame, about O'; symmetric positive definite. An
    /// impulse changes the velocity by `M^-1` times the generalised impulse.
    pub mass_matrix: [[f64; 3]; 3],
}

impl RigidBody {
    /// The change of body velocity an external generalised impulse (N s along
    /// x and y of the body frame, N m s about O') causes: `M^-1 J`.
    pub fn velocity_change(&self, impulse: [f64; 3]) -> [f64; 3] {
        crate::linalg::solve3(self.mass_matrix, impulse)
    }

    /// The generalised impulse of a force impulse `j` (body frame, N s) applied
    /// at the body point `r` (m): (j_x, j_y, r x j).
    pub fn impulse_at(r: [f64; 2], j: [f64; 2]) -> [f64; 3] {
        [j[0], j[1], r[0] * j[1] - r[1] * j[0]]
    }
}

/// The digital twin of one fish. Clone it, serialise it, resume it: a
/// deserialised twin steps bit for bit like the original.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Twin {
    params: FishParams,
    tail_model: TailModel,
    head: Vec<HeadNode>,
    servo: Servo,
    /// Bending angle Phi (rad), its rate, and the rate one substep earlier.
    phi: f64,
    phi_dot: f64,
    phi_dot_prev: f64,
    tail: TailState,
    /// Quasi-static mode: Phi at the start of the current step, and the rate and
    /// acceleration of Phi averaged over whole servo periods. The quasi-static
    /// load has no inertia to filter the 50 Hz staircase of the commands, so it
    /// takes its rates per servo period, as the paper's smooth Phi(t) does.
    step_phi_start: f64,
    qs_phi_dot: f64,
    qs_phi_ddot: f64,
    /// Momentum of fish + entrained fluid in the body frame (Px, Py, H about O').
    momentum: [f64; 3],
    /// Body velocity (u, v, r).
    nu: [f64; 3],
    /// Pose in the tank frame (x, y, heading rad, unwrapped).
    pose: [f64; 3],
    /// The current cycle of Phi so far (from its upward zero crossing), for the
    /// per-cycle figures of `cycle.rs`. Bounded by `MAX_CYCLE_SAMPLES`.
    #[serde(default)]
    cycle: Vec<CycleSample>,
    last_crossing_t: Option<f64>,
    prev_phi_sign: bool,
    /// Smoothed thrust (N) and wake power (W) for the Froude efficiency.
    power_thrust_avg: f64,
    power_wake_avg: f64,
    state: TwinState,
    /// Per-substep scratch (not state: not serialised, not compared).
    #[serde(skip)]
    scratch: DragRows,
}

/// What the cross-flow drag of one moving section needs once the body velocity
/// nu is known: the normal velocity is w = n.(nu_lin + rd) = nu0 n0 + nu1 n1 +
/// nu2 (x n1 - y n0) + n.rd, so the mass-matrix pass stores (n0, n1, x n1 - y n0,
/// n.rd, drag) and the drag pass does not walk the tail's kinematics again.
#[derive(Debug, Default)]
struct DragRows(Vec<[f64; 5]>);

impl Clone for DragRows {
    /// A clone (a prediction's twin) gets its own empty scratch: nothing in it
    /// outlives a substep, so there is nothing to copy.
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl PartialEq for DragRows {
    fn eq(&self, _: &Self) -> bool {
        true // scratch: its contents never outlive a substep
    }
}

/// One section of the fish in the body frame, as the momentum and force sums
/// of a substep see it.
#[derive(Clone, Copy)]
struct Node {
    r: [f64; 2],
    /// Velocity from the body's change of shape.
    rd: [f64; 2],
    /// Unit normal.
    n: [f64; 2],
    mass: f64,
    added: f64,
    drag: f64,
}

/// Mass, added mass and cross-flow drag factor of one vertebra section.
struct ActiveSection {
    mass_kg: f64,
    added_mass_kg: f64,
    drag_kg_m: f64,
}

/// See [`Twin::substep_consts`].
struct SubstepConsts {
    h: f64,
    servo_decay: f64,
    active: ActiveSection,
    head_mass: MassSums,
}

/// Generalised mass matrix (upper triangle) and shape momentum, summed over
/// sections.
#[derive(Clone, Copy, Default)]
struct MassSums {
    mm: [[f64; 3]; 3],
    hs: [f64; 3],
}

impl MassSums {
    #[inline(always)]
    fn add(&mut self, nd: &Node) {
        let [x, y] = nd.r;
        let [nx, ny] = nd.n;
        let a11 = nd.mass + nd.added * nx * nx;
        let a12 = nd.added * nx * ny;
        let a22 = nd.mass + nd.added * ny * ny;
        let c0 = -a11 * y + a12 * x;
        let c1 = -a12 * y + a22 * x;
        let mm = &mut self.mm;
        mm[0][0] += a11;
        mm[0][1] += a12;
        mm[1][1] += a22;
        mm[0][2] += c0;
        mm[1][2] += c1;
        mm[2][2] += -y * c0 + x * c1;
        let g0 = a11 * nd.rd[0] + a12 * nd.rd[1];
        let g1 = a12 * nd.rd[0] + a22 * nd.rd[1];
        self.hs[0] += g0;
        self.hs[1] += g1;
        self.hs[2] += -y * g0 + x * g1;
    }
}

const SMOOTHING_S: f64 = 0.5;

/// A cycle of Phi longer than this is not flapping (the slowest gait of Fig. 14
/// is 0.5 Hz, a 2 s cycle).
const NO_FLAPPING_S: f64 = 2.5;

/// A cycle of more samples than this (2.5 s at 800 Hz) is not kept whole; the
/// bound keeps a twin's state small whatever sample rate it is fed.
const MAX_CYCLE_SAMPLES: usize = 2000;

#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

const HEAD_NODES: usize = 4;

impl Twin {
    /// A fish at rest at the tank origin, heading +x, tail straight.
    pub fn new(params: FishParams) -> Result<Self, ParamsError> {
        params.validate()?;
        let tail_model = TailModel::new(&params);
        let lh = params.head_length_m();
        let mh = params.head_mass_kg();
        let ds = lh / HEAD_NODES as f64;
        let head = (0..HEAD_NODES)
            .map(|i| {
                let x = (i as f64 + 0.5) * ds;
                // Elliptic nose: full depth at the plate, none at the tip.
                let s = params.body.head_height_m * (1.0 - (x / lh).powi(2)).max(0.0).sqrt();
                HeadNode {
                    x_m: x,
                    mass_kg: mh / HEAD_NODES as f64,
                    added_mass_kg: tail::added_mass_kg_m(&params, s) * ds,
                    drag_kg_m: 0.5
                        * params.fluid.density_kg_m3
                        * params.hydro.crossflow_drag_coefficient
                        * s
                        * ds,
                }
            })
            .collect();
        let mut t = Self {
            params,
            tail_model,
            head,
            servo: Servo::default(),
            phi: 0.0,
            phi_dot: 0.0,
            phi_dot_prev: 0.0,
            tail: TailState::default(),
            step_phi_start: 0.0,
            qs_phi_dot: 0.0,
            qs_phi_ddot: 0.0,
            momentum: [0.0; 3],
            nu: [0.0; 3],
            pose: [0.0; 3],
            cycle: Vec::new(),
            last_crossing_t: None,
            prev_phi_sign: false,
            power_thrust_avg: 0.0,
            power_wake_avg: 0.0,
            state: TwinState::default(),
            scratch: DragRows::default(),
        };
        t.update_state(0.0);
        Ok(t)
    }

    /// Place the fish (before or between steps), e.g. at its observed pose.
    pub fn set_pose(&mut self, x_m: f64, y_m: f64, heading_deg: f64) {
        self.pose = [x_m, y_m, heading_deg.to_radians()];
        // A jump is not swimming: start the cycle figures afresh.
        self.cycle.clear();
        self.last_crossing_t = None;
        self.update_state(0.0);
    }

    pub fn params(&self) -> &FishParams {
        &self.params
    }

    /// Move the fish by (dx, dy) in the tank frame without touching anything
    /// else: its velocities, shape and the cycle figures go on (unlike
    /// [`Twin::set_pose`], which is a placement and starts the cycle figures
    /// afresh). For contact with the outside world: a wall pushing the fish back
    /// out by the depth it went in.
    pub fn displace(&mut self, dx_m: f64, dy_m: f64) {
        self.pose[0] += dx_m;
        self.pose[1] += dy_m;
        self.state.x_m = self.pose[0];
        self.state.y_m = self.pose[1];
        for p in &mut self.state.midline_m {
            p[0] += dx_m;
            p[1] += dy_m;
        }
    }

    /// Correct the fish's pose by (dx, dy) in the tank frame and its heading by
    /// `dheading_deg`, keeping everything else: the body-frame velocities, the
    /// shape and the cycle figures. What an estimator does with an
    /// observation (a placement is [`Twin::set_pose`]).
    pub fn nudge(&mut self, dx_m: f64, dy_m: f64, dheading_deg: f64) {
        self.pose[0] += dx_m;
        self.pose[1] += dy_m;
        self.pose[2] += dheading_deg.to_radians();
        let mut mid = std::mem::take(&mut self.state.midline_m);
        self.midline(&mut mid);
        self.state.midline_m = mid;
        self.state_pose();
    }

    /// The reported position and heading (wrapped and unwrapped) from the pose.
    fn state_pose(&mut self) {
        let st = &mut self.state;
        st.x_m = self.pose[0];
        st.y_m = self.pose[1];
        st.heading_unwrapped_deg = self.pose[2].to_degrees();
        let mut hd = st.heading_unwrapped_deg.rem_euclid(360.0);
        if hd > 180.0 {
            hd -= 360.0;
        }
        st.heading_deg = hd;
    }

    /// The rigid-body velocity and generalised mass matrix at this instant.
    /// Between steps only: it is what the next substep starts from. A twin with
    /// a fixed head (`model.head_fixed`) has zero velocity.
    pub fn rigid_body(&self) -> RigidBody {
        let (mm, hs) = self.mass_matrix_now();
        let velocity = if self.params.model.head_fixed {
            [0.0; 3]
        } else {
            crate::linalg::solve3(
                mm,
                [
                    self.momentum[0] - hs[0],
                    self.momentum[1] - hs[1],
                    self.momentum[2] - hs[2],
                ],
            )
        };
        RigidBody {
            velocity,
            mass_matrix: mm,
        }
    }

    /// Give the head the body velocity `velocity` (surge m/s, sway m/s, yaw rate
    /// rad/s) now, keeping the shape and its rates: the momentum of fish +
    /// fluid becomes `M nu + h_shape`, so the next substep moves with exactly
    /// this velocity. This is how an external impulse (a wall's contact) enters
    /// the model: [`RigidBody::velocity_change`] says by how much. The reported
    /// surge, sway and yaw rate follow at once; the smoothed speed and the
    /// energy figures go on from what they were. No effect with a fixed head.
    pub fn set_body_velocity(&mut self, velocity: [f64; 3]) {
        if self.params.model.head_fixed {
            return;
        }
        let (mm, hs) = self.mass_matrix_now();
        for (i, row) in mm.iter().enumerate() {
            self.momentum[i] =
                row[0] * velocity[0] + row[1] * velocity[1] + row[2] * velocity[2] + hs[i];
        }
        self.nu = velocity;
        self.state.surge_m_s = velocity[0];
        self.state.sway_m_s = velocity[1];
        self.state.yaw_rate_deg_s = velocity[2].to_degrees();
    }

    /// The midline points of [`TwinState::midline_m`] (nose, O', the active
    /// body's joints, the tail's P_0..P_3) with their body-frame positions and
    /// the velocities the change of shape gives them.
    pub fn body_points(&self) -> Vec<BodyPoint> {
        let ab = self.params.active_body;
        let shape = active::shape(&ab, self.phi, self.phi_dot);
        let kin = tail::kinematics(
            &self.tail_model,
            &shape,
            self.phi,
            self.phi_dot,
            0.0,
            self.tail.theta,
            self.tail.theta_dot,
        );
        // paper frame (X' towards the tail) -> body frame (x forward)
        let body = |p: [f64; 2]| [-p[0], p[1]];
        let mut out = Vec::with_capacity(shape.n + 6);
        out.push(([self.params.head_length_m(), 0.0], [0.0, 0.0]));
        for j in 0..=shape.n {
            out.push((body(shape.joints[j]), body(shape.joint_vel[j])));
        }
        for l in 1..=4 {
            out.push((body(kin.link_start[l]), body(kin.link_start_vel[l])));
        }
        let (s, c) = self.pose[2].sin_cos();
        out.into_iter()
            .map(|(b, v)| BodyPoint {
                body_m: b,
                shape_velocity_m_s: v,
                tank_m: [
                    self.pose[0] + c * b[0] - s * b[1],
                    self.pose[1] + s * b[0] + c * b[1],
                ],
            })
            .collect()
    }

    /// Generalised mass matrix and shape momentum at the present shape and
    /// rates: the same sums the next substep starts with (see `substep`).
    fn mass_matrix_now(&self) -> ([[f64; 3]; 3], [f64; 3]) {
        let ab = self.params.active_body;
        let shape = active::shape(&ab, self.phi, self.phi_dot);
        // Velocities do not depend on Phi_ddot; only the accelerations would.
        let kin = tail::kinematics(
            &self.tail_model,
            &shape,
            self.phi,
            self.phi_dot,
            0.0,
            self.tail.theta,
            self.tail.theta_dot,
        );
        let c = self.substep_consts(self.params.model.internal_dt_s);
        let mut sums = c.head_mass;
        self.for_each_moving_node(&shape, &kin, &c.active, |nd| sums.add(&nd));
        let MassSums { mut mm, hs } = sums;
        mm[0][0] += self.params.hydro.surge_added_mass_ratio * self.params.body.mass_kg;
        mm[1][0] = mm[0][1];
        mm[2][0] = mm[0][2];
        mm[2][1] = mm[1][2];
        (mm, hs)
    }

    pub fn state(&self) -> &TwinState {
        &self.state
    }

    /// Spring constants K_1..K_3 the tail uses (N m/rad).
    pub fn spring_constants_n_m(&self) -> [f64; 3] {
        self.tail_model.k_n_m
    }

    /// Advance by `dt_s` with the servo commanded to `servo_deg` (held for the
    /// whole period, as the servo holds its last PWM pulse).
    pub fn step(&mut self, servo_deg: f64, dt_s: f64) -> &TwinState {
        if dt_s > 0.0 && dt_s.is_finite() {
            let n = (dt_s / self.params.model.internal_dt_s - 1e-9)
                .ceil()
                .max(1.0) as usize;
            let c = self.substep_consts(dt_s / n as f64);
            for _ in 0..n {
                self.substep(servo_deg, &c);
            }
        }
        if dt_s > 0.0 && dt_s.is_finite() {
            let rate = (self.phi - self.step_phi_start) / dt_s;
            self.qs_phi_ddot = (rate - self.qs_phi_dot) / dt_s;
            self.qs_phi_dot = rate;
            self.step_phi_start = self.phi;
        }
        self.state.servo_cmd_deg = servo_deg;
        self.update_state(dt_s.max(0.0));
        &self.state
    }

    fn substep(&mut self, cmd_deg: f64, c: &SubstepConsts) {
        let h = c.h;
        let ab = self.params.active_body;
        let head_fixed = self.params.model.head_fixed;
        let shape = active::shape(&ab, self.phi, self.phi_dot);
        let phi_ddot = (self.phi_dot - self.phi_dot_prev) / h;
        let kin = tail::kinematics(
            &self.tail_model,
            &shape,
            self.phi,
            self.phi_dot,
            phi_ddot,
            self.tail.theta,
            self.tail.theta_dot,
        );

        // --- generalised mass matrix and shape momentum (the head's share is
        // the same every substep: start from it)
        let mut sums = c.head_mass;
        let mut rows = std::mem::take(&mut self.scratch.0);
        rows.clear();
        self.for_each_moving_node(&shape, &kin, &c.active, |nd| {
            sums.add(&nd);
            let [x, y] = nd.r;
            let [n0, n1] = nd.n;
            rows.push([n0, n1, x * n1 - y * n0, dot(nd.rd, nd.n), nd.drag]);
        });
        let MassSums { mut mm, hs } = sums;
        mm[0][0] += self.params.hydro.surge_added_mass_ratio * self.params.body.mass_kg;
        mm[1][0] = mm[0][1];
        mm[2][0] = mm[0][2];
        mm[2][1] = mm[1][2];

        let nu = if head_fixed {
            [0.0; 3]
        } else {
            crate::linalg::solve3(
                mm,
                [
                    self.momentum[0] - hs[0],
                    self.momentum[1] - hs[1],
                    self.momentum[2] - hs[2],
                ],
            )
        };
        self.nu = nu;

        // --- external forces: cross-flow drag, trailing edge, surge drag, yaw damping
        let mut f = [0.0; 3];
        let mut add_drag = |[n0, n1, m, a, drag]: [f64; 5]| {
            let w = nu[0] * n0 + nu[1] * n1 + nu[2] * m + a;
            let fm = -drag * w.abs() * w;
            f[0] += fm * n0;
            f[1] += fm * n1;
            f[2] += fm * m;
        };
        for hn in &self.head {
            // On the axis, normal to it, rigid: n = (0, 1), x n1 - y n0 = x.
            add_drag([0.0, 1.0, hn.x_m, 0.0, hn.drag_kg_m]);
        }
        for &row in &rows {
            add_drag(row);
        }
        self.scratch.0 = rows;
        // trailing edge (end of link 3)
        let te = kin.link_start[4];
        let tev = kin.link_start_vel[4];
        let [c3, s3] = kin.link_cs[3];
        let rt = [-te[0], te[1]];
        let vt = [
            nu[0] - nu[2] * rt[1] - tev[0],
            nu[1] + nu[2] * rt[0] + tev[1],
        ];
        let tt = [-c3, s3]; // tangent towards the tail
        let nt = [s3, c3];
        let w = dot(vt, nt);
        let u_t = -dot(vt, tt);
        let m_te = self.tail_model.te_added_mass_kg_m;
        // Shedding needs the flow to leave at the trailing edge; fade the wake
        // terms in over the first 2 cm/s of tangential flow.
        let shed = (u_t / 0.02).clamp(0.0, 1.0);
        let fte_n = -m_te * w * u_t.max(0.0);
        let fte_t = -0.5 * m_te * w * w * shed;
        let fte = [fte_n * nt[0] + fte_t * tt[0], fte_n * nt[1] + fte_t * tt[1]];
        f[0] += fte[0];
        f[1] += fte[1];
        f[2] += rt[0] * fte[1] - rt[1] * fte[0];
        let front = std::f64::consts::FRAC_PI_4
            * self.params.body.head_height_m
            * self.params.body.head_width_m;
        f[0] -= 0.5
            * self.params.fluid.density_kg_m3
            * self.params.hydro.surge_drag_coefficient
            * front
            * nu[0]
            * nu[0].abs();
        f[2] -= self.params.hydro.yaw_damping_n_m_s * nu[2];

        // energy bookkeeping (Lighthill: useful = thrust x speed, lost = wake energy flux)
        let p_wake = 0.5 * m_te * w * w * u_t.max(0.0);
        self.state.thrust_n = fte[0];
        self.state.thrust_impulse_n_s += fte[0] * h;
        self.state.wake_energy_j += p_wake * h;
        let a = h / (SMOOTHING_S + h);
        self.power_thrust_avg += a * (fte[0] - self.power_thrust_avg);
        self.power_wake_avg += a * (p_wake - self.power_wake_avg);

        if !head_fixed {
            let [px, py, hz] = self.momentum;
            self.momentum = [
                px + h * (f[0] + nu[2] * py),
                py + h * (f[1] - nu[2] * px),
                hz + h * (f[2] - (nu[0] * py - nu[1] * px)),
            ];
            let (s, c) = self.pose[2].sin_cos();
            self.pose[0] += h * (nu[0] * c - nu[1] * s);
            self.pose[1] += h * (nu[0] * s + nu[1] * c);
            self.pose[2] += h * nu[2];
        }

        // --- servo and reel to the next instant
        self.servo
            .advance_with_decay(&self.params.servo, cmd_deg, h, c.servo_decay);
        let phi_new = reel::phi_deg_from_servo_deg(&ab, self.servo.angle_deg).to_radians();
        self.phi_dot_prev = self.phi_dot;
        self.phi_dot = (phi_new - self.phi) / h;
        let phi_old = self.phi;
        self.phi = phi_new;

        // --- tail to the next instant
        match self.params.model.mode {
            Mode::Dynamic => {
                tail::step_dynamic(&self.tail_model, &mut self.tail, &kin, nu, phi_ddot, h);
            }
            Mode::QuasiStatic => {
                let _ = phi_old;
                let shape_new = active::shape(&ab, self.phi, self.qs_phi_dot);
                let th = tail::solve_quasi_static(
                    &self.tail_model,
                    &mut self.tail,
                    &ab,
                    &shape_new,
                    self.phi,
                    self.qs_phi_dot,
                    self.qs_phi_ddot,
                    // Only the cruising speed U (smoothed surge) enters the
                    // quasi-static load, as in eq. (6): with the instantaneous body
                    // velocity in it, the inertia-free tail would close an
                    // algebraic loop with the recoil and go unstable.
                    [self.state.speed_m_s, 0.0, 0.0],
                    h,
                );
                for j in 0..3 {
                    self.tail.theta_dot[j] = (th[j] - self.tail.theta[j]) / h;
                }
                self.tail.theta = th;
            }
        }
    }

    /// What every substep of one step shares: the substep, the servo's lag
    /// factor for it, the constant masses of the active-body sections, and the
    /// rigid head's share of the mass matrix.
    fn substep_consts(&self, h: f64) -> SubstepConsts {
        let p = &self.params;
        let seg = p.active_body.vertebra_length_m + p.active_body.gap_m;
        let mut head_mass = MassSums::default();
        for hn in &self.head {
            head_mass.add(&hn.node());
        }
        SubstepConsts {
            h,
            servo_decay: Servo::decay(&p.servo, h),
            head_mass,
            active: ActiveSection {
                mass_kg: p.body.active_body_mass_kg / p.active_body.vertebrae as f64,
                added_mass_kg: tail::added_mass_kg_m(p, p.body.active_body_height_m) * seg,
                drag_kg_m: 0.5
                    * p.fluid.density_kg_m3
                    * p.hydro.crossflow_drag_coefficient
                    * p.body.active_body_height_m
                    * seg,
            },
        }
    }

    /// Call `f` on every section of the fish in the body frame that moves with
    /// the shape, from head to trailing edge: the N vertebrae, then the tail
    /// strips (the rigid head nodes are [`HeadNode::node`]). The sections are
    /// rebuilt from `shape` and `kin` on each call (a few multiply-adds each)
    /// rather than stored in fixed-capacity arrays that would have to be
    /// zero-filled every substep.
    #[inline(always)]
    fn for_each_moving_node(
        &self,
        shape: &active::ActiveShape,
        kin: &tail::TailKin,
        act: &ActiveSection,
        mut f: impl FnMut(Node),
    ) {
        for j in 1..=shape.n {
            let a = shape.joints[j - 1];
            let b = shape.joints[j];
            let va = shape.joint_vel[j - 1];
            let vb = shape.joint_vel[j];
            let [c, s] = shape.seg_cs[j];
            f(Node {
                r: [-(a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5],
                rd: [-(va[0] + vb[0]) * 0.5, (va[1] + vb[1]) * 0.5],
                n: [s, c], // paper (-sin, cos) -> body (sin, cos)
                mass: act.mass_kg,
                added: act.added_mass_kg,
                drag: act.drag_kg_m,
            });
        }
        for st in &self.tail_model.strips {
            let [c, s] = kin.link_cs[st.link];
            let sk = kin.strip(st);
            f(Node {
                r: [-sk.p[0], sk.p[1]],
                rd: [-sk.v[0], sk.v[1]],
                n: [s, c],
                mass: st.mass_kg_m * st.ds_m,
                added: st.added_mass_kg_m * st.ds_m,
                drag: st.drag_kg_m2 * st.ds_m,
            });
        }
    }

    /// Midline in the tank frame (see [`TwinState::midline_m`]).
    fn midline(&self, out: &mut Vec<[f64; 2]>) {
        let ab = self.params.active_body;
        let shape = active::shape(&ab, self.phi, 0.0);
        let kin = tail::kinematics(
            &self.tail_model,
            &shape,
            self.phi,
            0.0,
            0.0,
            self.tail.theta,
            [0.0; 3],
        );
        let (s, c) = self.pose[2].sin_cos();
        let to_tank = |p: [f64; 2]| {
            let (bx, by) = (-p[0], p[1]);
            [
                self.pose[0] + c * bx - s * by,
                self.pose[1] + s * bx + c * by,
            ]
        };
        out.clear();
        out.push(to_tank([-self.params.head_length_m(), 0.0]));
        for j in 0..=shape.n {
            out.push(to_tank(shape.joints[j]));
        }
        for l in 1..=4 {
            out.push(to_tank(kin.link_start[l]));
        }
    }

    fn update_state(&mut self, dt_s: f64) {
        let mut mid = std::mem::take(&mut self.state.midline_m);
        self.midline(&mut mid);
        let te = *mid.last().unwrap();
        let base = mid[self.params.active_body.vertebrae as usize + 1];
        self.state.midline_m = mid;
        self.state.t_s += dt_s;
        self.state_pose();
        let st = &mut self.state;
        st.surge_m_s = self.nu[0];
        st.sway_m_s = self.nu[1];
        st.yaw_rate_deg_s = self.nu[2].to_degrees();
        st.servo_deg = self.servo.angle_deg;
        st.phi_deg = self.phi.to_degrees();
        st.theta_deg = self.tail.theta.map(f64::to_degrees);
        let bl = self.params.body.body_length_m;
        if dt_s > 0.0 {
            let a = dt_s / (SMOOTHING_S + dt_s);
            st.speed_m_s += a * (self.nu[0] - st.speed_m_s);
        }
        st.speed_bl_s = st.speed_m_s / bl;
        st.reynolds = st.speed_m_s.abs() * bl / self.params.fluid.kinematic_viscosity_m2_s;
        let useful = self.power_thrust_avg * st.speed_m_s;
        let total = useful + self.power_wake_avg;
        st.froude_efficiency_wake = if useful > 0.0 && total > 0.0 {
            useful / total
        } else {
            0.0
        };
        // Tail amplitude and body wave over the last whole cycle of Phi (from
        // one upward zero crossing to the next).
        let sample = CycleSample {
            t_s: st.t_s,
            head_m: [self.pose[0], self.pose[1]],
            base_m: base,
            trailing_edge_m: te,
        };
        if self.last_crossing_t.is_some() && self.cycle.len() < MAX_CYCLE_SAMPLES {
            self.cycle.push(sample);
        }
        let sign = self.phi > 0.0;
        if sign && !self.prev_phi_sign {
            if let Some(t0) = self.last_crossing_t {
                let period = st.t_s - t0;
                if period > 0.05 {
                    st.flapping_frequency_hz = 1.0 / period;
                    let fig = if self.cycle.len() < MAX_CYCLE_SAMPLES {
                        cycle::figures(&self.cycle, 1).unwrap_or_default()
                    } else {
                        CycleFigures::default() // a cycle too long to be swimming
                    };
                    st.tail_amplitude_pp_m = fig.tail_amplitude_pp_m;
                    st.body_wave_speed_m_s = fig.body_wave_speed_m_s;
                }
            }
            self.last_crossing_t = Some(st.t_s);
            self.cycle.clear();
            self.cycle.push(sample);
        }
        self.prev_phi_sign = sign;
        if let Some(t0) = self.last_crossing_t {
            if st.t_s - t0 > NO_FLAPPING_S {
                // Not flapping: no figures, and no samples kept for them (the
                // cycle is part of every checkpoint).
                st.flapping_frequency_hz = 0.0;
                st.tail_amplitude_pp_m = 0.0;
                st.body_wave_speed_m_s = 0.0;
                self.last_crossing_t = None;
                self.cycle.clear();
            }
        }
        let moving = st.speed_m_s > 1e-3;
        st.strouhal_peak_to_peak = if moving {
            st.flapping_frequency_hz * st.tail_amplitude_pp_m / st.speed_m_s
        } else {
            0.0
        };
        st.strouhal = 0.5 * st.strouhal_peak_to_peak;
        st.froude_efficiency =
            cycle::elongated_body_efficiency(st.speed_m_s, st.body_wave_speed_m_s);
    }
}
