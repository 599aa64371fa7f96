//! Running a plan: its steps one after another, each by its own controller,
//! on the fish's poses. The executor runs it on the fish; the planner flies
//! the same runner on a twin to choose it, so what is chosen is what runs.

use std::collections::VecDeque;

use shoal_proto::messages::{MissionRequest, PlanStep};
use shoal_twin::{Gait, TurnDirection};

use crate::control::{ControlParams, Controller, MeanHeading, Pose, Step};

/// A plan under way.
#[derive(Debug, Clone)]
pub struct PlanRunner {
    steps: Vec<PlanStep>,
    params: ControlParams,
    /// The step running now (`steps.len()`: all done).
    index: usize,
    current: Running,
    /// The fish's mean heading when the plan started (turn steps are
    /// measured from it), and as it is now.
    start_heading: Option<f64>,
    heading: MeanHeading,
    /// Recent positions (t, x, y): a glide ends on the speed over a second.
    trail: VecDeque<(f64, f64, f64)>,
    /// The last gait asked for, across steps.
    last_gait: Option<Gait>,
    /// When the running step started (None: before its first pose).
    step_started_s: Option<f64>,
}

/// What the running step is.
#[derive(Debug, Clone)]
enum Running {
    /// A mission controller (a mission step, or a turn step once sized).
    Controller(Box<Controller>),
    /// A turn step not yet sized: it needs the heading at its start.
    Turn {
        direction: TurnDirection,
        heading_deg: f64,
        fine: bool,
    },
    Gait {
        duration_s: f64,
    },
    Glide {
        below_m_s: f64,
        max_s: f64,
    },
    Done,
}

/// How long a window a glide's speed is measured over: a second of poses
/// (the head's swing averages out; a twin pose every 40 ms).
const GLIDE_SPEED_WINDOW_S: f64 = 1.0;

impl PlanRunner {
    /// A runner of `steps` (at least one) with the controllers' `params`.
    pub fn new(steps: Vec<PlanStep>, params: ControlParams) -> Self {
        let mut runner = Self {
            steps,
            params,
            index: 0,
            current: Running::Done,
            start_heading: None,
            heading: MeanHeading::default(),
            trail: VecDeque::new(),
            last_gait: None,
            step_started_s: None,
        };
        runner.current = runner.running(0);
        runner
    }

    /// A mission run as asked: a plan of one step.
    pub fn single(request: MissionRequest, params: ControlParams) -> Self {
        Self::new(vec![PlanStep::Mission { mission: request }], params)
    }

    /// The fish's mean heading when the plan starts (see
    /// [`Controller::set_mean_heading`]).
    pub fn set_mean_heading(&mut self, mean_deg: f64) {
        if !mean_deg.is_finite() {
            return;
        }
        self.start_heading = Some(mean_deg);
        if let Running::Controller(c) = &mut self.current {
            c.set_mean_heading(mean_deg);
        }
    }

    /// The gait the plan starts with, sent before any pose is needed.
    pub fn first_gait(&self) -> Gait {
        match &self.current {
            Running::Controller(c) => c.first_gait(),
            Running::Gait { .. } => self.step_gait(0),
            _ => Gait::Stop,
        }
    }

    /// Tell the runner which gait the plan started with.
    pub fn started_with(&mut self, gait: Gait) {
        self.last_gait = Some(gait);
        if let Running::Controller(c) = &mut self.current {
            c.started_with(gait);
        }
    }

    /// Whether this is a drive (one step), which a drive renews in place.
    pub fn is_drive(&self) -> bool {
        matches!(&self.current, Running::Controller(c) if c.is_drive())
    }

    /// A drive renewed ([`Controller::renew`]).
    pub fn renew(&mut self, request: MissionRequest, now_s: f64) -> Option<Gait> {
        match &mut self.current {
            Running::Controller(c) => {
                let g = c.renew(request, now_s);
                if g.is_some() {
                    self.last_gait = g;
                }
                g
            }
            _ => None,
        }
    }

    /// Advance to `now_s` with the freshest pose: the gait to send (only when
    /// it changes), done once the last step is, or failed with the step's
    /// reason.
    pub fn step(&mut self, now_s: f64, pose: Option<Pose>) -> Step {
        if let Some(p) = pose {
            self.heading.push(now_s, p.heading_deg);
            self.trail.push_back((now_s, p.x_m, p.y_m));
            while self.trail.len() > 2 && now_s - self.trail[1].0 >= GLIDE_SPEED_WINDOW_S {
                self.trail.pop_front();
            }
            if self.start_heading.is_none() {
                self.start_heading = self.heading.mean_deg();
            }
        }
        // A step that ends hands over to the next at once, in the same tick.
        for _ in 0..2 * self.steps.len() + 2 {
            let started = *self.step_started_s.get_or_insert(now_s);
            let step = match &mut self.current {
                Running::Done => return Step::Done(self.last_gait.unwrap_or(Gait::Stop)),
                Running::Controller(c) => c.step(now_s, pose),
                Running::Turn {
                    direction,
                    heading_deg,
                    fine,
                } => {
                    let (direction, heading_deg, fine) = (*direction, *heading_deg, *fine);
                    match self.size_turn(direction, heading_deg, fine) {
                        Some(c) => {
                            self.current = Running::Controller(Box::new(c));
                            continue;
                        }
                        // No heading yet, or already there.
                        None if pose.is_none() => Step::Run(None),
                        None => Step::Done(Gait::Stop),
                    }
                }
                Running::Gait { duration_s } => {
                    if now_s - started >= *duration_s {
                        Step::Done(Gait::Stop)
                    } else {
                        Step::Run(None)
                    }
                }
                Running::Glide { below_m_s, max_s } => {
                    let (below, max_s) = (*below_m_s, *max_s);
                    let slowed = now_s - started >= GLIDE_SPEED_WINDOW_S
                        && self.speed_m_s(now_s).is_some_and(|v| v < below);
                    if slowed || now_s - started >= max_s {
                        Step::Done(Gait::Stop)
                    } else {
                        Step::Run(None)
                    }
                }
            };
            match step {
                Step::Run(Some(g)) => return self.ask(g),
                Step::Run(None) => return Step::Run(None),
                Step::Fail(why) => {
                    return Step::Fail(if self.steps.len() > 1 {
                        format!(
                            "step {} of {} of its plan: {why}",
                            self.index + 1,
                            self.steps.len()
                        )
                    } else {
                        why
                    })
                }
                Step::Done(g) => {
                    self.index += 1;
                    self.step_started_s = Some(now_s);
                    self.current = self.running(self.index);
                    if matches!(self.current, Running::Done) {
                        self.last_gait = Some(g);
                        return Step::Done(g);
                    }
                    // The next step's first gait, if it has one to send now.
                    let first = match &mut self.current {
                        Running::Controller(c) => {
                            let f = c.first_gait();
                            c.started_with(f);
                            Some(f)
                        }
                        Running::Gait { .. } => Some(self.step_gait(self.index)),
                        Running::Glide { .. } => Some(Gait::Stop),
                        _ => None,
                    };
                    if let Some(f) = first.or(Some(g)) {
                        if self.last_gait != Some(f) {
                            return self.ask(f);
                        }
                    }
                }
            }
        }
        Step::Run(None)
    }

    /// Ask for `gait` unless it is the one running.
    fn ask(&mut self, gait: Gait) -> Step {
        if self.last_gait == Some(gait) {
            return Step::Run(None);
        }
        self.last_gait = Some(gait);
        Step::Run(Some(gait))
    }

    /// Speed over the last second of poses.
    fn speed_m_s(&self, now_s: f64) -> Option<f64> {
        let &(t0, x0, y0) = self.trail.front()?;
        let &(_, x1, y1) = self.trail.back()?;
        (now_s - t0 >= 0.9 * GLIDE_SPEED_WINDOW_S).then(|| (x1 - x0).hypot(y1 - y0) / (now_s - t0))
    }

    fn step_gait(&self, index: usize) -> Gait {
        match self.steps.get(index) {
            Some(PlanStep::Gait { gait, .. }) => *gait,
            _ => Gait::Stop,
        }
    }

    /// What step `index` is to run (Done past the last).
    fn running(&self, index: usize) -> Running {
        match self.steps.get(index) {
            None => Running::Done,
            Some(PlanStep::Mission { mission }) => {
                let mut c = Controller::new(*mission, self.params);
                // A later step is measured from the fish as it is then.
                if let Some(m) = self.heading.mean_deg().or(self.start_heading) {
                    c.set_mean_heading(m);
                }
                Running::Controller(Box::new(c))
            }
            Some(&PlanStep::Turn {
                direction,
                heading_deg,
                fine,
            }) => Running::Turn {
                direction,
                heading_deg,
                fine,
            },
            Some(&PlanStep::Gait { duration_s, .. }) => Running::Gait { duration_s },
            Some(&PlanStep::Glide { below_m_s, max_s }) => Running::Glide { below_m_s, max_s },
        }
    }

    /// A turn step as a turn controller: from the mean heading now to
    /// `heading_deg` from the plan's start, `direction`'s way (the other way
    /// if an earlier step overshot it). None: no heading yet, or within the
    /// turn tolerance already.
    fn size_turn(
        &self,
        direction: TurnDirection,
        heading_deg: f64,
        fine: bool,
    ) -> Option<Controller> {
        let now = self.heading.mean_deg()?;
        let start = self.start_heading.unwrap_or(now);
        let remaining = heading_deg - (now - start);
        let (direction, angle_deg) = if remaining * direction.sign() >= 0.0 {
            (direction, remaining.abs())
        } else {
            (direction.opposite(), remaining.abs())
        };
        if angle_deg <= self.params.turn_tolerance_deg {
            return None;
        }
        let mut params = self.params;
        if fine {
            params.turn_coarse_above_deg = f64::INFINITY;
        }
        // A turn of more than a full circle is not what any step means.
        let angle_deg = angle_deg.min(360.0);
        let mut c = Controller::new(
            MissionRequest::Turn {
                direction,
                angle_deg,
            },
            params,
        );
        c.set_mean_heading(now);
        c.started_with(self.last_gait.unwrap_or(Gait::Stop));
        Some(c)
    }
}
