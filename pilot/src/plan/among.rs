//! Planning among other fish: [`plan_among`] runs the search of
//! [`super::plan_mission`] keeping clear of the others' reservations
//! ([`super::traffic`]), then waits, cuts a swim short, or refuses with
//! advice that keeps clear of them (docs/planner.md, "Sharing the tank").

use shoal_proto::messages::{FenceVerdict, MissionRequest, Plan, PlanStep, Reservation};
use shoal_proto::Tank;

use super::traffic::{self, Traffic};
use super::{as_plan, plan_alone_or_around, Library};
use crate::fence;
use crate::predict::{fly_plan, Flight, FlightSetup, FlightStart};

/// [`plan_mission`] among other fish: every plan keeps clear of `avoid`
/// (see [`traffic`]), waiting first if it must, or the ask is refused.
pub fn plan_among(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
    library: Option<&Library>,
    avoid: &[Reservation],
) -> (FenceVerdict, Flight, Option<Plan>) {
    // A drive is the operator steering by sight, renewed every few tenths
    // of a second: its held-stick prediction is not where the fish will go,
    // so it is judged by the walls alone (the others keep clear of it).
    let avoid = if matches!(request, MissionRequest::Drive { .. }) {
        &[]
    } else {
        avoid
    };
    let mut traffic = Traffic::new(avoid, &start.twin);
    // A fish at a wall (its head inside the margin) must be let away from
    // it: its way back counts meetings only in the next few seconds (the
    // others' later plans keep clear of its new reservation).
    let at_wall = setup
        .walls
        .is_some_and(|w| w.head_clearance(&start.twin).0 < tank.margin_m + AT_WALL_M);
    if at_wall {
        traffic = traffic.within(WAY_BACK_SPAN_S);
    }
    let (verdict, flight, plan) =
        plan_alone_or_around(start, request, tank, setup, library, traffic);
    let Some(plan) = plan else {
        return (verdict, flight, None);
    };
    match traffic.first_meeting(&flight.path, 0.0) {
        None => (verdict, flight, Some(plan)),
        Some(meeting) => {
            let waited = wait_for_traffic(start, tank, setup, traffic, (verdict, plan), meeting);
            let answer = match (&waited.0, request) {
                (FenceVerdict::Refused { .. }, MissionRequest::Swim { .. }) => {
                    swim_short_of_traffic(start, request, tank, setup, traffic, meeting)
                        .unwrap_or(waited)
                }
                _ => waited,
            };
            match answer {
                (
                    FenceVerdict::Refused {
                        reason,
                        advice: None,
                        ..
                    },
                    flight,
                    None,
                ) => {
                    let (advice, instead) =
                        match traffic_advice(start, request, tank, setup, traffic) {
                            Some((words, mission)) => (Some(words), Some(mission)),
                            None => (None, None),
                        };
                    let verdict = FenceVerdict::Refused {
                        reason,
                        advice,
                        instead,
                        instead_after_s: None,
                    };
                    (verdict, flight, None)
                }
                other => other,
            }
        }
    }
}

/// A head this much beyond the margin (or less) is at a wall.
const AT_WALL_M: f64 = 0.02;

/// How far ahead a fish at a wall has its way back checked against the
/// others (s).
pub const WAY_BACK_SPAN_S: f64 = 4.0;

/// Waits tried, in turn, before a plan that would meet another fish: the
/// fish held still (tail straight) that long first.
const WAITS_S: [f64; 5] = [1.0, 2.0, 4.0, 8.0, MAX_WAIT_S];

/// The longest wait a plan starts with.
pub const MAX_WAIT_S: f64 = 16.0;

/// `plan` (accepted with `verdict`) would meet another fish (`meeting`):
/// the same plan after the shortest wait that clears every reservation and
/// still fits the tank, or a refusal naming the meeting.
fn wait_for_traffic(
    start: &FlightStart,
    tank: &Tank,
    setup: &FlightSetup,
    traffic: Traffic,
    (verdict, plan): (FenceVerdict, Plan),
    meeting: traffic::Meeting,
) -> (FenceVerdict, Flight, Option<Plan>) {
    let mut flown = plan.candidates;
    let mut last = None;
    for wait_s in WAITS_S {
        let hold = PlanStep::Gait {
            gait: shoal_proto::Gait::Stop,
            duration_s: wait_s,
        };
        let steps = [vec![hold], plan.steps.clone()].concat();
        let flight = fly_plan(start, &steps, setup, |_, _| {});
        flown += 1;
        let fits = fence::breach_of(&flight, false, tank.margin_m).is_none()
            && flight.contact_s == 0.0
            && matches!(flight.end, crate::Step::Done(_));
        if fits && traffic.first_meeting(&flight.path, 0.0).is_none() {
            let why = format!(
                "waits {wait_s:.0} s for fish {} to pass, then {}",
                meeting.fish, plan.why
            );
            let waited = as_plan(steps, &flight, flown, why);
            // A swim cut short stays cut short (its note goes with it).
            return (verdict, flight, Some(waited));
        }
        last = Some(flight);
    }
    let flight = last.expect("WAITS_S is not empty");
    let verdict = FenceVerdict::Refused {
        reason: format!(
            "{meeting}, and waiting up to {MAX_WAIT_S:.0} s does not clear its way ({flown} plans were tried)"
        ),
        advice: None,
        instead: None,
        instead_after_s: None,
    };
    (verdict, flight, None)
}

/// A mission that fits from here and keeps clear of the other fish, for a
/// refusal because of one: each of these flown as its controller flies it,
/// the first that fits the tank, finishes and meets nobody: the turn the
/// other way; a goto to the middle of the tank, or of either half; a goto
/// to the point of the tank's grid (quarters) furthest from every other
/// fish.
fn traffic_advice(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
    traffic: Traffic,
) -> Option<(String, MissionRequest)> {
    let mut candidates: Vec<(String, MissionRequest)> = Vec::new();
    if let MissionRequest::Turn {
        direction,
        angle_deg,
    } = request
    {
        let other = direction.opposite();
        candidates.push((
            format!(
                "the {angle_deg:.0} deg turn the other way ({})",
                other.word()
            ),
            MissionRequest::Turn {
                direction: other,
                angle_deg,
            },
        ));
    }
    let (l, w) = (tank.length_m, tank.width_m);
    let mut points = vec![(0.5 * l, 0.5 * w), (0.25 * l, 0.5 * w), (0.75 * l, 0.5 * w)];
    // The grid point furthest from the other fish (where they rest).
    let furthest = [0.25, 0.5, 0.75]
        .iter()
        .flat_map(|fx| [0.25, 0.5, 0.75].map(|fy| (fx * l, fy * w)))
        .max_by(|a, b| {
            let room = |p: &(f64, f64)| {
                traffic
                    .avoid
                    .iter()
                    .filter_map(|r| r.path.last())
                    .map(|q| (q.x_m - p.0).hypot(q.y_m - p.1))
                    .fold(f64::INFINITY, f64::min)
            };
            room(a).total_cmp(&room(b))
        });
    points.extend(furthest);
    for (x_m, y_m) in points {
        candidates.push((
            format!("a goto to ({x_m:.2}, {y_m:.2}) m"),
            MissionRequest::Goto { x_m, y_m },
        ));
    }
    candidates.into_iter().find_map(|(words, mission)| {
        if mission == request {
            return None;
        }
        let flight = fly_plan(start, &[PlanStep::Mission { mission }], setup, |_, _| {});
        let fits = fence::breach_of(&flight, false, tank.margin_m).is_none()
            && flight.contact_s == 0.0
            && matches!(flight.end, crate::Step::Done(_));
        (fits && traffic.first_meeting(&flight.path, 0.0).is_none()).then(|| {
            (
                format!("{words} fits, clear of the walls and the other fish"),
                mission,
            )
        })
    })
}

/// Shorter swims tried when no wait clears the way: these fractions of the
/// duration asked.
const SHORTER_SWIMS: [f64; 4] = [0.75, 0.5, 0.25, 0.1];

/// A swim `request` that would meet another fish (`meeting`) however long
/// it waits, cut short so that its coast stops short of the fish, as the
/// fence cuts one short of a wall; None if no shorter one is clear either.
fn swim_short_of_traffic(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
    traffic: Traffic,
    meeting: traffic::Meeting,
) -> Option<(FenceVerdict, Flight, Option<Plan>)> {
    let MissionRequest::Swim {
        frequency_hz,
        amplitude_deg,
        bias_deg,
        duration_s: Some(asked_s),
        distance_m,
    } = request
    else {
        return None;
    };
    for (n, fraction) in SHORTER_SWIMS.iter().enumerate() {
        let duration_s = ((asked_s * fraction) * 10.0).round() / 10.0;
        if duration_s <= 0.0 {
            break;
        }
        let mission = MissionRequest::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg,
            duration_s: Some(duration_s),
            distance_m,
        };
        let steps = vec![PlanStep::Mission { mission }];
        let flight = fly_plan(start, &steps, setup, |_, _| {});
        let fits =
            fence::breach_of(&flight, false, tank.margin_m).is_none() && flight.contact_s == 0.0;
        if fits && traffic.first_meeting(&flight.path, 0.0).is_none() {
            let reason = format!(
                "cut short to {duration_s:.1} s of the {asked_s:.1} s asked: longer, {meeting}"
            );
            let plan = as_plan(steps, &flight, n as u32 + 1, reason.clone());
            return Some((
                FenceVerdict::CutShort { duration_s, reason },
                flight,
                Some(plan),
            ));
        }
    }
    None
}
