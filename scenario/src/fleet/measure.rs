//! What a virtual fleet measures as it runs, for expectations to judge:
//! every fish's true path and wall contact, the twin as published against
//! the truth at the same moment, the twin service's own residuals, how
//! close fish come to each other, how long an e-stop takes to reach each
//! fish, and what the radio carried.

use std::collections::BTreeMap;
use std::time::Duration;

use shoal_proto::angle::wrap_deg;
use shoal_proto::messages::{TwinResidual, TwinSnapshot};
use shoal_proto::{FishId, Gait};
use shoal_sim::TruePose;

use shoal_sim::firmware::FirmwareStatus;

use super::fish::SERVO_PERIOD;

/// One camera frame's truth of a fish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueSample {
    pub t: Duration,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    pub speed_m_s: f64,
}

/// The latest published twin state against the truth at the same moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinError {
    pub t: Duration,
    pub position_m: f64,
    pub heading_deg: f64,
}

/// One e-stop and when each fish's firmware applied the stop.
#[derive(Debug, Clone, PartialEq)]
pub struct EstopRecord {
    pub at: Duration,
    /// Commands the fish's firmware had applied when the e-stop came.
    applied_before: BTreeMap<FishId, u64>,
    pub stopped: BTreeMap<FishId, Duration>,
}

#[derive(Debug, Clone, Default)]
pub struct FishMeasure {
    pub truth: Vec<TrueSample>,
    pub twin_errors: Vec<TwinError>,
    pub residuals_m: Vec<f64>,
    /// Servo frames in which a wall touched the fish, as (start, end) spans.
    pub wall_contact: Vec<(Duration, Duration)>,
    /// Servo frames in which another fish touched it.
    pub fish_contact_frames: u64,
}

impl FishMeasure {
    /// Seconds of wall contact between `from` and `to`.
    pub fn wall_contact_s(&self, from: Duration, to: Duration) -> f64 {
        self.wall_contact
            .iter()
            .map(|&(a, b)| {
                let (a, b) = (a.max(from), b.min(to));
                b.saturating_sub(a).as_secs_f64()
            })
            // An empty f64 sum is -0.0, which prints as "-0.00".
            .fold(0.0, |sum, s| sum + s)
    }

    /// The truth at `t`, interpolated between the camera frames around it
    /// (None before the first frame or after the last).
    pub fn truth_between(&self, t: Duration) -> Option<TrueSample> {
        let i = self.truth.partition_point(|s| s.t < t);
        let b = *self.truth.get(i)?;
        if b.t == t {
            return Some(b);
        }
        let a = *self.truth.get(i.checked_sub(1)?)?;
        let f = (t - a.t).as_secs_f64() / (b.t - a.t).as_secs_f64();
        let mix = |x: f64, y: f64| x + f * (y - x);
        Some(TrueSample {
            t,
            x_m: mix(a.x_m, b.x_m),
            y_m: mix(a.y_m, b.y_m),
            heading_deg: wrap_deg(a.heading_deg + f * wrap_deg(b.heading_deg - a.heading_deg)),
            speed_m_s: mix(a.speed_m_s, b.speed_m_s),
        })
    }

    /// The truth at the camera frame nearest `t`.
    pub fn truth_at(&self, t: Duration) -> Option<TrueSample> {
        let i = self.truth.partition_point(|s| s.t < t);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|i| self.truth.get(i))
            .min_by_key(|s| s.t.abs_diff(t))
            .copied()
    }
}

/// A fish's body at one moment, as the truth has it.
#[derive(Debug, Clone, Copy)]
pub struct Body<'a> {
    pub pose: TruePose,
    pub midline_m: &'a [[f64; 2]],
}

/// The closest two fish came, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    pub gap_m: f64,
    pub t: Duration,
    pub pair: (FishId, FishId),
}

#[derive(Debug, Clone, Default)]
pub struct Measurements {
    pub fish: BTreeMap<FishId, FishMeasure>,
    pub estops: Vec<EstopRecord>,
    /// The closest any two fish's midlines came.
    pub closest: Option<Closest>,
    /// Per pair, the closest they came.
    pub pairs: BTreeMap<(FishId, FishId), Closest>,
    /// Servo frames in which a fish touched another (as the sim's physics
    /// has it, `TruePose::fish_contact`; counted for each fish touched, so a
    /// pair's touch counts twice).
    pub fish_contact_frames: u64,
}

/// The moment a twin state is for on a measurement's timeline: `t` now,
/// and the wall clock's `wall_now_s` then; a state that states no moment is
/// taken as for now.
pub fn twin_moment(s: &TwinSnapshot, t: Duration, wall_now_s: f64) -> Duration {
    match s.moment {
        Some(m) => t.saturating_sub(Duration::from_secs_f64((wall_now_s - m.at_s).max(0.0))),
        None => t,
    }
}

/// Two fish whose origins are further apart than this cannot touch (two
/// body lengths): their midlines are not compared.
const TOO_FAR_TO_TOUCH_M: f64 = 0.7;

impl Measurements {
    pub fn new(ids: impl Iterator<Item = FishId>) -> Self {
        Measurements {
            fish: ids.map(|id| (id, FishMeasure::default())).collect(),
            ..Default::default()
        }
    }

    /// One servo frame of fish `id`: its true pose (what touched it), and its
    /// firmware's state (for the e-stops' latency).
    pub fn servo_frame(
        &mut self,
        t: Duration,
        id: FishId,
        pose: &shoal_sim::TruePose,
        firmware: &FirmwareStatus,
    ) {
        let m = self.fish.entry(id).or_default();
        if pose.fish_contact {
            m.fish_contact_frames += 1;
            self.fish_contact_frames += 1;
        }
        if pose.wall_contact {
            let end = t + SERVO_PERIOD;
            match m.wall_contact.last_mut() {
                Some((_, e)) if *e >= t => *e = end,
                _ => m.wall_contact.push((t, end)),
            }
        }
        for e in &mut self.estops {
            if e.stopped.contains_key(&id) {
                continue;
            }
            let before = e.applied_before.get(&id).copied().unwrap_or(0);
            // The e-stop's own stop applied (or the failsafe, which stops too).
            let stopped = firmware.gait == Some(Gait::Stop)
                && (firmware.commands_applied > before || firmware.failsafe);
            if stopped {
                e.stopped.insert(id, t);
            }
        }
    }

    /// An e-stop was sent at `t`; `applied`: the commands each fish's
    /// firmware had applied by then.
    pub fn estop_at(&mut self, t: Duration, applied: BTreeMap<FishId, u64>) {
        self.estops.push(EstopRecord {
            at: t,
            applied_before: applied,
            stopped: BTreeMap::new(),
        });
    }

    /// One camera frame of fish `id`: its truth, the latest twin state
    /// published of it with the moment it says it is for (on this
    /// timeline: [`twin_moment`]), and how close it came to every other
    /// fish (`bodies`: every fish's true pose and midline at this moment).
    /// The twin is scored against the truth at its moment, interpolated
    /// between camera frames, once per state, as a client would score it.
    pub fn camera_frame(
        &mut self,
        t: Duration,
        id: FishId,
        twin: Option<(&TwinSnapshot, Duration)>,
        bodies: &BTreeMap<FishId, Body<'_>>,
    ) {
        let Some(me) = bodies.get(&id) else {
            return;
        };
        let truth = me.pose;
        let m = self.fish.entry(id).or_default();
        m.truth.push(TrueSample {
            t,
            x_m: truth.x_m,
            y_m: truth.y_m,
            heading_deg: truth.heading_deg,
            speed_m_s: truth.speed_m_s,
        });
        if let Some((s, at)) = twin {
            let new = m.twin_errors.last().is_none_or(|e| e.t != at);
            if let Some(truth) = m.truth_between(at).filter(|_| new) {
                m.twin_errors.push(TwinError {
                    t: at,
                    position_m: (s.x_m - truth.x_m).hypot(s.y_m - truth.y_m),
                    heading_deg: wrap_deg(s.heading_deg - truth.heading_deg).abs(),
                });
            }
        }
        // Each pair once a frame: from the fish with the higher id.
        for (other_id, other) in bodies.range(..id) {
            let (a, b) = (me.pose, other.pose);
            if (a.x_m - b.x_m).hypot(a.y_m - b.y_m) > TOO_FAR_TO_TOUCH_M {
                continue;
            }
            let gap = midline_gap_m(me.midline_m, other.midline_m);
            let pair = (*other_id, id);
            let c = Closest {
                gap_m: gap,
                t,
                pair,
            };
            if self.pairs.get(&pair).is_none_or(|p| gap < p.gap_m) {
                self.pairs.insert(pair, c);
            }
            if self.closest.is_none_or(|p| gap < p.gap_m) {
                self.closest = Some(c);
            }
        }
    }

    pub fn residual(&mut self, r: &TwinResidual) {
        self.fish
            .entry(r.fish)
            .or_default()
            .residuals_m
            .push(r.position_error_m);
    }
}

/// The least distance between two midlines (polylines), point to segment.
fn midline_gap_m(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let mut best = f64::INFINITY;
    for (p, q) in [(a, b), (b, a)] {
        for pt in p {
            for seg in q.windows(2) {
                best = best.min(point_segment_m(*pt, seg[0], seg[1]));
            }
        }
    }
    best
}

fn point_segment_m(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let s = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - s * dx).hypot(p[1] - a[1] - s * dy)
}

/// The q-quantile (0..=1) of `v` (nearest rank); None when empty.
pub fn quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    Some(s[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn midlines_side_by_side_are_as_far_apart_as_they_are_placed() {
        let a = [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]];
        let b = [[0.05, 0.03], [0.15, 0.03]];
        assert!((midline_gap_m(&a, &b) - 0.03).abs() < 1e-12);
        let crossing = [[0.1, -0.1], [0.1, 0.1]];
        assert_eq!(midline_gap_m(&a, &crossing), 0.0);
    }

    #[test]
    fn quantiles_take_the_nearest_rank() {
        let v = [5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(quantile(&v, 0.5), Some(3.0));
        assert_eq!(quantile(&v, 0.95), Some(5.0));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn contact_spans_are_cut_to_the_window_asked() {
        let m = FishMeasure {
            wall_contact: vec![
                (Duration::from_secs(1), Duration::from_secs(2)),
                (Duration::from_secs(5), Duration::from_millis(5500)),
            ],
            ..Default::default()
        };
        assert_eq!(
            m.wall_contact_s(Duration::ZERO, Duration::from_secs(10)),
            1.5
        );
        assert_eq!(
            m.wall_contact_s(Duration::from_millis(1500), Duration::from_secs(5)),
            0.5
        );
    }
}
