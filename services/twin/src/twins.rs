//! The twin service's core: every fish's [`Lockstep`], what it is fed and
//! what it publishes, with no I/O and no clock.
//!
//! It takes servo batches, telemetry and observations in the order they
//! arrived, each with the moment it arrived ([`Now`]), and the predict tick;
//! it says what to publish as [`TwinOutput`]s. The Zenoh shell
//! ([`crate::service`]) carries them out on publishers; the virtual fleet
//! (`shoal-scenario`) hands them straight to the missions executor and the
//! log. The rules live here once: where a twin starts (its checkpoint, the
//! tracker's first sight of its fish), how its states are stamped with the
//! wall time they describe, how observations are paired with them and
//! correct them (the estimator), and what is published while the fish is
//! silent (the twin's own projection).

use std::collections::{BTreeMap, VecDeque};

use shoal_proto::clock::Now;
use shoal_proto::messages::{
    ObservedPose, ServoBatch, Telemetry, TwinAssimilation, TwinAt, TwinMoment, TwinPlacement,
    TwinResidual, TwinSnapshot, TwinSource,
};
use shoal_proto::FishId;

use crate::history::{self, History, NotKnown};
use crate::lockstep::{Lockstep, LockstepError, Predictor};
use crate::scene::{scene_update, SceneUpdate};
use crate::service::TwinConfig;
use shoal_twin::lockstep::ServiceCheckpoint;

/// What the core asks its shell to publish, in this order.
#[derive(Debug, Clone)]
pub enum TwinOutput {
    /// A new twin's effective parameters (`twin/params`, latched).
    Params(FishId, shoal_twin::FishParams),
    /// The twin now (`twin`): carried forward from the last servo sample to
    /// the moment it is published, with that moment in it (a now-cast).
    Twin(TwinSnapshot),
    /// The twin at a servo sample the fish reported (`twin/confirmed`).
    Confirmed(TwinSnapshot),
    /// Every `scene_every`-th state, drawn for Foxglove (`scene`).
    Scene(FishId, SceneUpdate),
    /// The twin minus an observation, before the correction (`twin/residual`).
    Residual(TwinResidual),
    /// A new twin moved to where the tracker saw its fish (`twin/placed`).
    Placed(FishId, TwinPlacement),
    /// An observation the estimator took or gated out (`twin/assimilated`).
    Assimilated(FishId, TwinAssimilation),
}

/// A twin state with the wall time it describes, for residuals.
#[derive(Debug, Clone, Copy)]
struct Stamped {
    wall_s: f64,
    x_m: f64,
    y_m: f64,
    heading_deg: f64,
}

struct Fish {
    lockstep: Lockstep,
    /// When the last batch arrived (for the silence check) and the wall time of
    /// its last sample.
    last_batch_at: Now,
    last_sample_wall_s: f64,
    /// The projection from the last confirmed state that the now-casts are
    /// taken from (made at the first one after a batch, advanced forward
    /// only; the next batch drops it).
    predictor: Option<Predictor>,
    /// The latest now-cast published, for the queryable.
    latest: TwinSnapshot,
    /// Every confirmed state of the last `history_s`, for `twin?at=`.
    past: History,
    /// When the last observation the estimator took was made.
    last_observation_s: Option<f64>,
    /// Recent states (2 s) and observations not yet matched, for residuals.
    history: VecDeque<Stamped>,
    pending_obs: VecDeque<ObservedPose>,
    /// The latest observation since the last servo batch, to place a twin
    /// still at its start with (`place_from_observation`).
    unplaced: Option<ObservedPose>,
    published: u64,
    /// The planner's motion primitives for this fish's model, flown the
    /// first time a prediction needs them (tens of milliseconds).
    library: std::sync::OnceLock<Option<std::sync::Arc<shoal_pilot::plan::Library>>>,
}

/// Every fish's twin.
pub struct Twins {
    config: TwinConfig,
    fleet: BTreeMap<FishId, Fish>,
    /// Checkpoints to resume from, taken by each fish's first batch.
    resume: BTreeMap<FishId, ServiceCheckpoint>,
    /// The latest observation of each fish that has no twin yet: where its twin
    /// starts (`LockstepOptions::start_from_observed`).
    seen: BTreeMap<FishId, ObservedPose>,
    out: Vec<TwinOutput>,
}

/// What a prediction of one fish starts from: its twin projected to when a
/// mission's first command reaches the fish, and its mean heading.
pub struct FlightFrom {
    pub projected: Predictor,
    /// The planner's primitives for the fish's model (None: they could not
    /// be flown; the planner then searches without its lattice).
    pub library: Option<std::sync::Arc<shoal_pilot::plan::Library>>,
    /// Seconds ahead of the last confirmed state to fly from.
    pub lead_s: f64,
    pub mean_heading_deg: Option<f64>,
}

/// How far past a fish's last servo sample `twin?at=` predicts (s).
pub const MAX_AHEAD_S: f64 = 60.0;

/// Why the twin cannot say where a fish was or will be at a moment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TwinAtError {
    #[error("fish {0} has no twin yet: no servo samples seen")]
    NoTwin(FishId),
    #[error(transparent)]
    NotKnown(#[from] NotKnown),
    #[error(
        "{at_s:.3} (UNIX s) is {ahead_s:.1} s past fish {fish}'s last servo sample: the twin predicts at most {MAX_AHEAD_S:.0} s ahead"
    )]
    TooFar {
        fish: FishId,
        at_s: f64,
        ahead_s: f64,
    },
}

/// How long after a prediction a mission's first command takes effect on the
/// fish: the missions service's query and the radio (one command frame at
/// 960 B/s, the ack wait), ~0.1 s.
pub const COMMAND_LEAD_S: f64 = 0.1;

pub use shoal_proto::angle::wrap_deg;

impl Twins {
    /// Refuses parameters the model cannot run.
    pub fn new(config: TwinConfig) -> Result<Self, LockstepError> {
        Lockstep::with_options(
            FishId::new(1).expect("1 is a fish id"),
            config.params.clone(),
            config.default_start,
            config.options,
        )?;
        Ok(Twins {
            config,
            fleet: BTreeMap::new(),
            resume: BTreeMap::new(),
            seen: BTreeMap::new(),
            out: Vec::new(),
        })
    }

    /// Resume these fish from their checkpoints when their first batch comes.
    pub fn resume_from(&mut self, checkpoints: BTreeMap<FishId, ServiceCheckpoint>) {
        self.resume = checkpoints;
    }

    pub fn take_outputs(&mut self) -> Vec<TwinOutput> {
        std::mem::take(&mut self.out)
    }

    pub fn config(&self) -> &TwinConfig {
        &self.config
    }

    pub fn fish(&self) -> impl Iterator<Item = FishId> + '_ {
        self.fleet.keys().copied()
    }

    /// The latest state published of `fish` (confirmed or predicted).
    pub fn latest(&self, fish: FishId) -> Option<&TwinSnapshot> {
        self.fleet.get(&fish).map(|f| &f.latest)
    }

    pub fn lockstep(&self, fish: FishId) -> Option<&Lockstep> {
        self.fleet.get(&fish).map(|f| &f.lockstep)
    }

    /// The twin's effective parameters as published on `twin/params`.
    pub fn params_json(&self, fish: FishId) -> Option<Vec<u8>> {
        self.fleet
            .get(&fish)
            .map(|f| serde_json::to_vec(f.lockstep.twin().params()).unwrap_or_default())
    }

    /// Every fish's checkpoint, stamped `now`.
    pub fn checkpoints(&self, now: Now) -> Vec<(FishId, ServiceCheckpoint)> {
        self.fleet
            .iter()
            .map(|(id, f)| {
                (
                    *id,
                    ServiceCheckpoint {
                        saved_s: now.wall_s,
                        checkpoint: f.lockstep.checkpoint(),
                    },
                )
            })
            .collect()
    }

    /// Where a prediction of `fish` asked at `now` starts: the last confirmed
    /// state is from the last report, which is already old, and a mission's
    /// first command reaches the fish later still: fly from the twin
    /// projected to then (a gliding fish is centimetres further on).
    pub fn flight_from(&self, fish: FishId, now: Now) -> Result<FlightFrom, String> {
        let f = self
            .fleet
            .get(&fish)
            .ok_or_else(|| format!("fish {fish} has no twin yet: no servo samples seen"))?;
        let library = f
            .library
            .get_or_init(|| {
                let params = f.lockstep.twin().params();
                let setup = shoal_pilot::predict::FlightSetup::default();
                match shoal_pilot::plan::Library::new(params, &setup) {
                    Ok(l) => Some(std::sync::Arc::new(l)),
                    Err(e) => {
                        tracing::warn!(fish = %fish, "no motion primitives for the planner: {e}");
                        None
                    }
                }
            })
            .clone();
        Ok(FlightFrom {
            projected: f.lockstep.predictor(),
            library,
            lead_s: now.since_s(f.last_batch_at) + self.config.link_delay_s + COMMAND_LEAD_S,
            mean_heading_deg: f.mean_heading_deg(),
        })
    }

    /// The twin of `fish` at each of `moments` (UNIX seconds, ascending):
    /// from its history (interpolated between confirmed states), or, past
    /// its last servo sample, predicted from the live twin with the gait it
    /// runs held (the now-cast's projection, up to [`MAX_AHEAD_S`]).
    pub fn twin_at(&self, fish: FishId, moments: &[f64]) -> Result<Vec<TwinAt>, TwinAtError> {
        let f = self.fleet.get(&fish).ok_or(TwinAtError::NoTwin(fish))?;
        let newest = f.past.span().map(|(_, to)| to);
        let mut ahead: Option<Predictor> = None;
        moments
            .iter()
            .map(|&at_s| match newest {
                Some(last) if at_s > last => {
                    let ahead_s = at_s - f.last_sample_wall_s;
                    if ahead_s > MAX_AHEAD_S {
                        return Err(TwinAtError::TooFar {
                            fish,
                            at_s,
                            ahead_s,
                        });
                    }
                    let p = ahead.get_or_insert_with(|| f.lockstep.predictor());
                    Ok(history::predicted(&p.state_at(ahead_s), at_s, ahead_s))
                }
                _ => Ok(f.past.at(at_s)?),
            })
            .collect()
    }

    /// Bytes every fish's history takes.
    pub fn history_bytes(&self) -> usize {
        self.fleet.values().map(|f| f.past.bytes()).sum()
    }

    /// A servo batch arrived at `now`.
    pub fn on_servo(&mut self, batch: &ServoBatch, now: Now) {
        let id = batch.fish;
        if !self.fleet.contains_key(&id) {
            match self.new_fish(id, now) {
                Ok(mut f) => {
                    self.out
                        .push(TwinOutput::Params(id, f.lockstep.twin().params().clone()));
                    if let Some(o) = self.seen.remove(&id) {
                        f.place_from_observation(&o, &mut self.out);
                    }
                    self.fleet.insert(id, f);
                }
                Err(e) => {
                    tracing::error!(fish = %id, "cannot start its twin: {e}");
                    return;
                }
            }
        }
        let scene_every = self.config.scene_every;
        let link_delay_s = self.config.link_delay_s;
        let Some(fish) = self.fleet.get_mut(&id) else {
            return;
        };
        let states = match fish.lockstep.on_servo(batch) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(fish = %id, "servo batch refused: {e}");
                return;
            }
        };
        fish.last_batch_at = now;
        let last_tick = batch.first_tick + batch.servo_deg.len() as u64 - 1;
        fish.last_sample_wall_s = now.wall_s - link_delay_s;
        fish.predictor = None;
        for s in states {
            let wall = fish.last_sample_wall_s
                - (last_tick.saturating_sub(s.tick)) as f64 * batch.period_s;
            fish.confirmed(s, wall, scene_every, &mut self.out);
        }
        if let Some(o) = fish.unplaced.take() {
            fish.place_from_observation(&o, &mut self.out);
        }
        let silent = self.config.predict_after.as_secs_f64();
        fish.nowcast(now, link_delay_s, silent, &mut self.out);
    }

    pub fn on_telemetry(&mut self, t: &Telemetry) {
        if let Some(fish) = self.fleet.get_mut(&t.fish) {
            fish.lockstep.on_telemetry(t);
        } else if let Some(c) = self.resume.get_mut(&t.fish) {
            // Not started yet: the resumed lockstep takes it when it starts.
            c.checkpoint.lockstep.on_telemetry(t);
        }
        // Otherwise the fish has no twin yet: the bridge sends a report's
        // servo batch before its telemetry, so nothing is lost.
    }

    pub fn on_observed(&mut self, o: ObservedPose) {
        if let Some(fish) = self.fleet.get_mut(&o.fish) {
            // Only a twin still at its start is placed (once it has swum,
            // nothing to keep).
            if fish.lockstep.at_start() {
                fish.unplaced = Some(o.clone());
            }
            fish.pending_obs.push_back(o);
            fish.residuals(&mut self.out);
        } else {
            // No twin yet (resumed or new): it starts from the latest.
            self.seen.insert(o.fish, o);
        }
    }

    /// The predict tick: every fish's twin now, between its reports (a fish
    /// whose samples have been silent for `predict_after` is carried on by
    /// its twin's own projection, and its state says `predicted`).
    pub fn tick(&mut self, now: Now) {
        let silent = self.config.predict_after.as_secs_f64();
        let link_delay_s = self.config.link_delay_s;
        for fish in self.fleet.values_mut() {
            fish.nowcast(now, link_delay_s, silent, &mut self.out);
        }
    }

    fn new_fish(&mut self, id: FishId, now: Now) -> Result<Fish, LockstepError> {
        let config = &self.config;
        let lockstep = match self
            .resume
            .remove(&id)
            .map(|c| Lockstep::restore(c.checkpoint))
        {
            Some(Ok(mut l)) => {
                tracing::info!(fish = %id, "twin resumed from its checkpoint");
                // This service's say, not the checkpoint's.
                l.set_start_from_observed(config.options.start_from_observed);
                l.set_walls(config.options.walls);
                l.set_estimator(config.options.estimator);
                l
            }
            other => {
                if let Some(Err(e)) = other {
                    tracing::warn!(fish = %id, "checkpoint not usable ({e}); starting afresh");
                }
                let start = config
                    .start_poses
                    .get(&id)
                    .copied()
                    .unwrap_or(config.default_start);
                Lockstep::with_options(id, config.params.clone(), start, config.options)?
            }
        };
        Ok(Fish {
            latest: lockstep.latest(),
            lockstep,
            last_batch_at: now,
            last_sample_wall_s: now.wall_s,
            predictor: None,
            last_observation_s: None,
            past: History::new(id, config.history_s),
            history: VecDeque::new(),
            pending_obs: VecDeque::new(),
            unplaced: None,
            published: 0,
            library: std::sync::OnceLock::new(),
        })
    }
}

impl Fish {
    /// The heading of the last second of published states, averaged (the
    /// head swings with every stroke; this is the way the fish is going).
    fn mean_heading_deg(&self) -> Option<f64> {
        let newest = self.history.back()?.wall_s;
        let mut mean = shoal_pilot::control::MeanHeading::default();
        for s in self.history.iter().filter(|s| newest - s.wall_s <= 1.0) {
            mean.push(s.wall_s, s.heading_deg);
        }
        mean.mean_deg()
    }

    /// Start the twin where the tracker sees the fish, if it has not swum yet,
    /// and publish the placement: it is an input of the twin, recorded so a
    /// replay applies it. The states before the move are at the old pose: drop
    /// them from the residual history, and show the new pose at once.
    ///
    /// Called with the latest observation once the servo batch after it has
    /// arrived (`unplaced`), not as it comes: the servo is what says the
    /// fish was still at rest when it was seen. An observation may already
    /// show the first stroke (a beat turns the head 10-30 deg in the ~0.1 s
    /// before its samples arrive: past `REPLACE_BEYOND_DEG`), and a twin
    /// placed there before it steps the same stroke would turn twice; after
    /// that batch, a twin that has stepped it is no longer at its start and
    /// is not placed. Arrival order, not time stamps: a camera's clock may
    /// be skewed. (A race found by reading, not seen in a recording: at rest
    /// the servo reports 10 times a second, so placement waits <= 0.1 s.)
    fn place_from_observation(&mut self, o: &ObservedPose, out: &mut Vec<TwinOutput>) {
        if let Some(p) = self.lockstep.on_observed(o) {
            tracing::info!(
                fish = %o.fish,
                "twin placed where {} sees the fish: ({:.3}, {:.3}) m, {:.1} deg",
                o.source,
                o.x_m,
                o.y_m,
                o.heading_deg
            );
            out.push(TwinOutput::Placed(o.fish, p));
            self.history.clear();
            self.predictor = None;
            self.latest = self.lockstep.latest();
        }
    }

    /// The twin now: the projection from the last confirmed state carried
    /// to `now` (the last sample was taken `link_delay_s` before its batch
    /// arrived), stamped with the moment and how far ahead it reaches.
    /// `predicted` once the fish has been silent `silent_s`.
    ///
    /// Published but never kept for matching observations: a projection is
    /// a guess that the next batch replaces, and matching the camera against
    /// it would "correct" the twin by the guess's error (seen in a scenario
    /// with 0.1 % radio loss: every lost telemetry frame put a projection in
    /// the history, and the corrections swung the twin by up to 0.35 m).
    fn nowcast(&mut self, now: Now, link_delay_s: f64, silent_s: f64, out: &mut Vec<TwinOutput>) {
        // The monotonic clock: a wall clock stepped by NTP moves no twin.
        let since_batch_s = now.since_s(self.last_batch_at);
        let ahead_s = since_batch_s + link_delay_s;
        let p = self
            .predictor
            .get_or_insert_with(|| self.lockstep.predictor());
        let mut s = p.state_at(ahead_s);
        s.source = if since_batch_s < silent_s {
            TwinSource::Confirmed
        } else {
            TwinSource::Predicted
        };
        s.moment = Some(TwinMoment {
            at_s: now.wall_s,
            ahead_of_servo_s: ahead_s,
            ahead_of_observation_s: self.last_observation_s.map(|t| now.wall_s - t),
        });
        out.push(TwinOutput::Twin(s.clone()));
        self.latest = s;
    }

    /// Publish a confirmed state (`twin/confirmed`, the scene every
    /// `scene_every`), keep it for the residuals, and match observations.
    fn confirmed(
        &mut self,
        s: TwinSnapshot,
        wall_s: f64,
        scene_every: u64,
        out: &mut Vec<TwinOutput>,
    ) {
        out.push(TwinOutput::Confirmed(s.clone()));
        self.past.push(wall_s, &s);
        if self.published % scene_every.max(1) == 0 {
            out.push(TwinOutput::Scene(s.fish, scene_update(&s, wall_s)));
        }
        self.published += 1;
        self.history.push_back(Stamped {
            wall_s,
            x_m: s.x_m,
            y_m: s.y_m,
            heading_deg: s.heading_deg,
        });
        while self
            .history
            .front()
            .is_some_and(|h| h.wall_s < wall_s - 2.0)
        {
            self.history.pop_front();
        }
        self.residuals(out);
    }

    /// Match waiting observations against the twin at their time (linear
    /// interpolation between the two states around it).
    fn residuals(&mut self, out: &mut Vec<TwinOutput>) {
        let Some(newest) = self.history.back().copied() else {
            return;
        };
        while let Some(obs) = self.pending_obs.front() {
            if obs.t_s > newest.wall_s {
                break; // the twin has not got there yet
            }
            let obs = self.pending_obs.pop_front().expect("front exists");
            let i = self.history.partition_point(|h| h.wall_s < obs.t_s);
            if i == 0 {
                continue; // older than anything kept
            }
            let (a, b) = (
                self.history[i - 1],
                self.history[i.min(self.history.len() - 1)],
            );
            let f = if b.wall_s > a.wall_s {
                ((obs.t_s - a.wall_s) / (b.wall_s - a.wall_s)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let x = a.x_m + f * (b.x_m - a.x_m);
            let y = a.y_m + f * (b.y_m - a.y_m);
            let h = a.heading_deg + f * wrap_deg(b.heading_deg - a.heading_deg);
            out.push(TwinOutput::Residual(TwinResidual {
                fish: self.lockstep.id(),
                t_s: obs.t_s,
                position_error_m: (x - obs.x_m).hypot(y - obs.y_m),
                heading_error_deg: wrap_deg(h - obs.heading_deg),
            }));
            // The estimator: correct the twin by the innovation, and shift the
            // states kept for matching by the same correction, so the next
            // observation is compared with the corrected trajectory.
            let before = self.lockstep.twin().state().clone();
            let innovation = [obs.x_m - x, obs.y_m - y, wrap_deg(obs.heading_deg - h)];
            if let Some(a) = self.lockstep.assimilate(innovation, obs.t_s) {
                out.push(TwinOutput::Assimilated(self.lockstep.id(), a));
                // The now-casts go on from the corrected twin.
                self.predictor = None;
                self.last_observation_s = Some(obs.t_s);
                let after = self.lockstep.twin().state();
                let (dx, dy) = (after.x_m - before.x_m, after.y_m - before.y_m);
                let dh = after.heading_unwrapped_deg - before.heading_unwrapped_deg;
                for s in &mut self.history {
                    s.x_m += dx;
                    s.y_m += dy;
                    s.heading_deg = wrap_deg(s.heading_deg + dh);
                }
            }
        }
        // Observations far ahead of the twin (a twin that stopped) are not kept forever.
        while self.pending_obs.len() > 64 {
            self.pending_obs.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_proto::clock::Clock;
    use shoal_proto::wire::GaitKind;
    use shoal_proto::Gait;
    use shoal_twin::gait::GaitGenerator;
    use std::time::Duration;

    const PERIOD_S: f64 = 0.02;

    fn fish() -> FishId {
        FishId::new(1).unwrap()
    }

    fn telemetry(tick: u64, gait: Gait) -> Telemetry {
        Telemetry {
            fish: fish(),
            received_s: 0.0,
            tick,
            gait: GaitKind::of(&gait),
            acked_gait: Some(gait),
            failsafe: false,
            battery_v: 8.0,
            fish_crc_errors: 0,
            fish_mac_rejects: 0,
            fish_replay_rejects: 0,
            servo_deg: vec![],
        }
    }

    /// A fish swimming 4 s, reporting 5 samples a report, each report
    /// arriving the link delay after its last sample, with the twin
    /// service's ticks between: every output, with the clock's moment.
    fn swim_through_the_twins() -> Vec<(f64, TwinOutput)> {
        let config = TwinConfig::default();
        let delay = config.link_delay_s;
        let mut twins = Twins::new(config).unwrap();
        let mut clock = Clock::starting_at(1_000.0);
        let gait = Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 30.0,
            bias_deg: 0.0,
        };
        let mut g = GaitGenerator::with_period(shoal_twin::ActiveBodyParams::default(), PERIOD_S);
        g.set(gait);
        let mut out = Vec::new();
        for b in 0..40u64 {
            let first_tick = b * 5;
            let batch = ServoBatch {
                fish: fish(),
                first_tick,
                period_s: PERIOD_S,
                servo_deg: (0..5).map(|_| g.next_servo_deg()).collect(),
                gap_ticks: 0,
            };
            let arrives = (first_tick + 4) as f64 * PERIOD_S + delay;
            for t in [arrives, arrives + 0.04, arrives + 0.08] {
                clock.advance_to(Duration::from_secs_f64(t));
                let now = clock.now();
                if t == arrives {
                    twins.on_telemetry(&telemetry(first_tick, gait));
                    twins.on_servo(&batch, now);
                } else {
                    twins.tick(now);
                }
                out.extend(twins.take_outputs().into_iter().map(|o| (now.wall_s, o)));
            }
        }
        out
    }

    #[test]
    fn the_twin_is_published_for_the_moment_it_is_sent_and_says_how_far_ahead_it_reached() {
        let out = swim_through_the_twins();
        let delay = TwinConfig::default().link_delay_s;
        let nowcasts: Vec<_> = out
            .iter()
            .filter_map(|(w, o)| match o {
                TwinOutput::Twin(s) => Some((*w, s)),
                _ => None,
            })
            .collect();
        // One at each report and at each tick between.
        assert_eq!(nowcasts.len(), 120);
        for (i, (wall, s)) in nowcasts.iter().enumerate() {
            let m = s.moment.expect("a now-cast says its moment");
            assert_eq!(m.at_s, *wall);
            let since_report = [0.0, 0.04, 0.08][i % 3];
            assert!(
                (m.ahead_of_servo_s - (delay + since_report)).abs() < 1e-9,
                "{m:?}"
            );
            assert_eq!(s.source, TwinSource::Confirmed, "samples flow");
        }
        // The states at the servo samples say no moment: they are at their tick.
        assert!(out.iter().all(|(_, o)| match o {
            TwinOutput::Confirmed(s) => s.moment.is_none(),
            _ => true,
        }));
    }

    #[test]
    fn a_now_cast_is_where_the_twin_turns_out_to_be_once_the_samples_arrive() {
        // The fish runs the gait the twin carries it forward with: the
        // now-cast must agree with the confirmed states of that moment
        // (interpolated between them, 40 ms apart: well under 1 mm, ~0.6 deg
        // of a 2 Hz head swing).
        let out = swim_through_the_twins();
        let base_wall = 1_000.0;
        let confirmed: Vec<(f64, &TwinSnapshot)> = out
            .iter()
            .filter_map(|(_, o)| match o {
                TwinOutput::Confirmed(s) => Some((base_wall + s.tick as f64 * PERIOD_S, s)),
                _ => None,
            })
            .collect();
        let mut worst = (0.0f64, 0.0f64);
        let mut compared = 0;
        for (_, o) in &out {
            let TwinOutput::Twin(s) = o else { continue };
            let at = s.moment.unwrap().at_s;
            // After the gait's blend from rest, and before the last report.
            if at < base_wall + 1.5 {
                continue;
            }
            let i = confirmed.partition_point(|(w, _)| *w < at);
            let (Some((wa, a)), Some((wb, b))) =
                (confirmed.get(i.wrapping_sub(1)), confirmed.get(i))
            else {
                continue;
            };
            let f = (at - wa) / (wb - wa);
            let (x, y) = (a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m));
            let h = a.heading_deg + f * wrap_deg(b.heading_deg - a.heading_deg);
            worst.0 = worst.0.max((s.x_m - x).hypot(s.y_m - y));
            worst.1 = worst.1.max(wrap_deg(s.heading_deg - h).abs());
            compared += 1;
        }
        println!("{compared} now-casts, worst {worst:?} (m, deg)");
        assert!(compared > 60, "{compared} now-casts compared");
        assert!(worst.0 < 0.001 && worst.1 < 1.5, "worst {worst:?} (m, deg)");
    }
}
