//! The tank's walls as the fish's body meets them: rigid, no penetration.
//!
//! One wall model for the whole system: the simulated fish's physics, the twin
//! service's lockstep (a fish held against a wall by the glass must be held there
//! in its twin too, or every prediction from the twin starts in the wrong place)
//! and the mission predictor all step [`Walls::resolve`] after each
//! [`Twin::step`].
//!
//! After a step the fish's outline (the twin's midline points, the head widened
//! to its elliptic plan) is checked against the four walls; a point that went
//! through is pushed back out (the whole fish translates by the depth), and a
//! contact impulse on the fish + entrained water (the twin's generalised mass
//! matrix, so a push at the nose, off the centre of mass, also turns the fish)
//! removes the contact point's inward velocity (restitution 0 by default) and
//! applies Coulomb friction along the wall. A fish that touches no wall is not
//! touched at all: bit for bit the fish without walls.
//!
//! The tank frame: x in `0..length_m` from the wall at x = 0, y in `0..width_m`.

use serde::{Deserialize, Serialize};

use crate::twin::{RigidBody, Twin};

/// How the fish's body meets a wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct WallContact {
    /// Coulomb friction coefficient along the wall. Assumed 0.3: a wet silicone
    /// skin and a 3D-printed head on glass or acrylic.
    pub friction: f64,
    /// Coefficient of restitution of the contact point's normal velocity. 0: a
    /// soft-skinned fish with water around it does not bounce measurably.
    pub restitution: f64,
}

impl Default for WallContact {
    fn default() -> Self {
        Self {
            friction: 0.3,
            restitution: 0.0,
        }
    }
}

/// The four walls of a rectangular tank.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Walls {
    pub length_m: f64,
    pub width_m: f64,
    #[serde(default)]
    pub contact: WallContact,
}

impl Default for Walls {
    /// The paper's tank, 2 m x 1 m.
    fn default() -> Self {
        Self::new(2.0, 1.0)
    }
}

/// Where a step's contact was: the outline point that went deepest through a
/// wall (tank frame, before the push back) and how deep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    pub point_m: [f64; 2],
    pub depth_m: f64,
}

/// Points of the rigid head between the nose and O' that widen the outline to
/// the head's elliptic plan (fractions of the head length ahead of O'); the
/// nose itself and O' are midline points of the twin.
pub(crate) const HEAD_OUTLINE: [f64; 3] = [0.3, 0.6, 0.85];

/// Sequential-impulse sweeps over the contacts of one step. A step has at most
/// a handful of contacts (a corner, or the head and tail on one wall); 20 sweeps
/// converge them to well under a micrometre per second.
const CONTACT_SWEEPS: usize = 20;

/// A point within this of a wall after the push back counts as touching it (the
/// depth it went in is removed exactly, so the deepest point is at the wall;
/// the others that went in are inside by the difference).
const CONTACT_SKIN_M: f64 = 5e-4;

/// A hair more than the depth is pushed out, so that rounding in the twin's own
/// midline arithmetic cannot leave a point a few ulps outside: a nanometre.
const PUSH_EXTRA_M: f64 = 1e-9;

/// Below this normal speed into a wall there is no bounce (restitution of a
/// resting contact would make it chatter).
const BOUNCE_MIN_M_S: f64 = 0.005;

/// One point of the fish's outline: a point of its midline (body frame) with
/// the radius of the body around it, and the velocity the change of shape gives
/// it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct OutlinePoint {
    pub(crate) body_m: [f64; 2],
    pub(crate) shape_velocity_m_s: [f64; 2],
    pub(crate) radius_m: f64,
    /// Part of the rigid head (nose to O'), not the active body or the tail.
    pub(crate) head: bool,
}

/// A point of the fish touching a wall (or another fish: `fish_contact`), in
/// the body frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Contact {
    /// Where the body touches the wall (the outline's circle's point nearest it).
    pub(crate) r: [f64; 2],
    /// Normal into the tank (away from the other body), and the tangent along
    /// the surface.
    pub(crate) n: [f64; 2],
    pub(crate) t: [f64; 2],
    pub(crate) shape_velocity_m_s: [f64; 2],
    /// Velocity changes M^-1 g of unit pushes along n and along t at r (g
    /// their generalised impulses), and the effective inverse masses g . M^-1 g.
    pub(crate) dn: [f64; 3],
    pub(crate) dt: [f64; 3],
    pub(crate) kn: f64,
    pub(crate) kt: f64,
    /// The surface's own motion at the contact point (body frame): zero for a
    /// wall, the other fish's point velocity for a fish.
    pub(crate) surface_velocity_m_s: [f64; 2],
    /// The other body's effective inverse masses along n and t at its side of
    /// the contact: zero for a wall (it does not move), the other fish's for
    /// a fish (it gives way as much as its mass lets it).
    pub(crate) other_kn: f64,
    pub(crate) other_kt: f64,
}

impl Walls {
    pub fn new(length_m: f64, width_m: f64) -> Self {
        Self {
            length_m,
            width_m,
            contact: WallContact::default(),
        }
    }

    /// Refuse walls no fish fits between or a contact that is not physical,
    /// naming the value.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("length_m", self.length_m), ("width_m", self.width_m)] {
            if !(v.is_finite() && (0.5..=100.0).contains(&v)) {
                return Err(format!(
                    "tank {name} {v} is out of range: a tank with walls is 0.5..=100 m (a fish is 0.31 m long)"
                ));
            }
        }
        let c = &self.contact;
        if !(c.friction.is_finite() && (0.0..=2.0).contains(&c.friction)) {
            return Err(format!(
                "wall friction {} is out of range: 0..=2",
                c.friction
            ));
        }
        if !(c.restitution.is_finite() && (0.0..=1.0).contains(&c.restitution)) {
            return Err(format!(
                "wall restitution {} is out of range: 0..=1",
                c.restitution
            ));
        }
        Ok(())
    }

    /// Whether a point is inside the walls (on them counts).
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        (0.0..=self.length_m).contains(&x_m) && (0.0..=self.width_m).contains(&y_m)
    }

    /// The smallest distance from the fish's outline to a wall (negative: that
    /// far through it), and the outline point (tank frame) where it is.
    pub fn clearance(&self, twin: &Twin) -> (f64, [f64; 2]) {
        self.clearance_of(twin, false)
    }

    /// [`Walls::clearance`] of the rigid head alone (nose to O', with its
    /// width): what a geofence keeps off the walls. The tail's beat sweeps
    /// centimetres sideways every stroke; judging a mission by it would refuse
    /// a fish near a wall every move, also the ones away from it.
    pub fn head_clearance(&self, twin: &Twin) -> (f64, [f64; 2]) {
        self.clearance_of(twin, true)
    }

    fn clearance_of(&self, twin: &Twin, head_only: bool) -> (f64, [f64; 2]) {
        let s = twin.state();
        let (sn, cs) = s.heading_unwrapped_deg.to_radians().sin_cos();
        let mut best = (f64::INFINITY, [s.x_m, s.y_m]);
        for p in outline(twin).iter().filter(|p| p.head || !head_only) {
            let q = to_tank([s.x_m, s.y_m], sn, cs, p.body_m);
            let r = p.radius_m;
            let gap = (q[0] - r)
                .min(self.length_m - q[0] - r)
                .min(q[1] - r)
                .min(self.width_m - q[1] - r);
            if gap < best.0 {
                best = (gap, q);
            }
        }
        best
    }

    /// The distance from the fish's outline to each wall, in the order x = 0,
    /// x = length, y = 0, y = width (negative: that far through it).
    pub fn gaps_m(&self, twin: &Twin) -> [f64; 4] {
        let s = twin.state();
        let (sn, cs) = s.heading_unwrapped_deg.to_radians().sin_cos();
        let mut gaps = [f64::INFINITY; 4];
        for p in outline(twin) {
            let q = to_tank([s.x_m, s.y_m], sn, cs, p.body_m);
            let r = p.radius_m;
            let g = [
                q[0] - r,
                self.length_m - q[0] - r,
                q[1] - r,
                self.width_m - q[1] - r,
            ];
            for k in 0..4 {
                gaps[k] = gaps[k].min(g[k]);
            }
        }
        gaps
    }

    /// Keep the fish inside the tank: push back out what went through a wall and
    /// take the contact impulse (see the module docs). Returns where it touched;
    /// when nothing touched, nothing was changed.
    pub fn resolve(&self, twin: &mut Twin) -> Option<Touch> {
        let outline = outline(twin);
        let s = twin.state();
        let (x0, y0) = (s.x_m, s.y_m);
        let (sn, cs) = s.heading_unwrapped_deg.to_radians().sin_cos();
        // Depths through each wall: x = 0, x = L, y = 0, y = W.
        let mut depth = [0.0f64; 4];
        let mut deepest = Touch {
            point_m: [x0, y0],
            depth_m: 0.0,
        };
        for p in &outline {
            let q = to_tank([x0, y0], sn, cs, p.body_m);
            let r = p.radius_m;
            let d = [
                r - q[0],
                q[0] + r - self.length_m,
                r - q[1],
                q[1] + r - self.width_m,
            ];
            for k in 0..4 {
                depth[k] = depth[k].max(d[k]);
                if d[k] > deepest.depth_m {
                    deepest = Touch {
                        point_m: q,
                        depth_m: d[k],
                    };
                }
            }
        }
        if depth.iter().all(|d| *d <= 0.0) {
            return None;
        }
        // Rigid walls: the fish translates out by the depth it went in (it fits
        // in the tank, validated, so opposite walls never both push).
        let out = |d: f64| if d > 0.0 { d + PUSH_EXTRA_M } else { 0.0 };
        let dx = out(depth[0]) - out(depth[1]);
        let dy = out(depth[2]) - out(depth[3]);
        twin.displace(dx, dy);
        let origin = [x0 + dx, y0 + dy];

        let rb = twin.rigid_body();
        let mut contacts = Vec::new();
        for p in &outline {
            let q = to_tank(origin, sn, cs, p.body_m);
            let r = p.radius_m;
            let gaps = [
                (q[0] - r, [1.0, 0.0]),
                (self.length_m - q[0] - r, [-1.0, 0.0]),
                (q[1] - r, [0.0, 1.0]),
                (self.width_m - q[1] - r, [0.0, -1.0]),
            ];
            for (gap, n_tank) in gaps {
                if gap > CONTACT_SKIN_M {
                    continue;
                }
                // Into the body frame.
                let n = [
                    cs * n_tank[0] + sn * n_tank[1],
                    -sn * n_tank[0] + cs * n_tank[1],
                ];
                let t = [-n[1], n[0]];
                // The body touches the wall on the side of the circle facing it.
                let rc = [p.body_m[0] - r * n[0], p.body_m[1] - r * n[1]];
                let gn = RigidBody::impulse_at(rc, n);
                let gt = RigidBody::impulse_at(rc, t);
                let dn = rb.velocity_change(gn);
                let dt = rb.velocity_change(gt);
                contacts.push(Contact {
                    r: rc,
                    n,
                    t,
                    shape_velocity_m_s: p.shape_velocity_m_s,
                    kn: dot3(gn, dn),
                    kt: dot3(gt, dt),
                    dn,
                    dt,
                    surface_velocity_m_s: [0.0; 2],
                    other_kn: 0.0,
                    other_kt: 0.0,
                });
            }
        }
        let nu = solve_contacts(&contacts, rb.velocity, self.contact);
        twin.set_body_velocity(nu);
        Some(deepest)
    }
}

pub(crate) fn to_tank(origin: [f64; 2], sn: f64, cs: f64, b: [f64; 2]) -> [f64; 2] {
    [
        origin[0] + cs * b[0] - sn * b[1],
        origin[1] + sn * b[0] + cs * b[1],
    ]
}

/// The fish's outline: the twin's midline points (nose, O', the active body's
/// joints, the tail's), with half the head's width around O' and the active
/// body (the skin over the vertebrae is about as wide as the head) and none
/// around the nose and the tail (a thin silicone fin), plus points of the rigid
/// head's elliptic plan between nose and O'.
pub(crate) fn outline(twin: &Twin) -> Vec<OutlinePoint> {
    let params = twin.params();
    let points = twin.body_points();
    let vertebrae = params.active_body.vertebrae as usize;
    let head_length = params.head_length_m();
    let w = 0.5 * params.body.head_width_m;
    let mut out: Vec<OutlinePoint> = points
        .iter()
        .enumerate()
        .map(|(i, p)| OutlinePoint {
            body_m: p.body_m,
            shape_velocity_m_s: p.shape_velocity_m_s,
            // 0: nose; 1..=vertebrae+1: O' and the joints; then the tail.
            radius_m: if (1..=vertebrae + 1).contains(&i) {
                w
            } else {
                0.0
            },
            head: i <= 1,
        })
        .collect();
    out.extend(HEAD_OUTLINE.iter().map(|f| OutlinePoint {
        body_m: [f * head_length, 0.0],
        shape_velocity_m_s: [0.0, 0.0],
        radius_m: w * (1.0 - f * f).sqrt(),
        head: true,
    }));
    out
}

pub(crate) fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Velocity of the contact point in the body frame relative to the surface it
/// touches: the rigid motion of the head at r plus the change of shape, less
/// the surface's own motion there.
fn point_velocity(nu: [f64; 3], c: &Contact) -> [f64; 2] {
    [
        nu[0] - nu[2] * c.r[1] + c.shape_velocity_m_s[0] - c.surface_velocity_m_s[0],
        nu[1] + nu[2] * c.r[0] + c.shape_velocity_m_s[1] - c.surface_velocity_m_s[1],
    ]
}

/// The body velocity after the walls' impulses: sequential impulses (projected
/// Gauss-Seidel) with accumulated normal impulses >= 0 (a wall pushes, never
/// pulls) driving each contact point's normal velocity to -e times its
/// approach speed (or to zero if it already leaves), and the friction impulse
/// within the Coulomb cone |Jt| <= mu Jn driving its velocity along the wall to
/// zero (sticking) or limited by it (sliding). Each impulse changes the whole
/// rigid-body velocity through M^-1, so a push off the centre of mass yaws.
pub(crate) fn solve_contacts(
    contacts: &[Contact],
    mut nu: [f64; 3],
    wall: WallContact,
) -> [f64; 3] {
    let approach: Vec<f64> = contacts
        .iter()
        .map(|c| {
            let v = point_velocity(nu, c);
            v[0] * c.n[0] + v[1] * c.n[1]
        })
        .collect();
    let mut jn = vec![0.0f64; contacts.len()];
    let mut jt = vec![0.0f64; contacts.len()];
    let add = |nu: &mut [f64; 3], d: [f64; 3], j: f64| {
        for k in 0..3 {
            nu[k] += d[k] * j;
        }
    };
    for _ in 0..CONTACT_SWEEPS {
        for (i, c) in contacts.iter().enumerate() {
            // The other body gave way by other_k times what it was pushed
            // with so far (0 for a wall).
            let v = point_velocity(nu, c);
            let vn = v[0] * c.n[0] + v[1] * c.n[1] + c.other_kn * jn[i];
            let target = if approach[i] < -BOUNCE_MIN_M_S {
                -wall.restitution * approach[i]
            } else {
                0.0
            };
            let new = (jn[i] + (target - vn) / (c.kn + c.other_kn)).max(0.0);
            add(&mut nu, c.dn, new - jn[i]);
            jn[i] = new;

            let v = point_velocity(nu, c);
            let vt = v[0] * c.t[0] + v[1] * c.t[1] + c.other_kt * jt[i];
            let limit = wall.friction * jn[i];
            let new = (jt[i] - vt / (c.kt + c.other_kt)).clamp(-limit, limit);
            add(&mut nu, c.dt, new - jt[i]);
            jt[i] = new;
        }
    }
    nu
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FishParams, Gait, GaitGenerator};

    #[test]
    fn a_fish_swimming_at_a_wall_is_held_at_it_and_one_in_the_middle_is_untouched() {
        let walls = Walls::default();
        let mut fish = Twin::new(FishParams::default()).unwrap();
        fish.set_pose(1.5, 0.5, 0.0);
        let mut free = fish.clone();
        let mut g = GaitGenerator::new(FishParams::default().active_body);
        g.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        });
        let mut first = None;
        for i in 0..1500 {
            let servo = g.next_servo_deg();
            fish.step(servo, 0.02);
            free.step(servo, 0.02);
            if let Some(t) = walls.resolve(&mut fish) {
                first.get_or_insert((i, t));
            }
            let (gap, _) = walls.clearance(&fish);
            assert!(gap > -1e-6, "through the wall by {gap} m at frame {i}");
            if first.is_none() {
                assert_eq!(fish.state(), free.state(), "untouched until it touches");
            }
        }
        let (i, t) = first.expect("a fish swimming at the end wall from 0.5 m reaches it");
        assert!(i > 10 && t.point_m[0] > 1.99, "frame {i}: {t:?}");
        assert!(free.state().x_m > 2.5, "without walls it swims on");
        assert!(fish.state().x_m < 2.0);
    }

    #[test]
    fn bad_walls_are_named() {
        let e = Walls::new(0.2, 1.0).validate().unwrap_err();
        assert!(e.contains("length_m 0.2"), "{e}");
        let mut w = Walls::default();
        w.contact.friction = f64::NAN;
        assert!(w.validate().unwrap_err().contains("friction NaN"));
    }
}
