//! Fish against fish: two fish's bodies do not pass through each other.
//!
//! The same contact law as the walls ([`crate::walls`]), between two moving
//! bodies. Each fish's outline is a chain of capsules from the nose to the
//! tail's tip through its midline points (the head widened to its elliptic
//! plan and the active body to the head's width, as for the walls; the thin
//! nose and tail fin get [`FIN_HALF_THICKNESS_M`]), the radius varying
//! linearly along each link. Where a link of one fish comes closer to a link
//! of another than their radii there:
//!
//! - each fish moves itself out by **half** the deepest overlap (the other,
//!   resolving against this one, moves the other half);
//! - a contact impulse along the line between the two closest points removes
//!   their approach speed, with Coulomb friction across it, on the *two-body*
//!   effective mass (both fish's generalised mass matrices with their
//!   entrained water, [`crate::RigidBody`]): a fish pushed at the nose turns as
//!   at a wall, and a light fish gives way more than a heavy one.
//!
//! Each fish takes only its own share of that impulse and sees the other as a
//! [`Neighbour`], a snapshot taken after the other's last step. That is what
//! lets fish that step on their own clocks (one task per fish behind its PTY,
//! in real time) share one tank: each resolves after its own step against the
//! latest snapshots of the others, and the pair's impulses are equal and
//! opposite to within the snapshot's age (one servo frame). The virtual fleet
//! does the same in a fixed order, so a run repeats bit for bit.
//!
//! A fish that touches no other fish is not touched at all.

use crate::twin::{RigidBody, Twin};
use crate::walls::{
    dot3, outline, solve_contacts, to_tank, Contact, Touch, WallContact, HEAD_OUTLINE,
};

/// Half the thickness of the nose and the tail fin where two fish meet: a
/// silicone fin is a few millimetres thick (the walls treat it as a line,
/// which against a flat wall is the same).
pub const FIN_HALF_THICKNESS_M: f64 = 0.004;

/// Skin on skin: wet silicone and a 3D-printed head on each other slide more
/// easily than on glass (0.3); no bounce.
pub const SKIN_ON_SKIN: WallContact = WallContact {
    friction: 0.2,
    restitution: 0.0,
};

/// Two fish whose origins are further apart than this cannot touch (a fish is
/// 0.31 m long, its origin O' about 0.12 m behind the nose).
const TOO_FAR_TO_TOUCH_M: f64 = 0.7;

/// A hair more than half the depth is pushed out (see the walls' `PUSH_EXTRA_M`).
const PUSH_EXTRA_M: f64 = 1e-9;

/// One point of a fish's outline chain.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Node {
    /// Body frame of its fish.
    body_m: [f64; 2],
    tank_m: [f64; 2],
    /// The velocity the change of shape gives it, body frame.
    shape_velocity_m_s: [f64; 2],
    /// The point's velocity (rigid motion and change of shape), tank frame.
    velocity_m_s: [f64; 2],
    radius_m: f64,
}

/// A point along a link: `f` of the way from node `i` to node `i + 1`.
fn along(a: &Node, b: &Node, f: f64) -> Node {
    let mix = |p: [f64; 2], q: [f64; 2]| [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])];
    Node {
        body_m: mix(a.body_m, b.body_m),
        tank_m: mix(a.tank_m, b.tank_m),
        shape_velocity_m_s: mix(a.shape_velocity_m_s, b.shape_velocity_m_s),
        velocity_m_s: mix(a.velocity_m_s, b.velocity_m_s),
        radius_m: a.radius_m + f * (b.radius_m - a.radius_m),
    }
}

/// A fish as the others see it: where its outline is and how it moves, taken
/// after one of its steps ([`Neighbour::of`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Neighbour {
    origin_m: [f64; 2],
    /// Unwrapped heading, radians.
    heading_rad: f64,
    rigid: RigidBody,
    /// Nose to tail tip.
    chain: Vec<Node>,
}

impl Neighbour {
    pub fn of(twin: &Twin) -> Neighbour {
        let s = twin.state();
        let heading_rad = s.heading_unwrapped_deg.to_radians();
        let (sn, cs) = heading_rad.sin_cos();
        let origin = [s.x_m, s.y_m];
        let rigid = twin.rigid_body();
        let nu = rigid.velocity;
        // The walls' outline: the midline's points from the nose (nose, O',
        // joints, tail), then the head's plan points between nose and O'.
        // In chain order: nose, head points from the nose back, O', ...
        let outline = outline(twin);
        let n_mid = outline.len() - HEAD_OUTLINE.len();
        let mut head: Vec<_> = outline[n_mid..].to_vec();
        head.sort_by(|a, b| b.body_m[0].total_cmp(&a.body_m[0]));
        let ordered = std::iter::once(&outline[0])
            .chain(head.iter())
            .chain(outline[1..n_mid].iter());
        let chain = ordered
            .map(|p| {
                let b = p.body_m;
                let v = [
                    nu[0] - nu[2] * b[1] + p.shape_velocity_m_s[0],
                    nu[1] + nu[2] * b[0] + p.shape_velocity_m_s[1],
                ];
                Node {
                    body_m: b,
                    tank_m: to_tank(origin, sn, cs, b),
                    shape_velocity_m_s: p.shape_velocity_m_s,
                    velocity_m_s: [cs * v[0] - sn * v[1], sn * v[0] + cs * v[1]],
                    radius_m: p.radius_m.max(FIN_HALF_THICKNESS_M),
                }
            })
            .collect();
        Neighbour {
            origin_m: origin,
            heading_rad,
            rigid,
            chain,
        }
    }

    /// The least distance between this fish's outline and another's
    /// (negative: that far into each other).
    pub fn gap_m(&self, other: &Neighbour) -> f64 {
        overlaps(self, other)
            .map(|o| -o.depth_m)
            .fold(f64::INFINITY, f64::min)
    }
}

/// Two links' closest points, and how far their capsules overlap there
/// (negative: apart).
struct Overlap {
    mine: Node,
    theirs: Node,
    /// Unit normal from their point towards mine, tank frame.
    n: [f64; 2],
    depth_m: f64,
}

/// Every pair of links of `a` and `b` with their closest points.
fn overlaps<'a>(a: &'a Neighbour, b: &'a Neighbour) -> impl Iterator<Item = Overlap> + 'a {
    a.chain.windows(2).flat_map(move |la| {
        b.chain.windows(2).filter_map(move |lb| {
            let (s, t) =
                closest_on_segments(la[0].tank_m, la[1].tank_m, lb[0].tank_m, lb[1].tank_m);
            let mine = along(&la[0], &la[1], s);
            let theirs = along(&lb[0], &lb[1], t);
            let d = [
                mine.tank_m[0] - theirs.tank_m[0],
                mine.tank_m[1] - theirs.tank_m[1],
            ];
            let len = d[0].hypot(d[1]);
            // Two midlines through each other exactly: no direction to part
            // them by (the next step moves them off it).
            (len > 1e-12).then(|| Overlap {
                mine,
                theirs,
                n: [d[0] / len, d[1] / len],
                depth_m: mine.radius_m + theirs.radius_m - len,
            })
        })
    })
}

/// The parameters (s on p0-p1, t on q0-q1, each in 0..=1) of the closest
/// points of two segments (Ericson, Real-Time Collision Detection, 5.1.9).
pub fn closest_on_segments(p0: [f64; 2], p1: [f64; 2], q0: [f64; 2], q1: [f64; 2]) -> (f64, f64) {
    let d1 = [p1[0] - p0[0], p1[1] - p0[1]];
    let d2 = [q1[0] - q0[0], q1[1] - q0[1]];
    let r = [p0[0] - q0[0], p0[1] - q0[1]];
    let dot = |u: [f64; 2], v: [f64; 2]| u[0] * v[0] + u[1] * v[1];
    let (a, e, f) = (dot(d1, d1), dot(d2, d2), dot(d2, r));
    const TINY: f64 = 1e-18;
    if a <= TINY && e <= TINY {
        return (0.0, 0.0);
    }
    if a <= TINY {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = dot(d1, r);
    if e <= TINY {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = dot(d1, d2);
    let denom = a * e - b * b;
    let mut s = if denom > TINY {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

/// Into a body frame of heading (sin, cos).
fn to_body(sn: f64, cs: f64, v: [f64; 2]) -> [f64; 2] {
    [cs * v[0] + sn * v[1], -sn * v[0] + cs * v[1]]
}

/// Keep `me` out of the other fish (see the module docs): push it out by half
/// the deepest overlap and take its share of the contact impulses. Returns
/// where it touched; when it touched no fish, nothing was changed.
pub fn resolve<'a>(
    me: &mut Twin,
    others: impl IntoIterator<Item = &'a Neighbour>,
    law: WallContact,
) -> Option<Touch> {
    let mine = Neighbour::of(me);
    resolve_from(me, &mine, others, law)
}

/// [`resolve`] with `me`'s snapshot already taken (`mine`, of `me` as it is):
/// a caller that keeps the snapshot for the others (the sim's pond) takes it
/// once.
pub fn resolve_from<'a>(
    me: &mut Twin,
    mine: &Neighbour,
    others: impl IntoIterator<Item = &'a Neighbour>,
    law: WallContact,
) -> Option<Touch> {
    let mut touching: Vec<(Overlap, &Neighbour)> = Vec::new();
    for other in others {
        let (a, b) = (mine.origin_m, other.origin_m);
        if (a[0] - b[0]).hypot(a[1] - b[1]) > TOO_FAR_TO_TOUCH_M {
            continue;
        }
        touching.extend(
            overlaps(&mine, other)
                .filter(|o| o.depth_m > 0.0)
                .map(|o| (o, other)),
        );
    }
    let (deepest, _) = touching
        .iter()
        .max_by(|x, y| x.0.depth_m.total_cmp(&y.0.depth_m))?;
    let (n, depth) = (deepest.n, deepest.depth_m);
    let at = deepest.mine;
    let touch = Touch {
        point_m: [
            at.tank_m[0] - at.radius_m * n[0],
            at.tank_m[1] - at.radius_m * n[1],
        ],
        depth_m: depth,
    };
    let push = 0.5 * depth + PUSH_EXTRA_M;
    me.displace(push * n[0], push * n[1]);

    let (sn, cs) = mine.heading_rad.sin_cos();
    let rb = me.rigid_body();
    let contacts: Vec<Contact> = touching
        .iter()
        .map(|(o, other)| {
            let n = to_body(sn, cs, o.n);
            let t = [-n[1], n[0]];
            let a = o.mine;
            let r = [
                a.body_m[0] - a.radius_m * n[0],
                a.body_m[1] - a.radius_m * n[1],
            ];
            let gn = RigidBody::impulse_at(r, n);
            let gt = RigidBody::impulse_at(r, t);
            let dn = rb.velocity_change(gn);
            let dt = rb.velocity_change(gt);
            // The other's side: its point facing me, the same directions in
            // its own frame.
            let (so, co) = other.heading_rad.sin_cos();
            let n_o = to_body(so, co, o.n);
            let t_o = [-n_o[1], n_o[0]];
            let b = o.theirs;
            let r_o = [
                b.body_m[0] + b.radius_m * n_o[0],
                b.body_m[1] + b.radius_m * n_o[1],
            ];
            let gn_o = RigidBody::impulse_at(r_o, n_o);
            let gt_o = RigidBody::impulse_at(r_o, t_o);
            Contact {
                r,
                n,
                t,
                shape_velocity_m_s: a.shape_velocity_m_s,
                dn,
                dt,
                kn: dot3(gn, dn),
                kt: dot3(gt, dt),
                surface_velocity_m_s: to_body(sn, cs, b.velocity_m_s),
                other_kn: dot3(gn_o, other.rigid.velocity_change(gn_o)),
                other_kt: dot3(gt_o, other.rigid.velocity_change(gt_o)),
            }
        })
        .collect();
    let nu = solve_contacts(&contacts, rb.velocity, law);
    me.set_body_velocity(nu);
    Some(touch)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FishParams, Gait, GaitGenerator};

    fn swimmer(x: f64, y: f64, heading_deg: f64) -> (Twin, GaitGenerator) {
        let mut fish = Twin::new(FishParams::default()).unwrap();
        fish.set_pose(x, y, heading_deg);
        let mut g = GaitGenerator::new(FishParams::default().active_body);
        g.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 30.0,
            bias_deg: 0.0,
        });
        (fish, g)
    }

    /// Both fish step, then each resolves against the other's snapshot, as
    /// the virtual fleet does.
    fn step_pair(a: &mut (Twin, GaitGenerator), b: &mut (Twin, GaitGenerator)) -> bool {
        for f in [&mut *a, &mut *b] {
            let servo = f.1.next_servo_deg();
            f.0.step(servo, 0.02);
        }
        let nb = Neighbour::of(&b.0);
        let ta = resolve(&mut a.0, [&nb], SKIN_ON_SKIN);
        let na = Neighbour::of(&a.0);
        let tb = resolve(&mut b.0, [&na], SKIN_ON_SKIN);
        ta.is_some() || tb.is_some()
    }

    #[test]
    fn two_fish_whose_paths_cross_meet_and_do_not_pass_through() {
        // b swims across a's path, timed so that the two would overlap.
        let mut a = swimmer(0.6, 0.5, 0.0);
        let mut b = swimmer(1.0, 0.15, 90.0);
        let (mut ghost_a, mut ghost_b) = (a.clone(), b.clone());
        let mut touched = 0;
        let (mut deepest, mut ghost_deepest): (f64, f64) = (0.0, 0.0);
        for _ in 0..500 {
            if step_pair(&mut a, &mut b) {
                touched += 1;
            }
            deepest = deepest.min(Neighbour::of(&a.0).gap_m(&Neighbour::of(&b.0)));
            for g in [&mut ghost_a, &mut ghost_b] {
                let servo = g.1.next_servo_deg();
                g.0.step(servo, 0.02);
            }
            ghost_deepest =
                ghost_deepest.min(Neighbour::of(&ghost_a.0).gap_m(&Neighbour::of(&ghost_b.0)));
        }
        // Without contact they swim through each other.
        assert!(
            ghost_deepest < -0.03,
            "the ghosts overlapped by {:.4} m",
            -ghost_deepest
        );
        assert!(touched > 5, "they met ({touched} frames)");
        // Half the depth is taken out by each fish every frame: what is left
        // is a fraction of one frame's approach.
        assert!(deepest > -0.005, "into each other by {:.4} m", -deepest);
    }

    #[test]
    fn a_fish_swimming_into_a_resting_fish_pushes_it() {
        let mut a = swimmer(0.5, 0.5, 0.0);
        let mut b = swimmer(0.9, 0.5, 90.0); // side on, in a's way
        b.1.set(Gait::Stop);
        let b0 = [b.0.state().x_m, b.0.state().y_m];
        let mut touched = false;
        for _ in 0..500 {
            touched |= step_pair(&mut a, &mut b);
        }
        assert!(touched);
        let moved = (b.0.state().x_m - b0[0]).hypot(b.0.state().y_m - b0[1]);
        assert!(moved > 0.02, "the resting fish moved {moved:.4} m");
    }

    #[test]
    fn fish_apart_are_not_touched_at_all() {
        let mut a = swimmer(0.5, 0.25, 0.0);
        let mut b = swimmer(0.5, 0.75, 0.0);
        let (mut free_a, mut free_b) = (a.clone(), b.clone());
        for _ in 0..200 {
            assert!(!step_pair(&mut a, &mut b));
            for g in [&mut free_a, &mut free_b] {
                let servo = g.1.next_servo_deg();
                g.0.step(servo, 0.02);
            }
        }
        assert_eq!(a.0.state(), free_a.0.state());
        assert_eq!(b.0.state(), free_b.0.state());
    }
}
