//! The executor's core: every mission's state and every decision about it,
//! with no I/O and no clock of its own.
//!
//! It is fed plain values (a submission, a pose, a link status, the bridge's
//! answer to a command, the time) and says what should happen as
//! [`Effect`]s (publish this mission, send this gait, write the journal,
//! answer that request), which the service ([`crate::service`]) carries out on
//! Zenoh and on disk. The shape is that of quinn-proto and str0m: a state
//! machine the network is plugged into, so its rules (who replaces whom, what
//! fails a mission, what the e-stop refuses, what a restart does) are unit
//! tested with plain values in no time, and the end-to-end tests are left to
//! prove the plumbing.
//!
//! Time is an argument: `now_s`, seconds on the service's clock (wall-clock
//! seconds that never step back; see `service::Clock`), used for the
//! missions' stamps, the controllers and the age of poses alike.
//!
//! # Submissions and the fence
//! A submission is checked ([`Executor::admit`]) and given a [`Ticket`]; when
//! the fence must judge it, the executor asks for its flights
//! ([`Effect::Fly`]: the service flies it on the fish's twins, a Zenoh query of
//! up to `predict_timeout`, while the control ticks go on) and takes them back
//! in [`Executor::fenced`]. Submissions take effect in the order they were
//! admitted for any fish they share (a stop asked after a swim is never
//! overtaken by that swim's slower prediction), and one is flown only once no
//! earlier submission of its fish is pending, so its flight starts from the
//! fish as it is then; those for other fish do not wait. The checks are made
//! again when a submission takes effect, and an e-stop refuses every pending
//! submission but a stop at once.

use std::collections::{BTreeMap, VecDeque};

use shoal_pilot::control::MeanHeading;
use shoal_pilot::plan::PlanRunner;
use shoal_pilot::{Pose, Step};
use shoal_proto::messages::{
    CmdOutcome, CmdState, Estop, EstopLatch, FenceVerdict, LinkState, LinkStatus, Mission,
    MissionRequest, MissionState, MissionSubmit, ObservedPose, Plan, Reservation, TwinSnapshot,
};
use shoal_proto::{FishId, Gait};

use crate::service::MissionsConfig;
use crate::validate::{validate, MissionError};

/// What the executor asks the service to do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Put the mission's new state on `shoal/fish/{id}/mission`.
    Publish(Mission),
    /// Put the e-stop latch on `shoal/missions/estop` and keep it beside the
    /// journal (a latch survives a restart).
    PublishLatch(EstopLatch),
    /// Write these missions to the journal (all of them, in creation order).
    /// If that fails, tell [`Executor::journal_failed`]: the next tick tries
    /// again.
    SaveJournal(Vec<Mission>),
    /// Send `gait` to `fish` through its bridge and hand the outcome to
    /// [`Executor::cmd_done`] with `mission` and `first`.
    Command {
        mission: String,
        fish: FishId,
        gait: Gait,
        first: bool,
    },
    /// Fly the submission of this ticket on each fish's live twin (or from
    /// rest at its pose, if given, when no twin answers), and hand the
    /// flights to [`Executor::fenced`].
    Fly {
        ticket: Ticket,
        mission: MissionRequest,
        fish: FishPoses,
        /// Where the fleet's other fish are to be meanwhile: the plans keep
        /// clear of them (the fish of one submission are planned one after
        /// another, each also clear of those planned before it).
        avoid: Vec<Reservation>,
    },
    /// Answer the submission of this ticket.
    Reply(Ticket, Result<Vec<Mission>, MissionError>),
}

/// The fish of a submission, each with its last fresh pose (None: none).
pub type FishPoses = Vec<(FishId, Option<Pose>)>;

/// A submission admitted and not yet answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Ticket(pub u64);

/// One fish's flight of a submission, as the fence judged it.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    pub verdict: FenceVerdict,
    /// The plan the planner chose for it, if it fits.
    pub plan: Option<Plan>,
    /// Where the flight takes the fish: the running geofence allows the
    /// mission that much.
    pub planned: Envelope,
}

/// What the running geofence allows a mission: how far outside the tank's
/// margin rectangle its accepted flight takes O' (0: never), and whether the
/// twin predicts it touches a wall (a way back may brush one).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Envelope {
    pub beyond_m: f64,
    pub touches_a_wall: bool,
}

impl Envelope {
    /// The envelope of a mission renewed in place: both flights'.
    fn and(self, other: Self) -> Self {
        Self {
            beyond_m: self.beyond_m.max(other.beyond_m),
            touches_a_wall: self.touches_a_wall || other.touches_a_wall,
        }
    }
}

/// The fence's word, per fish in the submission's order (None: that fish
/// could not be judged, having neither a twin nor a pose), or why the
/// submission could not be flown at all.
pub type Flights = Result<Vec<Option<Flight>>, MissionError>;

/// What the executor knows of one fish.
#[derive(Default)]
struct FishState {
    /// The twin's pose and when it came.
    twin: Option<(Pose, f64)>,
    /// The twin's forward speed then (m/s, smoothed over ~0.5 s).
    twin_speed_m_s: f64,
    /// The twin's heading over its last second: a turn is measured from the
    /// way the fish is going, not from its head's swing.
    heading: MeanHeading,
    observed: Option<(Pose, f64)>,
    link: Option<(LinkState, Option<String>)>,
    /// When the fish last said hello, by its bridge's clock.
    last_hello_s: Option<f64>,
    /// The fish's running or queued mission.
    active: Option<String>,
    /// The plan of its last mission that succeeded (its path, and when the
    /// path's time 0 was): a swim's fish glides on along it after the swim
    /// has ended, and is reserved there until the path's end.
    coasting: Option<(Vec<shoal_proto::messages::PathPoint>, f64)>,
}

/// A mission that has not finished.
struct Active {
    /// The mission's plan under way (one step, its own controller, when it
    /// was not planned).
    ctl: PlanRunner,
    /// Last gait sent, so a final stop is not sent twice.
    last_sent: Option<Gait>,
    /// Said when it succeeds (a swim the fence cut short says so).
    note: Option<String>,
    /// How far outside the geofence (the margin's rectangle) the fish's O'
    /// was when the mission first saw it (0 inside).
    start_beyond_m: Option<f64>,
    /// Where the accepted flight was predicted to take it: the way back
    /// from a wall may brush it, and the fence allowed that.
    planned: Envelope,
    /// The plan's predicted path (times from when the mission started
    /// running, or was last planned again), to tell when the fish parts
    /// from it; and when its time 0 was.
    plan_path: Vec<shoal_proto::messages::PathPoint>,
    plan_from_s: Option<f64>,
    /// A re-plan asked for and not answered yet; no new one before this
    /// time (one that found nothing is not asked again at once).
    replanning: Option<Ticket>,
    replan_after_s: f64,
    /// The fish's mean heading when the mission was accepted: a turn asked
    /// again is the rest of the turn from there.
    start_heading_deg: Option<f64>,
}

/// How a fish with its tail straight slows: the twin's drag is quadratic, so
/// from v0 it covers GLIDE_LENGTH_M ln(1 + v0 t / GLIDE_LENGTH_M) in t (a
/// 0.2 m/s fish glides ~0.7 m before it is down to 0.02 m/s, as the
/// predictor's coasts do).
const GLIDE_LENGTH_M: f64 = 0.3;
/// Slower than this, a fish is reserved at rest where it is.
const GLIDE_REST_M_S: f64 = 0.02;

/// Where a fish with no plan is to be: gliding on straight along `heading_deg`
/// from `p` at `speed_m_s` until it slows to rest (a point every 0.5 s), or
/// at rest there.
fn gliding(fish: FishId, p: Pose, heading_deg: f64, speed_m_s: f64) -> Reservation {
    if speed_m_s <= GLIDE_REST_M_S {
        return Reservation::at_rest(fish, p.x_m, p.y_m, heading_deg);
    }
    let (s, c) = heading_deg.to_radians().sin_cos();
    let l = GLIDE_LENGTH_M;
    let rest_s = l * (1.0 / GLIDE_REST_M_S - 1.0 / speed_m_s);
    let steps = (rest_s / 0.5).ceil().clamp(1.0, 120.0) as usize;
    let path = (0..=steps)
        .map(|k| {
            let t = rest_s * k as f64 / steps as f64;
            let d = l * (1.0 + speed_m_s * t / l).ln();
            shoal_proto::messages::PathPoint {
                t_s: t,
                x_m: p.x_m + d * c,
                y_m: p.y_m + d * s,
                mean_heading_deg: heading_deg,
                speed_m_s: speed_m_s / (1.0 + speed_m_s * t / l),
            }
        })
        .collect();
    Reservation { fish, path }
}

/// A fish that parts from its plan by more than this (m) has it planned
/// again from where it is (its twin), at most [`MAX_REPLANS`] times a
/// mission: the plan is the twin's prediction, the fish is not the twin.
pub const REPLAN_TOLERANCE_M: f64 = 0.1;
pub const MAX_REPLANS: u32 = 3;
/// After a re-plan that found nothing, the next is not asked before this.
const REPLAN_RETRY_S: f64 = 2.0;

/// The fence's word on one fish of a submission, once judged.
#[derive(Debug, Default)]
struct Judged {
    /// The cut-short swim it must run instead, and why.
    cut: Option<(MissionRequest, String)>,
    planned: Envelope,
    plan: Option<Plan>,
}

/// A submission waiting for its flights or for an earlier one of its fish.
struct Pending {
    ticket: Ticket,
    submit: MissionSubmit,
    judging: Judging,
}

enum Judging {
    /// To be flown once no earlier submission of its fish is pending.
    Waiting,
    /// Asked for ([`Effect::Fly`]).
    Flying,
    /// Flown (or not judged by the fence at all): ready to take effect.
    Flown(Flights),
}

/// The geofence's tolerance beyond the mission's envelope: the twin's error
/// over a mission and the head's recoil.
const GEOFENCE_TOLERANCE_M: f64 = 0.02;

/// The geofence: a mission that started with O' `start_beyond_m` outside the
/// margin rectangle (0: inside), and whose accepted flight was predicted to
/// go as `planned`, has broken it with O' now `beyond_m` outside. A mission
/// planned and started inside, touching no wall, fails on leaving the
/// rectangle at all; one that started in the margin (a fish that crept
/// there), or was allowed to brush a wall on its way back, fails only for
/// going further out than its envelope by more than the tolerance (a way
/// back the twin predicts brushes a wall with O' just inside the rectangle
/// takes the fish's O' to the wall too, millimetres further: `shoal up`, a
/// left 90 deg turn from the nose 3 cm off the end wall was failed so,
/// with O' at x = 1.97 m). A safety monitor of the plan: the fish is not
/// doing what was accepted.
fn geofence_broken(start_beyond_m: f64, planned: Envelope, beyond_m: f64) -> bool {
    let envelope = start_beyond_m.max(planned.beyond_m);
    let limit = if envelope > 0.0 || planned.touches_a_wall {
        envelope + GEOFENCE_TOLERANCE_M
    } else {
        0.0
    };
    beyond_m > limit
}

/// Every mission and what it is waiting for.
pub struct Executor {
    config: MissionsConfig,
    fish: BTreeMap<FishId, FishState>,
    missions: BTreeMap<String, Mission>,
    /// Creation order, for the list and for trimming history.
    order: Vec<String>,
    active: BTreeMap<String, Active>,
    next_id: u64,
    id_prefix: String,
    next_ticket: u64,
    pending: VecDeque<Pending>,
    /// Re-plans asked for ([`Effect::Fly`]), by ticket: the mission's id.
    replans: BTreeMap<Ticket, String>,
    /// Missions changed since the journal was last written (written on the
    /// next tick, so a burst of fleet changes is one write).
    dirty: bool,
    /// Set by an e-stop, cleared only by a reset: no mission but a stop starts
    /// while it is latched.
    latch: EstopLatch,
    effects: Vec<Effect>,
}

impl Executor {
    /// An executor with no missions. `id_prefix` starts every mission id
    /// (`m{prefix}-{n}`, groups `g{prefix}-{n}`); `latch` is the e-stop latch
    /// as it was left (the journal's), published at once.
    pub fn new(config: MissionsConfig, id_prefix: String, latch: EstopLatch) -> Self {
        let mut ex = Self {
            config,
            fish: BTreeMap::new(),
            missions: BTreeMap::new(),
            order: Vec::new(),
            active: BTreeMap::new(),
            next_id: 1,
            id_prefix,
            next_ticket: 1,
            pending: VecDeque::new(),
            replans: BTreeMap::new(),
            dirty: false,
            latch,
            effects: Vec::new(),
        };
        ex.effects.push(Effect::PublishLatch(ex.latch.clone()));
        ex
    }

    /// What to do, in order, since the last call.
    pub fn take_effects(&mut self) -> Vec<Effect> {
        std::mem::take(&mut self.effects)
    }

    /// Take back the missions of the journal. Any still queued or running was
    /// left so by a crash: its fish has been swimming its last gait with nobody
    /// watching the walls, so fail the mission, say why, and stop the fish.
    pub fn recover(&mut self, missions: Vec<Mission>, now_s: f64) {
        let mut left = 0;
        for mut m in missions {
            if self.missions.contains_key(&m.id) {
                continue;
            }
            if !m.state.is_final() {
                left += 1;
                let was = format!("{:?}", m.state).to_lowercase();
                m.state = MissionState::Failed;
                m.reason = Some(format!(
                    "the missions service restarted while this mission was {was}; \
                     its fish was told to stop"
                ));
                m.ended_s = Some(now_s);
                self.publish(&m);
                // Not an active mission: the stop's outcome is only logged.
                self.command(&m.id, m.fish, Gait::Stop, false);
            }
            self.order.push(m.id.clone());
            self.missions.insert(m.id.clone(), m);
        }
        if !self.missions.is_empty() {
            tracing::info!(
                "{} missions from the journal; {left} left unfinished by the last run were failed and their fish stopped",
                self.missions.len()
            );
        }
        // New ids never repeat a recovered one: the prefix (24 bits of the start
        // second) can recur, so start past the highest number under it.
        let prefix = self.id_prefix.as_str();
        let under_prefix = |id: &str| -> Option<u64> {
            let rest = id.strip_prefix('m').or_else(|| id.strip_prefix('g'))?;
            let (p, n) = rest.rsplit_once('-')?;
            (p == prefix).then(|| n.parse().ok()).flatten()
        };
        let highest = self
            .missions
            .values()
            .flat_map(|m| [Some(m.id.as_str()), m.group.as_deref()])
            .flatten()
            .filter_map(under_prefix)
            .max();
        if let Some(n) = highest {
            self.next_id = self.next_id.max(n + 1);
        }
        self.dirty = left > 0;
        self.save_journal();
    }

    /// The journal could not be written: try again on the next tick.
    pub fn journal_failed(&mut self) {
        self.dirty = true;
    }

    /// The e-stop latch as it is.
    pub fn latch(&self) -> &EstopLatch {
        &self.latch
    }

    /// The missions in creation order, of one fish and in one state if given.
    pub fn list(&self, fish: Option<FishId>, state: Option<MissionState>) -> Vec<Mission> {
        self.order
            .iter()
            .filter_map(|id| self.missions.get(id))
            .filter(|m| fish.is_none_or(|f| m.fish == f) && state.is_none_or(|s| m.state == s))
            .cloned()
            .collect()
    }

    pub fn twin(&mut self, t: &TwinSnapshot, now_s: f64) {
        let f = self.fish.entry(t.fish).or_default();
        f.twin = Some((pose(t.x_m, t.y_m, t.heading_deg), now_s));
        f.twin_speed_m_s = if t.speed_m_s.is_finite() {
            t.speed_m_s
        } else {
            0.0
        };
        f.heading.push(t.t_s, t.heading_deg);
    }

    pub fn observed(&mut self, o: &ObservedPose, now_s: f64) {
        self.fish.entry(o.fish).or_default().observed =
            Some((pose(o.x_m, o.y_m, o.heading_deg), now_s));
    }

    pub fn link(&mut self, l: LinkStatus) {
        let f = self.fish.entry(l.fish).or_default();
        // A restarted bridge has heard no hello yet: keep the one known.
        f.last_hello_s = l.last_hello_s.or(f.last_hello_s);
        f.link = Some((l.state, l.reason));
    }

    /// An e-stop: abort every mission and latch until a reset. Stopping the
    /// fish is the bridges' part (they take the e-stop themselves).
    pub fn estop(&mut self, Estop { source, reason }: Estop, now_s: f64) {
        tracing::warn!(
            "e-stop from {source}: aborting {} missions; latched until a reset",
            self.active.len()
        );
        if !self.latch.latched {
            self.latch = EstopLatch {
                latched: true,
                source: Some(source.clone()),
                reason,
                since_s: Some(now_s),
            };
            self.effects.push(Effect::PublishLatch(self.latch.clone()));
        }
        let why = format!("e-stop ({source})");
        for id in self.active.keys().cloned().collect::<Vec<_>>() {
            self.finish(&id, MissionState::Aborted, Some(why.clone()), now_s);
        }
        // Nothing asked before the e-stop starts after it, even if a reset
        // comes before its prediction does.
        let (stops, refused): (VecDeque<Pending>, VecDeque<Pending>) =
            std::mem::take(&mut self.pending)
                .into_iter()
                .partition(|p| matches!(p.submit.mission, MissionRequest::Stop));
        self.pending = stops;
        for p in refused {
            let e = MissionError::conflict(
                "mission",
                format!("{why} while this mission was being judged: it was not started"),
            );
            self.effects.push(Effect::Reply(p.ticket, Err(e)));
        }
        self.apply_ready(now_s);
    }

    /// Reset the e-stop latch; returns it as it was.
    pub fn reset_estop(&mut self) -> EstopLatch {
        let was = std::mem::take(&mut self.latch);
        if was.latched {
            tracing::warn!("e-stop latch reset: missions may start again");
        }
        self.effects.push(Effect::PublishLatch(self.latch.clone()));
        was
    }

    /// The operator aborts a mission: it ends and its fish is stopped. A
    /// finished one is returned as it is.
    pub fn abort(&mut self, id: &str, now_s: f64) -> Result<Mission, MissionError> {
        let m = self
            .missions
            .get(id)
            .ok_or_else(|| MissionError::not_found("id", format!("no mission {id}")))?;
        if m.state.is_final() {
            return Ok(m.clone());
        }
        let fish = m.fish;
        self.finish(
            id,
            MissionState::Aborted,
            Some("aborted by the operator".into()),
            now_s,
        );
        self.command(id, fish, Gait::Stop, false);
        Ok(self.missions[id].clone())
    }

    /// Check a submission and queue it: its answer comes as an
    /// [`Effect::Reply`] with the ticket returned here, once it has taken
    /// effect (after its flights, [`Effect::Fly`], if the fence judges it) or
    /// been refused.
    pub fn admit(&mut self, submit: MissionSubmit, now_s: f64) -> Result<Ticket, MissionError> {
        self.check(&submit)?;
        let ticket = Ticket(self.next_ticket);
        self.next_ticket += 1;
        let fenced = self.config.fence && !matches!(submit.mission, MissionRequest::Stop);
        let judging = if fenced {
            Judging::Waiting
        } else {
            Judging::Flown(Ok(submit.fish.iter().map(|_| None).collect()))
        };
        self.pending.push_back(Pending {
            ticket,
            submit,
            judging,
        });
        self.apply_ready(now_s);
        Ok(ticket)
    }

    /// The flights asked for by [`Effect::Fly`]: the submission takes effect
    /// now, or once the earlier submissions of its fish have. Flights for a
    /// submission no longer pending (refused by an e-stop) are dropped.
    pub fn fenced(&mut self, ticket: Ticket, flights: Flights, now_s: f64) {
        if let Some(id) = self.replans.remove(&ticket) {
            self.replanned(&id, flights, now_s);
            return;
        }
        if let Some(p) = self.pending.iter_mut().find(|p| p.ticket == ticket) {
            p.judging = Judging::Flown(flights);
        }
        self.apply_ready(now_s);
    }

    /// The bridge's answer to a command the executor asked for.
    pub fn cmd_done(
        &mut self,
        id: &str,
        first: bool,
        outcome: Result<CmdOutcome, String>,
        now_s: f64,
    ) {
        if !self.active.contains_key(id) {
            return; // the mission ended meanwhile
        }
        match outcome {
            Ok(o) if o.state == CmdState::Acked => {
                if first {
                    if let Some(m) = self.missions.get_mut(id) {
                        m.state = MissionState::Running;
                        m.started_s = Some(now_s);
                        let m = m.clone();
                        self.publish(&m);
                    }
                }
            }
            // A newer command for the same fish took its place: not a failure.
            Ok(o) if o.state == CmdState::Superseded => {}
            Ok(o) => {
                let why = o.error.unwrap_or_else(|| format!("command {:?}", o.state));
                self.finish(
                    id,
                    MissionState::Failed,
                    Some(format!("the fish did not take the command: {why}")),
                    now_s,
                );
            }
            Err(e) => self.finish(id, MissionState::Failed, Some(e), now_s),
        }
    }

    /// A control tick: step every running mission, then write the journal if
    /// anything changed.
    pub fn tick(&mut self, now_s: f64) {
        for id in self.active.keys().cloned().collect::<Vec<_>>() {
            self.step(&id, now_s);
        }
        self.save_journal();
    }

    /// The service stops: abort what is left (the fish are not stopped: a
    /// stopped missions service must not touch the fleet; their gaits go on
    /// until another mission, an e-stop or their failsafe) and write the
    /// journal.
    pub fn shut_down(&mut self, now_s: f64) {
        for id in self.active.keys().cloned().collect::<Vec<_>>() {
            self.finish(
                &id,
                MissionState::Aborted,
                Some("the missions service stopped".into()),
                now_s,
            );
        }
        let stopping = MissionError {
            error: "missions service stopping".into(),
            field: None,
            status: 503,
            instead: None,
            instead_after_s: None,
        };
        for p in std::mem::take(&mut self.pending) {
            self.effects
                .push(Effect::Reply(p.ticket, Err(stopping.clone())));
        }
        self.save_journal();
    }

    /// The checks made when a submission is admitted and again when it takes
    /// effect.
    fn check(&self, submit: &MissionSubmit) -> Result<(), MissionError> {
        if submit.fish.is_empty() {
            return Err(MissionError::bad(
                "fish",
                "a mission needs at least one fish".into(),
            ));
        }
        validate(&submit.mission, &self.config.tank)?;
        if self.latch.latched && !matches!(submit.mission, MissionRequest::Stop) {
            let l = &self.latch;
            return Err(MissionError::conflict(
                "mission",
                format!(
                    "the fleet is e-stopped ({} {}): no mission but a stop starts until \
                     an operator resets the e-stop (POST /api/fleet/estop/reset)",
                    l.source.as_deref().unwrap_or("unknown"),
                    l.reason
                        .as_deref()
                        .map(|r| format!("\"{r}\""))
                        .unwrap_or_default()
                ),
            ));
        }
        for (i, id) in submit.fish.iter().enumerate() {
            if !self.known(*id) {
                return Err(MissionError::not_found(
                    "fish",
                    format!("fish {id} is unknown: no bridge has reported it"),
                ));
            }
            if submit.fish[..i].contains(id) {
                return Err(MissionError::bad(
                    "fish",
                    format!("fish {id} is listed twice"),
                ));
            }
        }
        Ok(())
    }

    fn known(&self, id: FishId) -> bool {
        match &self.config.fleet {
            Some(fleet) => fleet.contains(&id),
            None => self.fish.get(&id).is_some_and(|f| f.link.is_some()),
        }
    }

    /// In admission order, for every pending submission with no earlier
    /// pending submission sharing a fish: ask for its flights if it has none
    /// yet (from the fish as they are now, and only while no other is being
    /// flown), or carry it out if it has them.
    fn apply_ready(&mut self, now_s: f64) {
        let mut i = 0;
        while i < self.pending.len() {
            let blocked = self.pending.iter().take(i).any(|earlier| {
                earlier
                    .submit
                    .fish
                    .iter()
                    .any(|f| self.pending[i].submit.fish.contains(f))
            });
            if blocked {
                i += 1;
                continue;
            }
            // One submission is planned at a time, so that each is planned
            // clear of the plans of those before it (their reservations).
            let planning = self
                .pending
                .iter()
                .any(|p| matches!(p.judging, Judging::Flying));
            match self.pending[i].judging {
                Judging::Flying => i += 1,
                Judging::Waiting if planning => i += 1,
                Judging::Waiting => {
                    let p = &self.pending[i];
                    let fish = p
                        .submit
                        .fish
                        .iter()
                        .map(|&f| (f, self.pose(f, now_s)))
                        .collect();
                    let avoid = self.traffic(&p.submit.fish, now_s);
                    self.effects.push(Effect::Fly {
                        ticket: p.ticket,
                        mission: p.submit.mission,
                        fish,
                        avoid,
                    });
                    self.pending[i].judging = Judging::Flying;
                    i += 1;
                }
                Judging::Flown(_) => {
                    let Some(Pending {
                        ticket,
                        submit,
                        judging: Judging::Flown(flights),
                    }) = self.pending.remove(i)
                    else {
                        break;
                    };
                    let answer = self.take_effect(submit, flights, now_s);
                    self.effects.push(Effect::Reply(ticket, answer));
                    // Those after it that waited for it are looked at next,
                    // from the same place.
                }
            }
        }
    }

    /// A submission takes effect: checked again, judged, then a drive renewed
    /// or new missions created and their first gaits sent.
    fn take_effect(
        &mut self,
        submit: MissionSubmit,
        flights: Flights,
        now_s: f64,
    ) -> Result<Vec<Mission>, MissionError> {
        self.check(&submit)?;
        let flights = flights?;
        let mut judged = Vec::new();
        for (i, &fish) in submit.fish.iter().enumerate() {
            let flight = flights.get(i).cloned().flatten();
            judged.push(self.judge(fish, submit.mission, flight)?);
        }
        if let Some(renewed) = self.renew_drives(&submit, &judged, now_s) {
            return Ok(renewed);
        }
        let group =
            (submit.fish.len() > 1).then(|| format!("g{}-{}", self.id_prefix, self.next_id));
        let mut created = Vec::new();
        let mut first_commands = Vec::new();
        for (&fish, judged) in submit.fish.iter().zip(judged) {
            let id = format!("m{}-{}", self.id_prefix, self.next_id);
            self.next_id += 1;
            // A new mission for a fish replaces its running one.
            if let Some(old) = self.fish.get(&fish).and_then(|f| f.active.clone()) {
                self.finish(
                    &old,
                    MissionState::Aborted,
                    Some(format!("replaced by mission {id}")),
                    now_s,
                );
            }
            let mission = Mission {
                id: id.clone(),
                fish,
                request: submit.mission,
                state: MissionState::Queued,
                reason: None,
                created_s: now_s,
                started_s: None,
                ended_s: None,
                group: group.clone(),
                plan: judged.plan.clone(),
                replans: 0,
            };
            // A swim the fence cut short runs the shorter duration.
            let (run, note) = match judged.cut {
                Some((run, note)) => (run, Some(note)),
                None => (submit.mission, None),
            };
            let mut ctl = match &judged.plan {
                Some(plan) => PlanRunner::new(plan.steps.clone(), self.config.control),
                None => PlanRunner::single(run, self.config.control),
            };
            let start_heading_deg = self.fish.get(&fish).and_then(|f| f.heading.mean_deg());
            if let Some(mean) = start_heading_deg {
                ctl.set_mean_heading(mean);
            }
            let first = ctl.first_gait();
            self.active.insert(
                id.clone(),
                Active {
                    ctl,
                    last_sent: None,
                    note,
                    start_beyond_m: None,
                    planned: judged.planned,
                    plan_path: judged
                        .plan
                        .as_ref()
                        .map(|p| p.path.clone())
                        .unwrap_or_default(),
                    plan_from_s: None,
                    replanning: None,
                    replan_after_s: f64::NEG_INFINITY,
                    start_heading_deg,
                },
            );
            self.fish.entry(fish).or_default().active = Some(id.clone());
            self.insert(mission.clone());
            created.push(mission);
            first_commands.push((id, fish, first));
        }
        // On disk before any fish moves: a crash from here on leaves a journal
        // that tells the next run which fish to stop.
        self.save_journal();
        // All fish of a fleet mission get their command at once, in parallel.
        for (id, fish, gait) in first_commands {
            self.command(&id, fish, gait, true);
        }
        Ok(created)
    }

    /// The fence's verdict on one fish, as the mission it runs: as asked, a
    /// cut-short swim, or a refusal with the fence's advice.
    fn judge(
        &self,
        fish: FishId,
        mission: MissionRequest,
        flight: Option<Flight>,
    ) -> Result<Judged, MissionError> {
        let Some(Flight {
            verdict,
            plan,
            planned,
        }) = flight
        else {
            return Ok(Judged::default());
        };
        match verdict {
            FenceVerdict::Fits => Ok(Judged {
                cut: None,
                planned,
                plan,
            }),
            FenceVerdict::CutShort { duration_s, reason } => {
                let MissionRequest::Swim {
                    frequency_hz,
                    amplitude_deg,
                    bias_deg,
                    distance_m,
                    ..
                } = mission
                else {
                    return Err(MissionError::conflict(
                        "mission",
                        format!(
                            "fish {fish}: the fence cut short a mission that is not a swim: {reason}"
                        ),
                    ));
                };
                let run = MissionRequest::Swim {
                    frequency_hz,
                    amplitude_deg,
                    bias_deg,
                    duration_s: Some(duration_s),
                    distance_m,
                };
                Ok(Judged {
                    cut: Some((run, format!("fish {fish}: {reason}"))),
                    planned,
                    plan,
                })
            }
            FenceVerdict::Refused {
                reason,
                advice,
                instead,
                instead_after_s,
            } => {
                let t = &self.config.tank;
                Err(MissionError::conflict(
                    "fish",
                    format!(
                        "fish {fish}: {reason} (the tank is {} x {} m, margin {} m); {}",
                        t.length_m,
                        t.width_m,
                        t.margin_m,
                        advice.unwrap_or_else(|| {
                            "no turn or goto was found that fits from here: stop the fish and let it come to rest".into()
                        })
                    ),
                )
                .instead_after(instead, instead_after_s))
            }
        }
    }

    /// A drive for fish that are all driving already renews their drives in
    /// place (same missions, new parameters, the lease started again) and
    /// returns them; anything else is a new mission (None).
    fn renew_drives(
        &mut self,
        submit: &MissionSubmit,
        judged: &[Judged],
        now_s: f64,
    ) -> Option<Vec<Mission>> {
        if !matches!(submit.mission, MissionRequest::Drive { .. }) {
            return None;
        }
        let driving: Vec<String> = submit
            .fish
            .iter()
            .filter_map(|fish| self.fish.get(fish).and_then(|f| f.active.clone()))
            .filter(|id| self.active.get(id).is_some_and(|a| a.ctl.is_drive()))
            .collect();
        if driving.len() != submit.fish.len() {
            return None;
        }
        let mut renewed = Vec::new();
        for (id, judged) in driving.iter().zip(judged) {
            let Some(active) = self.active.get_mut(id) else {
                continue;
            };
            let gait = active.ctl.renew(submit.mission, now_s);
            active.planned = active.planned.and(judged.planned);
            let Some(m) = self.missions.get_mut(id) else {
                continue;
            };
            let changed = m.request != submit.mission;
            m.request = submit.mission;
            let (m, fish) = (m.clone(), m.fish);
            if changed {
                self.publish(&m);
            }
            if let Some(gait) = gait {
                self.command(id, fish, gait, false);
            }
            renewed.push(m);
        }
        Some(renewed)
    }

    fn insert(&mut self, mission: Mission) {
        self.order.push(mission.id.clone());
        self.missions.insert(mission.id.clone(), mission.clone());
        // Trim finished missions beyond the history length.
        while self.order.len() > self.config.history {
            let oldest = &self.order[0];
            if !self
                .missions
                .get(oldest)
                .is_some_and(|m| m.state.is_final())
            {
                break;
            }
            let oldest = self.order.remove(0);
            self.missions.remove(&oldest);
        }
        self.publish(&mission);
    }

    /// Publish a mission's new state (and note it for the journal).
    fn publish(&mut self, m: &Mission) {
        self.dirty = true;
        self.effects.push(Effect::Publish(m.clone()));
    }

    fn command(&mut self, mission: &str, fish: FishId, gait: Gait, first: bool) {
        if let Some(a) = self.active.get_mut(mission) {
            a.last_sent = Some(gait);
        }
        self.effects.push(Effect::Command {
            mission: mission.to_string(),
            fish,
            gait,
            first,
        });
    }

    fn save_journal(&mut self) {
        if !self.dirty {
            return;
        }
        self.dirty = false;
        let list = self
            .order
            .iter()
            .filter_map(|id| self.missions.get(id))
            .cloned()
            .collect();
        self.effects.push(Effect::SaveJournal(list));
    }

    fn finish(&mut self, id: &str, state: MissionState, reason: Option<String>, now_s: f64) {
        let ended = self.active.remove(id);
        let Some(m) = self.missions.get_mut(id) else {
            return;
        };
        if m.state.is_final() {
            return;
        }
        m.state = state;
        m.reason = reason;
        m.ended_s = Some(now_s);
        let m = m.clone();
        if let Some(f) = self.fish.get_mut(&m.fish) {
            if f.active.as_deref() == Some(id) {
                f.active = None;
            }
            // A fish that failed or was aborted is stopped: its plan's
            // coast no longer says where it goes.
            f.coasting = ended
                .filter(|a| state == MissionState::Succeeded && !a.plan_path.is_empty())
                .map(|a| {
                    let from = a.plan_from_s.unwrap_or(now_s);
                    (a.plan_path, from)
                });
        }
        tracing::info!(mission = %m.id, fish = %m.fish, "mission {:?}{}", m.state, m.reason.as_deref().map(|r| format!(": {r}")).unwrap_or_default());
        self.publish(&m);
    }

    /// Where the fish other than `except` are to be: each one's running
    /// mission's plan from now on, else its last swim's coast, else (no
    /// plan) gliding on from where it is ([`gliding`]). What
    /// a new plan keeps clear of (the reservations of issue 29).
    pub fn traffic(&self, except: &[FishId], now_s: f64) -> Vec<Reservation> {
        let mut out = Vec::new();
        for (&id, f) in &self.fish {
            if except.contains(&id) {
                continue;
            }
            let planned = f
                .active
                .as_ref()
                .and_then(|m| self.active.get(m))
                .filter(|a| !a.plan_path.is_empty());
            let coasting = f
                .coasting
                .as_ref()
                .filter(|(path, from)| path.last().is_some_and(|p| now_s - from < p.t_s));
            if let Some(a) = planned {
                let ago = now_s - a.plan_from_s.unwrap_or(now_s);
                out.push(Reservation::of_path(id, &a.plan_path, ago));
            } else if let Some((path, from)) = coasting {
                out.push(Reservation::of_path(id, path, now_s - from));
            } else if let Some(p) = self.pose(id, now_s) {
                // No plan says where it goes (a stop, a mission that failed
                // or was aborted, no mission): it glides on, straight.
                let heading = f.heading.mean_deg().unwrap_or(p.heading_deg);
                out.push(gliding(id, p, heading, f.twin_speed_m_s));
            }
        }
        out
    }

    /// Where a fish is: its twin's pose (assimilated: the tracker's poses
    /// corrected into it, without their noise, and what the fence's
    /// predictions flew the controller on), else the camera's if recent.
    fn pose(&self, fish: FishId, now_s: f64) -> Option<Pose> {
        let f = self.fish.get(&fish)?;
        let max_age = self.config.pose_max_age.as_secs_f64();
        let fresh =
            |p: &Option<(Pose, f64)>| p.filter(|(_, t)| now_s - t <= max_age).map(|(p, _)| p);
        fresh(&f.twin).or_else(|| fresh(&f.observed))
    }

    /// One control tick of one mission: link loss and the geofence fail it
    /// and stop the fish; else its controller says what to send.
    fn step(&mut self, id: &str, now_s: f64) {
        let Some(m) = self.missions.get(id) else {
            return;
        };
        if m.state != MissionState::Running {
            return;
        }
        let fish = m.fish;
        let started_s = m.started_s;
        // A stop is already what the geofence would do: a fish coasting
        // past the fence while it stops is not a failed stop.
        let stopping = matches!(m.request, MissionRequest::Stop);
        if let Some((LinkState::Lost, reason)) = self.fish.get(&fish).and_then(|f| f.link.clone()) {
            let why = format!("link to fish {fish} lost: {}", reason.unwrap_or_default());
            self.fail_and_stop(id, fish, why, now_s);
            return;
        }
        // A hello after the mission started (its first command acked) is a
        // fish that rebooted or failsafed since: the gait is gone. (By
        // times, not by a count: the link status that reports a hello may
        // come after a mission started just after it.)
        let hello_s = self.fish.get(&fish).and_then(|f| f.last_hello_s);
        if hello_s.zip(started_s).is_some_and(|(h, s)| h > s) && !stopping {
            let why = format!(
                "fish {fish} restarted mid-mission (it said hello: a reboot or a link restart) \
                 and runs no gait until commanded"
            );
            self.fail_and_stop(id, fish, why, now_s);
            return;
        }
        let pose = self.pose(fish, now_s);
        if let Some(p) = pose.filter(|_| !stopping) {
            if let Some(why) = self.geofence(id, fish, p) {
                self.fail_and_stop(id, fish, why, now_s);
                return;
            }
        }
        if let Some(p) = pose.filter(|_| !stopping) {
            self.check_plan(id, fish, p, now_s);
        }
        let Some(active) = self.active.get_mut(id) else {
            return;
        };
        match active.ctl.step(now_s, pose) {
            Step::Run(None) => {}
            Step::Run(Some(gait)) => self.command(id, fish, gait, false),
            Step::Done(gait) => {
                let resend = active.last_sent != Some(gait);
                let note = active.note.take();
                self.finish(id, MissionState::Succeeded, note, now_s);
                if resend {
                    self.command(id, fish, gait, false);
                }
            }
            Step::Fail(why) => self.fail_and_stop(id, fish, why, now_s),
        }
    }

    /// Whether the fish at `p` has parted from its mission's plan by more
    /// than [`REPLAN_TOLERANCE_M`]: if so, ask for a new plan from where it
    /// is ([`Effect::Fly`], answered in [`Executor::fenced`]). Turns and
    /// gotos only (a swim or a drive is what it is); a turn is asked again
    /// for what is left of it, from the heading it started on.
    fn check_plan(&mut self, id: &str, fish: FishId, p: Pose, now_s: f64) {
        let Some(m) = self.missions.get(id) else {
            return;
        };
        let (request, replans) = (m.request, m.replans);
        let mean_now = self.fish.get(&fish).and_then(|f| f.heading.mean_deg());
        let Some(active) = self.active.get_mut(id) else {
            return;
        };
        if active.plan_path.is_empty()
            || active.replanning.is_some()
            || now_s < active.replan_after_s
            || replans >= MAX_REPLANS
        {
            return;
        }
        let from = *active.plan_from_s.get_or_insert(now_s);
        let Some(want) = point_at(&active.plan_path, now_s - from) else {
            return;
        };
        if (want.0 - p.x_m).hypot(want.1 - p.y_m) <= REPLAN_TOLERANCE_M {
            return;
        }
        let again = match request {
            MissionRequest::Goto { .. } => request,
            MissionRequest::Turn {
                direction,
                angle_deg,
            } => {
                let (Some(start), Some(now)) = (active.start_heading_deg, mean_now) else {
                    return;
                };
                let left = start + direction.sign() * angle_deg - now;
                if left.abs() < self.config.control.turn_tolerance_deg {
                    return;
                }
                MissionRequest::Turn {
                    direction: if left > 0.0 {
                        shoal_proto::TurnDirection::Left
                    } else {
                        shoal_proto::TurnDirection::Right
                    },
                    angle_deg: left.abs().min(360.0),
                }
            }
            _ => return,
        };
        let ticket = Ticket(self.next_ticket);
        self.next_ticket += 1;
        active.replanning = Some(ticket);
        self.replans.insert(ticket, id.to_string());
        tracing::info!(mission = %id, fish = %fish, "the fish parted from its plan by over {REPLAN_TOLERANCE_M} m: planning again");
        // Its reservation is renewed with the new plan; meanwhile the
        // others keep theirs.
        let avoid = self.traffic(&[fish], now_s);
        self.effects.push(Effect::Fly {
            ticket,
            mission: again,
            fish: vec![(fish, Some(p))],
            avoid,
        });
    }

    /// A re-plan's answer: the mission runs the new plan from here (its
    /// first gait at once), or, if none fits, goes on with the one it has
    /// (the geofence still guards it).
    fn replanned(&mut self, id: &str, flights: Flights, now_s: f64) {
        let mean_now = self
            .missions
            .get(id)
            .and_then(|m| self.fish.get(&m.fish))
            .and_then(|f| f.heading.mean_deg());
        let control = self.config.control;
        let Some(active) = self.active.get_mut(id) else {
            return; // ended meanwhile
        };
        active.replanning = None;
        let plan = match flights {
            Ok(f) => match f.into_iter().next().flatten() {
                Some(Flight {
                    verdict: FenceVerdict::Fits,
                    plan: Some(plan),
                    ..
                }) => Some(plan),
                _ => None,
            },
            Err(_) => None,
        };
        let Some(plan) = plan else {
            active.replan_after_s = now_s + REPLAN_RETRY_S;
            return;
        };
        let mut ctl = PlanRunner::new(plan.steps.clone(), control);
        if let Some(mean) = mean_now {
            ctl.set_mean_heading(mean);
        }
        let first = ctl.first_gait();
        ctl.started_with(first);
        active.ctl = ctl;
        active.plan_path = plan.path.clone();
        active.plan_from_s = Some(now_s);
        let Some(m) = self.missions.get_mut(id) else {
            return;
        };
        m.plan = Some(plan);
        m.replans += 1;
        let (m, fish) = (m.clone(), m.fish);
        self.publish(&m);
        self.command(id, fish, first, false);
    }

    /// Why the mission's fish at `p` has broken the geofence, if it has.
    fn geofence(&mut self, id: &str, fish: FishId, p: Pose) -> Option<String> {
        let t = self.config.tank;
        let beyond = t.beyond_margin(p.x_m, p.y_m);
        let active = self.active.get_mut(id)?;
        let start = *active.start_beyond_m.get_or_insert(beyond.max(0.0));
        let planned = active.planned;
        if !geofence_broken(start, planned, beyond) {
            return None;
        }
        let envelope = start.max(planned.beyond_m);
        Some(format!(
            "geofence: fish {fish} at ({:.2}, {:.2}) m left the tank area {:.2}..{:.2} x {:.2}..{:.2} m{}",
            p.x_m,
            p.y_m,
            t.margin_m,
            t.length_m - t.margin_m,
            t.margin_m,
            t.width_m - t.margin_m,
            if envelope > 0.0 || planned.touches_a_wall {
                format!(
                    " further than the {envelope:.3} m beyond it the mission started or was planned at{}",
                    if planned.touches_a_wall { " (brushing a wall)" } else { "" }
                )
            } else {
                String::new()
            }
        ))
    }

    fn fail_and_stop(&mut self, id: &str, fish: FishId, why: String, now_s: f64) {
        self.finish(id, MissionState::Failed, Some(why), now_s);
        self.command(id, fish, Gait::Stop, false);
    }
}

/// Where a path is at `t_s` (x, y), linearly between its points (its last
/// point after its end); None for no path.
fn point_at(path: &[shoal_proto::messages::PathPoint], t_s: f64) -> Option<(f64, f64)> {
    let last = path.last()?;
    if t_s >= last.t_s {
        return Some((last.x_m, last.y_m));
    }
    let i = path.iter().position(|q| q.t_s >= t_s)?;
    if i == 0 {
        return Some((path[0].x_m, path[0].y_m));
    }
    let (a, b) = (&path[i - 1], &path[i]);
    let f = ((t_s - a.t_s) / (b.t_s - a.t_s).max(1e-9)).clamp(0.0, 1.0);
    Some((a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m)))
}

fn pose(x_m: f64, y_m: f64, heading_deg: f64) -> Pose {
    Pose {
        x_m,
        y_m,
        heading_deg,
    }
}

#[cfg(test)]
mod tests;
