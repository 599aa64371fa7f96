//! Sharing the tank: a plan keeps clear of where the other fish are reserved
//! to be ([`Reservation`]: their accepted plans with the coast, and the fish
//! at rest), as Open-RMF's traffic schedule keeps robots' itineraries apart.
//!
//! Each fish is swept as a capsule along its mean heading, from its nose to
//! its tail's tip, as wide as its head plus the sway of a beat (the head
//! swings about 20 deg each stroke, the fin more): the body's outline at any
//! instant is inside it. Two capsules closer than [`CLEARANCE_M`] at one
//! moment are a meeting, unless they start closer than that: then only
//! coming closer than they start (by [`SLACK_M`]) is, so that a fish next to
//! another (or pushed against it) can always move away. Both paths are compared every
//! [`STEP_S`] from now until the later of them is at rest, each fish held
//! at its first point before it and at its last after it.

use shoal_proto::messages::{PathPoint, Reservation};
use shoal_proto::FishId;
use shoal_twin::fish_contact::closest_on_segments;
use shoal_twin::Twin;

/// Swept capsules closer than this meet: room for the twin's error over a
/// plan (its p95 is a few centimetres after seconds of open-loop flight)
/// before two bodies touch.
pub const CLEARANCE_M: f64 = 0.02;

/// Two fish that start closer than [`CLEARANCE_M`] may come this much
/// closer still before it counts (the swept capsule's own wobble as the
/// fish starts to beat) and no more.
pub const SLACK_M: f64 = 0.01;

/// How far each side of its mean heading a swimming fish's outline reaches
/// beyond half its head's width: the head's swing at the nose and the fin's
/// beat at the tip.
const SWAY_M: f64 = 0.03;

/// Paths compared this often.
const STEP_S: f64 = 0.1;

/// Longest span compared (a glide to rest is well under a minute).
const MAX_SPAN_S: f64 = 120.0;

/// The capsule a fish is swept as.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Nose ahead of O', and the tail's tip behind it, along the heading.
    pub nose_ahead_m: f64,
    pub tail_behind_m: f64,
    pub half_width_m: f64,
}

impl Footprint {
    /// The footprint of a fish of `twin`'s model (its straight body at rest).
    pub fn of(twin: &Twin) -> Footprint {
        let params = twin.params();
        let straight = Twin::new(params.clone()).map(|t| t.body_points());
        let tail_behind_m = match straight {
            Ok(points) => points.iter().map(|p| -p.body_m[0]).fold(0.0, f64::max),
            // A model the twin took once is a model it takes again.
            Err(_) => 0.2,
        };
        Footprint {
            nose_ahead_m: params.head_length_m(),
            tail_behind_m,
            half_width_m: 0.5 * params.body.head_width_m + SWAY_M,
        }
    }

    /// Nose and tail tip of a fish at `p`.
    fn segment(&self, p: &PathPoint) -> ([f64; 2], [f64; 2]) {
        let (s, c) = p.mean_heading_deg.to_radians().sin_cos();
        (
            [p.x_m + self.nose_ahead_m * c, p.y_m + self.nose_ahead_m * s],
            [
                p.x_m - self.tail_behind_m * c,
                p.y_m - self.tail_behind_m * s,
            ],
        )
    }

    /// The gap between two fish's capsules at `a` and `b` (negative:
    /// overlapping).
    fn gap_m(&self, a: &PathPoint, b: &PathPoint) -> f64 {
        let (a0, a1) = self.segment(a);
        let (b0, b1) = self.segment(b);
        let (s, t) = closest_on_segments(a0, a1, b0, b1);
        let on =
            |p: [f64; 2], q: [f64; 2], f: f64| [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])];
        let (pa, pb) = (on(a0, a1, s), on(b0, b1, t));
        (pa[0] - pb[0]).hypot(pa[1] - pb[1]) - 2.0 * self.half_width_m
    }
}

/// Where a plan would meet another fish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Meeting {
    pub fish: FishId,
    /// Seconds from now.
    pub t_s: f64,
    /// Where this fish (O') would be then.
    pub x_m: f64,
    pub y_m: f64,
    /// The capsules' gap then (under [`CLEARANCE_M`], and under the gap
    /// they started with).
    pub gap_m: f64,
}

impl std::fmt::Display for Meeting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "it would come within {:.2} m of fish {} near ({:.2}, {:.2}) m {:.1} s from now",
            (self.gap_m + 2.0 * SWAY_M).max(0.0),
            self.fish,
            self.x_m,
            self.y_m,
            self.t_s
        )
    }
}

/// The other fish a plan must keep clear of, and the planned fish's size.
#[derive(Debug, Clone, Copy)]
pub struct Traffic<'a> {
    pub avoid: &'a [Reservation],
    pub footprint: Footprint,
    /// How far ahead meetings with a moving fish count (s); a fish at rest
    /// (after its reservation's last point) counts however far ahead.
    pub span_s: f64,
}

impl<'a> Traffic<'a> {
    pub fn new(avoid: &'a [Reservation], twin: &Twin) -> Self {
        Traffic {
            avoid,
            footprint: Footprint::of(twin),
            span_s: MAX_SPAN_S,
        }
    }

    /// Only meetings within `span_s` of now count, but those with a fish
    /// at rest: a resting fish stays where it is until it is asked to move,
    /// and then its own plan keeps clear.
    pub fn within(self, span_s: f64) -> Self {
        Traffic {
            span_s: span_s.min(MAX_SPAN_S),
            ..self
        }
    }

    pub fn is_empty(&self) -> bool {
        self.avoid.is_empty()
    }

    /// The first meeting of `path` (times from its start, which is
    /// `delay_s` from now) with any reservation, if any.
    pub fn first_meeting(&self, path: &[PathPoint], delay_s: f64) -> Option<Meeting> {
        let last = path.last()?;
        let end = self
            .avoid
            .iter()
            .filter_map(|r| r.path.last().map(|p| p.t_s))
            .fold(last.t_s + delay_s, f64::max)
            .min(MAX_SPAN_S);
        let steps = (end / STEP_S).ceil().max(0.0) as usize;
        // How close each may come: the clearance, or no closer than the two
        // start (less the slack).
        let limits: Vec<f64> = self
            .avoid
            .iter()
            .map(|r| {
                let start_gap = self
                    .footprint
                    .gap_m(&pose_at(path, -delay_s), &pose_at(&r.path, 0.0));
                CLEARANCE_M.min(start_gap - SLACK_M)
            })
            .collect();
        // O's further apart than this cannot meet: no segment distance.
        let fp = &self.footprint;
        let reach = 2.0 * (fp.tail_behind_m.max(fp.nose_ahead_m) + fp.half_width_m) + CLEARANCE_M;
        for k in 0..=steps {
            let t = k as f64 * STEP_S;
            let me = pose_at(path, t - delay_s);
            for (r, limit) in self.avoid.iter().zip(&limits) {
                let moving = r.path.last().is_some_and(|p| t < p.t_s);
                if t > self.span_s && moving {
                    continue;
                }
                let other = pose_at(&r.path, t);
                if (me.x_m - other.x_m).hypot(me.y_m - other.y_m) > reach {
                    continue;
                }
                let gap_m = self.footprint.gap_m(&me, &other);
                if gap_m < *limit {
                    return Some(Meeting {
                        fish: r.fish,
                        t_s: t,
                        x_m: me.x_m,
                        y_m: me.y_m,
                        gap_m,
                    });
                }
            }
        }
        None
    }
}

/// Where a path is at `t` (linear between its points; held at its ends).
fn pose_at(path: &[PathPoint], t: f64) -> PathPoint {
    let i = path.partition_point(|p| p.t_s <= t);
    if i == 0 {
        return path[0];
    }
    if i == path.len() {
        return path[i - 1];
    }
    let (a, b) = (&path[i - 1], &path[i]);
    let span = b.t_s - a.t_s;
    let f = if span > 0.0 { (t - a.t_s) / span } else { 1.0 };
    let mix = |u: f64, v: f64| u + f * (v - u);
    PathPoint {
        t_s: t,
        x_m: mix(a.x_m, b.x_m),
        y_m: mix(a.y_m, b.y_m),
        mean_heading_deg: mix(a.mean_heading_deg, b.mean_heading_deg),
        speed_m_s: mix(a.speed_m_s, b.speed_m_s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_twin::FishParams;

    fn point(t_s: f64, x_m: f64, y_m: f64, heading: f64) -> PathPoint {
        PathPoint {
            t_s,
            x_m,
            y_m,
            mean_heading_deg: heading,
            speed_m_s: 0.1,
        }
    }

    fn fish(n: u8) -> FishId {
        FishId::new(n).unwrap()
    }

    #[test]
    fn a_path_through_a_resting_fish_meets_it_and_one_beside_it_does_not() {
        let twin = Twin::new(FishParams::default()).unwrap();
        let resting = [Reservation::at_rest(fish(2), 1.0, 0.5, 90.0)];
        let traffic = Traffic::new(&resting, &twin);
        // Straight along y = 0.5 through (1.0, 0.5), 0.1 m/s.
        let through: Vec<_> = (0..=100)
            .map(|i| point(i as f64 * 0.1, 0.3 + 0.01 * i as f64, 0.5, 0.0))
            .collect();
        let m = traffic
            .first_meeting(&through, 0.0)
            .expect("it meets the resting fish");
        assert_eq!(m.fish, fish(2));
        assert!(m.x_m < 1.0 && m.x_m > 0.6, "{m:?}");
        // The same path 0.4 m to the side.
        let beside: Vec<_> = through
            .iter()
            .map(|p| PathPoint { y_m: 0.1, ..*p })
            .collect();
        assert_eq!(traffic.first_meeting(&beside, 0.0), None);
    }

    #[test]
    fn a_short_span_drops_moving_fish_far_ahead_but_never_a_resting_one() {
        let twin = Twin::new(FishParams::default()).unwrap();
        // Mine reaches x = 1.0 on y = 0.5 at 7 s.
        let mine: Vec<_> = (0..=100)
            .map(|i| point(i as f64 * 0.1, 0.3 + 0.01 * i as f64, 0.5, 0.0))
            .collect();
        // Fish 2 at rest there; fish 3 crossing there at 7 s.
        let resting = [Reservation::at_rest(fish(2), 1.0, 0.5, 90.0)];
        let crossing = [Reservation {
            fish: fish(3),
            path: (0..=140)
                .map(|i| point(i as f64 * 0.1, 1.0, -0.2 + 0.01 * i as f64, 90.0))
                .collect(),
        }];
        for (avoid, counts) in [(&resting, true), (&crossing, false)] {
            let all = Traffic::new(avoid, &twin);
            assert!(all.first_meeting(&mine, 0.0).is_some());
            let soon = all.within(4.0);
            assert_eq!(
                soon.first_meeting(&mine, 0.0).is_some(),
                counts,
                "{avoid:?}"
            );
        }
    }

    #[test]
    fn crossing_paths_meet_only_if_they_are_there_at_the_same_time() {
        let twin = Twin::new(FishParams::default()).unwrap();
        // Fish 2 crosses x = 1.0 upwards, at y = 0.5 at t = 5 s.
        let crossing: Vec<_> = (0..=100)
            .map(|i| point(i as f64 * 0.1, 1.0, 0.0 + 0.01 * i as f64, 90.0))
            .collect();
        let theirs = [Reservation {
            fish: fish(2),
            path: crossing,
        }];
        let traffic = Traffic::new(&theirs, &twin);
        // Mine crosses y = 0.5 rightwards, at x = 1.0 at t = 5 s: a meeting;
        // 8 s later, none (fish 2 then rests at (1.0, 1.0), 0.5 m off).
        let mine: Vec<_> = (0..=100)
            .map(|i| point(i as f64 * 0.1, 0.5 + 0.01 * i as f64, 0.5, 0.0))
            .collect();
        let m = traffic.first_meeting(&mine, 0.0).expect("they meet");
        // Swept capsules (head swing and fin beat) meet before the O's do.
        assert!(m.t_s > 2.0 && m.t_s <= 5.0, "{m:?}");
        assert_eq!(traffic.first_meeting(&mine, 8.0), None);
    }

    #[test]
    fn a_reservation_made_of_a_plan_drops_what_is_behind_the_fish() {
        let plan = shoal_proto::messages::Plan {
            steps: Vec::new(),
            path: (0..=10)
                .map(|i| point(i as f64 * 0.2, i as f64 * 0.1, 0.5, 0.0))
                .collect(),
            end: point(2.0, 1.0, 0.5, 0.0),
            steps_end_s: 2.0,
            candidates: 1,
            why: String::new(),
        };
        let r = Reservation::of_path(fish(1), &plan.path, 0.5);
        // 0.5 s in: the fish is between the points at 0.4 and 0.6 s.
        assert!((r.path[0].t_s + 0.1).abs() < 1e-9, "{:?}", r.path[0]);
        assert!((r.path[0].x_m - 0.2).abs() < 1e-9);
        let done = Reservation::of_path(fish(1), &plan.path, 10.0);
        assert_eq!(done.path.len(), 1);
        assert_eq!(done.path[0].x_m, 1.0);
    }

    #[test]
    fn a_fish_that_starts_next_to_another_may_move_away_but_not_closer() {
        let twin = Twin::new(FishParams::default()).unwrap();
        // Side by side, 0.12 m apart: closer than the clearance already.
        let beside = [Reservation::at_rest(fish(2), 1.0, 0.62, 0.0)];
        let traffic = Traffic::new(&beside, &twin);
        let away: Vec<_> = (0..=50)
            .map(|i| {
                point(
                    i as f64 * 0.1,
                    1.0 + 0.01 * i as f64,
                    0.5 - 0.004 * i as f64,
                    -20.0,
                )
            })
            .collect();
        assert_eq!(traffic.first_meeting(&away, 0.0), None);
        let closer: Vec<_> = (0..=50)
            .map(|i| {
                point(
                    i as f64 * 0.1,
                    1.0 + 0.01 * i as f64,
                    0.5 + 0.004 * i as f64,
                    20.0,
                )
            })
            .collect();
        assert!(traffic.first_meeting(&closer, 0.0).is_some());
    }
}
