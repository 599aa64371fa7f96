//! Expectations judged against what a played fleet measured: each gives a
//! verdict with the value measured and the limit, and how far within (or
//! beyond) the limit it was, so many seeds can name the worst.

use std::collections::BTreeMap;
use std::time::Duration;

use shoal_proto::messages::MissionState;
use shoal_proto::FishId;

use shoal_proto::messages::Mission;

use crate::file::{Check, EndState, Expect, Scenario};
use crate::fleet::measure::{quantile, Measurements};
use crate::play::ActionOutcome;

/// What a played fleet leaves to judge, whichever engine played it
/// ([`crate::stage::Stage::ended`]): what was measured, every mission's
/// last state, the fish, how long it ran, and each fish's radio air time.
pub struct Ended<'a> {
    pub measure: &'a Measurements,
    pub missions: &'a BTreeMap<String, Mission>,
    pub fish: Vec<FishId>,
    pub elapsed: Duration,
    pub air_busy: BTreeMap<FishId, Duration>,
}

/// One expectation's verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Its line in the scenario file.
    pub line: usize,
    pub label: String,
    pub pass: bool,
    pub measured: String,
    pub limit: String,
    /// How far inside the limit the measurement was, in the limit's units
    /// (negative: beyond it). None where there is no distance (a state).
    pub margin: Option<f64>,
}

use shoal_proto::angle::wrap_deg;

/// Judge `e` against the fleet as it ended.
pub fn judge(
    e: &Expect,
    fleet: &Ended,
    outcomes: &BTreeMap<String, ActionOutcome>,
    scenario: &Scenario,
) -> Verdict {
    let verdict = |pass: bool, measured: String, limit: String, margin: Option<f64>| Verdict {
        line: e.line,
        label: e.label.clone(),
        pass,
        measured,
        limit,
        margin,
    };
    let ids = |f: &Option<FishId>| -> Vec<FishId> {
        match f {
            Some(id) => vec![*id],
            None => fleet.fish.clone(),
        }
    };
    match &e.check {
        Check::MissionEnds {
            action,
            state,
            reason_contains,
            status,
        } => {
            let (got, reason, got_status) = end_state(outcomes.get(action), fleet);
            // A swim the fence cut short succeeded: `succeeded` takes it,
            // `cut_short` asks for it.
            // A fleet mission's words, one per distinct end ("succeeded/
            // cut_short"): each must be what was asked.
            let mut pass = got.split('/').all(|word| {
                word == state.as_str()
                    || (*state == EndState::Succeeded && word == "cut_short")
                    || (*state == EndState::Accepted && is_accepted(word))
            });
            let mut limit = state.as_str().to_string();
            if let Some(words) = reason_contains {
                limit.push_str(&format!(", reason containing {words:?}"));
                pass &= reason
                    .as_deref()
                    .is_some_and(|r| r.contains(words.as_str()));
            }
            if let Some(s) = status {
                limit.push_str(&format!(", status {s}"));
                pass &= got_status == Some(*s);
            }
            let mut measured = got;
            if let Some(s) = got_status {
                measured.push_str(&format!(" ({s})"));
            }
            if let Some(r) = reason {
                measured.push_str(&format!(": {}", r.chars().take(160).collect::<String>()));
            }
            verdict(pass, measured, limit, None)
        }
        Check::Position {
            fish,
            by,
            x_m,
            y_m,
            within_m,
        } => match fleet.measure.fish.get(fish).and_then(|m| m.truth_at(*by)) {
            Some(s) => {
                let d = (s.x_m - x_m).hypot(s.y_m - y_m);
                verdict(
                    d <= *within_m,
                    format!("{d:.3} m off, at ({:.2}, {:.2}) m", s.x_m, s.y_m),
                    format!("<= {within_m:.3} m"),
                    Some(within_m - d),
                )
            }
            None => verdict(
                false,
                "no truth at that time".into(),
                format!("<= {within_m} m"),
                None,
            ),
        },
        Check::Heading {
            fish,
            by,
            heading_deg,
            within_deg,
        } => {
            let mean = fleet.measure.fish.get(fish).and_then(|m| {
                // The head swings with every stroke: the heading over the
                // second before, as the missions measure a turn.
                let from = by.saturating_sub(Duration::from_secs(1));
                let mut mh = shoal_pilot::control::MeanHeading::default();
                for s in m.truth.iter().filter(|s| s.t >= from && s.t <= *by) {
                    mh.push(s.t.as_secs_f64(), s.heading_deg);
                }
                mh.mean_deg()
            });
            match mean {
                Some(h) => {
                    let d = wrap_deg(h - heading_deg).abs();
                    verdict(
                        d <= *within_deg,
                        format!("{:.1} deg ({d:.1} off)", wrap_deg(h)),
                        format!("within {within_deg:.1} deg"),
                        Some(within_deg - d),
                    )
                }
                None => verdict(
                    false,
                    "no truth at that time".into(),
                    format!("within {within_deg} deg"),
                    None,
                ),
            }
        }
        Check::WallContact {
            fish,
            from,
            until,
            max_s,
        } => {
            let until = until.unwrap_or(scenario.duration);
            let total: f64 = ids(fish)
                .iter()
                .filter_map(|id| fleet.measure.fish.get(id))
                .map(|m| m.wall_contact_s(*from, until))
                .sum();
            verdict(
                total <= *max_s + 1e-9,
                format!("{total:.2} fish-s"),
                format!("<= {max_s:.2} fish-s"),
                Some(max_s - total),
            )
        }
        Check::FishGap { min_m } => match fleet.measure.closest {
            Some(c) => verdict(
                c.gap_m >= *min_m,
                format!(
                    "{:.3} m (fish {} and {} at {:.1} s)",
                    c.gap_m,
                    c.pair.0,
                    c.pair.1,
                    c.t.as_secs_f64()
                ),
                format!(">= {min_m:.3} m"),
                Some(c.gap_m - min_m),
            ),
            None => verdict(
                true,
                "never within 0.7 m".into(),
                format!(">= {min_m:.3} m"),
                Some(0.7 - min_m),
            ),
        },
        Check::TwinError {
            fish,
            p95_m,
            p95_deg,
        } => {
            let mut pos = Vec::new();
            let mut head = Vec::new();
            for id in ids(fish) {
                if let Some(m) = fleet.measure.fish.get(&id) {
                    pos.extend(m.twin_errors.iter().map(|e| e.position_m));
                    head.extend(m.twin_errors.iter().map(|e| e.heading_deg));
                }
            }
            let (values, limit, unit) = match (p95_m, p95_deg) {
                (Some(l), _) => (pos, *l, "m"),
                (None, Some(l)) => (head, *l, "deg"),
                (None, None) => (Vec::new(), 0.0, "m"),
            };
            match quantile(&values, 0.95) {
                Some(p) => verdict(
                    p <= limit,
                    format!("p95 {p:.4} {unit} over {} frames", values.len()),
                    format!("<= {limit} {unit}"),
                    Some(limit - p),
                ),
                None => verdict(
                    false,
                    "no twin state was published".into(),
                    format!("<= {limit} {unit}"),
                    None,
                ),
            }
        }
        Check::EstopLatency { max_s } => {
            if fleet.measure.estops.is_empty() {
                return verdict(
                    false,
                    "no e-stop in the run".into(),
                    format!("<= {max_s} s"),
                    None,
                );
            }
            let mut worst: Option<(f64, FishId)> = None;
            let mut never = Vec::new();
            for e in &fleet.measure.estops {
                for id in fleet.fish.iter().copied() {
                    match e.stopped.get(&id) {
                        Some(t) => {
                            let l = t.saturating_sub(e.at).as_secs_f64();
                            if worst.is_none_or(|(w, _)| l > w) {
                                worst = Some((l, id));
                            }
                        }
                        None => never.push(id),
                    }
                }
            }
            if !never.is_empty() {
                let list: Vec<String> = never.iter().map(|f| f.to_string()).collect();
                return verdict(
                    false,
                    format!("fish {} never stopped", list.join(", ")),
                    format!("<= {max_s} s"),
                    None,
                );
            }
            let (l, id) = worst.unwrap_or((0.0, FishId::new(1).expect("1 is a fish id")));
            verdict(
                l <= *max_s,
                format!("{:.0} ms (fish {id}, the slowest)", l * 1e3),
                format!("<= {:.0} ms", max_s * 1e3),
                Some(max_s - l),
            )
        }
        Check::RadioBusy { fish, max_fraction } => {
            let secs = fleet.elapsed.as_secs_f64().max(1e-9);
            let mut worst = (0.0, None);
            for id in ids(fish) {
                if let Some(busy) = fleet.air_busy.get(&id) {
                    let f = busy.as_secs_f64() / secs;
                    if f >= worst.0 {
                        worst = (f, Some(id));
                    }
                }
            }
            let who = worst.1.map(|f| format!(" (fish {f})")).unwrap_or_default();
            verdict(
                worst.0 <= *max_fraction,
                format!("{:.1} % of the air{who}", worst.0 * 100.0),
                format!("<= {:.1} %", max_fraction * 100.0),
                Some(max_fraction - worst.0),
            )
        }
    }
}

fn is_accepted(state: &str) -> bool {
    !matches!(state, "refused" | "not asked" | "unanswered")
}

/// How an action's mission(s) ended: the state's word, the reason, and the
/// refusal's status.
fn end_state(o: Option<&ActionOutcome>, fleet: &Ended) -> (String, Option<String>, Option<u16>) {
    let Some(o) = o else {
        return ("not asked".into(), None, None);
    };
    if let Some(r) = &o.refusal {
        return ("refused".into(), Some(r.error.clone()), Some(r.status));
    }
    if o.answered_at.is_none() {
        return ("unanswered".into(), None, None);
    }
    let mut states = Vec::new();
    let mut reason = None;
    for id in &o.mission_ids {
        match fleet.missions.get(id) {
            Some(m) => {
                let word = match m.state {
                    MissionState::Succeeded
                        if m.reason.as_deref().is_some_and(|r| r.contains("cut short")) =>
                    {
                        "cut_short"
                    }
                    MissionState::Succeeded => "succeeded",
                    MissionState::Failed => "failed",
                    MissionState::Aborted => "aborted",
                    MissionState::Running => "running",
                    MissionState::Queued => "queued",
                };
                states.push(word);
                if reason.is_none() {
                    reason = m.reason.clone();
                }
            }
            None => states.push("unknown"),
        }
    }
    states.sort_unstable();
    states.dedup();
    let word = if states.len() == 1 {
        states[0].to_string()
    } else {
        states.join("/")
    };
    (word, reason, None)
}
