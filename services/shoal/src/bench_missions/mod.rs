//! `shoal bench missions`: a seeded campaign of random operator missions on
//! simulated fish (the sim's perturbed physics, in the tank's walls), on one
//! of two engines: the virtual fleet (default; `virtual_fleet.rs`: the
//! services' cores on one virtual clock, in one thread, deterministic for a
//! seed) or the real stack in real time (`--real-time`; `real.rs`: bridge,
//! twin service and missions service on a private Zenoh session, the fish on
//! PTYs). The operator and the report are the same for both (this file).
//!
//! Every few seconds each idle fish gets a random mission (swims 1-10 s at
//! 1-3.5 Hz and 20-60 deg, turns 20-180 deg either way, gotos to random points
//! 0.1 m inside the walls, stops; now and then an e-stop, reset at once). The
//! report: missions accepted, cut short, refused (by reason), succeeded and
//! failed (by reason); the turn error on the settled mean heading; goto arrival
//! error and speed; time any fish touched a wall or had O' outside the margin
//! (from `sim/truth`); the twin's position error against the truth (paired by
//! servo tick). Last line of stdout: the report as JSON.

mod real;
mod virtual_fleet;

use std::collections::BTreeMap;
use std::time::Duration;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use shoal_proto::messages::{
    Mission, MissionRequest, MissionState, SimTruth, TwinResidual, TwinSnapshot,
};
use shoal_proto::stats::percentile;
use shoal_proto::{FishId, Keys, Tank, Topic, TurnDirection};
use tokio_util::sync::CancellationToken;

pub use real::missions_real_time;
pub use virtual_fleet::{missions_virtual, missions_virtual_seeds};

/// What the campaign saw, per fish, as it happened.
#[derive(Default)]
struct Seen {
    /// Truth by servo tick, and every truth (fish, sample) as it came.
    truth_by_tick: BTreeMap<(u8, u64), (f64, f64)>,
    truth: Vec<(u8, SimTruth)>,
    twin_by_tick: BTreeMap<(u8, u64), (f64, f64)>,
    missions: BTreeMap<String, Mission>,
    /// The twin service's residuals: twin minus tracker, paired by the
    /// states' wall stamps, before the estimator's correction (position m,
    /// heading deg).
    residuals: Vec<(f64, f64)>,
}

impl Seen {
    /// One sample of what the campaign watches (the truth, the twins, the
    /// missions, the residuals): from a Zenoh subscriber, or the virtual
    /// fleet's log of what it would have published.
    fn on_sample(&mut self, keys: &Keys, key: &str, bytes: &[u8]) {
        if let Some(id) = keys.parse_sim_truth(key) {
            if let Ok(t) = serde_json::from_slice::<SimTruth>(bytes) {
                if let Some(tick) = t.tick {
                    self.truth_by_tick.insert((id.get(), tick), (t.x_m, t.y_m));
                }
                self.truth.push((id.get(), t));
            }
        } else if let Some(id) = keys.parse_twin_confirmed(key) {
            // The twin at each servo tick, paired with the truth at that tick.
            if let Ok(t) = serde_json::from_slice::<TwinSnapshot>(bytes) {
                self.twin_by_tick.insert((id.get(), t.tick), (t.x_m, t.y_m));
            }
        } else if let Some((_, Topic::Mission)) = keys.parse_fish_key(key) {
            if let Ok(m) = serde_json::from_slice::<Mission>(bytes) {
                self.missions.insert(m.id.clone(), m);
            }
        } else if keys.parse_twin_residual(key).is_some() {
            if let Ok(r) = serde_json::from_slice::<TwinResidual>(bytes) {
                self.residuals
                    .push((r.position_error_m, r.heading_error_deg.abs()));
            }
        }
    }

    /// The kind of the fish's mission that is not over yet, if any.
    fn running(&self, fish: FishId) -> Option<&'static str> {
        self.missions
            .values()
            .find(|m| m.fish == fish && !m.state.is_final())
            .map(|m| m.request.kind())
    }
}

/// The keys the campaign watches (a subscriber each on the real stack).
fn watched_keys(keys: &Keys) -> [String; 4] {
    [
        keys.every_sim_truth(),
        keys.every_twin_confirmed(),
        keys.every_fish(Topic::Mission),
        keys.every_twin_residual(),
    ]
}

#[derive(Debug, Default, Serialize)]
pub struct CampaignReport {
    pub fish: u8,
    pub seconds: f64,
    pub seed: u64,
    pub mix: Mix,
    pub tank_m: [f64; 2],
    pub submitted: u64,
    pub accepted: u64,
    pub cut_short: u64,
    pub refused: BTreeMap<String, u64>,
    pub succeeded: u64,
    pub failed: BTreeMap<String, u64>,
    /// The first failures' reasons, whole (for diagnosis).
    pub failures: Vec<String>,
    /// Refusals that came with a mission to do instead; those the campaign
    /// then submitted that were accepted, and that succeeded.
    pub advice_given: u64,
    pub advice_accepted: u64,
    pub advice_succeeded: u64,
    /// The advice by the kind of mission advised (a stop is advised to a
    /// swimming fish that nothing else fits), and refusals without any.
    pub advice_by_kind: BTreeMap<String, u64>,
    /// Advice to take later (a coasting fish that nothing fits now: the
    /// refusal's `instead_after_s`), which the campaign submits when it says.
    pub advice_deferred: u64,
    /// Of those, the ones accepted when the campaign took them.
    pub advice_deferred_accepted: u64,
    pub refused_without_advice: u64,
    /// Missions planned again because the fish parted from its plan, and
    /// how many times in all.
    pub replanned_missions: u64,
    pub replans: u64,
    pub aborted: u64,
    pub still_running: u64,
    pub turn_error_deg_p50: f64,
    pub turn_error_deg_p90: f64,
    pub turns_measured: usize,
    /// The same over the turns that touched no wall from their start until
    /// their heading was read (contact swings the heading; the fence lets a
    /// way back brush the wall): the turn controller's own error.
    pub turn_error_deg_p90_clear_of_walls: f64,
    pub turns_touching_a_wall: usize,
    /// The three turns furthest off, each with where the fish was and how
    /// fast when asked, and whether it touched a wall (contact swings the
    /// heading): for diagnosis.
    pub worst_turns: Vec<String>,
    pub goto_error_m_p50: f64,
    pub goto_error_m_p90: f64,
    pub goto_speed_m_s_p50: f64,
    pub gotos_measured: usize,
    pub wall_contact_s: f64,
    /// Wall contact by what the fish was doing (during a mission of a kind,
    /// coasting after one, before any) and what touched (O' outside the
    /// margin, or only the body behind it), in fish-seconds; and the number of
    /// separate touches.
    pub wall_contact_by_cause: BTreeMap<String, f64>,
    pub wall_touches: u64,
    /// How the fish came to rest (slower than 3 cm/s) with its nose closer
    /// than 0.3 m to a wall it faces (heading within 60 deg of square to
    /// it), where every way back brushes that wall: what it was doing when
    /// its nose first came within 0.3 m, counted once until the fish has
    /// 0.35 m of room again.
    pub came_to_rest_facing_a_wall: BTreeMap<String, u64>,
    pub outside_margin_s: f64,
    pub twin_error_mm_p50: f64,
    pub twin_error_mm_p95: f64,
    pub twin_pairs: usize,
    /// The twin's residuals against the tracker (paired by time, before each
    /// correction): what the estimator is fed, stamping errors included.
    pub residual_mm_p50: f64,
    pub residual_mm_p95: f64,
    pub residual_heading_deg_p50: f64,
    pub residual_heading_deg_p95: f64,
    /// The closest two fish's midlines came (m), and servo frames (50 Hz)
    /// in which a fish touched another, counted per fish touched (the sim's
    /// fish-fish contact, `TruePose::fish_contact`). The virtual fleet's
    /// measurement (closest: None if no two fish came within 0.7 m); both
    /// None on the real stack.
    pub closest_fish_m: Option<f64>,
    pub fish_contact_frames: Option<u64>,
    /// Fish-fish contact (camera frames of `sim/truth` saying so, in
    /// fish-seconds; each fish touched counts) by what the touched fish was
    /// doing, as for the walls.
    pub fish_contact_by_cause: BTreeMap<String, f64>,
}

/// What fish `fish` was doing at wall time `t_s`: its latest mission created
/// by then, running or queued ("during a turn") or ended ("coasting after a
/// turn (succeeded)"), or none yet; a mission the campaign took from a
/// refusal's advice says so, and whether the twin predicted it brushes a
/// wall (`advised`: mission id -> predicted to brush).
fn contact_cause(
    missions: &BTreeMap<String, Mission>,
    advised: &BTreeMap<String, bool>,
    fish: u8,
    t_s: f64,
) -> String {
    let latest = missions
        .values()
        .filter(|m| m.fish.get() == fish && m.created_s <= t_s)
        .max_by(|a, b| a.created_s.total_cmp(&b.created_s));
    let Some(m) = latest else {
        return "before any mission".into();
    };
    let kind = match advised.get(&m.id) {
        Some(true) => format!(
            "{} (the fence's advice, predicted to brush)",
            m.request.kind()
        ),
        Some(false) => format!("{} (the fence's advice)", m.request.kind()),
        None => m.request.kind().to_string(),
    };
    match m.ended_s {
        Some(end) if end < t_s => format!("coasting after a {kind} ({:?})", m.state).to_lowercase(),
        _ => format!("during a {kind}"),
    }
}

/// The operator's mix of asks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mix {
    /// Asks idle fish: swims, turns 20-180 deg, gotos 0.1 m inside the
    /// walls, stops.
    #[default]
    Standard,
    /// As an operator would (issue 29's evidence): asks swimming fish too
    /// (the new mission replaces the swim), a third of its turns are
    /// 180 deg turn-arounds, half its gotos go to a point 0.1 m from a wall.
    Harsh,
}

fn random_mission(rng: &mut StdRng, tank: &Tank, mix: Mix) -> MissionRequest {
    let pick = rng.gen_range(0..10);
    if mix == Mix::Harsh {
        match pick {
            3..=5 if rng.gen_bool(1.0 / 3.0) => {
                return MissionRequest::Turn {
                    direction: if rng.gen_bool(0.5) {
                        TurnDirection::Left
                    } else {
                        TurnDirection::Right
                    },
                    angle_deg: 180.0,
                }
            }
            6..=8 if rng.gen_bool(0.5) => {
                // One coordinate 0.1 m from a wall, the other anywhere.
                let along = |rng: &mut StdRng, side: f64| {
                    (rng.gen_range(0.1..=side - 0.1) * 100.0).round() / 100.0
                };
                let near = |rng: &mut StdRng, side: f64| {
                    if rng.gen_bool(0.5) {
                        0.1
                    } else {
                        ((side - 0.1) * 100.0).round() / 100.0
                    }
                };
                let (x_m, y_m) = if rng.gen_bool(0.5) {
                    (near(rng, tank.length_m), along(rng, tank.width_m))
                } else {
                    (along(rng, tank.length_m), near(rng, tank.width_m))
                };
                return MissionRequest::Goto { x_m, y_m };
            }
            _ => {}
        }
    }
    match pick {
        0..=2 => {
            let amplitude_deg: f64 = rng.gen_range(20.0..=60.0_f64).round();
            MissionRequest::Swim {
                frequency_hz: (rng.gen_range(1.0..=3.5_f64) * 10.0).round() / 10.0,
                amplitude_deg,
                bias_deg: 0.0,
                duration_s: Some((rng.gen_range(1.0..=10.0_f64) * 10.0).round() / 10.0),
                distance_m: None,
            }
        }
        3..=5 => MissionRequest::Turn {
            direction: if rng.gen_bool(0.5) {
                TurnDirection::Left
            } else {
                TurnDirection::Right
            },
            angle_deg: rng.gen_range(20.0..=180.0_f64).round(),
        },
        6..=8 => MissionRequest::Goto {
            x_m: (rng.gen_range(0.1..=tank.length_m - 0.1) * 100.0).round() / 100.0,
            y_m: (rng.gen_range(0.1..=tank.width_m - 0.1) * 100.0).round() / 100.0,
        },
        _ => MissionRequest::Stop,
    }
}

/// A reason's class, for counting: without its "fish N: " prefix, the words
/// before a colon if they are few ("geofence", "link to fish 1 lost"), else
/// the first four words ("the twin predicts its", "a swim this way").
fn reason_class(reason: &str) -> String {
    let r = match reason.split_once(": ") {
        Some((head, rest)) if head.starts_with("fish ") && head.len() <= 9 => rest,
        _ => reason,
    };
    if let Some((head, _)) = r.split_once(':') {
        if head.split_whitespace().count() <= 5 {
            return head.to_string();
        }
    }
    r.split_whitespace().take(4).collect::<Vec<_>>().join(" ")
}

/// What to run.
pub struct Campaign {
    pub fish: u8,
    pub seconds: f64,
    pub seed: u64,
    pub mix: Mix,
    pub tank: Tank,
    /// The twins' parameters (default: the twin's own defaults).
    pub twin_params: Option<shoal_twin::FishParams>,
    /// Record everything into MCAP files in this directory.
    pub record: Option<std::path::PathBuf>,
}

impl Campaign {
    /// `max_fish`: 20 on the real stack (a PTY and a task each), 100 on
    /// the virtual fleet.
    fn validate(&self, max_fish: u8) -> anyhow::Result<()> {
        let (n, seconds) = (self.fish, self.seconds);
        anyhow::ensure!(
            (1..=max_fish).contains(&n),
            "--fish {n} is out of range: 1..={max_fish}"
        );
        anyhow::ensure!(
            seconds.is_finite() && (10.0..=3600.0).contains(&seconds),
            "--seconds {seconds} is out of range: 10..=3600"
        );
        Ok(())
    }
}

/// What the missions service said to a submission.
pub(crate) enum Answer {
    Created(Vec<Mission>),
    /// Refused: why, and the mission the fence advises instead, if any, with
    /// how long to wait before asking it (None: at once).
    Refused(String, Option<(MissionRequest, Option<f64>)>),
    Unanswered,
}

/// What the operator needs of an engine: its time, to wait, to ask for a
/// mission, to e-stop, and whether a fish is busy. The virtual fleet's
/// answers come at once in virtual time; the real stack's after Zenoh.
pub(crate) trait Engine {
    /// Time since the campaign's operator began.
    fn elapsed(&self) -> Duration;
    async fn sleep(&mut self, d: Duration);
    async fn ask(&mut self, fish: FishId, mission: MissionRequest) -> anyhow::Result<Answer>;
    /// An e-stop of the whole fleet, reset half a second later.
    async fn estop_and_reset(&mut self);
    /// The kind of the fish's mission that is not over yet, if any.
    fn running(&self, fish: FishId) -> Option<&'static str>;
}

/// What the operator did, for the report.
#[derive(Default)]
struct Operated {
    /// Per accepted mission: (fish, request).
    started: BTreeMap<String, (u8, MissionRequest)>,
    /// Missions submitted as the fence's advice (a refusal's `instead`).
    /// Each with whether the twin predicted it brushes a wall (the advice's
    /// words say so: "brushes a wall for ..."; or "clear of the walls", or a
    /// stop): is the contact of the ways back the physics', or the twin's
    /// error?
    advised_ids: BTreeMap<String, bool>,
}

/// The operator takes the fence's advice (the mission, and whether the twin
/// predicted it brushes a wall): submit it as it is and count it. Whether it
/// was accepted.
async fn take_advice<E: Engine>(
    engine: &mut E,
    fish: FishId,
    (advised, brushes): (MissionRequest, bool),
    report: &mut CampaignReport,
    op: &mut Operated,
) -> anyhow::Result<bool> {
    Ok(match engine.ask(fish, advised).await? {
        Answer::Created(created) => {
            for m in created {
                report.advice_accepted += 1;
                op.advised_ids.insert(m.id.clone(), brushes);
                op.started.insert(m.id.clone(), (fish.get(), advised));
            }
            true
        }
        _ => false,
    })
}

/// The operator: every 0.2 s, each idle fish whose turn has come gets a
/// random mission (or the advice it was told to take later); a refusal's
/// advice is taken as it is, when it says; now and then an e-stop. Then the
/// last missions are given 5 s to end.
async fn operate<E: Engine>(
    engine: &mut E,
    ids: &[FishId],
    tank: &Tank,
    mix: Mix,
    seconds: f64,
    seed: u64,
    shutdown: &CancellationToken,
) -> anyhow::Result<(CampaignReport, Operated)> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut report = CampaignReport {
        fish: ids.len() as u8,
        seconds,
        seed,
        mix,
        tank_m: [tank.length_m, tank.width_m],
        ..CampaignReport::default()
    };
    let mut op = Operated::default();
    // Advice to take later, by fish: the mission, and whether the twin
    // predicted it brushes a wall. Taken when the fish's turn next comes.
    let mut deferred: BTreeMap<u8, (MissionRequest, bool)> = BTreeMap::new();
    let deadline = engine.elapsed() + Duration::from_secs_f64(seconds);
    let mut next_at: BTreeMap<u8, Duration> =
        ids.iter().map(|i| (i.get(), engine.elapsed())).collect();
    while engine.elapsed() < deadline && !shutdown.is_cancelled() {
        engine.sleep(Duration::from_millis(200)).await;
        for id in ids {
            let i = id.get();
            if next_at.get(&i).is_some_and(|t| engine.elapsed() < *t) {
                continue;
            }
            // The standard operator waits for a fish's mission to end; the
            // harsh one asks a swimming fish too (its new mission replaces
            // the swim: a turn or a goto from a 2 Hz swim).
            match (mix, engine.running(*id)) {
                (_, None) | (Mix::Harsh, Some("swim")) => {}
                _ => continue,
            }
            if let Some(advice) = deferred.remove(&i) {
                let took = take_advice(engine, *id, advice, &mut report, &mut op);
                let wait = if took.await? {
                    report.advice_deferred_accepted += 1;
                    rng.gen_range(0.5..3.0)
                } else {
                    0.5
                };
                next_at.insert(i, engine.elapsed() + Duration::from_secs_f64(wait));
                continue;
            }
            // Now and then an e-stop of the whole fleet, reset at once.
            if rng.gen_bool(0.02) {
                engine.estop_and_reset().await;
                report
                    .refused
                    .entry("(e-stops sent)".into())
                    .and_modify(|c| *c += 1)
                    .or_insert(1);
            }
            let mission = random_mission(&mut rng, tank, mix);
            report.submitted += 1;
            let wait = match engine.ask(*id, mission).await? {
                Answer::Created(created) => {
                    for m in created {
                        report.accepted += 1;
                        op.started.insert(m.id.clone(), (i, mission));
                    }
                    rng.gen_range(0.5..3.0)
                }
                Answer::Refused(why, instead) => {
                    *report.refused.entry(reason_class(&why)).or_default() += 1;
                    // The operator takes the fence's advice, as it is, when
                    // it says.
                    match instead {
                        Some((advised, after_s)) => {
                            report.advice_given += 1;
                            *report
                                .advice_by_kind
                                .entry(advised.kind().to_string())
                                .or_default() += 1;
                            let advice = (advised, why.contains("brushes a wall"));
                            match after_s {
                                Some(after_s) => {
                                    report.advice_deferred += 1;
                                    deferred.insert(i, advice);
                                    after_s
                                }
                                None => {
                                    let took =
                                        take_advice(engine, *id, advice, &mut report, &mut op);
                                    if took.await? {
                                        rng.gen_range(0.5..3.0)
                                    } else {
                                        0.5
                                    }
                                }
                            }
                        }
                        None => {
                            report.refused_without_advice += 1;
                            0.5
                        }
                    }
                }
                Answer::Unanswered => {
                    *report.refused.entry("no answer".into()).or_default() += 1;
                    1.0
                }
            };
            next_at.insert(i, engine.elapsed() + Duration::from_secs_f64(wait));
        }
    }
    // Let the last missions end and the fish come to rest a little.
    engine.sleep(Duration::from_secs(5)).await;
    Ok((report, op))
}

/// The report of a campaign from what was seen and what the operator did.
fn finish_report(
    s: &Seen,
    tank: &Tank,
    mut report: CampaignReport,
    op: Operated,
) -> CampaignReport {
    let Operated {
        started,
        advised_ids,
    } = op;
    // Outcomes.
    for id in started.keys() {
        if let Some(m) = s.missions.get(id).filter(|m| m.replans > 0) {
            report.replanned_missions += 1;
            report.replans += u64::from(m.replans);
        }
        match s.missions.get(id) {
            Some(m) => match m.state {
                MissionState::Succeeded => {
                    report.succeeded += 1;
                    if advised_ids.contains_key(id) {
                        report.advice_succeeded += 1;
                    }
                    if m.reason.as_deref().is_some_and(|r| r.contains("cut short")) {
                        report.cut_short += 1;
                    }
                }
                MissionState::Failed => {
                    let kind = m.request.kind();
                    let class = reason_class(m.reason.as_deref().unwrap_or("?"));
                    if report.failures.len() < 12 {
                        report
                            .failures
                            .push(format!("{kind}: {}", m.reason.as_deref().unwrap_or("?")));
                    }
                    *report
                        .failed
                        .entry(format!("{class} ({kind})"))
                        .or_default() += 1
                }
                MissionState::Aborted => report.aborted += 1,
                _ => report.still_running += 1,
            },
            None => report.still_running += 1,
        }
    }
    // Turn and goto errors, from the truth around each succeeded mission, on
    // the truth's own clock (UNIX seconds, the missions' clock too), not on
    // when the campaign received it (later by its session's queue).
    let truth_of = |fish: u8| s.truth.iter().filter(move |(f, _)| *f == fish);
    let mean_heading = |fish: u8, from: f64, to: f64| -> Option<f64> {
        let mut unwrapped = Vec::new();
        let mut last: Option<f64> = None;
        let mut total = 0.0;
        for (_, tr) in truth_of(fish) {
            let h = tr.heading_deg;
            total = match last {
                None => h,
                Some(l) => total + ((h - l + 540.0).rem_euclid(360.0) - 180.0),
            };
            last = Some(h);
            if (from..=to).contains(&tr.t_s) {
                unwrapped.push(total);
            }
        }
        (!unwrapped.is_empty()).then(|| unwrapped.iter().sum::<f64>() / unwrapped.len() as f64)
    };
    let mut turn_err = Vec::new();
    let mut turn_err_clear = Vec::new();
    let mut turns: Vec<(f64, String)> = Vec::new();
    let mut goto_err = Vec::new();
    let mut goto_speed = Vec::new();
    for (id, (fish, req)) in &started {
        let Some(m) = s
            .missions
            .get(id)
            .filter(|m| m.state == MissionState::Succeeded)
        else {
            continue;
        };
        let (Some(started_s), Some(ended_s)) = (m.started_s, m.ended_s) else {
            continue;
        };
        // The campaign asks an idle fish again at once, so the second after
        // a mission may already be the next one's (a goto's first turn):
        // the settled heading is read until the next mission starts, or,
        // if that is at once, over the controller's settle window before
        // the end (the turn ended with the head within 4 deg over it).
        let next_start = s
            .missions
            .values()
            .filter(|n| n.fish == m.fish)
            .filter_map(|n| n.started_s)
            .filter(|&t| t >= ended_s)
            .fold(f64::INFINITY, f64::min);
        let settled = if next_start - ended_s >= 0.2 {
            (ended_s, (ended_s + 1.0).min(next_start))
        } else {
            (ended_s - 0.3, ended_s)
        };
        match req {
            MissionRequest::Turn {
                direction,
                angle_deg,
            } => {
                let before = mean_heading(*fish, started_s - 1.0, started_s);
                let after = mean_heading(*fish, settled.0, settled.1);
                if let (Some(b), Some(a)) = (before, after) {
                    // Off the heading asked, either way round: a planner may
                    // turn a left 180 as a right 180 (they end alike), or a
                    // right 151 as a left 209.
                    let off =
                        shoal_pilot::control::wrap_deg(direction.sign() * (a - b) - angle_deg);
                    turn_err.push(off.abs());
                    let asked = truth_of(*fish).find(|(_, tr)| tr.t_s >= started_s);
                    let (x, y, speed) = asked.map_or((f64::NAN, f64::NAN, f64::NAN), |(_, tr)| {
                        (tr.x_m, tr.y_m, tr.speed_m_s)
                    });
                    // Contact swings the heading: a turn that touched a
                    // wall (or was still touching one) is told apart.
                    let touched = truth_of(*fish)
                        .filter(|(_, tr)| (started_s..=settled.1).contains(&tr.t_s))
                        .any(|(_, tr)| tr.wall_contact);
                    if touched {
                        report.turns_touching_a_wall += 1;
                    } else {
                        turn_err_clear.push(off.abs());
                    }
                    turns.push((
                        off.abs(),
                        format!(
                            "fish {fish}: {direction:?} {angle_deg:.0} deg asked at ({x:.2}, {y:.2}) m, \
                             {speed:.2} m/s, ended {off:+.1} deg off in {:.1} s{}",
                            ended_s - started_s,
                            if touched { ", touching a wall" } else { "" }
                        ),
                    ));
                }
            }
            MissionRequest::Goto { x_m, y_m } => {
                if let Some((_, tr)) = truth_of(*fish).find(|(_, tr)| tr.t_s >= ended_s) {
                    goto_err.push((tr.x_m - x_m).hypot(tr.y_m - y_m));
                    goto_speed.push(tr.speed_m_s.abs());
                }
            }
            _ => {}
        }
    }
    report.turns_measured = turn_err.len();
    turns.sort_by(|a, b| b.0.total_cmp(&a.0));
    report.worst_turns = turns.into_iter().take(3).map(|(_, t)| t).collect();
    report.turn_error_deg_p50 = percentile(&mut turn_err, 0.5);
    report.turn_error_deg_p90 = percentile(&mut turn_err, 0.9);
    report.turn_error_deg_p90_clear_of_walls = percentile(&mut turn_err_clear, 0.9);
    report.gotos_measured = goto_err.len();
    report.goto_error_m_p50 = percentile(&mut goto_err, 0.5);
    report.goto_error_m_p90 = percentile(&mut goto_err, 0.9);
    report.goto_speed_m_s_p50 = percentile(&mut goto_speed, 0.5);
    // Walls: the tracker's rate is 30 Hz per fish.
    let frame_s = 1.0 / shoal_sim::PhysicsConfig::default().tracker_rate_hz;
    report.wall_contact_s = s.truth.iter().filter(|(_, t)| t.wall_contact).count() as f64 * frame_s;
    let mut touching = BTreeMap::new();
    for (fish, truth) in &s.truth {
        let was = touching.insert(*fish, truth.wall_contact);
        if !truth.wall_contact {
            continue;
        }
        if was != Some(true) {
            report.wall_touches += 1;
        }
        let cause = contact_cause(&s.missions, &advised_ids, *fish, truth.t_s);
        let part = if tank.contains(truth.x_m, truth.y_m) {
            "the body behind O'"
        } else {
            "O' beyond the margin"
        };
        *report
            .wall_contact_by_cause
            .entry(format!("{cause}; {part}"))
            .or_default() += frame_s;
    }
    for (fish, truth) in s.truth.iter().filter(|(_, t)| t.fish_contact) {
        let cause = contact_cause(&s.missions, &advised_ids, *fish, truth.t_s);
        *report.fish_contact_by_cause.entry(cause).or_default() += frame_s;
    }
    // Where ways back start from: a fish at rest with little room ahead,
    // by what it was doing when its nose first came that close to the wall
    // (not when it slowed: the campaign asks an idle fish again at once, so
    // a fish still creeping would be counted under the next mission).
    let nose_m = shoal_twin::FishParams::default().head_length_m();
    // Per fish: what it was doing when it came within 0.3 m, and whether
    // its coming to rest there was counted; until it has room again (0.35 m:
    // the room flickers about 0.3 m with the head's swing).
    let mut cornered: BTreeMap<u8, (String, bool)> = BTreeMap::new();
    // The fence's own measure of "facing a wall without room to turn back"
    // (it measures the outline on the twin; here the nose on the truth).
    let facing = shoal_pilot::fence::FACING_WITHIN_DEG.to_radians().cos();
    for (fish, truth) in &s.truth {
        let (sin, cos) = truth.heading_deg.to_radians().sin_cos();
        let nose = (truth.x_m + nose_m * cos, truth.y_m + nose_m * sin);
        let room = [
            (-cos, nose.0),
            (cos, tank.length_m - nose.0),
            (-sin, nose.1),
            (sin, tank.width_m - nose.1),
        ]
        .iter()
        .filter(|(towards, _)| *towards > facing)
        .map(|&(_, gap)| gap)
        .fold(f64::INFINITY, f64::min);
        if room > 0.35 {
            cornered.remove(fish);
            continue;
        }
        if room < shoal_pilot::fence::ROOM_AHEAD_M && !cornered.contains_key(fish) {
            let cause = contact_cause(&s.missions, &advised_ids, *fish, truth.t_s);
            cornered.insert(*fish, (cause, false));
        }
        if let Some((cause, counted)) = cornered.get_mut(fish) {
            if !*counted && truth.speed_m_s.abs() < 0.03 {
                *counted = true;
                *report
                    .came_to_rest_facing_a_wall
                    .entry(cause.clone())
                    .or_default() += 1;
            }
        }
    }
    report.outside_margin_s = s
        .truth
        .iter()
        .filter(|(_, t)| !tank.contains(t.x_m, t.y_m))
        .count() as f64
        * frame_s;
    let mut twin_err: Vec<f64> = s
        .truth_by_tick
        .iter()
        .filter_map(|(k, (x, y))| {
            s.twin_by_tick
                .get(k)
                .map(|(tx, ty)| 1e3 * (tx - x).hypot(ty - y))
        })
        .collect();
    report.twin_pairs = twin_err.len();
    report.twin_error_mm_p50 = percentile(&mut twin_err, 0.5);
    report.twin_error_mm_p95 = percentile(&mut twin_err, 0.95);
    let mut residual_mm: Vec<f64> = s.residuals.iter().map(|r| 1e3 * r.0).collect();
    let mut residual_deg: Vec<f64> = s.residuals.iter().map(|r| r.1).collect();
    report.residual_mm_p50 = percentile(&mut residual_mm, 0.5);
    report.residual_mm_p95 = percentile(&mut residual_mm, 0.95);
    report.residual_heading_deg_p50 = percentile(&mut residual_deg, 0.5);
    report.residual_heading_deg_p95 = percentile(&mut residual_deg, 0.95);

    report
}

/// The report as `shoal bench missions` prints it: in words, then as JSON
/// on the last line.
fn print_report(report: &CampaignReport, tank: &Tank, residuals: usize) -> anyhow::Result<()> {
    let (n, seconds, seed) = (report.fish, report.seconds, report.seed);
    println!(
        "{} fish, {:.0} s, seed {}: {} missions submitted, {} accepted ({} cut short), refused {:?}",
        n, seconds, seed, report.submitted, report.accepted, report.cut_short, report.refused
    );
    println!(
        "  succeeded {}, failed {:?}, aborted {}, still running {}",
        report.succeeded, report.failed, report.aborted, report.still_running
    );
    for f in &report.failures {
        println!("    failed {f}");
    }
    println!(
        "  advice: {} refusals said what would fit instead ({}; {} of them once the fish has coasted on, of which {} were accepted then), {} said none; taken, {} were accepted and {} succeeded",
        report.advice_given,
        report
            .advice_by_kind
            .iter()
            .map(|(kind, n)| format!("{n} {kind}"))
            .collect::<Vec<_>>()
            .join(", "),
        report.advice_deferred,
        report.advice_deferred_accepted,
        report.refused_without_advice,
        report.advice_accepted,
        report.advice_succeeded
    );
    println!(
        "  plans: {} missions planned again ({} re-plans in all) when the fish parted from its plan by over {} m",
        report.replanned_missions,
        report.replans,
        shoal_missions::executor::REPLAN_TOLERANCE_M
    );
    println!(
        "  turns: {} measured, error p50/p90 {:.1}/{:.1} deg on the settled mean heading; \
         p90 {:.1} deg over the {} that touched no wall",
        report.turns_measured,
        report.turn_error_deg_p50,
        report.turn_error_deg_p90,
        report.turn_error_deg_p90_clear_of_walls,
        report.turns_measured - report.turns_touching_a_wall
    );
    println!(
        "  gotos: {} measured, arrival error p50/p90 {:.3}/{:.3} m, speed at arrival p50 {:.3} m/s",
        report.gotos_measured,
        report.goto_error_m_p50,
        report.goto_error_m_p90,
        report.goto_speed_m_s_p50
    );
    println!(
        "  walls: {:.1} s touching, {:.1} s with O' outside the {:.2} m margin (fish-seconds)",
        report.wall_contact_s, report.outside_margin_s, tank.margin_m
    );
    println!("    in {} touches:", report.wall_touches);
    for (cause, seconds) in &report.wall_contact_by_cause {
        println!("    {seconds:5.1} s {cause}");
    }
    println!("  came to rest facing a wall with under 0.3 m of room:");
    for (cause, n) in &report.came_to_rest_facing_a_wall {
        println!("    {n:5} {cause}");
    }
    println!(
        "  twin vs true pose: p50/p95 {:.1}/{:.1} mm over {} states",
        report.twin_error_mm_p50, report.twin_error_mm_p95, report.twin_pairs
    );
    println!(
        "  twin vs tracker, paired by time before each correction: p50/p95 {:.1}/{:.1} mm, {:.1}/{:.1} deg over {} poses",
        report.residual_mm_p50,
        report.residual_mm_p95,
        report.residual_heading_deg_p50,
        report.residual_heading_deg_p95,
        residuals
    );
    if let Some(frames) = report.fish_contact_frames {
        println!(
            "  fish and fish: closest midlines {}, {frames} fish-frames of contact ({:.2} fish-s)",
            report
                .closest_fish_m
                .map_or("never within 0.7 m".to_string(), |g| format!("{g:.3} m")),
            frames as f64 * 0.02
        );
    }
    for (cause, seconds) in &report.fish_contact_by_cause {
        println!("    {seconds:5.2} s {cause}");
    }
    println!("{}", serde_json::to_string(report)?);
    Ok(())
}
