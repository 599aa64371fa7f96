//! Mission controllers: what gait a fish should run, given where it is. Pure: no
//! Zenoh, no clock (time is passed in), so each controller is tested against the
//! twin model itself, in closed loop, deterministically.
//!
//! The executor calls [`Controller::step`] at its control rate with the fish's
//! pose (its twin's, assimilated; the camera's when there is no twin) and
//! sends the gait it asks for whenever it changes. The predictor flies the
//! same controller on a twin.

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

/// Tunables of the controllers. Defaults were tuned in closed loop against the
/// calibrated twin (see the tests below).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlParams {
    /// Turns longer than this start with full-strength cycles back to back.
    pub turn_coarse_above_deg: f64,
    /// A turn has succeeded once settled within this of the target.
    pub turn_tolerance_deg: f64,
    /// Settled: the heading stayed within this band over the window.
    pub settle_band_deg: f64,
    pub settle_window_s: f64,
    /// Longest wait for the fish to settle.
    pub settle_max_s: f64,
    /// Sized beats allowed beyond what the angle needs.
    pub max_beats: u32,
    /// Goto: swim gait, and steering: the bias that swims a path of curvature
    /// 1/m is `goto_bias_deg_m` deg (measured on the calibrated twin at 1.5 Hz:
    /// radius 0.54 m at 25 deg, 0.37 m at 40, 0.17 m at 60; `cargo run -p
    /// shoal-twin --example steering`). The controller steers on the arc through
    /// the target (pure pursuit), curvature 2 sin(error) / distance.
    pub goto_frequency_hz: f64,
    pub goto_amplitude_deg: f64,
    pub goto_bias_deg_m: f64,
    pub goto_max_bias_deg: f64,
    /// Goto: heading error beyond which the fish turns on the spot first.
    pub goto_turn_above_deg: f64,
    /// Goto: arrived within this distance of the point...
    pub goto_arrive_m: f64,
    /// ...or on passing its closest point within this distance (its
    /// tightest steady turn has a radius of ~0.17 m, so a point beside the
    /// fish's path is passed, not hit; circling back takes ~25 s slowed)...
    pub goto_pass_m: f64,
    /// ...and slower than this (over the last second): a fish that passes
    /// the point faster comes round again. What "slowed down" means: a
    /// third of the goto's cruising speed (0.18 m/s). Arrived, the fish
    /// still coasts on, ~0.3 m on the twin (its drag is quadratic: from
    /// 0.07 m/s it takes ~10 s to fall below 0.02 m/s).
    pub goto_arrived_below_m_s: f64,
    /// Goto: the speed it arrives at. The approach slows the fish on a glide
    /// profile, v(d) = this x exp((d - goto_arrive_m) / goto_glide_m), so it
    /// swims (and steers) all the way in and reaches the point this slow.
    pub goto_arrive_speed_m_s: f64,
    /// Goto: how far the twin glides while its speed falls by a factor e (its
    /// drag is quadratic: a glide from v to v' is ln(v / v') x this).
    pub goto_glide_m: f64,
    /// Goto: steady speed per hertz at `goto_amplitude_deg` (calibrated
    /// twin at 40 deg: 0.5 Hz 0.056 m/s, 1 Hz 0.105, 1.5 Hz 0.179), to
    /// choose the frequency that swims the profile's speed. It slows by
    /// frequency, not amplitude: the amplitude is what steers (a biased
    /// swim's radius is 0.29 m at 40 deg amplitude, 0.48 m at 10).
    pub goto_speed_per_hz_m_s: f64,
    /// Goto: the least frequency it swims at on the approach (0.3 Hz at
    /// 40 deg holds ~0.035 m/s).
    pub goto_min_frequency_hz: f64,
    /// Goto: the frequency is the one for the profile's speed this much
    /// nearer the point: a fish takes ~0.2 m to reach a new frequency's
    /// speed, so one that starts near its point from rest would otherwise
    /// still be speeding up when it gets there.
    pub goto_profile_lead_m: f64,
    /// Goto: faster than this, steer on the course over the ground (the last
    /// second's displacement), not the heading.
    pub goto_course_above_m_s: f64,
    /// Goto: do not resend a steering change smaller than this (radio airtime).
    pub goto_bias_step_deg: f64,
    /// Goto: at most one steering change per this period. Each new gait restarts
    /// the stroke's blend, so steering faster than a stroke stalls the fish.
    pub goto_steer_period_s: f64,
    /// Goto: closer than this, never turn on the spot (the bearing swings
    /// wildly), and steer at most `goto_near_max_bias_deg`: the fish is
    /// slow there, and a bent tail then yaws it on the spot rather than
    /// curving its path; swerving onto the point at the last moment also
    /// sends its coast (above) off sideways, towards a wall.
    pub goto_near_m: f64,
    pub goto_near_max_bias_deg: f64,
    /// Goto: a fish slower than this whose heading is more than
    /// `goto_line_up_above_deg` (and at most `goto_turn_above_deg`) off the
    /// point's bearing lines up first with the turn controller's sized
    /// beats, each from a settled fish. The approach slows the fish, and a
    /// slow tail barely steers (a biased swim's radius is 0.29 m at 40 deg
    /// and 1.5 Hz, wider slower), so a fish that starts off the line passes
    /// the point wide and circles. Facing further away it turns as before.
    pub goto_line_up_below_m_s: f64,
    pub goto_line_up_above_deg: f64,
    /// Goto: at most this many line-up turns (then it only steers).
    pub goto_max_line_ups: u32,
    /// Goto: a turn cycle travels ~0.3 m while it turns 40 deg, so a fish that
    /// turns with the target closer than this orbits it. Facing away from a
    /// target this close, it swims straight on to open the distance, then turns.
    pub goto_turn_room_m: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            turn_coarse_above_deg: 90.0,
            turn_tolerance_deg: 5.0,
            settle_band_deg: 4.0,
            settle_window_s: 0.3,
            settle_max_s: 1.2,
            max_beats: 5,
            goto_frequency_hz: 1.5,
            goto_amplitude_deg: 40.0,
            goto_bias_deg_m: 14.0,
            goto_max_bias_deg: 60.0,
            goto_turn_above_deg: 75.0,
            goto_arrive_m: 0.07,
            goto_pass_m: 0.1,
            goto_arrived_below_m_s: 0.1,
            goto_arrive_speed_m_s: 0.05,
            goto_glide_m: 0.33,
            goto_speed_per_hz_m_s: 0.115,
            goto_min_frequency_hz: 0.3,
            goto_profile_lead_m: 0.15,
            goto_course_above_m_s: 0.05,
            goto_bias_step_deg: 3.0,
            goto_steer_period_s: 0.6,
            goto_near_m: 0.25,
            goto_near_max_bias_deg: 0.0,
            goto_line_up_below_m_s: 0.04,
            goto_line_up_above_deg: 25.0,
            goto_max_line_ups: 3,
            goto_turn_room_m: 0.6,
        }
    }
}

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

/// An angle in (-180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let r = (a + 180.0).rem_euclid(360.0) - 180.0;
    if r == -180.0 {
        180.0
    } else {
        r
    }
}

#[derive(Debug, Clone)]
enum TurnPhase {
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

    fn turn_step(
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

    /// First-order low pass of the unwrapped heading, time constant one stroke.
    fn low_pass_heading(&mut self, now_s: f64, heading: f64) -> f64 {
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
    fn line_up_step(&mut self, now_s: f64, heading: f64) -> Option<Step> {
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

    fn goto_step(&mut self, now_s: f64, p: Pose, heading: f64, x_m: f64, y_m: f64) -> Step {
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
            let curvature = 2.0 * steer_error.to_radians().sin() / distance;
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
    use shoal_twin::{FishParams, Twin};

    /// Closed loop against the calibrated twin in open water (`predict::fly`).
    fn fly(request: MissionRequest, start: Pose, max_s: f64) -> (Step, Twin, f64) {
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

    /// A fish doing something, for `seconds`: its twin, gait generator in
    /// phase, and its heading over the last second (see `MeanHeading`).
    fn moving(program: &[(Gait, f64)]) -> (crate::predict::FlightStart, f64) {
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
    fn beat_angles_invert_the_gain_table() {
        assert_eq!(beat_angle_for(32.2), 80.0);
        assert_eq!(beat_angle_for(100.0), 80.0);
        assert_eq!(beat_angle_for(0.5), 10.0);
        assert_eq!(beat_angle_for(6.7), 30.0);
        assert_eq!(beat_angle_for(8.4), 35.0);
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

    #[test]
    fn wrap_is_half_open() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
    }
}
