//! Turns: let the tail straighten and the swing die out, then beat cycles
//! sized to the remaining error from the twin's gain table, each from a
//! settled fish; long turns start with the paper's full cycles back to back.

use shoal_twin::{Gait, TurnDirection};

use super::{wrap_deg, Controller, Step};

/// One beat+restore cycle of [`Gait::paper_turn`].
const PAPER_CYCLE_S: f64 = 0.708;

/// Net heading change (deg, after settling) of one beat+restore cycle from rest,
/// by beat angle (deg), with the paper's 167 ms beat and 541 ms restore, on the
/// calibrated twin (`cargo run -p shoal-pilot --example turn_gain`).
const TURN_GAIN_TABLE: [(f64, f64); 7] = [
    (10.0, 1.0),
    (15.0, 2.1),
    (20.0, 3.6),
    (30.0, 6.7),
    (40.0, 10.1),
    (60.0, 19.4),
    (80.0, 32.2),
];

/// The beat angle whose cycle turns by about `want_deg` (clamped to the table).
fn beat_angle_for(want_deg: f64) -> f64 {
    let t = &TURN_GAIN_TABLE;
    if want_deg <= t[0].1 {
        return t[0].0;
    }
    for w in t.windows(2) {
        let ((a0, g0), (a1, g1)) = (w[0], w[1]);
        if want_deg <= g1 {
            return (a0 + (a1 - a0) * (want_deg - g0) / (g1 - g0)).round();
        }
    }
    t[t.len() - 1].0
}

#[derive(Debug, Clone)]
pub(super) enum TurnPhase {
    /// Not started: the first step picks coarse or beat.
    Start,
    /// Long turns: whole full-strength beat+restore cycles back to back. The
    /// heading swings by tens of degrees within a cycle (recoil), so progress is
    /// judged only at cycle ends.
    Coarse { cycle_start_s: f64 },
    /// Tail straight, waiting for the rotation to die out: the heading must stay
    /// within a small band for a while.
    Settle {
        since_s: f64,
        window: std::collections::VecDeque<(f64, f64)>,
    },
    /// One beat+restore cycle sized to the remaining error, until `until_s`.
    Beat { until_s: f64 },
}

impl Controller {
    pub(super) fn turn_step(
        &mut self,
        now_s: f64,
        heading: f64,
        direction: TurnDirection,
        angle_deg: f64,
    ) -> Step {
        let mean = self.mean_heading;
        let start = *self
            .start_heading
            .get_or_insert_with(|| mean.map_or(heading, |m| heading + wrap_deg(m - heading)));
        let sign = direction.sign();
        let remaining = angle_deg - sign * (heading - start);
        let p = self.params;
        // A goto's line-up turns in sized beats only, each from a settled
        // fish: back-to-back full cycles speed the fish up to ~0.25 m/s and
        // carry it ~0.3 m a cycle, which near its point it does not have.
        let coarse_above = if self.line_up.is_some() {
            f64::INFINITY
        } else {
            p.turn_coarse_above_deg
        };
        let settle = |now_s| TurnPhase::Settle {
            since_s: now_s,
            window: Default::default(),
        };
        match &mut self.turn {
            // First let the tail straighten and the head's swing die out: a
            // beat sized for a fish at rest turns a fish mid-stroke, or still
            // turning, by anything. Then beat from the settled heading.
            TurnPhase::Start => {
                self.turn = settle(now_s);
                Step::Run(Some(Gait::Stop))
            }
            TurnPhase::Coarse { cycle_start_s } => {
                if now_s - *cycle_start_s < PAPER_CYCLE_S {
                    return Step::Run(Some(Gait::paper_turn(direction)));
                }
                if remaining > coarse_above {
                    // The turn gait cycles on by itself: nothing new to send.
                    *cycle_start_s = now_s;
                    Step::Run(None)
                } else {
                    self.turn = settle(now_s);
                    Step::Run(Some(Gait::Stop))
                }
            }
            TurnPhase::Beat { until_s } => {
                if now_s >= *until_s {
                    self.turn = settle(now_s);
                    Step::Run(Some(Gait::Stop))
                } else {
                    Step::Run(None)
                }
            }
            TurnPhase::Settle { since_s, window } => {
                window.push_back((now_s, heading));
                while window
                    .front()
                    .is_some_and(|w| now_s - w.0 > p.settle_window_s)
                {
                    window.pop_front();
                }
                let spans = window
                    .front()
                    .is_some_and(|w| now_s - w.0 >= 0.9 * p.settle_window_s);
                let (lo, hi) = window.iter().fold((f64::MAX, f64::MIN), |(lo, hi), w| {
                    (lo.min(w.1), hi.max(w.1))
                });
                let settled = spans && hi - lo < p.settle_band_deg;
                if !settled && now_s - *since_s < p.settle_max_s {
                    return Step::Run(Some(Gait::Stop));
                }
                if remaining.abs() <= p.turn_tolerance_deg {
                    return Step::Done(Gait::Stop);
                }
                let max_beats =
                    p.max_beats + (angle_deg / TURN_GAIN_TABLE[TURN_GAIN_TABLE.len() - 1].1) as u32;
                if self.beats >= max_beats && remaining.abs() <= 2.0 * p.turn_tolerance_deg {
                    // Out of corrective beats but within what a turn promises
                    // (+-10 deg on the settled heading): done, not failed.
                    return Step::Done(Gait::Stop);
                }
                if self.beats >= max_beats {
                    return Step::Fail(format!(
                        "heading still {remaining:.1} deg from the target after {} corrective beats",
                        self.beats
                    ));
                }
                if remaining > coarse_above {
                    self.turn = TurnPhase::Coarse {
                        cycle_start_s: now_s,
                    };
                    return Step::Run(Some(Gait::paper_turn(direction)));
                }
                self.beat(now_s, remaining * sign)
            }
        }
    }

    /// Start one beat+restore cycle turning by about `want_deg` (positive: left).
    fn beat(&mut self, now_s: f64, want_deg: f64) -> Step {
        self.beats += 1;
        let direction = if want_deg > 0.0 {
            TurnDirection::Left
        } else {
            TurnDirection::Right
        };
        let gait = match Gait::paper_turn(direction) {
            Gait::Turn {
                beat_s, restore_s, ..
            } => Gait::Turn {
                direction,
                beat_angle_deg: beat_angle_for(want_deg.abs()),
                beat_s,
                restore_s,
            },
            other => other,
        };
        self.turn = TurnPhase::Beat {
            until_s: now_s + PAPER_CYCLE_S,
        };
        Step::Run(Some(gait))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::tests::{fly, moving};
    use crate::control::Pose;
    use shoal_proto::messages::MissionRequest;

    #[test]
    fn turns_end_within_10_degrees_of_the_target_either_way() {
        for angle in [20.0, 45.0, 90.0, 180.0] {
            for (dir, sign) in [(TurnDirection::Left, 1.0), (TurnDirection::Right, -1.0)] {
                let start = Pose {
                    x_m: 1.0,
                    y_m: 0.5,
                    heading_deg: 0.0,
                };
                let (end, twin, t) = fly(
                    MissionRequest::Turn {
                        direction: dir,
                        angle_deg: angle,
                    },
                    start,
                    40.0,
                );
                assert!(matches!(end, Step::Done(_)), "{angle} {dir:?}: {end:?}");
                let turned = twin.state().heading_unwrapped_deg * sign;
                assert!(
                    (turned - angle).abs() <= 10.0,
                    "{dir:?} turned {turned:.1} of {angle} deg in {t:.1} s"
                );
            }
        }
    }

    /// Issue 12.4: from a swim at 1-3.5 Hz, a glide and mid-turn, either
    /// way, 20-180 deg: within 10 deg of the asked angle on the settled
    /// heading, measured from the mean heading when the turn was asked.
    #[test]
    fn turns_from_motion_end_within_10_degrees_on_the_mean_heading() {
        let swim = |f: f64, a: f64| Gait::Swim {
            frequency_hz: f,
            amplitude_deg: a,
            bias_deg: 0.0,
        };
        let starts = [
            ("swimming 1 Hz", vec![(swim(1.0, 40.0), 3.0)]),
            ("swimming 2 Hz", vec![(swim(2.0, 40.0), 3.3)]),
            ("swimming 3.5 Hz", vec![(swim(3.5, 60.0), 2.7)]),
            ("gliding", vec![(swim(2.5, 50.0), 3.0), (Gait::Stop, 1.5)]),
            (
                "mid-turn",
                vec![(Gait::paper_turn(TurnDirection::Left), 1.1)],
            ),
        ];
        let mut worst: f64 = 0.0;
        for (what, program) in &starts {
            for angle in [20.0, 90.0, 180.0] {
                for (dir, sign) in [(TurnDirection::Left, 1.0), (TurnDirection::Right, -1.0)] {
                    let (from, start) = moving(program);
                    let setup = crate::predict::FlightSetup {
                        walls: None,
                        max_s: 40.0,
                        coast_max_s: 3.0,
                        ..Default::default()
                    };
                    let request = MissionRequest::Turn {
                        direction: dir,
                        angle_deg: angle,
                    };
                    let f = crate::predict::fly(&from, request, &setup, |_, _| {});
                    assert!(
                        matches!(f.end, Step::Done(_)),
                        "{what}, {angle} {dir:?}: {:?}",
                        f.end
                    );
                    let turned = (f.twin.state().heading_unwrapped_deg - start) * sign;
                    worst = worst.max((turned - angle).abs());
                    assert!(
                        (turned - angle).abs() <= 10.0,
                        "{what}: {dir:?} turned {turned:.1} of {angle} deg"
                    );
                }
            }
        }
        eprintln!("worst turn error from motion: {worst:.1} deg");
    }

    #[test]
    fn beat_angles_invert_the_gain_table() {
        assert_eq!(beat_angle_for(32.2), 80.0);
        assert_eq!(beat_angle_for(100.0), 80.0);
        assert_eq!(beat_angle_for(0.5), 10.0);
        assert_eq!(beat_angle_for(6.7), 30.0);
        assert_eq!(beat_angle_for(8.4), 35.0);
    }
}
