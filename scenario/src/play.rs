//! A scenario played on a stage (a virtual fleet, or the real stack in
//! real time, [`crate::stage`]): the faults and the operator's actions
//! happen on their timeline, the fleet runs between them, and at the end
//! every expectation is judged.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use shoal_proto::messages::{MissionRequest, MissionState};
use shoal_proto::FishId;

use crate::expect::{judge, Verdict};
use crate::file::{Do, Firmware, Scenario, When};
use crate::fleet::{Asked, Fleet, Happening, Measurements, Record};
use crate::stage::Stage;

/// What became of one named action.
#[derive(Debug, Clone, Default)]
pub struct ActionOutcome {
    /// When it was taken (None: never, its time or condition did not come).
    pub taken_at: Option<Duration>,
    pub asked: Vec<Asked>,
    /// The missions it started (for a fleet mission, one per fish).
    pub mission_ids: Vec<String>,
    /// When the missions service answered, and its refusal if it refused.
    pub answered_at: Option<Duration>,
    pub refusal: Option<shoal_missions::MissionError>,
    /// The advice was taken (its missions are those above).
    pub took_advice: bool,
}

/// One play of a scenario with one seed.
pub struct Played {
    pub seed: u64,
    pub verdicts: Vec<Verdict>,
    /// Wall time the play took.
    pub took: Duration,
    /// The log, when asked for.
    pub log: Vec<Record>,
    pub outcomes: BTreeMap<String, ActionOutcome>,
    /// What happened, a line each (answers, missions' states, e-stops), with
    /// where each fish truly was.
    pub timeline: Vec<String>,
    /// Everything measured (true paths, contact, twin errors, gaps).
    pub measure: crate::fleet::Measurements,
}

/// Why a scenario cannot be played here.
#[derive(Debug, thiserror::Error)]
pub enum PlayError {
    #[error("{path}: {message}")]
    Refused { path: String, message: String },
}

impl PlayError {
    /// `scenario` cannot be played here, for `message`.
    pub fn refused(scenario: &Scenario, message: String) -> PlayError {
        PlayError::Refused {
            path: scenario.path.display().to_string(),
            message,
        }
    }
}

/// The first fish of `scenario` that runs the AVR firmware, if any (no
/// engine here runs the emulated Nano yet).
pub fn avr_fish(scenario: &Scenario) -> Option<FishId> {
    scenario
        .firmware
        .iter()
        .find(|(_, f)| *f == Firmware::Avr)
        .map(|(id, _)| *id)
}

/// How often conditions ("when mission X ends") are looked at.
const POLL: Duration = Duration::from_millis(20);

/// A state a mission does not leave.
pub fn is_final(state: MissionState) -> bool {
    matches!(
        state,
        MissionState::Succeeded | MissionState::Failed | MissionState::Aborted
    )
}

/// When (time since the start) the outcome's missions all ended, if they have.
pub fn ended_at(o: &ActionOutcome, stage: &impl Stage) -> Option<Duration> {
    if o.refusal.is_some() {
        return o.answered_at;
    }
    if o.mission_ids.is_empty() {
        return None;
    }
    let mut last = Duration::ZERO;
    for id in &o.mission_ids {
        let m = stage.mission(id)?;
        if !is_final(m.state) {
            return None;
        }
        let end = m
            .ended_s
            .map(|s| (s - stage.start_wall_s()).max(0.0))
            .unwrap_or(0.0);
        last = last.max(Duration::from_secs_f64(end));
    }
    Some(last)
}

/// Play `scenario` with `seed` on a virtual fleet; `record`: keep the log
/// for an MCAP file.
pub fn play(scenario: &Scenario, seed: u64, record: bool) -> Result<Played, PlayError> {
    let started = Instant::now();
    let refused = |message| PlayError::refused(scenario, message);
    if let Some(id) = avr_fish(scenario) {
        return Err(refused(format!(
            "fish {id} runs the AVR firmware: the virtual fleet runs the Rust firmware (the same \
             logic); the emulated Nano needs real processes and PTYs (`shoal test --real-time`)"
        )));
    }
    let mut setup = scenario.setup.clone();
    setup.seed = seed;
    let mut fleet = Fleet::new(setup, record).map_err(|e| refused(e.to_string()))?;
    Ok(play_on(&mut fleet, scenario, seed, started))
}

/// Play `scenario` on `stage` (a virtual fleet, or the real stack in real
/// time): the same timeline, the same conditions, the same judging.
/// `started`: when the engine began building the stage (for `took`).
pub fn play_on(stage: &mut impl Stage, scenario: &Scenario, seed: u64, started: Instant) -> Played {
    let mut player = Player {
        scenario,
        outcomes: BTreeMap::new(),
        done: vec![false; scenario.actions.len()],
        advice: Vec::new(),
        fault_edges: fault_edges(scenario),
    };
    let end = scenario.duration;
    loop {
        let t = stage.t();
        player.due(stage, t);
        if t >= end {
            break;
        }
        let next = player.next_time(t).min(end).min(t + POLL);
        stage.run_until(next.max(t + Duration::from_micros(1)).min(end));
    }
    stage.finish();
    let ended = stage.ended();
    let verdicts = scenario
        .expects
        .iter()
        .map(|e| judge(e, &ended, &player.outcomes, scenario))
        .collect();
    let timeline = timeline(stage.happenings(), ended.measure);
    let (measure, log) = stage.take_results();
    Played {
        measure,
        timeline,
        seed,
        verdicts,
        took: started.elapsed(),
        log,
        outcomes: player.outcomes,
    }
}

/// A fault's start or end, on the timeline.
struct Edge {
    at: Duration,
    index: usize,
    start: bool,
    done: bool,
}

fn fault_edges(s: &Scenario) -> Vec<Edge> {
    let mut edges = Vec::new();
    for (index, f) in s.faults.iter().enumerate() {
        edges.push(Edge {
            at: f.at,
            index,
            start: true,
            done: false,
        });
        if let Some(u) = f.until {
            edges.push(Edge {
                at: u,
                index,
                start: false,
                done: false,
            });
        }
    }
    // Stable: at one instant, faults in file order, starts before ends.
    edges.sort_by_key(|e| (e.at, !e.start, e.index));
    edges
}

struct Player<'a> {
    scenario: &'a Scenario,
    outcomes: BTreeMap<String, ActionOutcome>,
    done: Vec<bool>,
    /// Advice to submit: when, for which action (by index), what.
    advice: Vec<(Duration, usize, Vec<FishId>, MissionRequest)>,
    fault_edges: Vec<Edge>,
}

impl Player<'_> {
    fn key(&self, i: usize) -> String {
        self.scenario.actions[i]
            .name
            .clone()
            .unwrap_or_else(|| format!("line {}", self.scenario.actions[i].line))
    }

    /// The next instant something is due (conditions are polled).
    fn next_time(&self, now: Duration) -> Duration {
        let mut next = Duration::MAX;
        for (i, a) in self.scenario.actions.iter().enumerate() {
            if let (false, When::At(t)) = (self.done[i], &a.when) {
                next = next.min((*t).max(now));
            }
        }
        for e in self.fault_edges.iter().filter(|e| !e.done) {
            next = next.min(e.at.max(now));
        }
        for (t, ..) in &self.advice {
            next = next.min((*t).max(now));
        }
        next
    }

    /// Take everything due at `t`, in the file's order.
    fn due(&mut self, stage: &mut impl Stage, t: Duration) {
        for i in 0..self.fault_edges.len() {
            let e = &self.fault_edges[i];
            if e.done || e.at > t {
                continue;
            }
            let (index, start) = (e.index, e.start);
            self.fault_edges[i].done = true;
            stage.fault(&self.scenario.faults[index], start);
        }
        self.note_answers(stage, t);
        for i in 0..self.scenario.actions.len() {
            if self.done[i] {
                continue;
            }
            let a = &self.scenario.actions[i];
            let due = match &a.when {
                When::At(at) => *at <= t,
                When::After { action, delay } => self
                    .outcomes
                    .get(action)
                    .and_then(|o| ended_at(o, stage))
                    .is_some_and(|end| end + *delay <= t),
            };
            if due {
                self.done[i] = true;
                self.take(stage, i, t);
            }
        }
        let (now, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.advice)
            .into_iter()
            .partition(|(at, ..)| *at <= t);
        self.advice = later;
        for (_, i, fish, mission) in now {
            let asked = stage.ask(fish, mission);
            let key = self.key(i);
            let o = self.outcomes.entry(key).or_default();
            o.asked.push(asked);
            o.refusal = None;
            o.answered_at = None;
            o.took_advice = true;
        }
        self.note_answers(stage, t);
    }

    fn take(&mut self, stage: &mut impl Stage, i: usize, t: Duration) {
        let key = self.key(i);
        let a = self.scenario.actions[i].clone();
        let o = self.outcomes.entry(key).or_default();
        o.taken_at = Some(t);
        match a.what {
            Do::Mission { fish, mission, .. } => {
                let asked = stage.ask(fish, mission);
                o.asked.push(asked);
            }
            Do::Estop => stage.estop("scenario"),
            Do::Release => stage.release(),
            Do::Abort(name) => {
                let ids = self
                    .outcomes
                    .get(&name)
                    .map(|o| o.mission_ids.clone())
                    .unwrap_or_default();
                for id in ids {
                    // An abort of a mission that already ended is refused;
                    // the expectations say what the test makes of it.
                    stage.abort(&id);
                }
            }
        }
    }

    /// Take the missions service's answers into the actions' outcomes, and
    /// schedule advice where it is to be taken.
    fn note_answers(&mut self, stage: &impl Stage, t: Duration) {
        for i in 0..self.scenario.actions.len() {
            let key = self.key(i);
            let Some(o) = self.outcomes.get_mut(&key) else {
                continue;
            };
            if o.answered_at.is_some() {
                continue;
            }
            let Some(last) = o.asked.last() else {
                continue;
            };
            let Some(answer) = stage.answer(*last) else {
                continue;
            };
            o.answered_at = Some(t);
            match answer {
                Ok(missions) => o.mission_ids = missions.iter().map(|m| m.id.clone()).collect(),
                Err(e) => {
                    o.refusal = Some(e.clone());
                    let advice = match &self.scenario.actions[i].what {
                        Do::Mission {
                            take_advice: true,
                            fish,
                            ..
                        } if !o.took_advice => e.instead.as_ref().map(|m| (fish.clone(), **m)),
                        _ => None,
                    };
                    if let Some((fish, mission)) = advice {
                        let wait = Duration::from_secs_f64(
                            e.instead_after_s.unwrap_or(0.0).clamp(0.0, 60.0),
                        );
                        self.advice.push((t + wait, i, fish, mission));
                        // Not ended: the advice is on its way.
                        o.answered_at = None;
                        o.took_advice = true;
                    }
                }
            }
        }
    }
}

/// The fleet's happenings as lines a person reads.
fn timeline(happenings: &[(Duration, Happening)], measure: &Measurements) -> Vec<String> {
    let mut out = Vec::new();
    for (t, h) in happenings {
        let secs = t.as_secs_f64();
        let line = match h {
            Happening::Answered { asked, answer } => match answer {
                Ok(ms) => format!(
                    "ask {}: accepted {}",
                    asked.0,
                    ms.iter()
                        .map(|m| m.id.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                Err(e) => format!("ask {}: refused ({}): {}", asked.0, e.status, e.error),
            },
            Happening::Mission(m) => {
                let pose = measure
                    .fish
                    .get(&m.fish)
                    .and_then(|f| f.truth_at(*t))
                    .map(|s| {
                        format!(
                            " at ({:.2}, {:.2}) m {:.0} deg",
                            s.x_m, s.y_m, s.heading_deg
                        )
                    })
                    .unwrap_or_default();
                let kind = serde_json::to_value(m.request)
                    .ok()
                    .and_then(|v| v.get("kind").and_then(|k| k.as_str()).map(str::to_string))
                    .unwrap_or_default();
                format!(
                    "mission {} ({kind}, fish {}) {:?}{pose}{}",
                    m.id,
                    m.fish,
                    m.state,
                    m.reason
                        .as_deref()
                        .map(|r| format!(": {r}"))
                        .unwrap_or_default()
                )
            }
            Happening::Estop => "E-STOP".into(),
            Happening::Released => "e-stop released".into(),
        };
        out.push(format!("{secs:8.2} s  {line}"));
    }
    for (id, m) in &measure.fish {
        for bout in contact_bouts(&m.wall_contact) {
            let (a, b) = (bout.from.as_secs_f64(), bout.to.as_secs_f64());
            out.push(if bout.spans == 1 {
                format!("{a:8.2} s  fish {id} touches a wall for {:.2} s", b - a)
            } else {
                format!(
                    "{a:8.2} s  fish {id} touches a wall on and off until {b:.2} s ({} touches, {:.2} s in all)",
                    bout.spans,
                    bout.touching.as_secs_f64()
                )
            });
        }
    }
    out.sort_by(|a, b| {
        let t = |s: &str| {
            s.trim_start()
                .split(' ')
                .next()
                .and_then(|x| x.parse::<f64>().ok())
                .unwrap_or(0.0)
        };
        t(a).total_cmp(&t(b))
    });
    out
}

/// Wall contact as a reader wants it: a fish resting against a wall touches
/// it every other servo frame, so touches less than half a second apart are
/// one bout.
struct ContactBout {
    from: Duration,
    to: Duration,
    spans: usize,
    touching: Duration,
}

fn contact_bouts(spans: &[(Duration, Duration)]) -> Vec<ContactBout> {
    const APART: Duration = Duration::from_millis(500);
    let mut bouts: Vec<ContactBout> = Vec::new();
    for &(a, b) in spans {
        match bouts.last_mut() {
            Some(last) if a.saturating_sub(last.to) < APART => {
                last.to = b;
                last.spans += 1;
                last.touching += b.saturating_sub(a);
            }
            _ => bouts.push(ContactBout {
                from: a,
                to: b,
                spans: 1,
                touching: b.saturating_sub(a),
            }),
        }
    }
    bouts
}
