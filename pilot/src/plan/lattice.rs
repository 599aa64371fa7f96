//! A state lattice over motion primitives from rest, for the asks no single
//! program fits: nav2's Smac State Lattice in miniature.
//!
//! Every primitive starts and ends with the fish at rest: a braked turn
//! program either way (the measured programs of [`super::BRAKED_TURNS`],
//! open loop), or a gentle straight swim by a distance, each then glided to
//! rest. From rest a primitive moves the fish
//! the same way wherever it starts (open water), so each is flown once per
//! fish model, at the origin, and kept ([`Library`]): its swept path in the
//! fish's frame. A search then chains primitives in the tank, placing each
//! path by the pose the previous one left the fish at and checking its head
//! against the walls, microseconds a primitive; the chains that end where
//! the ask wants are then flown whole with the predictor, best first, and
//! the first that fits is the plan.

use shoal_proto::messages::{MissionRequest, PlanStep};
use shoal_proto::Tank;
use shoal_twin::{FishParams, TurnDirection};

use crate::control::Pose;
use crate::predict::{fly_plan, FlightSetup, FlightStart};

/// The straight swims of the library: swum distance (m), at 1 Hz / 40 deg.
const STRAIGHT_SWIMS_M: [f64; 5] = [0.05, 0.1, 0.2, 0.35, 0.5];
/// The path is kept every this many of the flight's 0.1 s points.
const PATH_EVERY: usize = 2;
/// Kept this much further off the walls than the margin: the lattice's
/// placement of a path is not the flight (the final check is).
const SAFETY_M: f64 = 0.02;

/// One primitive, flown from rest at the origin heading +x.
#[derive(Debug, Clone)]
pub struct Primitive {
    pub kind: Kind,
    /// Where it leaves the fish at rest: x, y (m) and heading change (deg).
    pub end: (f64, f64, f64),
    pub duration_s: f64,
    /// O' and the heading along the way (fish frame at the start), coast
    /// included.
    pub path: Vec<(f64, f64, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// The braked turn program [`super::BRAKED_TURNS`]`[i]`, open loop
    /// (no closing beats: they are strokes, and would double its travel),
    /// turning left (true) or right.
    Turn(usize, bool),
    /// A straight swim of this distance (m).
    Straight(f64),
}

/// The primitives of one fish model.
#[derive(Debug, Clone)]
pub struct Library {
    pub primitives: Vec<Primitive>,
    head_length_m: f64,
    head_half_width_m: f64,
}

impl Library {
    /// Fly every primitive of `params` from rest in open water (~25
    /// flights: a few tens of milliseconds in a release build).
    pub fn new(params: &FishParams, setup: &FlightSetup) -> Result<Self, String> {
        let open_water = FlightSetup {
            walls: None,
            ..*setup
        };
        let origin = FlightStart::at_rest(
            params,
            Pose {
                x_m: 0.0,
                y_m: 0.0,
                heading_deg: 0.0,
            },
        )?;
        let mut primitives = Vec::new();
        let mut kinds: Vec<Kind> = Vec::new();
        for i in 0..super::BRAKED_TURNS.len() {
            kinds.push(Kind::Turn(i, true));
            kinds.push(Kind::Turn(i, false));
        }
        kinds.extend(STRAIGHT_SWIMS_M.map(Kind::Straight));
        for kind in kinds {
            let steps = steps_of(kind, setup);
            let f = fly_plan(&origin, &steps, &open_water, |_, _| {});
            if !matches!(f.end, crate::Step::Done(_)) {
                continue;
            }
            let e = f.end_point();
            primitives.push(Primitive {
                kind,
                end: (e.x_m, e.y_m, e.mean_heading_deg),
                duration_s: e.t_s,
                path: f
                    .path
                    .iter()
                    .step_by(PATH_EVERY)
                    .map(|p| (p.x_m, p.y_m, p.mean_heading_deg))
                    .chain([(e.x_m, e.y_m, e.mean_heading_deg)])
                    .collect(),
            });
        }
        Ok(Self {
            primitives,
            head_length_m: params.head_length_m(),
            head_half_width_m: 0.5 * params.body.head_width_m,
        })
    }

    /// The head's least clearance of the walls along `p` placed at `at`
    /// (deg heading), and the pose it ends at.
    fn place(&self, p: &Primitive, at: (f64, f64, f64), tank: &Tank) -> (f64, (f64, f64, f64)) {
        let (sin, cos) = at.2.to_radians().sin_cos();
        let world = |x: f64, y: f64| (at.0 + cos * x - sin * y, at.1 + sin * x + cos * y);
        let gap = |(x, y): (f64, f64), r: f64| {
            (x - r)
                .min(tank.length_m - x - r)
                .min(y - r)
                .min(tank.width_m - y - r)
        };
        let mut least = f64::INFINITY;
        for &(x, y, h) in &p.path {
            let o = world(x, y);
            let (hs, hc) = (at.2 + h).to_radians().sin_cos();
            let nose = (o.0 + hc * self.head_length_m, o.1 + hs * self.head_length_m);
            let mid = (
                o.0 + 0.5 * hc * self.head_length_m,
                o.1 + 0.5 * hs * self.head_length_m,
            );
            least = least
                .min(gap(o, self.head_half_width_m))
                .min(gap(mid, 0.87 * self.head_half_width_m))
                .min(gap(nose, 0.0));
        }
        let e = world(p.end.0, p.end.1);
        (least, (e.0, e.1, at.2 + p.end.2))
    }
}

/// The plan steps of a primitive.
pub fn steps_of(kind: Kind, setup: &FlightSetup) -> Vec<PlanStep> {
    let rest = PlanStep::Glide {
        below_m_s: setup.rest_speed_m_s,
        max_s: super::GLIDE_MAX_S,
    };
    match kind {
        Kind::Turn(i, left) => {
            let direction = if left {
                TurnDirection::Left
            } else {
                TurnDirection::Right
            };
            let mut steps = super::braked_gaits(direction, i);
            steps.push(rest);
            steps
        }
        Kind::Straight(d) => vec![
            PlanStep::Mission {
                mission: MissionRequest::Swim {
                    frequency_hz: super::STRAIGHT_FREQUENCY_HZ,
                    amplitude_deg: super::STRAIGHT_AMPLITUDE_DEG,
                    bias_deg: 0.0,
                    duration_s: None,
                    distance_m: Some(d),
                },
            },
            rest,
        ],
    }
}

/// What a chain must end at.
#[derive(Debug, Clone, Copy)]
pub enum Goal {
    /// At rest on this heading (deg, unwrapped as the start's), within
    /// `within_deg`.
    Heading { heading_deg: f64, within_deg: f64 },
    /// At rest this close to a point.
    Point { x_m: f64, y_m: f64, within_m: f64 },
}

/// A chain of primitives found, best first.
#[derive(Debug, Clone)]
pub struct Chain {
    pub kinds: Vec<Kind>,
    pub cost_s: f64,
}

/// Chains from `from` (at rest: x, y, heading deg) of at most `depth`
/// primitives to get somewhere, then the goal's closing move (a turn onto
/// the heading; or a turn to face the point and a straight swim onto it),
/// with every head placement inside the margin: cheapest (time) first, at
/// most `keep`.
pub fn search(
    library: &Library,
    from: (f64, f64, f64),
    goal: Goal,
    tank: &Tank,
    depth: usize,
    keep: usize,
) -> Vec<Chain> {
    let floor = tank.margin_m + SAFETY_M;
    let mut found: Vec<Chain> = Vec::new();
    let mut stack: Vec<(Vec<Kind>, (f64, f64, f64), f64)> = vec![(Vec::new(), from, 0.0)];
    while let Some((kinds, at, cost)) = stack.pop() {
        if let Some((closing, end, closing_s)) = library.close(goal, at, tank, floor) {
            if meets(goal, end) {
                let mut all = kinds.clone();
                all.extend(closing);
                found.push(Chain {
                    kinds: all,
                    cost_s: cost + closing_s,
                });
            }
        }
        if kinds.len() == depth {
            continue;
        }
        for p in &library.primitives {
            let (least, end) = library.place(p, at, tank);
            if least < floor {
                continue;
            }
            let mut next = kinds.clone();
            next.push(p.kind);
            stack.push((next, end, cost + p.duration_s));
        }
    }
    found.sort_by(|a, b| a.cost_s.total_cmp(&b.cost_s));
    found.dedup_by(|a, b| a.kinds == b.kinds);
    found.truncate(keep);
    found
}

impl Library {
    /// The turn primitive whose heading change is nearest `angle_deg`
    /// (signed), or None.
    fn nearest_turn(&self, angle_deg: f64) -> Option<&Primitive> {
        self.primitives
            .iter()
            .filter(|p| matches!(p.kind, Kind::Turn(..)))
            .min_by(|a, b| {
                (a.end.2 - angle_deg)
                    .abs()
                    .total_cmp(&(b.end.2 - angle_deg).abs())
            })
    }

    /// The turn nearest `angle_deg` placed at `at`: its kind, where it
    /// leaves the fish and how long it takes; None if it meets a wall.
    fn place_turn(
        &self,
        angle_deg: f64,
        at: (f64, f64, f64),
        tank: &Tank,
        floor: f64,
    ) -> Option<(Kind, (f64, f64, f64), f64)> {
        let p = self.nearest_turn(angle_deg)?;
        let (least, end) = self.place(p, at, tank);
        (least >= floor).then_some((p.kind, end, p.duration_s))
    }

    /// The goal's closing move from `at`: its primitives, where it ends,
    /// and how long it takes; None if it does not fit.
    fn close(
        &self,
        goal: Goal,
        at: (f64, f64, f64),
        tank: &Tank,
        floor: f64,
    ) -> Option<(Vec<Kind>, (f64, f64, f64), f64)> {
        match goal {
            Goal::Heading { heading_deg, .. } => {
                // Either way round: the heading is what the ask wants.
                let a = crate::control::wrap_deg(heading_deg - at.2);
                if a.abs() < 5.0 {
                    return Some((Vec::new(), at, 0.0));
                }
                let (kind, end, t) = self.place_turn(a, at, tank, floor)?;
                Some((vec![kind], end, t))
            }
            Goal::Point { x_m, y_m, .. } => {
                // Face the point (twice: the turn moves the fish, and so the
                // bearing), then swim at it.
                let mut kinds = Vec::new();
                let mut here = at;
                let mut time = 0.0;
                let bearing = |p: (f64, f64, f64)| (y_m - p.1).atan2(x_m - p.0).to_degrees();
                let mut a = crate::control::wrap_deg(bearing(at) - at.2);
                if a.abs() >= 10.0 {
                    let (_, moved, _) = self.place_turn(a, at, tank, floor)?;
                    a = crate::control::wrap_deg(bearing(moved) - at.2);
                    let (kind, end, t) = self.place_turn(a, at, tank, floor)?;
                    kinds.push(kind);
                    here = end;
                    time += t;
                }
                // Facing the point within 10 deg, or the straight misses.
                let off = crate::control::wrap_deg(bearing(here) - here.2);
                if off.abs() > 10.0 {
                    return None;
                }
                let distance = (x_m - here.0).hypot(y_m - here.1);
                let (swim_m, p) = self.straight_for(distance)?;
                let (least, end) = self.place_scaled(p, distance, here, tank);
                if least < floor {
                    return None;
                }
                kinds.push(Kind::Straight(swim_m));
                Some((kinds, end, time + p.duration_s))
            }
        }
    }

    /// The swim distance whose straight glides to rest `travel_m` on, by
    /// the library's straights (linear between them, and beyond the
    /// longest), and the straight nearest it.
    fn straight_for(&self, travel_m: f64) -> Option<(f64, &Primitive)> {
        let mut straights: Vec<(&Primitive, f64, f64)> = self
            .primitives
            .iter()
            .filter_map(|p| match p.kind {
                Kind::Straight(s) => Some((p, s, p.end.0.hypot(p.end.1))),
                Kind::Turn(..) => None,
            })
            .collect();
        straights.sort_by(|a, b| a.2.total_cmp(&b.2));
        let first = *straights.first()?;
        if travel_m < first.2 {
            return None; // closer than the shortest swim glides
        }
        let pair = straights
            .windows(2)
            .find(|w| travel_m <= w[1].2)
            .map(|w| (w[0], w[1]))
            .unwrap_or_else(|| {
                let n = straights.len();
                (straights[n.saturating_sub(2)], straights[n - 1])
            });
        let ((p0, s0, t0), (p1, s1, t1)) = pair;
        let swim = s0 + (s1 - s0) * (travel_m - t0) / (t1 - t0).max(1e-6);
        let nearest = if (travel_m - t0).abs() < (travel_m - t1).abs() {
            p0
        } else {
            p1
        };
        (swim > 0.0 && swim <= 5.0).then_some((swim, nearest))
    }

    /// A straight's path stretched to travel `travel_m`, placed at `at`.
    fn place_scaled(
        &self,
        p: &Primitive,
        travel_m: f64,
        at: (f64, f64, f64),
        tank: &Tank,
    ) -> (f64, (f64, f64, f64)) {
        let k = travel_m / p.end.0.hypot(p.end.1).max(1e-6);
        let scaled = Primitive {
            kind: p.kind,
            end: (p.end.0 * k, p.end.1 * k, p.end.2),
            duration_s: p.duration_s,
            path: p.path.iter().map(|&(x, y, h)| (x * k, y * k, h)).collect(),
        };
        self.place(&scaled, at, tank)
    }
}

fn meets(goal: Goal, at: (f64, f64, f64)) -> bool {
    match goal {
        Goal::Heading {
            heading_deg,
            within_deg,
        } => crate::control::wrap_deg(at.2 - heading_deg).abs() <= within_deg,
        Goal::Point { x_m, y_m, within_m } => (at.0 - x_m).hypot(at.1 - y_m) <= within_m,
    }
}

/// A chain as plan steps.
pub fn chain_steps(chain: &Chain, setup: &FlightSetup) -> Vec<PlanStep> {
    chain
        .kinds
        .iter()
        .flat_map(|&kind| steps_of(kind, setup))
        .collect()
}
