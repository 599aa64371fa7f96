//! Step 4 of DESIGN §4: the compliant tail as a 3R PRBM under the hydrodynamic
//! load of eq. (6), solved quasi-statically (eq. 10) or dynamically.
//!
//! Geometry is in the paper frame X'O'Y' (see `active.rs`). The tail base O and
//! its direction Phi come from eq. (13)-(14); link 0 (gamma_0 L_c) is clamped to
//! the last vertebra; link l has absolute angle phi_l = Phi + theta_1 + .. + theta_l.
//!
//! The load is integrated over strips, `strips_per_link` per link. On a strip
//! with normal n, tangent e (towards the tail), velocity v relative to the water:
//! w = v.n (lateral relative velocity), U = -v.e (the flow passing tailwards) and
//! eq. (6), L = m (d2h/dt2 + 2U d2h/dxdt + U^2 d2h/dx2), becomes on a rigid link
//! -m (a.n + 2 U omega) per unit length (omega = the link's rate relative to the
//! water), with the U^2 curvature term concentrated at the joints where the slope
//! jumps. Cross-flow drag 1/2 rho C S |w| w is added (not in the paper).

use serde::{Deserialize, Serialize};

use crate::active::ActiveShape;
use crate::params::{FishParams, LeverArms, LoadModel, StiffnessModel};

/// Most strips per link.
pub const MAX_STRIPS_PER_LINK: usize = 8;
const MAX_STRIPS: usize = 4 * MAX_STRIPS_PER_LINK;

/// One strip of the tail, precomputed from the parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct Strip {
    /// PRBM link (0..=3).
    pub link: usize,
    /// Distance of the strip centre from the start of its link.
    pub offset_m: f64,
    /// Arc length from the tail base (x of eq. 6 and 10).
    pub x_m: f64,
    pub ds_m: f64,
    /// m(x) = 0.25 pi S_c^2 rho tau, eq. (6).
    pub added_mass_kg_m: f64,
    /// Silicone mass per unit length.
    pub mass_kg_m: f64,
    /// 1/2 rho C S_c.
    pub drag_kg_m2: f64,
}

/// The tail's precomputed geometry, springs and damping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TailModel {
    pub strips: Vec<Strip>,
    pub gamma: [f64; 4],
    pub length_m: f64,
    /// Spring constants K_1..K_3 (N m/rad).
    pub k_n_m: [f64; 3],
    /// Joint damping (N m s/rad).
    pub c_n_m_s: [f64; 3],
    /// m(x) at joints 1..3 (for the concentrated U^2 term) and at the trailing edge.
    pub joint_added_mass_kg_m: [f64; 3],
    pub te_added_mass_kg_m: f64,
    pub lever_arms: LeverArms,
    pub load: LoadModel,
}

/// Added mass per unit length of eq. (6) for a section of height `s_m`.
pub fn added_mass_kg_m(p: &FishParams, s_m: f64) -> f64 {
    0.25 * std::f64::consts::PI * s_m * s_m * p.fluid.density_kg_m3 * p.hydro.added_mass_tau
}

impl TailModel {
    pub fn new(p: &FishParams) -> Self {
        let t = &p.tail;
        let l = t.length_m;
        let nsub = t.strips_per_link as usize;
        let mut strips = Vec::with_capacity(4 * nsub);
        let mut start = 0.0;
        for link in 0..4 {
            let len = t.gamma[link] * l;
            let ds = len / nsub as f64;
            for k in 0..nsub {
                let off = (k as f64 + 0.5) * ds;
                let x = start + off;
                let s = t.height_m(x);
                strips.push(Strip {
                    link,
                    offset_m: off,
                    x_m: x,
                    ds_m: ds,
                    added_mass_kg_m: added_mass_kg_m(p, s),
                    mass_kg_m: t.mass_per_length_kg_m(x),
                    drag_kg_m2: 0.5
                        * p.fluid.density_kg_m3
                        * p.hydro.crossflow_drag_coefficient
                        * s,
                });
            }
            start += len;
        }
        // Su's model is for a uniform beam; for the tapered tail each spring takes
        // the EI where it sits (the joint), which is exact for a uniform tail.
        let ei = [1, 2, 3].map(|j| t.ei_n_m2(t.joint_position_m(j)));
        let k = crate::prbm::spring_constants(p.model.stiffness, &t.gamma, ei, l);
        let c = k.map(|k| k * p.hydro.structural_damping_s);
        let jm = [1, 2, 3].map(|j| added_mass_kg_m(p, t.height_m(t.joint_position_m(j))));
        Self {
            strips,
            gamma: t.gamma,
            length_m: l,
            k_n_m: k,
            c_n_m_s: c,
            joint_added_mass_kg_m: jm,
            te_added_mass_kg_m: added_mass_kg_m(p, t.height_m(l)),
            lever_arms: p.model.lever_arms,
            load: p.model.load,
        }
    }
}

/// Kinematics of the tail at one instant, paper frame, relative to the body.
///
/// Only the per-link values are stored; a strip's point, velocity and
/// acceleration are two multiply-adds away from its link's, so they are computed
/// where they are used ([`TailKin::strip`]) rather than filled into fixed
/// `MAX_STRIPS` arrays (and zeroed) every substep.
#[derive(Debug, Clone, Copy)]
pub struct TailKin {
    /// Phi_ddot, for the strip accelerations.
    pub phi_ddot: f64,
    /// Start points of links 0..3 and the trailing edge (index 4).
    pub link_start: [[f64; 2]; 5],
    pub link_start_vel: [[f64; 2]; 5],
    /// Accelerations of the link starts with theta_ddot = 0.
    pub link_start_acc: [[f64; 2]; 4],
    /// Absolute link angles phi_l and rates.
    pub link_angle: [f64; 4],
    pub link_rate: [f64; 4],
    /// (cos, sin) of the link angles.
    pub link_cs: [[f64; 2]; 4],
}

/// A strip centre's kinematics, relative to the body frame.
#[derive(Debug, Clone, Copy)]
pub struct StripKin {
    pub p: [f64; 2],
    pub v: [f64; 2],
    /// Acceleration with theta_ddot = 0.
    pub a0: [f64; 2],
}

impl TailKin {
    /// Point, velocity and acceleration (theta_ddot = 0) of the centre of `st`.
    #[inline(always)]
    pub fn strip(&self, st: &Strip) -> StripKin {
        let l = st.link;
        let [c, sn] = self.link_cs[l];
        let r = self.link_rate[l];
        let b = self.link_start[l];
        let bv = self.link_start_vel[l];
        let ba = self.link_start_acc[l];
        let d = st.offset_m;
        let phi_ddot = self.phi_ddot;
        StripKin {
            p: [b[0] + d * c, b[1] + d * sn],
            v: [bv[0] - d * r * sn, bv[1] + d * r * c],
            a0: [
                ba[0] + d * (-phi_ddot * sn - r * r * c),
                ba[1] + d * (phi_ddot * c - r * r * sn),
            ],
        }
    }
}

/// Compute [`TailKin`] for the base `shape` at Phi (`shape` must be for the same
/// Phi) and joint angles theta.
#[allow(clippy::too_many_arguments)]
pub fn kinematics(
    m: &TailModel,
    shape: &ActiveShape,
    phi: f64,
    phi_dot: f64,
    phi_ddot: f64,
    theta: [f64; 3],
    theta_dot: [f64; 3],
) -> TailKin {
    let mut k = TailKin {
        phi_ddot,
        link_start: [[0.0; 2]; 5],
        link_start_vel: [[0.0; 2]; 5],
        link_start_acc: [[0.0; 2]; 4],
        link_angle: [0.0; 4],
        link_rate: [0.0; 4],
        link_cs: [[0.0; 2]; 4],
    };
    let o = shape.joints[shape.n];
    let od = [shape.base_d1[0] * phi_dot, shape.base_d1[1] * phi_dot];
    let odd = [
        shape.base_d2[0] * phi_dot * phi_dot + shape.base_d1[0] * phi_ddot,
        shape.base_d2[1] * phi_dot * phi_dot + shape.base_d1[1] * phi_ddot,
    ];
    let mut ang = phi;
    let mut rate = phi_dot;
    let mut s = o;
    let mut sv = od;
    let mut sa = odd;
    for l in 0..4 {
        let (sn, c) = if l == 0 {
            // Link 0 is clamped along the last vertebra: its direction is Phi,
            // whose (cos, sin) the active body's rotation recurrence already has.
            let [c, sn] = shape.seg_cs[shape.n];
            (sn, c)
        } else {
            ang += theta[l - 1];
            rate += theta_dot[l - 1];
            ang.sin_cos()
        };
        k.link_angle[l] = ang;
        k.link_rate[l] = rate;
        k.link_cs[l] = [c, sn];
        k.link_start[l] = s;
        k.link_start_vel[l] = sv;
        k.link_start_acc[l] = sa;
        let len = m.gamma[l] * m.length_m;
        // advance to the next link start
        s = [s[0] + len * c, s[1] + len * sn];
        sv = [sv[0] - len * rate * sn, sv[1] + len * rate * c];
        sa = [
            sa[0] + len * (-phi_ddot * sn - rate * rate * c),
            sa[1] + len * (phi_ddot * c - rate * rate * sn),
        ];
    }
    k.link_start[4] = s;
    k.link_start_vel[4] = sv;
    k
}

/// Velocity (paper frame) of the body-fixed point `p` (paper frame) when the
/// body moves with surge u, sway v (body frame: x forward, y left) and yaw rate r.
#[inline]
pub fn body_point_velocity(nu: [f64; 3], p: [f64; 2]) -> [f64; 2] {
    [-nu[0] + nu[2] * p[1], nu[1] - nu[2] * p[0]]
}

/// The tail's joint state, integrated in the dynamic mode.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
pub struct TailState {
    pub theta: [f64; 3],
    pub theta_dot: [f64; 3],
    /// Paper load model: eq. (17) lateral velocities of the strips at the last
    /// substep, for d2h/dt2 by finite difference.
    #[serde(default)]
    pub paper_vy: Vec<f64>,
}

#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// What one strip adds to the joint-space sums of [`step_dynamic`].
struct StripLoad {
    p: [f64; 2],
    n: [f64; 2],
    /// Explicit load on the strip.
    f: [f64; 2],
    /// Strip mass and added mass.
    mu: f64,
    ma: f64,
    /// Tangential flow U.
    u: f64,
    /// d(drag)/dw = 2 dr |w|.
    drag_rate: f64,
}

/// Generalised mass, linearised damping and load of the tail joints.
#[derive(Default)]
struct JointSums {
    mass: [[f64; 3]; 3],
    damp: [[f64; 3]; 3],
    q: [f64; 3],
}

impl JointSums {
    /// Add a strip on link `L` (1..=3), felt by joints 1..=L. With J the
    /// strip's Jacobian columns jc_a = z x (p - P_a) and n its normal:
    ///   mass += J^T (mu I + ma n n^T) J,   damp_ab += jn_a (2 dr |w| jn_b + 2 ma U),
    ///   q += J^T f,
    /// with jn_a = jc_a . n. `L` is a constant so the loops unroll; only the
    /// upper triangle of the (symmetric) mass is summed, see [`Self::mass`].
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // matrix indices read clearer here
    fn add_strip<const L: usize>(&mut self, link_start: &[[f64; 2]; 5], s: &StripLoad) {
        let (p, n, f) = (s.p, s.n, s.f);
        let mut jc = [[0.0; 2]; L];
        let mut jn = [0.0; L];
        // (mu I + ma n n^T) jc_a, and the damping row factor of column b
        let mut mj = [[0.0; 2]; L];
        let mut t = [0.0; L];
        // d(2 m U omega)/d theta_dot_b = 2 m U for b <= l
        let two_ma_u = 2.0 * s.ma * s.u;
        for j in 0..L {
            let piv = link_start[j + 1];
            jc[j] = [-(p[1] - piv[1]), p[0] - piv[0]];
            jn[j] = dot(jc[j], n);
            let an = s.ma * jn[j];
            mj[j] = [s.mu * jc[j][0] + an * n[0], s.mu * jc[j][1] + an * n[1]];
            t[j] = s.drag_rate * jn[j] + two_ma_u;
        }
        for a in 0..L {
            self.q[a] += dot(jc[a], f);
            for b in a..L {
                self.mass[a][b] += dot(mj[a], jc[b]);
            }
            for b in 0..L {
                self.damp[a][b] += jn[a] * t[b];
            }
        }
    }

    /// The generalised mass, its lower triangle filled from the upper.
    fn mass(&self) -> [[f64; 3]; 3] {
        let mut m = self.mass;
        m[1][0] = m[0][1];
        m[2][0] = m[0][2];
        m[2][1] = m[1][2];
        m
    }
}

/// One dynamic step of the tail (semi-implicit: springs, joint damping and the
/// velocity-proportional hydrodynamic terms implicit, the rest explicit).
pub fn step_dynamic(
    m: &TailModel,
    st: &mut TailState,
    kin: &TailKin,
    nu: [f64; 3],
    phi_ddot: f64,
    h: f64,
) {
    let _ = phi_ddot;
    let mut sums = JointSums::default();
    for s in &m.strips {
        let l = s.link;
        if l == 0 {
            continue; // link 0 is clamped: no joint feels its load
        }
        let [c, sn] = kin.link_cs[l];
        let n = [-sn, c];
        let e = [c, sn];
        let sk = kin.strip(s);
        let p = sk.p;
        let bp = body_point_velocity(nu, p);
        let vw = [sk.v[0] + bp[0], sk.v[1] + bp[1]];
        let w = dot(vw, n);
        let u = -dot(vw, e);
        let omega = kin.link_rate[l] - nu[2];
        let ma = s.added_mass_kg_m * s.ds_m;
        let mu = s.mass_kg_m * s.ds_m;
        let dr = s.drag_kg_m2 * s.ds_m;
        let a0 = sk.a0;
        let fn_ = -ma * (dot(a0, n) + 2.0 * u * omega) - dr * w.abs() * w;
        let f = [fn_ * n[0] - mu * a0[0], fn_ * n[1] - mu * a0[1]];
        let load = StripLoad {
            p,
            n,
            f,
            mu,
            ma,
            u,
            drag_rate: 2.0 * dr * w.abs(),
        };
        // Dispatch on the link so the loops over the joints that feel the strip
        // have a constant trip count and unroll.
        match l {
            1 => sums.add_strip::<1>(&kin.link_start, &load),
            2 => sums.add_strip::<2>(&kin.link_start, &load),
            _ => sums.add_strip::<3>(&kin.link_start, &load),
        }
    }
    let mass = sums.mass();
    let JointSums { damp, mut q, .. } = sums;
    // The U^2 curvature term of eq. (6), concentrated where the slope jumps.
    for j in 1..=3 {
        let piv = kin.link_start[j];
        let bp = body_point_velocity(nu, piv);
        let vw = [
            kin.link_start_vel[j][0] + bp[0],
            kin.link_start_vel[j][1] + bp[1],
        ];
        let [c0, s0] = kin.link_cs[j - 1];
        let [c1, s1] = kin.link_cs[j];
        let dw = dot(vw, [-s1 + s0, c1 - c0]);
        let u = -dot(vw, [c1, s1]);
        let fmag = -m.joint_added_mass_kg_m[j - 1] * u * dw;
        let f = [-s1 * fmag, c1 * fmag];
        for a in 1..j {
            let pa = kin.link_start[a];
            let jc = [-(piv[1] - pa[1]), piv[0] - pa[0]];
            q[a - 1] += dot(jc, f);
        }
    }
    // (M + h (D + C) + h^2 K) a = Q - K theta - C theta_dot - h K theta_dot, with D
    // the linearised hydrodynamic damping and C the joint damping.
    let mut a = mass;
    let mut rhs = q;
    for r in 0..3 {
        for c in 0..3 {
            // Q already holds these terms at the current rates: only the change is implicit.
            a[r][c] += h * damp[r][c];
        }
        a[r][r] += h * m.c_n_m_s[r] + h * h * m.k_n_m[r];
        rhs[r] -= m.k_n_m[r] * (st.theta[r] + h * st.theta_dot[r]) + m.c_n_m_s[r] * st.theta_dot[r];
    }
    let acc = crate::linalg::solve3(a, rhs);
    for j in 0..3 {
        st.theta_dot[j] += h * acc[j];
        st.theta[j] += h * st.theta_dot[j];
    }
}

/// Quasi-static tail (eq. 10): the normal load per strip on the tail as a rigid
/// continuation of the last vertebra, then K theta = tau(theta). Returns theta.
#[allow(clippy::too_many_arguments)]
pub fn solve_quasi_static(
    m: &TailModel,
    st: &mut TailState,
    body: &crate::params::ActiveBodyParams,
    shape: &ActiveShape,
    phi: f64,
    phi_dot: f64,
    phi_ddot: f64,
    nu: [f64; 3],
    h: f64,
) -> [f64; 3] {
    let mut f = [0.0; MAX_STRIPS];
    match m.load {
        LoadModel::RigidTail => {
            let kin = kinematics(m, shape, phi, phi_dot, phi_ddot, [0.0; 3], [0.0; 3]);
            let [c, sn] = kin.link_cs[0];
            let n = [-sn, c];
            let e = [c, sn];
            let omega = phi_dot - nu[2];
            for (i, s) in m.strips.iter().enumerate() {
                let sk = kin.strip(s);
                let bp = body_point_velocity(nu, sk.p);
                let vw = [sk.v[0] + bp[0], sk.v[1] + bp[1]];
                let w = dot(vw, n);
                let u = -dot(vw, e);
                let an = dot(sk.a0, n);
                f[i] = -s.added_mass_kg_m * s.ds_m * (an + 2.0 * u * omega)
                    - s.mass_kg_m * s.ds_m * an
                    - s.drag_kg_m2 * s.ds_m * w.abs() * w;
            }
        }
        LoadModel::Paper => {
            // Eq. (16)-(17) for dh/dt, slope tan(Phi) along the tail (so d2h/dx2 = 0,
            // d2h/dxdt = Phi_dot / cos^2 Phi), d2h/dt2 = d/dt of eq. (17) along the
            // motion (central difference in time over +-0.1 ms).
            let _ = (h, &st.paper_vy);
            let u = nu[0];
            let cph = phi.cos();
            let eps = 1e-4;
            let vy_at = |ph: f64, pd: f64, x: f64| {
                let sh = crate::active::shape(body, ph, pd);
                let v_oy = crate::active::paper_base_velocity(&sh, ph, pd);
                crate::active::paper_tail_velocity(&sh, ph, v_oy, x)
            };
            for (i, s) in m.strips.iter().enumerate() {
                let acc = (vy_at(phi + eps * phi_dot, phi_dot + eps * phi_ddot, s.x_m)
                    - vy_at(phi - eps * phi_dot, phi_dot - eps * phi_ddot, s.x_m))
                    / (2.0 * eps);
                f[i] = -s.added_mass_kg_m * s.ds_m * (acc + 2.0 * u * phi_dot / (cph * cph));
            }
        }
    }
    let k = m.k_n_m;
    let mut theta = st.theta;
    match m.lever_arms {
        LeverArms::Undeformed => {
            let mut tau = [0.0; 3];
            for (i, s) in m.strips.iter().enumerate() {
                for j in 1..=s.link.min(3) {
                    let xj = m.gamma[..j].iter().sum::<f64>() * m.length_m;
                    tau[j - 1] += f[i] * (s.x_m - xj);
                }
            }
            theta = [tau[0] / k[0], tau[1] / k[1], tau[2] / k[2]];
        }
        LeverArms::Deformed => {
            // Follower loads normal to the deformed links: the lever arm of a strip
            // about joint j is (p - P_j).e_link, which depends only on the relative
            // link angles. Newton from the last solution (finite-difference Jacobian).
            let residual = |t: [f64; 3]| {
                let tau = deformed_torques(m, &f, t);
                [
                    k[0] * t[0] - tau[0],
                    k[1] * t[1] - tau[1],
                    k[2] * t[2] - tau[2],
                ]
            };
            for _ in 0..8 {
                let r0 = residual(theta);
                let scale = k[0] + k[1] + k[2];
                if r0.iter().map(|x| x.abs()).sum::<f64>() < 1e-13 * scale {
                    break;
                }
                let mut jac = [[0.0; 3]; 3];
                for c in 0..3 {
                    let mut t = theta;
                    t[c] += 1e-7;
                    let r = residual(t);
                    for row in 0..3 {
                        jac[row][c] = (r[row] - r0[row]) * 1e7;
                    }
                }
                let d = crate::linalg::solve3(jac, [-r0[0], -r0[1], -r0[2]]);
                // Limit a Newton step to 0.3 rad so a poor start cannot run away.
                let big = d.iter().fold(0.0f64, |a, x| a.max(x.abs()));
                let s = if big > 0.3 { 0.3 / big } else { 1.0 };
                for j in 0..3 {
                    theta[j] += s * d[j];
                }
            }
        }
    }
    // A quasi-static tail has no inertia to stop it: under eq. (12)'s soft
    // springs the load can ask for more than a half turn, which no silicone tail
    // does. Clamp each joint to +-90 deg (only the paper configuration gets near).
    theta.map(|x| x.clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2))
}

/// Joint torques of the normal strip loads `f` on the chain bent by `theta`
/// (lever arms from the deformed chain).
fn deformed_torques(m: &TailModel, f: &[f64; MAX_STRIPS], theta: [f64; 3]) -> [f64; 3] {
    let rel = [
        0.0,
        theta[0],
        theta[0] + theta[1],
        theta[0] + theta[1] + theta[2],
    ];
    let cs = rel.map(|a| [a.cos(), a.sin()]);
    let mut starts = [[0.0; 2]; 4];
    for l in 1..4 {
        let len = m.gamma[l - 1] * m.length_m;
        starts[l] = [
            starts[l - 1][0] + len * cs[l - 1][0],
            starts[l - 1][1] + len * cs[l - 1][1],
        ];
    }
    let mut tau = [0.0; 3];
    for (i, s) in m.strips.iter().enumerate() {
        let l = s.link;
        let e = cs[l];
        let p = [
            starts[l][0] + s.offset_m * e[0],
            starts[l][1] + s.offset_m * e[1],
        ];
        for j in 1..=l.min(3) {
            tau[j - 1] += f[i] * dot([p[0] - starts[j][0], p[1] - starts[j][1]], e);
        }
    }
    tau
}

/// For tests and the README: is the spring model Su's?
pub fn is_su(p: &FishParams) -> bool {
    p.model.stiffness == StiffnessModel::Su2009
}
