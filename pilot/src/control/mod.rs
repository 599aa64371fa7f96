//! Mission controllers: what gait a fish should run, given where it is. Pure: no
//! Zenoh, no clock (time is passed in), so each controller is tested against the
//! twin model itself, in closed loop, deterministically.
//!
//! The executor calls [`Controller::step`] at its control rate with the fish's
//! pose (its twin's, assimilated; the camera's when there is no twin) and
//! sends the gait it asks for whenever it changes. The predictor flies the
//! same controller on a twin.
//!
//! # Layout
//! - `params.rs`: the tunables ([`ControlParams`]), each with why it is what it is.
//! - `turn.rs`: turns: settle, then beats sized from the twin's gain table
//!   (or the paper's full cycles back to back for long turns).
//! - `goto.rs`: gotos: line up, approach on the glide profile, arrive slowed.
//! - here: the [`Controller`] a mission runs, swims, stops and drives, and
//!   the headings they are measured on.

mod goto;
mod params;
mod turn;

pub use params::ControlParams;
use turn::TurnPhase;

use shoal_proto::messages::{MissionRequest, DRIVE_LEASE_S};
use shoal_twin::{Gait, TurnDirection};

/// Where a fish is, as the controller sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub x_m: f64,
    pub y_m: f64,
    /// Counter-clockwise from +x, any wrapping.
    pub heading_deg: f64,
}

/// How long a window the mean heading averages: whole flapping cycles at 1,
/// 2 and 3 Hz (and 3.5 cycles at 3.5 Hz, within 3% of whole).
pub const MEAN_HEADING_WINDOW_S: f64 = 1.0;

/// The heading averaged over the last [`MEAN_HEADING_WINDOW_S`]: the way a
/// swimming fish is going, where its head swings +-20 deg with every stroke.
/// Fed the head's heading (any wrapping) with its time; unwraps it.
#[derive(Debug, Clone, Default)]
pub struct MeanHeading {
    samples: std::collections::VecDeque<(f64, f64)>,
    unwrap: Unwrap,
}

impl MeanHeading {
    pub fn push(&mut self, t_s: f64, heading_deg: f64) {
        if self.samples.back().is_some_and(|&(t, _)| t_s < t) {
            // Time went back (a restarted source): start again.
            *self = Self::default();
        }
        let h = self.unwrap.push(heading_deg);
        self.samples.push_back((t_s, h));
        while self
            .samples
            .front()
            .is_some_and(|&(t, _)| t_s - t > MEAN_HEADING_WINDOW_S)
        {
            self.samples.pop_front();
        }
    }

    /// The mean, unwrapped as the headings pushed (None before any).
    pub fn mean_deg(&self) -> Option<f64> {
        let n = self.samples.len();
        (n > 0).then(|| self.samples.iter().map(|s| s.1).sum::<f64>() / n as f64)
    }
}

/// What the controller wants now.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Keep going; run this gait (None: no pose yet, nothing to change).
    Run(Option<Gait>),
    /// Done: send this last gait (a stop, usually) and mark the mission succeeded.
    Done(Gait),
    /// Cannot do it: stop the fish and fail the mission with this reason.
    Fail(String),
}

/// Heading unwrapping: successive headings in any wrapping to a continuous angle.
#[derive(Debug, Clone, Copy, Default)]
struct Unwrap {
    last: Option<f64>,
    total: f64,
}

impl Unwrap {
    fn push(&mut self, heading_deg: f64) -> f64 {
        match self.last {
            None => self.total = heading_deg,
            Some(last) => self.total += wrap_deg(heading_deg - last),
        }
        self.last = Some(heading_deg);
        self.total
    }
}

pub use shoal_proto::angle::wrap_deg;

/// One mission's controller.
#[derive(Debug, Clone)]
pub struct Controller {
    request: MissionRequest,
    params: ControlParams,
    started_s: Option<f64>,
    unwrap: Unwrap,
    /// Unwrapped heading at the start (turn) and distance so far (swim).
    start_heading: Option<f64>,
    last_pos: Option<(f64, f64)>,
    distance_m: f64,
    turn: TurnPhase,
    /// Sized beat cycles done so far.
    beats: u32,
    /// Last gait asked for, to avoid resending near-identical steering.
    last_gait: Option<Gait>,
    /// Goto: heading low-passed over about a stroke (the head yaws +-15 deg
    /// with every tail beat), and when the steering last changed.
    heading_lp: Option<(f64, f64)>,
    last_steer_s: Option<f64>,
    /// Goto: recent positions (time, x, y), to tell the fish's speed over a
    /// stroke or more; and the closest it has come to the point.
    trail: std::collections::VecDeque<(f64, f64, f64)>,
    closest_m: f64,
    /// Goto: the line-up turn under way (way and angle), and how many so far.
    line_up: Option<(TurnDirection, f64)>,
    line_ups: u32,
    /// The fish's mean heading when the mission started (see
    /// [`Controller::set_mean_heading`]).
    mean_heading: Option<f64>,
    /// Drive: when its lease was last renewed (the start, at first).
    renewed_s: Option<f64>,
}

impl Controller {
    pub fn new(request: MissionRequest, params: ControlParams) -> Self {
        Self {
            request,
            params,
            started_s: None,
            unwrap: Unwrap::default(),
            start_heading: None,
            last_pos: None,
            distance_m: 0.0,
            turn: TurnPhase::Start,
            beats: 0,
            last_gait: None,
            heading_lp: None,
            last_steer_s: None,
            trail: Default::default(),
            closest_m: f64::INFINITY,
            line_up: None,
            line_ups: 0,
            mean_heading: None,
            renewed_s: None,
        }
    }

    /// The fish's mean heading when the mission starts ([`MeanHeading`], any
    /// wrapping): a turn is measured from the way the fish was going, not
    /// from where its head happened to point mid-stroke (it swings +-20 deg
    /// at 2 Hz / 40 deg, at up to 250 deg/s). Without it, from the first
    /// pose's heading (right for a fish at rest).
    pub fn set_mean_heading(&mut self, mean_deg: f64) {
        if mean_deg.is_finite() {
            self.mean_heading = Some(mean_deg);
        }
    }

    /// How long a mission of this kind may run before it has failed.
    pub fn timeout_s(&self) -> Option<f64> {
        match self.request {
            MissionRequest::Swim {
                duration_s: Some(d),
                ..
            } => Some(d + 5.0),
            MissionRequest::Swim {
                distance_m: Some(d),
                ..
            } => Some(30.0 + 20.0 * d),
            MissionRequest::Swim { .. } => None,
            MissionRequest::Turn { angle_deg, .. } => Some(15.0 + angle_deg / 20.0),
            MissionRequest::Goto { .. } => Some(90.0),
            MissionRequest::Stop => Some(10.0),
            // Ended by its lease, not a clock.
            MissionRequest::Drive { .. } => None,
        }
    }

    /// The gait that starts the mission, sent before any pose is needed.
    pub fn first_gait(&self) -> Gait {
        // Turns and gotos are sized from the pose: they start straight.
        self.request.swim_gait().unwrap_or(Gait::Stop)
    }

    /// Advance to `now_s` (seconds, any origin) with the freshest pose. Asks for
    /// a gait only when it differs from the last one asked for: restarting a
    /// turn's beat every control tick would never let it finish.
    pub fn step(&mut self, now_s: f64, pose: Option<Pose>) -> Step {
        match self.step_inner(now_s, pose) {
            Step::Run(Some(g)) if self.last_gait == Some(g) => Step::Run(None),
            Step::Run(Some(g)) => {
                // Every gait a controller asks for must pass the bridge's
                // check (a refused command fails the mission).
                debug_assert!(g.validate(f64::INFINITY).is_ok(), "{g:?}");
                self.last_gait = Some(g);
                Step::Run(Some(g))
            }
            other => other,
        }
    }

    /// Tell the controller which gait the mission started with.
    pub fn started_with(&mut self, gait: Gait) {
        self.last_gait = Some(gait);
    }

    fn step_inner(&mut self, now_s: f64, pose: Option<Pose>) -> Step {
        let started = *self.started_s.get_or_insert(now_s);
        let elapsed = now_s - started;
        if let Some(t) = self.timeout_s() {
            if elapsed > t {
                return Step::Fail(format!("timed out after {t:.0} s"));
            }
        }
        let heading = pose.map(|p| self.unwrap.push(p.heading_deg));
        if let Some(p) = pose {
            if let Some((x, y)) = self.last_pos {
                self.distance_m += (p.x_m - x).hypot(p.y_m - y);
            }
            self.last_pos = Some((p.x_m, p.y_m));
        }
        match self.request {
            MissionRequest::Stop => Step::Done(Gait::Stop),
            MissionRequest::Swim {
                duration_s,
                distance_m,
                ..
            } => {
                if duration_s.is_some_and(|d| elapsed >= d)
                    || distance_m.is_some_and(|d| self.distance_m >= d)
                {
                    Step::Done(Gait::Stop)
                } else {
                    Step::Run(None)
                }
            }
            MissionRequest::Turn {
                direction,
                angle_deg,
            } => match heading {
                None => Step::Run(None),
                Some(h) => self.turn_step(now_s, h, direction, angle_deg),
            },
            MissionRequest::Goto { x_m, y_m } => match (pose, heading) {
                (Some(p), Some(h)) => {
                    if let Some(run) = self.line_up_step(now_s, h) {
                        return run;
                    }
                    let lp = self.low_pass_heading(now_s, h);
                    self.goto_step(now_s, p, lp, x_m, y_m)
                }
                _ => Step::Run(None),
            },
            MissionRequest::Drive { .. } => {
                let renewed = *self.renewed_s.get_or_insert(started);
                if now_s - renewed > DRIVE_LEASE_S {
                    Step::Done(Gait::Stop)
                } else {
                    // Its gait went out at the start and with each renewal.
                    Step::Run(None)
                }
            }
        }
    }

    /// Whether this is a drive, which a drive renews in place.
    pub fn is_drive(&self) -> bool {
        matches!(self.request, MissionRequest::Drive { .. })
    }

    /// A drive renewed at `now_s`, perhaps with new parameters: the lease
    /// starts again. Returns the gait to send now if it changed. Only for a
    /// drive ([`Controller::is_drive`]) renewed by a drive; anything else is
    /// ignored (a new mission replaces the old one instead).
    pub fn renew(&mut self, request: MissionRequest, now_s: f64) -> Option<Gait> {
        if !self.is_drive() || !matches!(request, MissionRequest::Drive { .. }) {
            return None;
        }
        // A drive's gait is its parameters: sent at the start, and again only
        // when a renewal changes them.
        let before = self.first_gait();
        self.request = request;
        self.renewed_s = Some(now_s);
        let gait = self.first_gait();
        (gait != before).then(|| {
            self.last_gait = Some(gait);
            gait
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use shoal_twin::{FishParams, Twin};

    /// Closed loop against the calibrated twin in open water (`predict::fly`).
    pub(crate) fn fly(request: MissionRequest, start: Pose, max_s: f64) -> (Step, Twin, f64) {
        let from = crate::predict::FlightStart::at_rest(&FishParams::default(), start).unwrap();
        // The twin 2 s after the end: what these tests were tuned on.
        let setup = crate::predict::FlightSetup {
            walls: None,
            max_s,
            coast_max_s: 2.0,
            ..Default::default()
        };
        let f = crate::predict::fly(&from, request, &setup, |_, _| {});
        (f.end, f.twin, f.end_s.unwrap_or(max_s))
    }

    fn drive(frequency_hz: f64, bias_deg: f64) -> MissionRequest {
        MissionRequest::Drive {
            frequency_hz,
            amplitude_deg: 30.0,
            bias_deg,
        }
    }

    #[test]
    fn a_drive_runs_while_renewed_and_stops_when_let_go() {
        let mut c = Controller::new(drive(2.0, 0.0), ControlParams::default());
        assert!(c.is_drive());
        assert_eq!(c.timeout_s(), None);
        let pose = Some(Pose {
            x_m: 1.0,
            y_m: 0.5,
            heading_deg: 0.0,
        });
        assert_eq!(c.step(0.0, pose), Step::Run(None));
        // Renewed every 0.2 s for 3 s: it runs on; the same parameters send nothing new.
        for i in 1..15 {
            let t = 0.2 * i as f64;
            assert_eq!(c.renew(drive(2.0, 0.0), t), None);
            assert_eq!(c.step(t + 0.1, pose), Step::Run(None), "at {t} s");
        }
        // Steering: the new gait, once.
        let steer = c.renew(drive(2.0, 15.0), 3.0);
        assert_eq!(
            steer,
            Some(Gait::Swim {
                frequency_hz: 2.0,
                amplitude_deg: 30.0,
                bias_deg: 15.0
            })
        );
        assert_eq!(c.step(3.1, pose), Step::Run(None));
        // Let go: the lease runs out and the fish stops.
        assert_eq!(c.step(3.0 + DRIVE_LEASE_S - 0.01, pose), Step::Run(None));
        assert_eq!(
            c.step(3.0 + DRIVE_LEASE_S + 0.01, pose),
            Step::Done(Gait::Stop)
        );
    }

    #[test]
    fn only_a_drive_renews_a_drive() {
        let swim = MissionRequest::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 30.0,
            bias_deg: 0.0,
            duration_s: None,
            distance_m: None,
        };
        let mut c = Controller::new(swim, ControlParams::default());
        assert!(!c.is_drive());
        assert_eq!(c.renew(drive(1.0, 0.0), 1.0), None);
        let mut d = Controller::new(drive(1.0, 0.0), ControlParams::default());
        assert_eq!(d.renew(swim, 1.0), None);
        assert!(d.is_drive());
    }

    #[test]
    fn a_drive_flown_ahead_is_its_lease_then_the_coast() {
        let start = Pose {
            x_m: 1.0,
            y_m: 0.5,
            heading_deg: 0.0,
        };
        let (end, _, t) = fly(drive(2.0, 0.0), start, 10.0);
        assert_eq!(end, Step::Done(Gait::Stop));
        // The lease, to within a control tick.
        assert!(
            (DRIVE_LEASE_S..DRIVE_LEASE_S + 0.1).contains(&t),
            "ended at {t} s"
        );
    }

    /// A fish doing something, for `seconds`: its twin, gait generator in
    /// phase, and its heading over the last second (see `MeanHeading`).
    pub(crate) fn moving(program: &[(Gait, f64)]) -> (crate::predict::FlightStart, f64) {
        let p = FishParams::default();
        let mut from = crate::predict::FlightStart::at_rest(
            &p,
            Pose {
                x_m: 1.0,
                y_m: 0.5,
                heading_deg: 0.0,
            },
        )
        .unwrap();
        let mut mean = MeanHeading::default();
        let dt = 0.02;
        let mut t = 0.0;
        for &(gait, seconds) in program {
            from.gait.set(gait);
            for _ in 0..(seconds / dt) as usize {
                let s = from.twin.step(from.gait.next_servo_deg(), dt);
                t += dt;
                mean.push(t, s.heading_deg);
            }
        }
        from.mean_heading_deg = mean.mean_deg();
        (from, mean.mean_deg().unwrap())
    }
    #[test]
    fn the_mean_heading_averages_out_the_stroke() {
        let mut mean = MeanHeading::default();
        let mut twin = Twin::new(FishParams::default()).unwrap();
        let mut gen = shoal_twin::GaitGenerator::new(FishParams::default().active_body);
        gen.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        });
        let (mut worst_head, mut worst_mean): (f64, f64) = (0.0, 0.0);
        let mut path = std::collections::VecDeque::new();
        for i in 0..300 {
            let s = twin.step(gen.next_servo_deg(), 0.02);
            mean.push(i as f64 * 0.02, s.heading_deg);
            path.push_back((s.x_m, s.y_m));
            if path.len() > 51 {
                path.pop_front();
            }
            if i >= 100 {
                // The way it went over the last second.
                let (a, b) = (path[0], path[path.len() - 1]);
                let course = (b.1 - a.1).atan2(b.0 - a.0).to_degrees();
                worst_head = worst_head.max(wrap_deg(s.heading_deg - course).abs());
                worst_mean = worst_mean.max(wrap_deg(mean.mean_deg().unwrap() - course).abs());
            }
        }
        assert!(worst_head > 10.0, "the head swings: {worst_head:.1} deg");
        assert!(
            worst_mean < 3.0,
            "the mean goes the fish's way: {worst_mean:.1} deg"
        );
    }

    #[test]
    fn a_swim_with_a_duration_succeeds_and_stops() {
        let start = Pose {
            x_m: 0.3,
            y_m: 0.5,
            heading_deg: 0.0,
        };
        let req = MissionRequest::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
            duration_s: Some(3.0),
            distance_m: None,
        };
        let (end, twin, t) = fly(req, start, 10.0);
        assert_eq!(end, Step::Done(Gait::Stop));
        assert!((t - 3.0).abs() < 0.05, "ended at {t}");
        assert!(twin.state().x_m > 0.6, "it swam: x = {}", twin.state().x_m);
    }

    #[test]
    fn a_swim_by_distance_stops_near_the_distance() {
        let start = Pose {
            x_m: 0.3,
            y_m: 0.5,
            heading_deg: 0.0,
        };
        let req = MissionRequest::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
            duration_s: None,
            distance_m: Some(0.8),
        };
        let (end, twin, _) = fly(req, start, 20.0);
        assert_eq!(end, Step::Done(Gait::Stop));
        let moved = (twin.state().x_m - 0.3).hypot(twin.state().y_m - 0.5);
        // The head's path wiggles (recoil), so the straight distance is a little
        // shorter than the path length; the glide after the stop adds 0.2-0.3 m.
        assert!((0.7..1.2).contains(&moved), "moved {moved:.2} m");
    }
}
