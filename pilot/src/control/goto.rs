//! Gotos: a fish slow and off the line lines up first (the turn
//! controller's sized beats); facing away it turns round or opens the
//! distance; then it steers on the arc through the point (pure pursuit, on
//! its course over the ground once moving), slows by frequency on the glide
//! profile, and has arrived near the point only slowed down.

use shoal_twin::{Gait, TurnDirection};

use super::turn::TurnPhase;
use super::{wrap_deg, Controller, Pose, Step};

impl Controller {
    /// First-order low pass of the unwrapped heading, time constant one stroke.
    pub(super) fn low_pass_heading(&mut self, now_s: f64, heading: f64) -> f64 {
        let tau = 1.0 / self.params.goto_frequency_hz.max(0.1);
        let h = match self.heading_lp {
            Some((t, h)) => {
                let a = ((now_s - t) / tau).clamp(0.0, 1.0);
                h + a * (heading - h)
            }
            None => heading,
        };
        self.heading_lp = Some((now_s, h));
        h
    }

    /// Goto: while a line-up turn runs, its step; None once it is over (done
    /// or given up: the approach goes on from wherever it left the fish).
    pub(super) fn line_up_step(&mut self, now_s: f64, heading: f64) -> Option<Step> {
        let (direction, angle) = self.line_up?;
        match self.turn_step(now_s, heading, direction, angle) {
            Step::Run(g) => Some(Step::Run(g)),
            Step::Done(_) | Step::Fail(_) => {
                self.line_up = None;
                // The approach measures speed and heading afresh: the turn's
                // recoil is not the way the fish is going.
                self.trail.clear();
                self.heading_lp = None;
                self.last_steer_s = None;
                None
            }
        }
    }

    /// Goto: start a line-up turn onto `bearing` from the (low-passed)
    /// `heading`, `error` = bearing - heading.
    fn start_line_up(&mut self, now_s: f64, heading: f64, error: f64) -> Step {
        let direction = if error > 0.0 {
            TurnDirection::Left
        } else {
            TurnDirection::Right
        };
        self.line_up = Some((direction, error.abs()));
        self.line_ups += 1;
        self.turn = TurnPhase::Start;
        self.beats = 0;
        // Measured from the heading the bearing was taken on.
        self.start_heading = Some(heading);
        self.turn_step(now_s, heading, direction, error.abs())
    }

    /// Speed and course (deg) over the last second of positions (the
    /// head's sideways swing averages out over a stroke); None until a
    /// second of them (over less, the first stroke's swing reads as a
    /// course tens of degrees off, and steering on it yaws the fish).
    fn velocity(&mut self, now_s: f64, p: Pose) -> Option<(f64, f64)> {
        self.trail.push_back((now_s, p.x_m, p.y_m));
        while self.trail.len() > 2 && now_s - self.trail[1].0 >= 1.0 {
            self.trail.pop_front();
        }
        let &(t0, x0, y0) = self.trail.front()?;
        let (dx, dy) = (p.x_m - x0, p.y_m - y0);
        (now_s - t0 >= 0.95).then(|| (dx.hypot(dy) / (now_s - t0), dy.atan2(dx).to_degrees()))
    }

    pub(super) fn goto_step(
        &mut self,
        now_s: f64,
        p: Pose,
        heading: f64,
        x_m: f64,
        y_m: f64,
    ) -> Step {
        let c = self.params;
        let (dx, dy) = (x_m - p.x_m, y_m - p.y_m);
        let distance = dx.hypot(dy);
        let velocity = self.velocity(now_s, p);
        let speed = velocity.map(|v| v.0);
        let closest = self.closest_m.min(distance);
        self.closest_m = closest;
        // Arrived: at the point, or past the closest it will come near it,
        // and slowed down.
        let near =
            distance <= c.goto_arrive_m || (distance <= c.goto_pass_m && distance > closest + 0.01);
        if near && speed.is_some_and(|v| v <= c.goto_arrived_below_m_s) {
            return Step::Done(Gait::Stop);
        }
        if self
            .last_steer_s
            .is_some_and(|t| now_s - t < c.goto_steer_period_s)
        {
            return Step::Run(None);
        }
        let bearing = dy.atan2(dx).to_degrees();
        let error = wrap_deg(bearing - heading);
        // Slow and off the line: line up before the approach, which steers
        // too little once slowed.
        if error.abs() > c.goto_line_up_above_deg
            && error.abs() <= c.goto_turn_above_deg
            && self.line_ups < c.goto_max_line_ups
        {
            match speed {
                // Not known yet (a second of poses): hold the stop a goto
                // starts with.
                None => return Step::Run(None),
                Some(v) if v < c.goto_line_up_below_m_s => {
                    return self.start_line_up(now_s, heading, error)
                }
                Some(_) => {}
            }
        }
        let facing_away = error.abs() > c.goto_turn_above_deg;
        // Steer the way the fish is going, not the way it points: after a
        // turn it slips sideways at up to ~40 deg to its heading.
        let steer_error = match velocity {
            Some((v, course)) if v >= c.goto_course_above_m_s => wrap_deg(bearing - course),
            _ => error,
        };
        // Near the target the bearing swings wildly: only steer (below).
        let gait = if facing_away && distance > c.goto_near_m && distance <= c.goto_turn_room_m {
            // Too close to turn round onto the target: open the distance first.
            Gait::Swim {
                frequency_hz: c.goto_frequency_hz,
                amplitude_deg: c.goto_amplitude_deg,
                bias_deg: 0.0,
            }
        } else if facing_away && distance > c.goto_turn_room_m {
            let dir = if error > 0.0 {
                TurnDirection::Left
            } else {
                TurnDirection::Right
            };
            Gait::paper_turn(dir)
        } else {
            // On the point itself (a goto asked where the fish is) the arc
            // is undefined: no steering.
            let curvature = if distance > 1e-6 {
                2.0 * steer_error.to_radians().sin() / distance
            } else {
                0.0
            };
            let max_bias = if distance < c.goto_near_m {
                c.goto_near_max_bias_deg
            } else {
                c.goto_max_bias_deg
            };
            let bias = (c.goto_bias_deg_m * curvature).clamp(-max_bias, max_bias);
            let bias = (bias * 10.0).round() / 10.0;
            // Slow down on the glide profile that ends at the point at the
            // arrival speed: the fish coasts on for ~goto_glide_m from
            // whatever speed its tail stops at, so it must arrive slow, not
            // stop early. Faster than the profile: the least frequency
            // (drag slows it almost as a glide would) while it still steers.
            let profile = c.goto_arrive_speed_m_s
                * ((distance - c.goto_arrive_m).max(0.0) / c.goto_glide_m).exp();
            let ahead = c.goto_arrive_speed_m_s
                * ((distance - c.goto_arrive_m - c.goto_profile_lead_m).max(0.0) / c.goto_glide_m)
                    .exp();
            let frequency = if speed.is_some_and(|v| v > 1.2 * profile) {
                c.goto_min_frequency_hz
            } else {
                (ahead / c.goto_speed_per_hz_m_s)
                    .clamp(c.goto_min_frequency_hz, c.goto_frequency_hz)
            };
            let frequency = (frequency * 10.0).round() / 10.0;
            // (rounded before the cap: |bias| + amplitude <= 80 is the contract)
            let amplitude = c.goto_amplitude_deg.round().min(80.0 - bias.abs());
            // Keep the previous gait if the change is too small to be worth airtime.
            if let Some(Gait::Swim {
                bias_deg,
                amplitude_deg,
                frequency_hz,
            }) = self.last_gait
            {
                if (bias_deg - bias).abs() < c.goto_bias_step_deg
                    && (amplitude_deg - amplitude).abs() < c.goto_bias_step_deg
                    // (frequencies go in 0.1 Hz steps: resend from 0.2 Hz)
                    && (frequency_hz - frequency).abs() < 0.15
                {
                    return Step::Run(None);
                }
            }
            Gait::Swim {
                frequency_hz: frequency,
                amplitude_deg: amplitude,
                bias_deg: bias,
            }
        };
        if self.last_gait != Some(gait) {
            self.last_steer_s = Some(now_s);
        }
        Step::Run(Some(gait))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::tests::{fly, moving};
    use crate::control::ControlParams;
    use shoal_proto::messages::MissionRequest;
    use shoal_twin::FishParams;

    #[test]
    fn goto_reaches_a_point_behind_and_to_the_side() {
        let start = Pose {
            x_m: 1.5,
            y_m: 0.3,
            heading_deg: 0.0,
        };
        let (end, twin, t) = fly(MissionRequest::Goto { x_m: 0.6, y_m: 0.7 }, start, 80.0);
        let s = twin.state();
        assert!(
            matches!(end, Step::Done(_)),
            "{end:?} at ({:.2}, {:.2}) after {t:.1} s",
            s.x_m,
            s.y_m
        );
        let miss = (s.x_m - 0.6).hypot(s.y_m - 0.7);
        assert!(miss < 0.2, "ended {miss:.2} m from the target");
    }

    /// Where and how fast a goto flown from `from` ends (open water).
    fn goto_end(from: &crate::predict::FlightStart, x_m: f64, y_m: f64) -> (Step, f64, f64) {
        let setup = crate::predict::FlightSetup {
            walls: None,
            coast_max_s: 0.0,
            ..Default::default()
        };
        let f = crate::predict::fly(from, MissionRequest::Goto { x_m, y_m }, &setup, |_, _| {});
        let Some(at) = f.end_s.and_then(|t| f.point_at(t)) else {
            return (f.end, f64::NAN, f64::NAN);
        };
        (f.end, (at.x_m - x_m).hypot(at.y_m - y_m), at.speed_m_s)
    }

    /// Issue 12.4: a goto ends within 0.1 m of its point, slowed down, also
    /// the short ones (a fish that starts near its point has no room to
    /// line up or slow down): from rest, points 0.35 and 0.5 m away all
    /// round; the hardest of `goto_grid`'s sets.
    #[test]
    fn short_gotos_from_rest_end_within_a_tenth_of_a_metre_slowed() {
        let p = FishParams::default();
        let start = Pose {
            x_m: 1.0,
            y_m: 0.5,
            heading_deg: 0.0,
        };
        let from = crate::predict::FlightStart::at_rest(&p, start).unwrap();
        let c = ControlParams::default();
        for r in [0.35, 0.5] {
            for k in 0..8 {
                let b = (f64::from(k) * 45.0).to_radians();
                let (x, y) = (1.0 + r * b.cos(), 0.5 + r * b.sin());
                let (end, miss, speed) = goto_end(&from, x, y);
                let at = format!("goto ({x:.2}, {y:.2}) from rest at (1, 0.5) facing +x");
                assert!(matches!(end, Step::Done(_)), "{at}: {end:?}");
                assert!(miss <= 0.1, "{at}: ended {miss:.3} m off");
                assert!(speed <= c.goto_arrived_below_m_s, "{at}: at {speed:.3} m/s");
            }
        }
    }

    /// Issue 12.4, from motion: swimming at 2 Hz, coasting, and mid-turn.
    #[test]
    fn gotos_from_motion_end_within_a_tenth_of_a_metre_slowed() {
        let swim = Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        };
        let c = ControlParams::default();
        let programs: [&[(Gait, f64)]; 3] = [
            &[(swim, 2.0)],
            &[(swim, 2.0), (Gait::Stop, 1.5)],
            &[(Gait::paper_turn(TurnDirection::Left), 1.0)],
        ];
        for program in programs {
            let (from, _) = moving(program);
            let s = from.twin.state();
            for (x, y) in [(0.4, 0.5), (1.0, 0.2), (1.6, 0.8)] {
                let (end, miss, speed) = goto_end(&from, x, y);
                let at = format!(
                    "goto ({x}, {y}) from ({:.2}, {:.2}) at {:.2} m/s after {program:?}",
                    s.x_m, s.y_m, s.speed_m_s
                );
                assert!(matches!(end, Step::Done(_)), "{at}: {end:?}");
                assert!(miss <= 0.1, "{at}: ended {miss:.3} m off");
                assert!(speed <= c.goto_arrived_below_m_s, "{at}: at {speed:.3} m/s");
            }
        }
    }
}
