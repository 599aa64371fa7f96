//! The planner: every ask turned into a plan that fits the tank, searched
//! over the fish's own primitives from its live twin, with the one predictor
//! ([`crate::predict`]) and judged by the fence's rules ([`crate::fence`]).
//!
//! # What is searched
//! A plan is a short sequence of [`PlanStep`]s: the mission controllers'
//! own programs (a turn, a goto to a point the plan chose, a swim), open-loop
//! gaits (a braked turn program's beats, the tail held bent), and a glide
//! that ends only once the fish has slowed. For each ask the planner flies
//! candidate plans from the fish as it is (speed, yaw rate, tail and servo
//! phase, its own parameters) and keeps the one that stays inside the
//! margin, coast included, touches no wall, finishes, and meets the ask
//! best:
//!
//! - **a turn**: the turn controller; braked programs ([`BRAKED_TURNS`])
//!   closed by sized beats; from a moving fish, a held bend first; then the
//!   [`lattice`]'s chains of primitives from rest that first take the fish
//!   where the turn fits. It ends with a glide, on the heading asked
//!   (measured from the plan's start, either way round).
//! - **a goto**: the goto controller aimed by shooting (up to [`SHOTS`]) so
//!   that the fish comes to *rest* on the point; straight in (face it, swim
//!   a shot distance, glide); then the lattice.
//! - **a swim, a stop, a drive**: as the fence judges them (a swim cut short
//!   where its coast would reach the margin): one step.
//!
//! With no plan found, the fence judges the ask as before (its way back
//! from a wall, its refusal and advice). docs/planner.md has the rest.
//!
//! # Other fish ([`traffic`])
//! [`plan_among`] plans the same way among other fish's reservations (their
//! accepted plans, the fish at rest): a candidate that would meet one is not
//! kept, so the search takes another way; if the plan found (or the fence's
//! one) still meets one, it waits first (the fish held still, 1 to
//! [`MAX_WAIT_S`] s) or is refused, naming the fish and where.
//!
//! # Its cost
//! One candidate is one flight: a few milliseconds in a release build
//! (`cargo bench -p shoal-pilot --bench predict -- plan_`). A candidate
//! that meets the ask within half its tolerance and touches nothing ends the
//! search; at most [`MAX_CANDIDATES`] are flown.

mod among;
mod lattice;
mod runner;
pub mod traffic;

pub use among::{plan_among, MAX_WAIT_S};
pub use lattice::Library;

pub use runner::PlanRunner;

use shoal_proto::messages::{FenceVerdict, MissionRequest, PathPoint, Plan, PlanStep};
use shoal_proto::Tank;
use shoal_twin::TurnDirection;

use crate::fence;
use crate::predict::{fly_plan, Flight, FlightSetup, FlightStart};
use traffic::Traffic;

/// Aiming a goto: at most this many shots.
pub const SHOTS: usize = 4;
/// At most this many candidate plans are flown for one ask.
pub const MAX_CANDIDATES: u32 = 14;
/// A goto's plan meets its ask if the fish comes to rest this close to the
/// point; a turn's, on a heading this close to the one asked. A plan within
/// [`GOOD_ENOUGH`] of these (and touching nothing) ends the search.
pub const GOTO_MET_M: f64 = 0.08;
pub const TURN_MET_DEG: f64 = 10.0;
pub const GOOD_ENOUGH: f64 = 0.5;
/// A glide that ends a plan: until slower than the predictor's rest speed,
/// at most this long.
pub const GLIDE_MAX_S: f64 = 30.0;
/// A held bend that brakes: its servo angle (the fish's limit is ~39.9,
/// the wires' Phi = 80 deg: `shoal_twin::gait::max_servo_deg`).
const HOLD_DEG: f64 = 39.0;
/// Faster than this, a fish is moving (glide-first and braking candidates).
const MOVING_M_S: f64 = 0.06;
/// A goto straight in: the gentle swim at the point, and the glide it is
/// first guessed to leave (the twin glides ~0.3 m from 0.1 m/s).
const STRAIGHT_FREQUENCY_HZ: f64 = 1.0;
const STRAIGHT_AMPLITUDE_DEG: f64 = 40.0;
const STRAIGHT_GLIDE_M: f64 = 0.3;
/// The lattice: chains of at most this many primitives before the closing
/// move, and this many of them flown whole.
const LATTICE_DEPTH: usize = 2;
const LATTICE_KEEP: usize = 4;
/// A lattice chain for a goto must end this close to the point (its
/// straights are stretched onto it; the flight is judged by [`GOTO_MET_M`]).
const LATTICE_GOTO_WITHIN_M: f64 = 0.05;
/// A glide before a turn: until this slow.
const GLIDE_FIRST_BELOW_M_S: f64 = 0.05;

/// A plan found, with its flight.
#[derive(Debug, Clone)]
pub struct Planned {
    pub plan: Plan,
    pub flight: Flight,
}

/// The fence's verdict on `request` from `start`, and, if it fits, the plan
/// that runs it, with the flight of what would run.
pub fn plan_mission(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
    library: Option<&Library>,
) -> (FenceVerdict, Flight, Option<Plan>) {
    plan_among(start, request, tank, setup, library, &[])
}

/// The search for `request` (keeping clear of `traffic` where it can), or
/// the fence's judgement of it.
fn plan_alone_or_around(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
    library: Option<&Library>,
    traffic: Traffic,
) -> (FenceVerdict, Flight, Option<Plan>) {
    let searched = match request {
        MissionRequest::Turn {
            direction,
            angle_deg,
        } => Some(plan_turn(
            start, direction, angle_deg, tank, setup, library, traffic,
        )),
        MissionRequest::Goto { x_m, y_m } => {
            Some(plan_goto(start, (x_m, y_m), tank, setup, library, traffic))
        }
        _ => None,
    };
    match searched {
        Some((Some(p), _)) => (FenceVerdict::Fits, p.flight, Some(p.plan)),
        Some((None, flown)) => {
            // Nothing searched fits: the fence's refusal, with its advice.
            let (verdict, flight) = fence::judge(start, request, tank, setup);
            let verdict = match verdict {
                FenceVerdict::Refused {
                    reason,
                    advice,
                    instead,
                    instead_after_s,
                } => FenceVerdict::Refused {
                    reason: format!("{reason}; {flown} plans were tried"),
                    advice,
                    instead,
                    instead_after_s,
                },
                // The plain mission fits, but misses its ask (a turn
                // the coast swings off, a goto resting off its point):
                // run as asked, as the fence allows.
                fits => fits,
            };
            let plan = matches!(verdict, FenceVerdict::Fits).then(|| {
                as_plan(
                    vec![PlanStep::Mission { mission: request }],
                    &flight,
                    flown,
                    "as asked: no plan met the ask better".into(),
                )
            });
            (verdict, flight, plan)
        }
        None => {
            let (verdict, flight) = fence::judge(start, request, tank, setup);
            let run = match &verdict {
                FenceVerdict::Fits => Some(request),
                FenceVerdict::CutShort { duration_s, .. } => match request {
                    MissionRequest::Swim {
                        frequency_hz,
                        amplitude_deg,
                        bias_deg,
                        distance_m,
                        ..
                    } => Some(MissionRequest::Swim {
                        frequency_hz,
                        amplitude_deg,
                        bias_deg,
                        duration_s: Some(*duration_s),
                        distance_m,
                    }),
                    _ => None,
                },
                FenceVerdict::Refused { .. } => None,
            };
            let plan = run.map(|mission| {
                let why = if mission == request {
                    "as asked"
                } else {
                    "cut short where its coast reaches the margin"
                };
                as_plan(vec![PlanStep::Mission { mission }], &flight, 1, why.into())
            });
            (verdict, flight, plan)
        }
    }
}

/// One candidate: its steps, and why it might be chosen.
struct Candidate {
    steps: Vec<PlanStep>,
    why: String,
}

/// A flown candidate that fits and finishes, with how well it meets the ask.
struct Scored {
    candidate: Candidate,
    flight: Flight,
    /// The miss, in units of the ask's tolerance (1: just met).
    miss: f64,
}

impl Scored {
    /// Lower is better: a miss, wall contact, and time all cost.
    fn cost(&self) -> f64 {
        self.miss + 20.0 * self.flight.contact_s + 0.01 * self.flight.end_point().t_s
    }
}

/// The search's state: the best so far and how many were flown.
struct Search<'a> {
    start: &'a FlightStart,
    tank: &'a Tank,
    setup: &'a FlightSetup,
    traffic: Traffic<'a>,
    best: Option<Scored>,
    /// The best candidate that fits the tank but meets another fish: what
    /// is left to wait with when none keeps clear of them.
    blocked: Option<Scored>,
    flown: u32,
}

impl<'a> Search<'a> {
    fn new(
        start: &'a FlightStart,
        tank: &'a Tank,
        setup: &'a FlightSetup,
        traffic: Traffic<'a>,
    ) -> Self {
        Self {
            start,
            tank,
            setup,
            traffic,
            best: None,
            blocked: None,
            flown: 0,
        }
    }

    /// Whether the search is over: a plan good enough, or the budget spent.
    fn done(&self) -> bool {
        self.flown >= MAX_CANDIDATES
            || self
                .best
                .as_ref()
                .is_some_and(|b| b.miss <= GOOD_ENOUGH && b.flight.contact_s == 0.0)
    }

    /// Fly `c`; keep it if it fits, finishes and beats the best. `miss`
    /// says how far its flight is from the ask (in tolerances). Returns the
    /// flight (for aiming the next shot).
    fn try_candidate(&mut self, c: Candidate, miss: &impl Fn(&Flight) -> f64) -> Flight {
        // Every gait of a plan must be one the fish takes (its servo's reach).
        let max_servo_deg = shoal_twin::gait::max_servo_deg(&self.start.twin.params().active_body);
        debug_assert!(
            c.steps.iter().all(|s| match s {
                PlanStep::Gait { gait, .. } => gait.validate(max_servo_deg).is_ok(),
                _ => true,
            }),
            "{:?}",
            c.steps
        );
        let flight = fly_plan(self.start, &c.steps, self.setup, |_, _| {});
        self.flown += 1;
        // Strictly inside the margin, coast included: the fence's way back
        // (allowed to brush a wall) is left to the fence, for the asks no
        // plan fits (`plan_mission`).
        let fits = fence::breach_of(&flight, false, self.tank.margin_m).is_none()
            && flight.contact_s == 0.0;
        let clear =
            self.traffic.is_empty() || self.traffic.first_meeting(&flight.path, 0.0).is_none();
        let finished = matches!(flight.end, crate::Step::Done(_));
        if fits && finished {
            let scored = Scored {
                candidate: c,
                miss: miss(&flight),
                flight: flight.clone(),
            };
            let keep = if clear {
                &mut self.best
            } else {
                &mut self.blocked
            };
            if scored.miss <= 1.0 && keep.as_ref().is_none_or(|b| scored.cost() < b.cost()) {
                *keep = Some(scored);
            }
        }
        flight
    }

    /// The lattice's chains to `goal`, flown whole (best first) until one
    /// is good enough or the budget is spent. A moving fish glides to rest
    /// first: the lattice's primitives start from rest.
    fn lattice(&mut self, library: &Library, goal: lattice::Goal, miss: impl Fn(&Flight) -> f64) {
        if self.done() {
            return;
        }
        let (speed, heading0) = speed_and_heading(self.start);
        let mut prefix = Vec::new();
        let from = if speed > 2.0 * self.setup.rest_speed_m_s {
            let rest = glide(self.setup);
            prefix.push(rest);
            let coast = fly_plan(self.start, &prefix, self.setup, |_, _| {});
            self.flown += 1;
            let e = coast.end_point();
            (e.x_m, e.y_m, e.mean_heading_deg)
        } else {
            let s = self.start.twin.state();
            (s.x_m, s.y_m, heading0)
        };
        let chains = lattice::search(library, from, goal, self.tank, LATTICE_DEPTH, LATTICE_KEEP);
        for chain in chains {
            if self.done() {
                break;
            }
            let steps = [prefix.clone(), lattice::chain_steps(&chain, self.setup)].concat();
            let why = format!(
                "a chain of {} primitives from the lattice{}: {}",
                chain.kinds.len(),
                if prefix.is_empty() {
                    ""
                } else {
                    ", after gliding to rest"
                },
                chain
                    .kinds
                    .iter()
                    .map(|k| match k {
                        &lattice::Kind::Turn(i, left) => format!(
                            "turn {}{:.0} deg",
                            if left { "+" } else { "-" },
                            BRAKED_TURNS[i].0
                        ),
                        lattice::Kind::Straight(d) => format!("swim {d:.2} m"),
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            self.try_candidate(Candidate { steps, why }, &miss);
        }
    }

    /// The best plan clear of the other fish; else the best that meets one
    /// (for [`plan_among`] to wait with, or refuse).
    fn finish(self) -> (Option<Planned>, u32) {
        let flown = self.flown;
        let planned = self.best.or(self.blocked).map(|b| Planned {
            plan: as_plan(b.candidate.steps, &b.flight, flown, b.candidate.why),
            flight: b.flight,
        });
        (planned, flown)
    }
}

/// The fish's speed and mean heading at the start.
fn speed_and_heading(start: &FlightStart) -> (f64, f64) {
    let s = start.twin.state();
    (
        s.surge_m_s.hypot(s.sway_m_s),
        start.mean_heading_deg.unwrap_or(s.heading_unwrapped_deg),
    )
}

fn glide(setup: &FlightSetup) -> PlanStep {
    PlanStep::Glide {
        below_m_s: setup.rest_speed_m_s,
        max_s: GLIDE_MAX_S,
    }
}

/// A turn `direction` by `angle_deg`, ending on that heading from the
/// plan's start, slowed.
///
/// Every turn travels: a beat is a stroke, and the twin's glide is long
/// (quadratic drag), so from rest a 45 deg turn moves the fish ~0.4 m and a
/// 180 deg one ~0.7 m before it is at rest, even braked (`--example
/// turn_programs`). In a 1 m wide tank most turns therefore fit only from
/// the right place: where none fits from here, the lattice first takes the
/// fish where the turn's own travel keeps it inside.
fn plan_turn(
    start: &FlightStart,
    direction: TurnDirection,
    angle_deg: f64,
    tank: &Tank,
    setup: &FlightSetup,
    library: Option<&Library>,
    traffic: Traffic,
) -> (Option<Planned>, u32) {
    let (speed, heading0) = speed_and_heading(start);
    let target = direction.sign() * angle_deg;
    let sign = direction.sign();
    let end = glide(setup);
    // The heading asked, either way round (a left 180 ends where a right
    // 180 does).
    let miss = |f: &Flight| {
        let turned = f.end_point().mean_heading_deg - heading0;
        crate::control::wrap_deg(turned - target).abs() / TURN_MET_DEG
    };
    let mut search = Search::new(start, tank, setup, traffic);
    let turns = turn_programs(direction, target);
    let mut candidates: Vec<Candidate> = turns
        .iter()
        .map(|(steps, why)| Candidate {
            steps: [steps.clone(), vec![end]].concat(),
            why: why.clone(),
        })
        .collect();
    if speed > MOVING_M_S {
        // Brake first, yawing into the turn, then turn the rest.
        for hold_s in [1.0, 2.0] {
            candidates.push(Candidate {
                steps: vec![
                    PlanStep::Gait {
                        gait: shoal_twin::Gait::Servo {
                            servo_deg: sign * HOLD_DEG,
                        },
                        duration_s: hold_s,
                    },
                    turn_step(direction, target, true),
                    end,
                ],
                why: format!(
                    "brakes first from {speed:.2} m/s with its tail held bent into the turn for \
                     {hold_s:.0} s"
                ),
            });
        }
    }
    for c in candidates {
        if search.done() {
            break;
        }
        search.try_candidate(c, &miss);
    }
    // From where no turn fits: chains of primitives that get it to where
    // the turn fits (without a library, as when no twin answers, none).
    if let Some(library) = library {
        let goal = lattice::Goal::Heading {
            heading_deg: heading0 + target,
            within_deg: TURN_MET_DEG,
        };
        search.lattice(library, goal, miss);
    }
    search.finish()
}

fn turn_step(direction: TurnDirection, heading_deg: f64, fine: bool) -> PlanStep {
    PlanStep::Turn {
        direction,
        heading_deg,
        fine,
    }
}

/// Braked turn programs from rest, open loop: (heading turned at rest, deg;
/// beat cycles of a left turn gait: beat angle, beat and restore time, how
/// many; then the tail held bent: servo deg, s). Of 1,440 programs flown on
/// the calibrated twin from rest (holds within the servo's reach), the one with the least excursion (O's
/// furthest from where it started, coast included) for each heading band:
/// half the turn controller's own (a 45 deg turn of sized beats travels
/// 1.1 m, this one 0.35 m). `cargo run --release -p shoal-pilot --example
/// turn_programs`.
const BRAKED_TURNS: [(f64, (f64, f64, f64, u32), (f64, f64)); 11] = [
    (20.3, (40.0, 0.05, 0.3, 0), (39.0, 4.0)),
    (44.3, (40.0, 0.167, 0.541, 1), (39.0, 4.0)),
    (58.7, (40.0, 0.05, 0.541, 1), (39.0, 4.0)),
    (72.1, (60.0, 0.167, 1.0, 1), (39.0, 4.0)),
    (94.4, (80.0, 0.05, 1.0, 1), (39.0, 4.0)),
    (103.2, (80.0, 0.167, 2.0, 1), (39.0, 4.0)),
    (117.4, (60.0, 0.05, 0.3, 2), (39.0, 4.0)),
    (134.7, (80.0, 0.167, 0.541, 2), (39.0, 4.0)),
    (145.0, (80.0, 0.167, 1.0, 2), (39.0, 4.0)),
    (162.5, (80.0, 0.05, 2.0, 2), (39.0, 3.0)),
    (182.2, (80.0, 0.167, 1.0, 3), (39.0, 2.0)),
];

/// The ways to turn to `target` (deg from the plan's start): the turn
/// controller as it is; and braked programs ([`BRAKED_TURNS`], the one
/// nearest the angle and the one below it), each closed by sized beats
/// from the settled fish onto the heading asked.
fn turn_programs(direction: TurnDirection, target: f64) -> Vec<(Vec<PlanStep>, String)> {
    let angle = target.abs();
    let mut programs = vec![(
        vec![turn_step(direction, target, false)],
        "as asked".to_string(),
    )];
    // The nearest braked program, and the next smaller one (the closing
    // beats then turn the rest, travelling a little further).
    let nearest = BRAKED_TURNS
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 .0 - angle).abs().total_cmp(&(b.1 .0 - angle).abs()))
        .map_or(0, |(i, _)| i);
    for i in [nearest, nearest.saturating_sub(1)] {
        let turned = BRAKED_TURNS[i].0;
        if i == nearest && programs.len() > 1 || i != nearest && turned > angle + 5.0 {
            continue; // tried, or a bigger turn than asked
        }
        let (_, (_, _, _, cycles), (hold_deg, hold_s)) = BRAKED_TURNS[i];
        programs.push((
            braked_program(direction, i, target),
            format!(
                "braked: {cycles} beat cycles, then the tail held bent {hold_deg:.0} deg for \
                 {hold_s:.0} s (about {turned:.0} deg at rest), then sized beats onto the heading"
            ),
        ));
    }
    programs
}

/// [`BRAKED_TURNS`]`[i]` turning `direction`, closed onto `heading_deg`.
fn braked_program(direction: TurnDirection, i: usize, heading_deg: f64) -> Vec<PlanStep> {
    let mut steps = braked_gaits(direction, i);
    steps.push(turn_step(direction, heading_deg, true));
    steps
}

/// [`BRAKED_TURNS`]`[i]` turning `direction`, open loop: its beat cycles
/// and its hold.
pub(crate) fn braked_gaits(direction: TurnDirection, i: usize) -> Vec<PlanStep> {
    let sign = direction.sign();
    let (_, (beat_angle_deg, beat_s, restore_s, cycles), (hold_deg, hold_s)) = BRAKED_TURNS[i];
    let mut steps = Vec::new();
    if cycles > 0 {
        steps.push(PlanStep::Gait {
            gait: shoal_twin::Gait::Turn {
                direction,
                beat_angle_deg,
                beat_s,
                restore_s,
            },
            duration_s: f64::from(cycles) * (beat_s + restore_s),
        });
    }
    steps.push(PlanStep::Gait {
        gait: shoal_twin::Gait::Servo {
            servo_deg: sign * hold_deg,
        },
        duration_s: hold_s,
    });
    steps
}

/// A goto to `goal`, aimed so that the fish comes to rest there.
fn plan_goto(
    start: &FlightStart,
    goal: (f64, f64),
    tank: &Tank,
    setup: &FlightSetup,
    library: Option<&Library>,
    traffic: Traffic,
) -> (Option<Planned>, u32) {
    let miss = |f: &Flight| {
        let e = f.end_point();
        (e.x_m - goal.0).hypot(e.y_m - goal.1) / GOTO_MET_M
    };
    // Aim points are kept this far inside the margin, where the goto
    // controller's own checks let it go.
    let inset = tank.margin_m + 0.01;
    let clamp = |(x, y): (f64, f64)| {
        (
            x.clamp(inset, tank.length_m - inset),
            y.clamp(inset, tank.width_m - inset),
        )
    };
    let mut search = Search::new(start, tank, setup, traffic);
    let s = start.twin.state();
    // The way in: from the fish to the point.
    let (ux, uy) = {
        let (dx, dy) = (goal.0 - s.x_m, goal.1 - s.y_m);
        let d = dx.hypot(dy).max(1e-9);
        (dx / d, dy / d)
    };
    let mut aim = goal;
    for shot in 0..SHOTS {
        if search.done() {
            break;
        }
        let steps = vec![
            PlanStep::Mission {
                mission: MissionRequest::Goto {
                    x_m: aim.0,
                    y_m: aim.1,
                },
            },
            glide(setup),
        ];
        let why = if shot == 0 {
            "as asked, then a glide to rest".to_string()
        } else {
            let short = (aim.0 - goal.0).hypot(aim.1 - goal.1);
            format!(
                "aimed at ({:.2}, {:.2}) m, {short:.2} m off the point, so that its glide ends there",
                aim.0, aim.1
            )
        };
        let flight = search.try_candidate(Candidate { steps, why }, &miss);
        let rest = flight.end_point();
        let (ex, ey) = (rest.x_m - goal.0, rest.y_m - goal.1);
        // The first shots correct along the way in only (the glide's
        // length); later ones the whole miss, damped: aiming sideways
        // changes how the fish arrives, and so where it glides.
        aim = if shot < 2 {
            let along = ex * ux + ey * uy;
            clamp((aim.0 - along * ux, aim.1 - along * uy))
        } else {
            clamp((aim.0 - 0.7 * ex, aim.1 - 0.7 * ey))
        };
    }
    // The goto controller's last strokes steer, and where its glide goes
    // depends on the stroke it stopped in: near its point it can rest
    // 0.2 m to the side whatever it is aimed at. Straight in instead: face
    // the point, swim at it gently, stop where the glide ends on it (its
    // length shot for along the way in).
    let bearing = (goal.1 - s.y_m).atan2(goal.0 - s.x_m).to_degrees();
    let (_, heading0) = speed_and_heading(start);
    let face = crate::control::wrap_deg(bearing - heading0);
    let distance = (goal.0 - s.x_m).hypot(goal.1 - s.y_m);
    let mut swim_m = (distance - STRAIGHT_GLIDE_M).max(0.05);
    for _ in 0..3 {
        if search.done() {
            break;
        }
        let mut steps = Vec::new();
        if face.abs() > crate::control::ControlParams::default().turn_tolerance_deg {
            let direction = if face > 0.0 {
                TurnDirection::Left
            } else {
                TurnDirection::Right
            };
            steps.push(turn_step(direction, face, false));
            steps.push(PlanStep::Glide {
                below_m_s: GLIDE_FIRST_BELOW_M_S,
                max_s: 10.0,
            });
        }
        steps.push(PlanStep::Mission {
            mission: MissionRequest::Swim {
                frequency_hz: STRAIGHT_FREQUENCY_HZ,
                amplitude_deg: STRAIGHT_AMPLITUDE_DEG,
                bias_deg: 0.0,
                duration_s: None,
                distance_m: Some(swim_m),
            },
        });
        steps.push(glide(setup));
        let why =
            format!("straight in: faces the point, swims {swim_m:.2} m at it and glides the rest");
        let flight = search.try_candidate(Candidate { steps, why }, &miss);
        let rest = flight.end_point();
        // Along the line from where the swim starts: short or long.
        let along = (rest.x_m - goal.0) * ux + (rest.y_m - goal.1) * uy;
        swim_m = (swim_m - along).max(0.05);
        if along.abs() < 0.01 {
            break;
        }
    }
    if let Some(library) = library {
        let point = lattice::Goal::Point {
            x_m: goal.0,
            y_m: goal.1,
            within_m: LATTICE_GOTO_WITHIN_M,
        };
        search.lattice(library, point, miss);
    }
    search.finish()
}

/// A plan as the contract carries it: its path every 0.2 s to the
/// millimetre (a mission's plan is published with every change of state).
fn as_plan(steps: Vec<PlanStep>, flight: &Flight, candidates: u32, why: String) -> Plan {
    let mm = |v: f64| (v * 1e3).round() / 1e3;
    let point = |p: &PathPoint| PathPoint {
        t_s: (p.t_s * 1e3).round() / 1e3,
        x_m: mm(p.x_m),
        y_m: mm(p.y_m),
        mean_heading_deg: (p.mean_heading_deg * 10.0).round() / 10.0,
        speed_m_s: mm(p.speed_m_s),
    };
    let mut path: Vec<PathPoint> = flight.path.iter().step_by(2).map(point).collect();
    let end = point(&flight.end_point());
    if path.last() != Some(&end) {
        path.push(end);
    }
    Plan {
        steps,
        path,
        end,
        steps_end_s: flight.end_s.unwrap_or(end.t_s),
        candidates,
        why,
    }
}

#[cfg(test)]
mod tests;
