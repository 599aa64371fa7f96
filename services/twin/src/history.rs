//! What the twin was: every confirmed state of a fish for the last
//! `keep_s` (10 min by default), kept compact (56 bytes a state, 25 states a
//! second: ~0.8 MB per fish for 10 min), answered at any moment by
//! interpolation between the two states around it.
//!
//! The states are kept as they were published (before any later correction
//! by the estimator: what the twin said then), stamped with the wall time
//! of their servo sample (the report's arrival less the link delay).

use std::collections::VecDeque;

use shoal_proto::angle::wrap_deg;
use shoal_proto::messages::{TwinAt, TwinAtSource, TwinSnapshot};
use shoal_proto::FishId;

/// Two states further apart than this are a gap (a silent fish): nothing is
/// interpolated across it. Five reports' worth (the fish reports at 10 Hz).
pub const MAX_GAP_S: f64 = 0.5;

/// A state stamped this much before the last kept is a clock stepped back,
/// not a late report.
const CLOCK_STEP_S: f64 = 1.0;

/// How many moments a range may ask for at once.
pub const MAX_MOMENTS: usize = 10_000;

/// One confirmed state, compact.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Kept {
    at_s: f64,
    tick: u64,
    x_m: f32,
    y_m: f32,
    heading_deg: f32,
    speed_m_s: f32,
    yaw_rate_deg_s: f32,
    servo_deg: f32,
    phi_deg: f32,
    theta_deg: [f32; 3],
}

/// Why a moment cannot be answered from the history.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotKnown {
    #[error("fish {fish} has no twin state kept yet")]
    Empty { fish: FishId },
    #[error(
        "fish {fish}'s twin is known from {from_s:.3} to {to_s:.3} (UNIX s, the last {kept_s:.0} s kept): {at_s:.3} is outside"
    )]
    Outside {
        fish: FishId,
        at_s: f64,
        from_s: f64,
        to_s: f64,
        kept_s: f64,
    },
    #[error(
        "fish {fish} was silent from {gap_from_s:.3} to {gap_to_s:.3} (UNIX s): no twin state at {at_s:.3}"
    )]
    Gap {
        fish: FishId,
        at_s: f64,
        gap_from_s: f64,
        gap_to_s: f64,
    },
}

/// One fish's confirmed states for the last `keep_s`.
#[derive(Debug, Clone)]
pub struct History {
    fish: FishId,
    keep_s: f64,
    kept: VecDeque<Kept>,
}

impl History {
    pub fn new(fish: FishId, keep_s: f64) -> Self {
        History {
            fish,
            keep_s,
            kept: VecDeque::new(),
        }
    }

    /// Keep `s`, the state at wall time `at_s`; drop what is older than
    /// `keep_s`. A state stamped no later than the last kept is dropped (the
    /// stamps come from each report's arrival, so radio jitter can put a
    /// report's first state a few milliseconds before the last one's); one
    /// stamped far earlier (a clock stepped back) starts the history afresh.
    pub fn push(&mut self, at_s: f64, s: &TwinSnapshot) {
        if !at_s.is_finite() {
            return;
        }
        if let Some(last) = self.kept.back().map(|k| k.at_s) {
            if last - at_s > CLOCK_STEP_S {
                self.kept.clear();
            } else if at_s <= last {
                return;
            }
        }
        let f = |v: f64| v as f32;
        self.kept.push_back(Kept {
            at_s,
            tick: s.tick,
            x_m: f(s.x_m),
            y_m: f(s.y_m),
            heading_deg: f(s.heading_deg),
            speed_m_s: f(s.speed_m_s),
            yaw_rate_deg_s: f(s.yaw_rate_deg_s),
            servo_deg: f(s.servo_deg),
            phi_deg: f(s.phi_deg),
            theta_deg: s.theta_deg.map(f),
        });
        while self
            .kept
            .front()
            .is_some_and(|k| k.at_s < at_s - self.keep_s)
        {
            self.kept.pop_front();
        }
    }

    /// The first and last moments kept.
    pub fn span(&self) -> Option<(f64, f64)> {
        Some((self.kept.front()?.at_s, self.kept.back()?.at_s))
    }

    pub fn len(&self) -> usize {
        self.kept.len()
    }

    pub fn is_empty(&self) -> bool {
        self.kept.is_empty()
    }

    /// Bytes the kept states take (what the aim of 200 MB for 100 fish over
    /// 10 min is measured by).
    pub fn bytes(&self) -> usize {
        self.kept.capacity() * std::mem::size_of::<Kept>()
    }

    /// The twin at `at_s`, interpolated between the two states around it.
    pub fn at(&self, at_s: f64) -> Result<TwinAt, NotKnown> {
        let fish = self.fish;
        let (from_s, to_s) = self.span().ok_or(NotKnown::Empty { fish })?;
        if !(from_s..=to_s).contains(&at_s) {
            return Err(NotKnown::Outside {
                fish,
                at_s,
                from_s,
                to_s,
                kept_s: self.keep_s,
            });
        }
        let i = self.kept.partition_point(|k| k.at_s < at_s);
        let b = self.kept[i];
        if b.at_s == at_s {
            return Ok(self.answer(&b, &b, 0.0));
        }
        let a = self.kept[i - 1];
        if b.at_s - a.at_s > MAX_GAP_S {
            return Err(NotKnown::Gap {
                fish,
                at_s,
                gap_from_s: a.at_s,
                gap_to_s: b.at_s,
            });
        }
        Ok(self.answer(&a, &b, (at_s - a.at_s) / (b.at_s - a.at_s)))
    }

    /// `f` of the way from `a` to `b`.
    fn answer(&self, a: &Kept, b: &Kept, f: f64) -> TwinAt {
        let mix = |x: f32, y: f32| x as f64 + f * (y as f64 - x as f64);
        let near = if f < 0.5 { a } else { b };
        TwinAt {
            fish: self.fish,
            at_s: a.at_s + f * (b.at_s - a.at_s),
            from: TwinAtSource::History,
            tick: near.tick,
            x_m: mix(a.x_m, b.x_m),
            y_m: mix(a.y_m, b.y_m),
            heading_deg: wrap_deg(
                a.heading_deg as f64 + f * wrap_deg(b.heading_deg as f64 - a.heading_deg as f64),
            ),
            speed_m_s: mix(a.speed_m_s, b.speed_m_s),
            yaw_rate_deg_s: mix(a.yaw_rate_deg_s, b.yaw_rate_deg_s),
            servo_deg: mix(a.servo_deg, b.servo_deg),
            phi_deg: mix(a.phi_deg, b.phi_deg),
            theta_deg: [0, 1, 2].map(|j| mix(a.theta_deg[j], b.theta_deg[j])),
            ahead_of_servo_s: None,
            estimate: None,
        }
    }
}

/// The moments of a range: `from_s`, `from_s + step_s`, ... up to `to_s`
/// (included when it falls on a step), refusing what is not a range.
pub fn moments(from_s: f64, to_s: f64, step_s: f64) -> Result<Vec<f64>, String> {
    if !(from_s.is_finite() && to_s.is_finite()) || to_s < from_s {
        return Err(format!(
            "from = {from_s} and to = {to_s}: give from <= to, both UNIX seconds"
        ));
    }
    if !(step_s.is_finite() && step_s >= 0.001) {
        return Err(format!("step = {step_s}: give a step of at least 0.001 s"));
    }
    // A step that lands on `to_s` within what f64 holds of UNIX seconds
    // (~0.2 us) counts: from=T-0.45, to=T-0.25, step=0.1 is three moments.
    let n = ((to_s - from_s) / step_s + 1e-5).floor() as usize + 1;
    if n > MAX_MOMENTS {
        return Err(format!(
            "from = {from_s}, to = {to_s}, step = {step_s} is {n} moments: at most {MAX_MOMENTS} at once"
        ));
    }
    Ok((0..n).map(|k| from_s + k as f64 * step_s).collect())
}

/// A prediction (the twin carried forward `ahead_s` past its last sample)
/// as a [`TwinAt`] for `at_s`.
pub fn predicted(s: &TwinSnapshot, at_s: f64, ahead_s: f64) -> TwinAt {
    TwinAt {
        fish: s.fish,
        at_s,
        from: TwinAtSource::Predicted,
        tick: s.tick,
        x_m: s.x_m,
        y_m: s.y_m,
        heading_deg: s.heading_deg,
        speed_m_s: s.speed_m_s,
        yaw_rate_deg_s: s.yaw_rate_deg_s,
        servo_deg: s.servo_deg,
        phi_deg: s.phi_deg,
        theta_deg: s.theta_deg,
        ahead_of_servo_s: Some(ahead_s),
        estimate: s.estimate,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_proto::messages::TwinSource;

    fn fish() -> FishId {
        FishId::new(2).unwrap()
    }

    fn state(tick: u64, x_m: f64, heading_deg: f64) -> TwinSnapshot {
        TwinSnapshot {
            fish: fish(),
            t_s: tick as f64 * 0.02,
            tick,
            x_m,
            y_m: 0.5,
            heading_deg,
            speed_m_s: 0.1,
            speed_bl_s: 0.5,
            yaw_rate_deg_s: 0.0,
            servo_deg: 0.0,
            phi_deg: 0.0,
            theta_deg: [0.0; 3],
            midline_m: vec![],
            strouhal: 0.0,
            reynolds: 0.0,
            froude_efficiency: 0.0,
            tail_amplitude_pp_m: 0.0,
            source: TwinSource::Confirmed,
            estimate: None,
            moment: None,
        }
    }

    #[test]
    fn a_moment_between_two_states_is_interpolated_across_the_wrap() {
        let mut h = History::new(fish(), 600.0);
        h.push(100.00, &state(10, 1.00, 179.0));
        h.push(100.04, &state(12, 1.01, -179.0));
        let t = h.at(100.01).unwrap();
        assert!((t.x_m - 1.0025).abs() < 1e-6, "{t:?}");
        assert!((t.heading_deg - 179.5).abs() < 1e-4, "{t:?}");
        assert_eq!(t.tick, 10);
        assert_eq!(t.from, TwinAtSource::History);
        let t = h.at(100.03).unwrap();
        assert!((t.heading_deg - -179.5).abs() < 1e-4, "{t:?}");
        assert_eq!(t.tick, 12);
    }

    #[test]
    fn a_moment_outside_or_in_a_silence_is_refused_naming_what_is_known() {
        let mut h = History::new(fish(), 600.0);
        assert_eq!(h.at(5.0), Err(NotKnown::Empty { fish: fish() }));
        h.push(100.0, &state(10, 1.0, 0.0));
        h.push(100.04, &state(12, 1.0, 0.0));
        h.push(103.0, &state(160, 1.2, 0.0));
        let e = h.at(99.0).unwrap_err().to_string();
        assert!(e.contains("known from 100.000 to 103.000"), "{e}");
        assert!(e.contains("99.000 is outside"), "{e}");
        let e = h.at(101.0).unwrap_err().to_string();
        assert!(e.contains("silent from 100.040 to 103.000"), "{e}");
        assert!(h.at(103.0).is_ok());
    }

    #[test]
    fn a_report_stamped_a_little_early_is_dropped_and_a_clock_step_starts_afresh() {
        let mut h = History::new(fish(), 600.0);
        h.push(100.00, &state(10, 1.00, 0.0));
        h.push(100.04, &state(12, 1.01, 0.0));
        // Jitter: the next report's first state stamped before the last.
        h.push(100.03, &state(14, 1.02, 0.0));
        assert_eq!(h.len(), 2);
        assert_eq!(h.span(), Some((100.0, 100.04)));
        // The clock stepped back 50 s.
        h.push(50.0, &state(16, 1.03, 0.0));
        assert_eq!(h.span(), Some((50.0, 50.0)));
    }

    #[test]
    fn ten_minutes_are_kept_and_no_more() {
        let mut h = History::new(fish(), 600.0);
        // 25 states a second for 11 minutes.
        for k in 0..(25 * 660) {
            h.push(k as f64 * 0.04, &state(2 * k, 1.0, 0.0));
        }
        let (from, to) = h.span().unwrap();
        assert!((to - from - 600.0).abs() < 0.05, "{from} .. {to}");
        assert!((15_000..=15_001).contains(&h.len()), "{}", h.len());
        // 100 fish: well under 200 MB.
        assert!(100 * h.bytes() < 200_000_000, "{} bytes a fish", h.bytes());
    }

    #[test]
    fn a_range_is_its_steps_and_a_bad_one_is_named() {
        assert_eq!(moments(1.0, 2.0, 0.5).unwrap(), vec![1.0, 1.5, 2.0]);
        assert_eq!(moments(1.0, 1.0, 0.1).unwrap(), vec![1.0]);
        assert!(moments(2.0, 1.0, 0.1).unwrap_err().contains("from <= to"));
        assert!(moments(1.0, 2.0, 0.0).unwrap_err().contains("step = 0"));
        assert!(moments(0.0, 100.0, 0.001)
            .unwrap_err()
            .contains("at most 10000"));
    }
}
