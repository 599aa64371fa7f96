//! The fence: which missions a fish may run where it is, judged on its
//! predicted flight ([`crate::predict`]), coast included.
//!
//! # The policy
//! - **The margin.** No mission may bring any part of the fish's rigid head
//!   (nose to O', with its width) closer than the tank's margin to a wall
//!   (default 0.03 m), from the start of the mission until the fish has coasted
//!   to rest. The tail is not judged: its beat sweeps centimetres sideways every
//!   stroke, and the walls are soft on it (the model holds it off the glass).
//! - **From inside the margin**, the head may not get closer to a wall than it
//!   already is: any move away from the wall is allowed.
//! - **Never a dead end.** A fish near a wall cannot turn without travelling
//!   forward (a turn cycle travels ~0.3 m), so from there no turn fits the rules
//!   above. From closer than [`RECOVERY_BELOW_M`] to a wall, a mission that
//!   takes the head at least [`RECOVERY_GAIN_M`] further from every wall than
//!   it started and leaves it at rest no closer than it started (or than the
//!   margin) is allowed even if the twin predicts it brushes a wall on the way:
//!   it is the way back. Only turns and gotos count (a swim at a wall slides
//!   along it and may end further off, but it was a swim into the wall). A
//!   goto to the middle is such a mission.
//! - **Turns and gotos must finish.** One the twin predicts its controller
//!   gives up on (a turn along a wall, whose contact swings the heading) or
//!   is still at when the flight's time runs out (a goto circling a point
//!   inside its turning circle) is refused, not accepted to fail later.
//! - **Swims that do not fit are cut short**: the swim runs as long as its
//!   coast still ends inside the margin, then stops, and the mission succeeds
//!   with the reason. An open-ended swim is flown up to the horizon, so it is
//!   always cut where its coast would reach the margin.
//! - **Turns and gotos that do not fit are refused**, with advice: of the
//!   other turn direction, a goto to the middle of the tank or of either
//!   half, and a turn that faces the middle, the one that fits and that the
//!   twin predicts touches the walls least (most advice is a way back, and a
//!   way back may brush); with none of them fitting, for a fish whose tail
//!   is beating, a stop. For a coasting fish that nothing fits now, the
//!   asked mission or one of those candidates that fits once it has coasted
//!   on (flown from where the twin predicts it then, the soonest of 1-30 s),
//!   with the wait (`instead_after_s`). With none, the refusal says why:
//!   where the coasting fish will come to rest, to ask again from there.
//!
//! # Known limitations
//! - Braking (a held bend or counter-beats to shorten the coast) is not used:
//!   a swim is cut at the last moment its unbraked coast fits.
//! - A fish at rest cannot turn away from a wall it faces without moving
//!   towards it: of 216 beat programs, none turns it 90 deg with less than
//!   ~0.22 m of forward reach (`--example turn_away_reach`), and the ways back
//!   the advice tries need ~0.3 m ([`ROOM_AHEAD_M`], `--example wall_room`).
//!   Closer, a way back brushes the wall, and the fence allows it.

use shoal_proto::messages::{FenceVerdict, FlightEvent, MissionRequest};
use shoal_proto::Tank;
use shoal_twin::TurnDirection;

use crate::control::Step;
use crate::predict::{fly, fly_gaits, Flight, FlightSetup, FlightStart};

/// The model is not the fish: the head may come this much closer than the
/// rules say before a flight breaks them (the twin's position error is a few
/// millimetres over a mission).
pub const TOLERANCE_M: f64 = 0.005;

/// A mission from closer than `RECOVERY_BELOW_M` to a wall that takes the
/// head this much further from every wall than it started, and leaves it no
/// closer than it started, is a way back, and is allowed to brush a wall.
/// `RECOVERY_BELOW_M` is the room a turn needs ahead (a turn cycle travels
/// ~0.3 m): with 0.15 m, a fish at rest 0.2-0.35 m from the wall it faces
/// had no mission at all (26 of 100 poses of `fence_survey` at rest).
pub const RECOVERY_GAIN_M: f64 = 0.05;
pub const RECOVERY_BELOW_M: f64 = 0.35;

/// Cut-short swims are searched to this resolution.
const CUT_RESOLUTION_S: f64 = 0.1;

/// Shorter than this, a cut-short swim is not worth starting (one stroke).
const CUT_MIN_S: f64 = 0.5;

/// A fish needs this much room between its body and a wall it faces to turn
/// back without touching it: from rest closer than this to the wall ahead,
/// every way back the advice tries brushes it (a turn travels), for 0.1-0.2 s;
/// from 0.30-0.35 m, square or at 45 deg to the wall, one touches nothing
/// (`cargo run --release -p shoal-pilot --example wall_room`). Measured,
/// not judged: the fence rules that used it made things worse
/// (docs/experiments: fence-room-ahead, advice-room-at-rest).
pub const ROOM_AHEAD_M: f64 = 0.3;
/// A fish faces a wall when it heads within this of square to it.
pub const FACING_WITHIN_DEG: f64 = 60.0;

/// How far short of [`ROOM_AHEAD_M`] a flight leaves the fish at rest of the
/// walls it faces (0: room enough, or open water).
pub fn room_short_at_rest_m(flight: &Flight) -> f64 {
    let heading = flight.end_point().mean_heading_deg;
    let (sin, cos) = heading.to_radians().sin_cos();
    // The heading's component towards each wall, in the gaps' order.
    let towards = [-cos, cos, -sin, sin];
    let facing = FACING_WITHIN_DEG.to_radians().cos();
    (0..4)
        .filter(|&k| towards[k] > facing)
        .map(|k| (ROOM_AHEAD_M - flight.end_gaps_m[k]).max(0.0))
        .fold(0.0, f64::max)
}

/// Where a flight of `request` first breaks the fence, if it does.
pub fn breach(flight: &Flight, request: &MissionRequest, margin_m: f64) -> Option<FlightEvent> {
    // The way back is a turn or a goto: a swim at a wall it touches slides
    // along it and may end further off, but it was a swim into the wall.
    // A drive is steered by the operator, a lease at a time: one that takes
    // the fish off a wall is a way back too.
    let may_recover = matches!(
        request,
        MissionRequest::Turn { .. } | MissionRequest::Goto { .. } | MissionRequest::Drive { .. }
    );
    breach_of(flight, may_recover, margin_m)
}

/// [`breach`], with whether the flight may count as a way back.
pub(crate) fn breach_of(flight: &Flight, may_recover: bool, margin_m: f64) -> Option<FlightEvent> {
    let c0 = flight.start_clearance_m;
    let floor = margin_m.min(c0) - TOLERANCE_M;
    let end = flight.clearance.last().map_or(c0, |&(_, c)| c);
    let furthest = flight.clearance.iter().fold(c0, |m, &(_, c)| m.max(c));
    if may_recover && c0 < RECOVERY_BELOW_M && furthest >= c0 + RECOVERY_GAIN_M && end >= floor {
        return None;
    }
    let &(t, _) = flight.clearance.iter().find(|(_, c)| *c < floor)?;
    let at = flight.point_at(t).map_or((0.0, 0.0), |p| (p.x_m, p.y_m));
    Some(FlightEvent {
        t_s: t,
        x_m: at.0,
        y_m: at.1,
    })
}

/// Judge a program of gaits (open loop, then the coast) from `start`: it
/// fits or it is refused (a program is what it is: no cut or advice; a
/// program is never a way back).
pub fn judge_gaits(
    start: &FlightStart,
    gaits: &[(shoal_twin::Gait, f64)],
    tank: &Tank,
    setup: &FlightSetup,
) -> (FenceVerdict, Flight) {
    let flight = fly_gaits(start, gaits, setup, |_, _| {});
    match breach_of(&flight, false, tank.margin_m) {
        None => (FenceVerdict::Fits, flight),
        Some(e) => (
            FenceVerdict::Refused {
                reason: format!(
                    "the twin predicts its head would come within {:.2} m of a wall at ({:.2}, {:.2}) m, {:.1} s from now",
                    tank.margin_m, e.x_m, e.y_m, e.t_s
                ),
                advice: None,
                instead: None,
                instead_after_s: None,
            },
            flight,
        ),
    }
}

/// Judge `request` from `start` in `tank` (its walls are `setup.walls`'s):
/// the verdict and the flight of what would run (the cut-short swim, if cut).
pub fn judge(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
) -> (FenceVerdict, Flight) {
    let flight = fly(start, request, setup, |_, _| {});
    if matches!(request, MissionRequest::Stop) {
        // A stop is always allowed: it is what the fence itself would do.
        return (FenceVerdict::Fits, flight);
    }
    let Some(hit) = breach(&flight, &request, tank.margin_m) else {
        // Inside the walls, but a turn or goto must also be predicted to
        // finish: accepted, one that does not would fail on its timeout.
        if let Some(reason) = unfinished(&flight, &request, setup) {
            let advice = advise(start, request, tank, setup);
            return (refused(reason, advice), flight);
        }
        return (FenceVerdict::Fits, flight);
    };
    let near = |e: &FlightEvent| {
        format!(
            "the twin predicts its head would come within {:.2} m of a wall at ({:.2}, {:.2}) m, \
             {:.1} s from now",
            tank.margin_m, e.x_m, e.y_m, e.t_s
        )
    };
    match request {
        MissionRequest::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg,
            duration_s,
            distance_m,
        } => {
            let asked = duration_s.unwrap_or(setup.max_s).min(setup.max_s);
            let swim = |d: f64| MissionRequest::Swim {
                frequency_hz,
                amplitude_deg,
                bias_deg,
                duration_s: Some(d),
                distance_m,
            };
            // The longest duration that fits: the breach comes at or after the
            // swim's end, so search below min(asked, breach time).
            let mut lo = 0.0;
            let mut hi = asked.min(hit.t_s);
            let mut best: Option<(f64, Flight)> = None;
            while hi - lo > CUT_RESOLUTION_S {
                let mid = 0.5 * (lo + hi);
                let f = fly(start, swim(mid), setup, |_, _| {});
                if breach(&f, &request, tank.margin_m).is_none() {
                    lo = mid;
                    best = Some((mid, f));
                } else {
                    hi = mid;
                }
            }
            match best {
                Some((d, f)) if d >= CUT_MIN_S => {
                    let d = (d / CUT_RESOLUTION_S).floor() * CUT_RESOLUTION_S;
                    let asked = match duration_s {
                        Some(a) => format!("of the {a:.1} s asked"),
                        None => "(asked: until stopped)".to_string(),
                    };
                    (
                        FenceVerdict::CutShort {
                            duration_s: d,
                            reason: format!(
                                "cut short to {d:.1} s {asked}: longer, {}",
                                near(&hit)
                            ),
                        },
                        f,
                    )
                }
                _ => {
                    let advice = advise(start, request, tank, setup);
                    (
                        refused(
                            format!("a swim this way does not fit: {}", near(&hit)),
                            advice,
                        ),
                        flight,
                    )
                }
            }
        }
        MissionRequest::Turn { .. } | MissionRequest::Goto { .. } => {
            let advice = advise(start, request, tank, setup);
            (refused(near(&hit), advice), flight)
        }
        MissionRequest::Stop => (FenceVerdict::Fits, flight),
        // Judged as the last drive of its run would be (its lease, then the
        // coast): refused, the running drive's lease runs out and the fish
        // stops, unless the operator steers away.
        MissionRequest::Drive { .. } => {
            let advice = advise(start, request, tank, setup);
            (
                refused(
                    format!(
                        "driving on this way does not fit: {}; steer away or let go",
                        near(&hit)
                    ),
                    advice,
                ),
                flight,
            )
        }
    }
}

/// Why a turn or goto flown ahead does not finish, if it does not: its
/// controller gives up, or is still at it when the flight's time runs out
/// (a goto circling a point it cannot line up on).
fn unfinished(flight: &Flight, request: &MissionRequest, setup: &FlightSetup) -> Option<String> {
    if !matches!(
        request,
        MissionRequest::Turn { .. } | MissionRequest::Goto { .. }
    ) {
        return None;
    }
    match (&flight.end, request) {
        (Step::Fail(why), _) => Some(format!("the twin predicts it would not finish: {why}")),
        (Step::Done(_), _) => None,
        (Step::Run(_), MissionRequest::Goto { x_m, y_m }) => {
            let closest = flight
                .path
                .iter()
                .map(|p| (p.x_m - x_m).hypot(p.y_m - y_m))
                .fold(f64::INFINITY, f64::min);
            Some(format!(
                "the twin predicts it would not reach ({x_m:.2}, {y_m:.2}) m within {:.0} s \
                 (it comes within {closest:.2} m of it, circling)",
                setup.max_s
            ))
        }
        (Step::Run(_), _) => Some(format!(
            "the twin predicts it would not finish within {:.0} s",
            setup.max_s
        )),
    }
}

/// What a refusal tells the operator to do instead.
#[derive(Debug, Clone, PartialEq)]
struct Advice {
    /// What fits, or why nothing does.
    words: String,
    /// The mission that fits, to submit as it is...
    instead: Option<MissionRequest>,
    /// ... this many seconds from now (None: at once).
    after_s: Option<f64>,
}

fn refused(reason: String, advice: Advice) -> FenceVerdict {
    FenceVerdict::Refused {
        reason,
        advice: Some(advice.words),
        instead: advice.instead,
        instead_after_s: advice.after_s,
    }
}

/// How long the fence looks ahead along a coast for a mission that fits
/// once the fish has coasted on (s from now): nothing fits while a fish
/// glides towards a wall, and the way back does once it is near enough for
/// the recovery rule. Each wait costs a flight per candidate (~20 ms).
const WAITS_S: [f64; 8] = [1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0];

/// What to tell the operator of a refusal: a mission that fits instead
/// ([`advice`]); with none, for a coasting fish, the asked mission or one of
/// the advice's that fits once it has coasted on (the soonest of
/// [`WAITS_S`]), to submit then; with none at all, why not.
fn advise(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
) -> Advice {
    if let Some((words, instead)) = advice(start, request, tank, setup) {
        return Advice {
            words,
            instead: Some(instead),
            after_s: None,
        };
    }
    let s = start.twin.state();
    let speed = s.surge_m_s.hypot(s.sway_m_s);
    if speed <= 2.0 * setup.rest_speed_m_s {
        return Advice {
            words: "no turn or goto was found that fits from here: a turn travels ~0.3 m while \
                    it turns, and the goto to the middle turns first"
                .to_string(),
            instead: None,
            after_s: None,
        };
    }
    let rest = fly(start, MissionRequest::Stop, setup, |_, _| {}).end_point();
    let mut later = start.clone();
    let mut waited_s = 0.0;
    for wait_s in WAITS_S.into_iter().take_while(|w| *w < rest.t_s) {
        later = later.later(wait_s - waited_s, setup);
        waited_s = wait_s;
        let asked = fits(&later, request, tank, setup)
            .then(|| ("the mission asked fits".to_string(), request));
        if let Some((what, instead)) = asked.or_else(|| advice(&later, request, tank, setup)) {
            let s = later.twin.state();
            return Advice {
                words: format!(
                    "nothing fits while it coasts at {speed:.2} m/s; in {wait_s:.0} s (the twin \
                     predicts it at ({:.2}, {:.2}) m, at {:.2} m/s) {what}: ask it then",
                    s.x_m, s.y_m, s.speed_m_s
                ),
                instead: Some(instead),
                after_s: Some(wait_s),
            };
        }
    }
    Advice {
        words: format!(
            "nothing fits while it coasts at {speed:.2} m/s: the twin predicts it comes to \
             rest at ({:.2}, {:.2}) m in {:.0} s; ask again then",
            rest.x_m, rest.y_m, rest.t_s
        ),
        instead: None,
        after_s: None,
    }
}

/// Whether `request` flown from `start` fits as it is.
fn fits(start: &FlightStart, request: MissionRequest, tank: &Tank, setup: &FlightSetup) -> bool {
    flight_fits(
        &fly(start, request, setup, |_, _| {}),
        &request,
        tank,
        setup,
    )
}

/// Whether a flight of `request` fits as it is: inside the fence and, for a
/// turn or goto, finished.
fn flight_fits(f: &Flight, request: &MissionRequest, tank: &Tank, setup: &FlightSetup) -> bool {
    breach(f, request, tank.margin_m).is_none() && unfinished(f, request, setup).is_none()
}

/// A mission that fits from here, in words and as a request, if one is
/// found: of these candidates, each flown, the one that fits (and finishes)
/// and that the twin predicts touches a wall for the least time, the first
/// of them on a tie:
/// 1. for a turn, the same turn the other way (or the rest of the circle);
/// 2. a goto to the middle of the tank;
/// 3. a goto to the middle of either half: from near an end wall the
///    nearer one is a shorter way back, and turns off the wall in less room;
/// 4. a turn that faces the middle: a goto turns on the spot only with room
///    ahead, so a fish at rest facing away from a nearby middle (and a wall)
///    is refused the goto, and lined up it fits.
///
/// With none of them fitting, for a fish whose tail is beating, a stop:
/// nothing else fits while it swims on, and a stop always does (it coasts,
/// then the operator asks again from where it slowed).
///
/// Most advice is a way back from near a wall, which the fence lets brush
/// it: taking the first candidate that fits (as before 2026-12-23), 1,369 of
/// 1,660 advised missions of `fence_survey` touched a wall, for 385 s in
/// all; the least-touching of these, 972 of 1,774 for 85 s (and 24 refusals
/// without advice instead of 138). It costs a flight per candidate, 2-5 ms
/// each in a release build (`judge_refused_with_advice`: 18 ms in all).
fn advice(
    start: &FlightStart,
    request: MissionRequest,
    tank: &Tank,
    setup: &FlightSetup,
) -> Option<(String, MissionRequest)> {
    let mut candidates: Vec<(String, MissionRequest)> = Vec::with_capacity(6);
    if let MissionRequest::Turn {
        direction,
        angle_deg,
    } = request
    {
        let other = direction.opposite();
        for a in [angle_deg, 360.0 - angle_deg] {
            if a > 0.0 && a <= 360.0 {
                let turn = MissionRequest::Turn {
                    direction: other,
                    angle_deg: a,
                };
                let words = format!("a {} turn of {a:.0} deg fits", direction_word(other));
                candidates.push((words, turn));
            }
        }
    }
    let (x_m, y_m) = (0.5 * tank.length_m, 0.5 * tank.width_m);
    candidates.push((
        format!("a goto to the middle of the tank ({x_m:.2}, {y_m:.2}) m fits"),
        MissionRequest::Goto { x_m, y_m },
    ));
    for gx in [0.25 * tank.length_m, 0.75 * tank.length_m] {
        candidates.push((
            format!("a goto to ({gx:.2}, {y_m:.2}) m, the middle of that half, fits"),
            MissionRequest::Goto { x_m: gx, y_m },
        ));
    }
    if let Some((direction, angle_deg)) = turn_to_face(start, (x_m, y_m)) {
        candidates.push((
            format!(
                "a {} turn of {angle_deg:.0} deg fits: it faces the middle of the tank, \
                 for a goto there next",
                direction_word(direction)
            ),
            MissionRequest::Turn {
                direction,
                angle_deg,
            },
        ));
    }
    let mut best: Option<(f64, String, MissionRequest)> = None;
    for (words, r) in candidates {
        if r == request {
            continue;
        }
        let f = fly(start, r, setup, |_, _| {});
        if flight_fits(&f, &r, tank, setup)
            && best.as_ref().is_none_or(|b| f.contact_s < b.0 - 1e-9)
        {
            best = Some((f.contact_s, words, r));
        }
    }
    if let Some((contact_s, words, r)) = best {
        let words = if contact_s > 0.0 {
            let how_long = if contact_s < 0.1 {
                "under 0.1 s".to_string()
            } else {
                format!("{contact_s:.1} s")
            };
            format!(
                "{words} (the twin predicts it brushes a wall for {how_long} on the way: \
                 nothing tried touches less)"
            )
        } else {
            format!("{words}, clear of the walls")
        };
        return Some((words, r));
    }
    if start.gait.gait() != shoal_twin::Gait::Stop && request != MissionRequest::Stop {
        return Some((
            "nothing else fits while it swims on: a stop fits (it coasts on; ask again once it \
             has slowed)"
                .to_string(),
            MissionRequest::Stop,
        ));
    }
    None
}

/// The turn (direction, degrees: at least 20; None if the fish already faces
/// it within that) that points the fish's mean heading at `point`.
fn turn_to_face(start: &FlightStart, point: (f64, f64)) -> Option<(TurnDirection, f64)> {
    let s = start.twin.state();
    let heading = start.mean_heading_deg.unwrap_or(s.heading_unwrapped_deg);
    let bearing = (point.1 - s.y_m).atan2(point.0 - s.x_m).to_degrees();
    let error = crate::control::wrap_deg(bearing - heading);
    let angle_deg = (error.abs() / 5.0).round() * 5.0;
    let direction = if error > 0.0 {
        TurnDirection::Left
    } else {
        TurnDirection::Right
    };
    (angle_deg >= 20.0).then_some((direction, angle_deg))
}

fn direction_word(direction: TurnDirection) -> &'static str {
    match direction {
        TurnDirection::Left => "left",
        TurnDirection::Right => "right",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Pose;
    use shoal_twin::FishParams;

    fn at(x_m: f64, y_m: f64, heading_deg: f64) -> FlightStart {
        FlightStart::at_rest(
            &FishParams::default(),
            Pose {
                x_m,
                y_m,
                heading_deg,
            },
        )
        .unwrap()
    }

    fn swim(duration_s: Option<f64>) -> MissionRequest {
        MissionRequest::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
            duration_s,
            distance_m: None,
        }
    }

    #[test]
    fn the_dashboards_default_swim_from_the_start_pose_is_cut_short_not_refused() {
        let tank = Tank::default();
        let (v, f) = judge(
            &at(0.3, 0.5, 0.0),
            swim(Some(10.0)),
            &tank,
            &FlightSetup::default(),
        );
        let FenceVerdict::CutShort { duration_s, reason } = &v else {
            panic!("{v:?}");
        };
        println!("{reason}");
        assert!((1.0..10.0).contains(duration_s), "{duration_s}");
        assert!(reason.contains("of the 10.0 s asked"), "{reason}");
        assert!(breach(&f, &swim(Some(10.0)), tank.margin_m).is_none());
        assert!(f.least_clearance_m >= tank.margin_m - TOLERANCE_M);
        // An open-ended swim is cut the same way.
        let (v, _) = judge(
            &at(0.3, 0.5, 0.0),
            swim(None),
            &tank,
            &FlightSetup::default(),
        );
        assert!(matches!(v, FenceVerdict::CutShort { .. }), "{v:?}");
    }

    /// The value of the dashboard's input `id` (web-ui/index.html).
    fn dashboard_default(id: &str) -> f64 {
        let page = include_str!("../../web-ui/index.html");
        let at = page.find(&format!("id=\"{id}\"")).expect(id);
        let tag = &page[at..at + page[at..].find('>').expect("a tag's end")];
        let v = tag
            .split("value=\"")
            .nth(1)
            .and_then(|v| v.split('"').next())
            .expect("a value");
        v.parse().expect("a number")
    }

    /// Issue 12.6: what the dashboard offers before the operator types
    /// anything runs from where `shoal up` puts its three fish (at rest at
    /// x = 0.3 m, y = W n / 4, facing +x: `shoal_sim::start_position`): the
    /// swim (cut short: the tank is 2 m long), the turn either way, the goto.
    /// A 90 deg turn and a goto to (1.5, 0.5) were the defaults and were
    /// refused from there: the turn travels ~1 m, the goto glides on into the
    /// far wall.
    #[test]
    fn the_dashboards_defaults_run_from_the_start_poses() {
        let tank = Tank::default();
        let setup = FlightSetup::default();
        let swim = MissionRequest::Swim {
            frequency_hz: dashboard_default("swim-frequency"),
            amplitude_deg: dashboard_default("swim-amplitude"),
            bias_deg: 0.0,
            duration_s: Some(dashboard_default("swim-duration")),
            distance_m: None,
        };
        let angle_deg = dashboard_default("turn-angle");
        let goto = MissionRequest::Goto {
            x_m: dashboard_default("goto-x"),
            y_m: dashboard_default("goto-y"),
        };
        for n in 1..=3 {
            let start = at(0.3, tank.width_m * f64::from(n) / 4.0, 0.0);
            let missions = [
                swim,
                MissionRequest::Turn {
                    direction: TurnDirection::Left,
                    angle_deg,
                },
                MissionRequest::Turn {
                    direction: TurnDirection::Right,
                    angle_deg,
                },
                goto,
            ];
            for m in missions {
                let (v, _) = judge(&start, m, &tank, &setup);
                assert!(
                    matches!(v, FenceVerdict::Fits | FenceVerdict::CutShort { .. }),
                    "fish {n}: {m:?}: {v:?}"
                );
            }
        }
    }

    /// How close a flight comes to the middle of the default tank.
    fn closest_to_middle(f: &Flight) -> f64 {
        f.path
            .iter()
            .map(|p| (p.x_m - 1.0).hypot(p.y_m - 0.5))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn a_fish_facing_a_wall_can_always_be_brought_back_to_the_middle() {
        let tank = Tank::default();
        let setup = FlightSetup::default();
        // Nose 1 cm off the end wall, and in two corners.
        for (x, y, h) in [(1.86, 0.5, 0.0), (1.85, 0.12, -45.0), (0.14, 0.88, 135.0)] {
            let start = at(x, y, h);
            let (v, f) = judge(
                &start,
                MissionRequest::Goto { x_m: 1.0, y_m: 0.5 },
                &tank,
                &setup,
            );
            assert_eq!(v, FenceVerdict::Fits, "from ({x}, {y}) heading {h}");
            // It gets there (and glides on: the twin's coast is long).
            let nearest = closest_to_middle(&f);
            assert!(
                nearest < 0.2,
                "from ({x}, {y}) it passes {nearest:.2} m off the middle"
            );
            // A swim straight on is refused, and the advice names a way back.
            let (v, _) = judge(&start, swim(Some(2.0)), &tank, &setup);
            let FenceVerdict::Refused { advice, .. } = &v else {
                panic!("from ({x}, {y}): {v:?}");
            };
            assert!(
                advice.as_deref().is_some_and(|a| a.contains("fits")),
                "{v:?}"
            );
        }
    }

    /// Advice is a way back, and a way back may brush the wall: of the
    /// candidates the fence tries, it gives the one the twin predicts
    /// touches least. At rest 0.3 m from the end wall it faces, a turn
    /// does not fit, the goto to the middle (the advice before) brushes the
    /// wall as it turns round, and the goto to the middle of that half
    /// does not touch at all.
    #[test]
    fn the_advice_is_the_way_back_that_touches_the_walls_least() {
        let tank = Tank::default();
        let setup = FlightSetup::default();
        let start = at(1.58, 0.5, 0.0);
        let turn = MissionRequest::Turn {
            direction: TurnDirection::Left,
            angle_deg: 90.0,
        };
        let (v, _) = judge(&start, turn, &tank, &setup);
        let FenceVerdict::Refused {
            advice: Some(words),
            instead: Some(instead),
            ..
        } = &v
        else {
            panic!("{v:?}");
        };
        println!("{words}");
        let advised = fly(&start, *instead, &setup, |_, _| {});
        let middle = fly(
            &start,
            MissionRequest::Goto { x_m: 1.0, y_m: 0.5 },
            &setup,
            |_, _| {},
        );
        assert!(
            middle.contact_s > 0.0,
            "the goto to the middle touches no wall here"
        );
        assert!(
            advised.contact_s < middle.contact_s,
            "{words}: {} s",
            advised.contact_s
        );
        assert_eq!(advised.contact_s, 0.0, "{words}");
        assert!(words.contains("clear of the walls"), "{words}");
        let (again, _) = judge(&start, *instead, &tank, &setup);
        assert_eq!(again, FenceVerdict::Fits, "the advice, taken");
    }

    #[test]
    fn room_at_rest_is_counted_towards_the_walls_the_fish_faces() {
        let setup = FlightSetup::default();
        let rest_at = |x, y, h| fly(&at(x, y, h), MissionRequest::Stop, &setup, |_, _| {});
        // Mid-tank facing the end wall 0.8 m off, and across the tank (its
        // nose ~0.39 m off the side wall): room.
        assert_eq!(room_short_at_rest_m(&rest_at(1.0, 0.5, 0.0)), 0.0);
        assert_eq!(room_short_at_rest_m(&rest_at(1.0, 0.5, 90.0)), 0.0);
        // The nose 0.1 m off the end wall it faces (square, or at 45 deg):
        // ~0.2 m short; with the end wall behind it, none.
        let nose = FishParams::default().head_length_m();
        for h in [0.0, 45.0] {
            let x = 1.9 - nose * f64::to_radians(h).cos();
            let short = room_short_at_rest_m(&rest_at(x, 0.5, h));
            assert!(
                (0.15..0.25).contains(&short),
                "heading {h}: {short:.3} m short"
            );
        }
        assert_eq!(room_short_at_rest_m(&rest_at(1.9, 0.5, 180.0)), 0.0);
    }

    #[test]
    fn a_turn_towards_a_wall_is_refused_with_the_other_way_as_advice() {
        let tank = Tank::default();
        // Near the bottom wall heading +x, 0.2 m off it: right goes into it.
        let (v, _) = judge(
            &at(0.3, 0.2, 0.0),
            MissionRequest::Turn {
                direction: TurnDirection::Right,
                angle_deg: 20.0,
            },
            &tank,
            &FlightSetup::default(),
        );
        let FenceVerdict::Refused {
            reason,
            advice,
            instead,
            ..
        } = &v
        else {
            panic!("{v:?}");
        };
        assert!(reason.contains("within 0.03 m of a wall"), "{reason}");
        assert!(
            advice.as_deref().is_some_and(|a| a.contains("left turn")),
            "{v:?}"
        );
        // The advice as a request, to submit as it is.
        assert!(
            matches!(
                instead,
                Some(MissionRequest::Turn {
                    direction: TurnDirection::Left,
                    ..
                })
            ),
            "{v:?}"
        );
    }

    /// A fish at (x, y) heading `h` that swam at 2 Hz / 40 deg for 2 s, then
    /// glided for `glide_s` (0: still swimming).
    fn after_a_swim(x_m: f64, y_m: f64, heading_deg: f64, glide_s: f64) -> FlightStart {
        let swim = shoal_twin::Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        };
        let mut program = vec![(swim, 2.0)];
        if glide_s > 0.0 {
            program.push((shoal_twin::Gait::Stop, glide_s));
        }
        let pose = Pose {
            x_m,
            y_m,
            heading_deg,
        };
        FlightStart::after(&FishParams::default(), pose, &program).unwrap()
    }

    #[test]
    fn a_fish_at_rest_facing_a_wall_a_turn_away_is_never_at_a_dead_end() {
        // 0.2-0.3 m from the wall ahead: a turn travels ~0.3 m while it turns,
        // so every turn and goto meets the margin. These were dead ends when
        // ways back were allowed only from closer than 0.15 m.
        let tank = Tank::default();
        let setup = FlightSetup::default();
        let goto = MissionRequest::Goto { x_m: 1.0, y_m: 0.5 };
        // The goto to the middle is the way back, from 0.3 m off an end
        // wall, a corner and a side wall, each faced.
        for (x, y, h) in [(1.7, 0.5, 0.0), (0.3, 0.3, 180.0), (1.4, 0.3, -90.0)] {
            let (v, f) = judge(&at(x, y, h), goto, &tank, &setup);
            assert_eq!(v, FenceVerdict::Fits, "from ({x}, {y}) heading {h}");
            // It ends at rest outside the margin (it may brush a wall on
            // the way: a way back is allowed to), having passed near the
            // middle.
            let end = f.clearance.last().unwrap().1;
            assert!(
                end >= tank.margin_m,
                "from ({x}, {y}): ends {end:.3} m off a wall"
            );
            let nearest = closest_to_middle(&f);
            assert!(
                nearest < 0.2,
                "from ({x}, {y}): passes {nearest:.2} m off the middle"
            );
        }
    }

    #[test]
    fn a_swimming_fish_with_nothing_else_that_fits_is_advised_to_stop() {
        let tank = Tank::default();
        let setup = FlightSetup::default();
        // Swimming at 0.26 m/s, 0.45 m from the end wall and heading for it.
        let start = after_a_swim(1.0, 0.5, 0.0, 0.0);
        let turn = MissionRequest::Turn {
            direction: TurnDirection::Left,
            angle_deg: 90.0,
        };
        let (v, _) = judge(&start, turn, &tank, &setup);
        let FenceVerdict::Refused {
            advice, instead, ..
        } = &v
        else {
            panic!("{v:?}");
        };
        assert_eq!(*instead, Some(MissionRequest::Stop), "{v:?}");
        assert!(
            advice.as_deref().is_some_and(|a| a.contains("stop")),
            "{v:?}"
        );
        let (v, _) = judge(&start, MissionRequest::Stop, &tank, &setup);
        assert_eq!(v, FenceVerdict::Fits);
    }

    #[test]
    fn a_goto_the_twin_predicts_would_circle_is_refused_not_accepted_to_time_out() {
        // From the start pose at rest, 0.36 m from a point at 56 deg to its
        // left: the first line-up leaves it beside the point, inside its
        // turning circle, and it circles (`goto_survey`).
        let tank = Tank::default();
        let setup = FlightSetup::default();
        let goto = MissionRequest::Goto { x_m: 0.5, y_m: 0.8 };
        let (v, f) = judge(&at(0.3, 0.5, 0.0), goto, &tank, &setup);
        assert!(f.end_s.is_none(), "the flight finished: {:?}", f.end);
        let FenceVerdict::Refused { reason, advice, .. } = &v else {
            panic!("{v:?}");
        };
        assert!(reason.contains("would not reach (0.50, 0.80)"), "{reason}");
        assert!(advice.is_some(), "{v:?}");
    }

    #[test]
    fn a_coasting_fish_with_nothing_that_fits_now_is_told_what_fits_once_it_has_coasted_on() {
        let tank = Tank::default();
        let setup = FlightSetup::default();
        // Gliding at 0.12 m/s towards the end wall, its tail already still:
        // every turn and goto from here meets the wall.
        let start = after_a_swim(0.6, 0.5, 0.0, 1.5);
        let goto = MissionRequest::Goto { x_m: 1.0, y_m: 0.5 };
        let (v, _) = judge(&start, goto, &tank, &setup);
        let FenceVerdict::Refused {
            advice,
            instead: Some(instead),
            instead_after_s: Some(after_s),
            ..
        } = &v
        else {
            panic!("{v:?}");
        };
        assert!(
            advice.as_deref().is_some_and(|a| a.contains(&format!(
                "nothing fits while it coasts at 0.12 m/s; in {after_s:.0} s"
            ))),
            "{v:?}"
        );
        // Not now: then,
        assert!(!fits(&start, *instead, &tank, &setup), "{v:?}");
        // and then it does, judged as it would be when asked.
        let then = start.later(*after_s, &setup);
        let (again, flight) = judge(&then, *instead, &tank, &setup);
        assert_eq!(again, FenceVerdict::Fits, "{v:?}");
        assert!(matches!(flight.end, Step::Done(_)), "{:?}", flight.end);
    }
}
