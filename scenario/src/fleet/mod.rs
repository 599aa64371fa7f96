//! The virtual fleet: N simulated fish and the services that drive them, all
//! in one process on one virtual clock, with no sleeps and no sockets.
//!
//! What runs is the fleet's own code, wired the way Zenoh wires it in `shoal
//! up`: each fish's firmware logic, perturbed physics, walls and radio
//! channel (`shoal-sim`); the bridge's link state machine
//! (`shoal_bridge::link_core`); the twin service's core
//! (`shoal_twin_service::twins`: lockstep, placement, estimator) and its
//! predictions; the missions executor (`shoal_missions::executor`) with the
//! fence; the e-stop path (every link commands a stop, the executor latches).
//! What is not here is the plumbing: Zenoh, the PTYs, HTTP and the browser
//! (the real-time end-to-end tests keep those).
//!
//! Time moves from event to event (the next servo frame, byte landing, camera
//! frame, link timer, control tick or prediction answer), so a 120 s scenario
//! costs what its computation costs. Everything that happens at one instant
//! happens in a fixed order, and every random draw comes from the seed: the
//! same setup and seed give the same run, bit for bit.
//!
//! Modelled where the real system has a latency of its own: a prediction is
//! answered [`FleetSetup::predict_latency`] after it is asked (the twin
//! service's query and the flight's computation; the control ticks go on
//! meanwhile); Zenoh delivers at once.

mod fish;
pub mod measure;

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use shoal_bridge::link_core::{LinkCore, LinkEvent, LinkOutput, ReplyTo};
use shoal_bridge::{FishLinkConfig, LinkTiming};
use shoal_missions::executor::{Effect, Executor, Flight, Flights, Ticket};
use shoal_missions::{MissionError, MissionsConfig};
use shoal_pilot::Pose;
use shoal_proto::clock::{Clock, Now};
use shoal_proto::messages::{
    Estop, EstopLatch, Mission, MissionRequest, MissionSubmit, ObservedPose, PredictRequest,
    TwinSnapshot,
};
use shoal_proto::{FishId, FishKey, Gait, Keys, Tank, Topic};
use shoal_sim::{ChannelConfig, PhysicsConfig};
use shoal_twin::FishParams;
use shoal_twin_service::lockstep::ServiceCheckpoint;
use shoal_twin_service::twins::{TwinOutput, Twins};
use shoal_twin_service::TwinConfig;

pub use fish::{SimFish, SERVO_PERIOD};
pub use measure::Measurements;

/// A fixed start for the fleet's wall clock (2026-12-24T00:00:00Z), so that
/// stamps, ids and the MCAP are the same on every run.
pub const START_WALL_S: f64 = 1_798_070_400.0;

/// One fish of a virtual fleet.
#[derive(Debug, Clone)]
pub struct FishSetup {
    pub id: FishId,
    /// Where it starts (O', the body's origin) and its heading.
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    /// Its true body (the sim's perturbed parameters, servo errors, camera
    /// noise); the start pose and walls are set from the setup.
    pub physics: PhysicsConfig,
}

/// What a virtual fleet is made of.
#[derive(Debug, Clone)]
pub struct FleetSetup {
    pub tank: Tank,
    pub fish: Vec<FishSetup>,
    /// Every random draw (channel, servo errors, camera noise, keys) comes from it.
    pub seed: u64,
    /// The radio channel of every fish (the same both ways).
    pub channel: ChannelConfig,
    /// The twins' model (the calibrated default unless a file says otherwise).
    pub twin_params: FishParams,
    /// Judge missions by the fence before they run.
    pub fence: bool,
    /// How long after it is asked a prediction's answer reaches the executor.
    pub predict_latency: Duration,
    /// The twin service is told where each fish starts (as `shoal up` tells
    /// it). False: it starts every twin at its default pose and places it
    /// where the camera first sees the fish.
    pub twin_knows_starts: bool,
}

impl FishSetup {
    /// Its true body at its start pose, in `walls`, sharing `pond` with the
    /// fleet's other fish: what the sim swims.
    pub fn true_physics(&self, walls: shoal_twin::Walls, pond: &shoal_sim::Pond) -> PhysicsConfig {
        PhysicsConfig {
            start_x_m: self.x_m,
            start_y_m: self.y_m,
            start_heading_deg: self.heading_deg,
            walls: Some(walls),
            pond: Some(pond.clone()),
            ..self.physics.clone()
        }
    }
}

impl FleetSetup {
    /// The twin service's config for this fleet: the twins' model, in the
    /// tank's walls, told where each fish starts if `twin_knows_starts`.
    pub fn twin_config(&self) -> TwinConfig {
        let mut twin = TwinConfig::default();
        twin.params = self.twin_params.clone();
        twin.options.walls = Some(shoal_sim::walls_of(&self.tank));
        if self.twin_knows_starts {
            for f in &self.fish {
                let pose = shoal_twin_service::lockstep::Pose {
                    x_m: f.x_m,
                    y_m: f.y_m,
                    heading_deg: f.heading_deg,
                };
                twin.start_poses.insert(f.id, pose);
            }
        }
        twin
    }

    /// `count` fish as `shoal up` places them (x = 0.3 m, spread across the
    /// width, heading +x), the sim's default perturbed physics, the paper's
    /// tank.
    pub fn like_shoal_up(count: u8, seed: u64) -> FleetSetup {
        let tank = Tank::default();
        let fish = (1..=count)
            .filter_map(|n| {
                let id = FishId::new(n).ok()?;
                let (x_m, y_m) = shoal_sim::start_position(n, count, &tank);
                Some(FishSetup {
                    id,
                    x_m,
                    y_m,
                    heading_deg: 0.0,
                    physics: PhysicsConfig::default(),
                })
            })
            .collect();
        FleetSetup {
            tank,
            fish,
            seed,
            channel: ChannelConfig::default(),
            twin_params: FishParams::default(),
            fence: true,
            predict_latency: Duration::from_millis(30),
            twin_knows_starts: true,
        }
    }
}

/// Something that happened to the fleet that a test may look back on.
#[derive(Debug, Clone, PartialEq)]
pub enum Happening {
    /// A submission was answered.
    Answered {
        asked: Asked,
        answer: Result<Vec<Mission>, MissionError>,
    },
    /// A mission changed state.
    Mission(Mission),
    Estop,
    Released,
}

/// A submission to the missions service, as the fleet numbers them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Asked(pub u64);

/// One record for the log (MCAP): a key of the fleet's Zenoh tree, its
/// payload and when it was published.
#[derive(Debug, Clone)]
pub struct Record {
    pub key: String,
    pub t_ns: u64,
    pub payload: Vec<u8>,
    /// Raw bytes (radio frames), not JSON.
    pub raw: bool,
}

/// Why a fleet could not be built.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error("{0}")]
    Setup(String),
}

/// Which service a restart fault restarts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Service {
    Missions,
    Twin,
    Bridge,
}

/// Something on the fleet's work list: what one part said for another.
enum Work {
    Link(FishId, LinkOutput),
    Twin(TwinOutput),
    Missions(Effect),
}

/// A fleet's services and fish on one virtual clock.
pub struct Fleet {
    setup: FleetSetup,
    clock: Clock,
    keys: Keys,
    fish: BTreeMap<FishId, SimFish>,
    links: BTreeMap<FishId, LinkCore>,
    twins: Twins,
    missions: Executor,
    missions_config: MissionsConfig,
    /// The missions service's journal as last saved (what a restart reads).
    journal: Vec<Mission>,
    latch: EstopLatch,
    /// Which executor a ticket belongs to (a restarted service numbers anew).
    generation: u64,
    tickets: BTreeMap<(u64, Ticket), Asked>,
    next_asked: u64,
    /// Commands sent for a mission, waiting for the link's outcome.
    waiting_cmds: BTreeMap<ReplyTo, (String, bool)>,
    next_reply: ReplyTo,
    /// Predictions on their way back to the executor.
    in_flight: Vec<(Duration, u64, Ticket, Flights)>,
    checkpoints: Vec<(FishId, ServiceCheckpoint)>,
    next_twin_tick: Duration,
    next_missions_tick: Duration,
    next_checkpoint: Duration,
    work: VecDeque<Work>,
    /// Every submission's answer, and every mission's latest state.
    pub answers: BTreeMap<Asked, Result<Vec<Mission>, MissionError>>,
    pub mission_states: BTreeMap<String, Mission>,
    pub happenings: Vec<(Duration, Happening)>,
    latest_twin: BTreeMap<FishId, TwinSnapshot>,
    pub measure: Measurements,
    /// The log, when asked for (`record`).
    record: bool,
    pub log: Vec<Record>,
}

/// A deterministic key for fish `n` of the run seeded `seed`.
fn key_for(seed: u64, id: FishId) -> FishKey {
    let mut rng =
        rand::rngs::StdRng::seed_from_u64(seed ^ (0x6b65_7973 << 8) ^ u64::from(id.get()));
    let mut bytes = [0u8; 32];
    rng.fill(&mut bytes);
    FishKey::from_bytes(bytes)
}

fn link_config(f: &SimFish, key: FishKey) -> FishLinkConfig {
    FishLinkConfig {
        id: f.id,
        port: format!("virtual:fish-{}", f.id),
        baud: 9600,
        key,
    }
}

impl Fleet {
    /// Build the fleet: fish in the water, links open, services started.
    /// Nothing has happened yet (t = 0).
    pub fn new(setup: FleetSetup, record: bool) -> Result<Fleet, FleetError> {
        let bad = FleetError::Setup;
        setup.tank.validate().map_err(bad)?;
        if setup.fish.is_empty() {
            return Err(FleetError::Setup("a fleet needs at least one fish".into()));
        }
        let clock = Clock::starting_at(START_WALL_S);
        let now = clock.now();
        let walls = shoal_sim::walls_of(&setup.tank);
        // One water: the fish meet each other's bodies.
        let pond = shoal_sim::Pond::default();
        let mut fish = BTreeMap::new();
        let mut links = BTreeMap::new();
        for (n, f) in setup.fish.iter().enumerate() {
            if fish.contains_key(&f.id) {
                return Err(FleetError::Setup(format!("fish {} is given twice", f.id)));
            }
            let physics = f.true_physics(walls, &pond);
            let key = key_for(setup.seed, f.id);
            // The fish's servo frames do not all start on one instant.
            let phase = Duration::from_millis((n as u64 * 7) % 20);
            let sim = SimFish::new(
                f.id,
                key.clone(),
                physics,
                setup.channel,
                setup.seed.wrapping_add(u64::from(f.id.get())),
                &clock,
                phase,
            )
            .map_err(|e| FleetError::Setup(format!("fish {}: {e}", f.id)))?;
            let mut link = LinkCore::new(
                link_config(&sim, key),
                LinkTiming::default(),
                START_WALL_S as u32,
                now,
            );
            link.port_opened(now);
            links.insert(f.id, link);
            fish.insert(f.id, sim);
        }
        let twins =
            Twins::new(setup.twin_config()).map_err(|e| FleetError::Setup(e.to_string()))?;
        let missions_config = MissionsConfig {
            fleet: Some(fish.keys().copied().collect()),
            tank: setup.tank,
            fence: setup.fence,
            ..MissionsConfig::default()
        };
        let missions = Executor::new(
            missions_config.clone(),
            format!("{:x}", (START_WALL_S as u64) & 0xff_ffff),
            EstopLatch::default(),
        );
        let mut fleet = Fleet {
            measure: Measurements::new(fish.keys().copied()),
            clock,
            keys: Keys::default(),
            fish,
            links,
            twins,
            missions,
            missions_config,
            journal: Vec::new(),
            latch: EstopLatch::default(),
            generation: 0,
            tickets: BTreeMap::new(),
            next_asked: 0,
            waiting_cmds: BTreeMap::new(),
            next_reply: 0,
            in_flight: Vec::new(),
            checkpoints: Vec::new(),
            next_twin_tick: Duration::from_millis(5),
            next_missions_tick: Duration::from_millis(15),
            next_checkpoint: Duration::from_secs(1),
            work: VecDeque::new(),
            answers: BTreeMap::new(),
            mission_states: BTreeMap::new(),
            happenings: Vec::new(),
            latest_twin: BTreeMap::new(),
            record,
            log: Vec::new(),
            setup,
        };
        let tank = serde_json::to_vec(&fleet.setup.tank).unwrap_or_default();
        fleet.put(fleet.keys.config_tank(), tank);
        fleet.pump();
        Ok(fleet)
    }

    pub fn setup(&self) -> &FleetSetup {
        &self.setup
    }

    /// Virtual time since the start.
    pub fn t(&self) -> Duration {
        self.clock.elapsed()
    }

    pub fn now(&self) -> Now {
        self.clock.now()
    }

    pub fn fish_ids(&self) -> Vec<FishId> {
        self.fish.keys().copied().collect()
    }

    pub fn sim(&self, id: FishId) -> Option<&SimFish> {
        self.fish.get(&id)
    }

    pub fn sim_mut(&mut self, id: FishId) -> Option<&mut SimFish> {
        self.fish.get_mut(&id)
    }

    /// The fish's true pose now.
    pub fn truth(&self, id: FishId) -> Option<shoal_sim::TruePose> {
        self.fish.get(&id).map(|f| f.physics.pose())
    }

    /// The twin's latest published state of a fish.
    pub fn twin(&self, id: FishId) -> Option<&TwinSnapshot> {
        self.latest_twin.get(&id)
    }

    pub fn link(&self, id: FishId) -> Option<&shoal_proto::messages::LinkStatus> {
        self.links.get(&id).map(LinkCore::status)
    }

    pub fn latch(&self) -> &EstopLatch {
        &self.latch
    }

    pub fn missions(&self) -> Vec<Mission> {
        self.missions.list(None, None)
    }

    /// Ask the missions service, as `POST /api/fish/{id}/missions` (one
    /// fish) or `POST /api/fleet/missions` (several) does. A submission it
    /// refuses at once (a bad value, an unknown fish) is answered at once;
    /// one the fence judges is answered once its flights are back.
    pub fn ask(&mut self, fish: Vec<FishId>, mission: MissionRequest) -> Asked {
        let asked = Asked(self.next_asked);
        self.next_asked += 1;
        let now_s = self.now().wall_s;
        match self.missions.admit(MissionSubmit { fish, mission }, now_s) {
            Ok(ticket) => {
                self.tickets.insert((self.generation, ticket), asked);
            }
            Err(e) => self.answered(asked, Err(e)),
        }
        self.pump();
        asked
    }

    /// A raw gait for one fish, as `{root}/fish/{id}/cmd` takes it (the
    /// dashboard's servo panel, a calibration session): straight to the
    /// fish's link, no mission and no fence. False for a fish not in the
    /// fleet.
    pub fn command(&mut self, id: FishId, gait: Gait) -> bool {
        let now = self.now();
        let Some(link) = self.links.get_mut(&id) else {
            return false;
        };
        link.command(gait, None, now);
        self.pump();
        true
    }

    /// The fish reboots (its firmware starts afresh, its EEPROM kept).
    pub fn reboot(&mut self, id: FishId) {
        let t = self.t();
        if let Some(f) = self.fish.get_mut(&id) {
            f.reboot(t, &self.clock);
        }
    }

    /// `DELETE /api/missions/{id}`.
    pub fn abort(&mut self, mission: &str) -> Result<Mission, MissionError> {
        let now_s = self.now().wall_s;
        let r = self.missions.abort(mission, now_s);
        self.pump();
        r
    }

    /// `POST /api/fleet/estop` with `{"reason": reason}`: the gateway puts
    /// the e-stop on `fleet/estop` (as its source, with the reason), every
    /// bridge stops its fish and the missions service latches.
    pub fn estop(&mut self, reason: &str) {
        let now = self.now();
        let estop = Estop {
            source: "gateway".into(),
            reason: Some(reason.into()),
        };
        self.put(
            self.keys.estop(),
            serde_json::to_vec(&estop).unwrap_or_default(),
        );
        let applied = self
            .fish
            .iter()
            .map(|(id, f)| (*id, f.firmware.status().commands_applied))
            .collect();
        self.measure.estop_at(self.t(), applied);
        for link in self.links.values_mut() {
            link.command(Gait::Stop, None, now);
        }
        self.missions.estop(estop, now.wall_s);
        self.happenings.push((self.t(), Happening::Estop));
        self.pump();
    }

    /// `POST /api/fleet/estop/reset`.
    pub fn release(&mut self) {
        self.missions.reset_estop();
        self.happenings.push((self.t(), Happening::Released));
        self.pump();
    }

    /// Run the fleet for `d` of virtual time.
    pub fn run_for(&mut self, d: Duration) {
        let end = self.t() + d;
        self.run_until(end);
    }

    /// Run the fleet until `end` (virtual time since the start).
    pub fn run_until(&mut self, end: Duration) {
        loop {
            let next = self.next_event();
            if next > end {
                self.clock.advance_to(end);
                return;
            }
            self.clock.advance_to(next);
            self.step(next);
        }
    }

    /// A service restarts, as a process does: what it held in memory is
    /// gone, what it keeps on disk (the journal and latch, the checkpoints) is
    /// read back.
    pub fn restart(&mut self, service: Service) {
        let now = self.now();
        match service {
            Service::Missions => {
                self.generation += 1;
                self.missions = Executor::new(
                    self.missions_config.clone(),
                    format!("{:x}", ((now.wall_s as u64) & 0xff_ffff) ^ self.generation),
                    self.latch.clone(),
                );
                self.missions.recover(self.journal.clone(), now.wall_s);
                // Those waiting on the old process are told it went.
                let orphans: Vec<Asked> = self
                    .tickets
                    .iter()
                    .filter(|((g, _), _)| *g < self.generation)
                    .map(|(_, a)| *a)
                    .collect();
                self.tickets.retain(|(g, _), _| *g == self.generation);
                for asked in orphans {
                    self.answered(
                        asked,
                        Err(MissionError {
                            error: "the missions service restarted before answering".into(),
                            field: None,
                            status: 503,
                            instead: None,
                            instead_after_s: None,
                        }),
                    );
                }
                self.in_flight.clear();
                self.waiting_cmds.clear();
            }
            Service::Twin => {
                let mut twins = match Twins::new(self.twins.config().clone()) {
                    Ok(t) => t,
                    Err(e) => {
                        tracing::error!("the twin service cannot restart: {e}");
                        return;
                    }
                };
                twins.resume_from(self.checkpoints.iter().cloned().collect());
                self.twins = twins;
                self.latest_twin.clear();
            }
            Service::Bridge => {
                for (id, link) in self.links.iter_mut() {
                    link.shutdown(now);
                    let f = &self.fish[id];
                    let key = key_for(self.setup.seed, *id);
                    // A restarted bridge numbers its frames from the time.
                    let mut fresh = LinkCore::new(
                        link_config(f, key),
                        LinkTiming::default(),
                        now.wall_s as u32 + 1,
                        now,
                    );
                    fresh.port_opened(now);
                    let old = std::mem::replace(link, fresh);
                    // The old link's last words (outcomes of what it held).
                    let mut old = old;
                    for out in old.take_outputs() {
                        self.work.push_back(Work::Link(*id, out));
                    }
                }
            }
        }
        self.pump();
    }

    fn next_event(&self) -> Duration {
        let mut next = self.next_twin_tick.min(self.next_missions_tick);
        next = next.min(self.next_checkpoint);
        for f in self.fish.values() {
            next = next.min(f.next_tick).min(f.next_frame);
            let (down, up) = f.next_arrivals(&self.clock);
            for t in [down, up].into_iter().flatten() {
                next = next.min(t);
            }
        }
        for link in self.links.values() {
            if let Some(d) = link.next_deadline() {
                next = next.min(self.clock.offset_of(d));
            }
        }
        for (t, ..) in &self.in_flight {
            next = next.min(*t);
        }
        next
    }

    /// Everything due at `t`, in a fixed order: servo frames, bytes landing
    /// at the fish and at the ground, link timers, camera frames, the twin
    /// service's and the missions service's ticks, predictions coming back.
    fn step(&mut self, t: Duration) {
        let now = self.clock.now();
        let ids = self.fish_ids();
        for id in &ids {
            let f = self.fish.get_mut(id).expect("fish of the fleet");
            if f.next_tick <= t {
                f.tick(t, &self.clock);
                let pose = f.physics.pose();
                self.measure
                    .servo_frame(t, f.id, &pose, f.firmware.status());
            }
        }
        for id in &ids {
            let f = self.fish.get_mut(id).expect("fish of the fleet");
            f.hear(t, &self.clock);
        }
        for id in &ids {
            let bytes = self
                .fish
                .get_mut(id)
                .expect("fish of the fleet")
                .landed(t, &self.clock);
            if !bytes.is_empty() {
                if let Some(link) = self.links.get_mut(id) {
                    link.on_bytes(&bytes, now);
                }
            }
        }
        for link in self.links.values_mut() {
            if link
                .next_deadline()
                .is_some_and(|d| self.clock.offset_of(d) <= t)
            {
                link.on_timer(now);
            }
        }
        self.pump();
        for id in &ids {
            if self.fish[id].next_frame <= t {
                self.camera_frame(*id, t);
            }
        }
        if self.next_twin_tick <= t {
            self.next_twin_tick += self.twins.config().predict_period;
            self.twins.tick(now);
        }
        if self.next_missions_tick <= t {
            self.next_missions_tick += self.missions_config.control_period;
            self.missions.tick(now.wall_s);
        }
        if self.next_checkpoint <= t {
            self.next_checkpoint += self.twins.config().checkpoint_period;
            self.checkpoints = self.twins.checkpoints(now);
        }
        let due: Vec<_> = {
            let (due, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.in_flight)
                .into_iter()
                .partition(|(at, ..)| *at <= t);
            self.in_flight = later;
            due
        };
        for (_, generation, ticket, flights) in due {
            if generation == self.generation {
                self.missions.fenced(ticket, flights, now.wall_s);
            }
        }
        self.pump();
    }

    /// The overhead camera's frame of one fish: the truth for the score,
    /// the noisy pose for the twin and the missions (unless it is unseen).
    fn camera_frame(&mut self, id: FishId, t: Duration) {
        let now = self.clock.now();
        let f = self.fish.get_mut(&id).expect("fish of the fleet");
        f.next_frame += f.frame_period;
        let truth = f.physics.pose();
        let tick = f.firmware.status().tick.checked_sub(1);
        let sim_truth = truth.as_sim_truth(id, now.wall_s, tick);
        let observed = (!f.unseen).then(|| {
            let (x_m, y_m, heading_deg) = f.physics.observe();
            ObservedPose {
                fish: id,
                t_s: now.wall_s,
                x_m,
                y_m,
                heading_deg,
                source: "sim-overhead-camera".into(),
                quality: None,
            }
        });
        let bodies = self
            .fish
            .iter()
            .map(|(id, f)| {
                let body = measure::Body {
                    pose: f.physics.pose(),
                    midline_m: &f.physics.body().state().midline_m,
                };
                (*id, body)
            })
            .collect();
        let twin = self
            .latest_twin
            .get(&id)
            .map(|s| (s, measure::twin_moment(s, t, now.wall_s)));
        self.measure.camera_frame(t, id, twin, &bodies);
        self.put_json(self.keys.sim_truth(id), &sim_truth);
        if let Some(o) = observed {
            self.put_json(self.keys.fish(id, Topic::Observed), &o);
            self.missions.observed(&o, now.wall_s);
            self.twins.on_observed(o);
        }
        self.pump();
    }

    fn answered(&mut self, asked: Asked, answer: Result<Vec<Mission>, MissionError>) {
        self.happenings.push((
            self.t(),
            Happening::Answered {
                asked,
                answer: answer.clone(),
            },
        ));
        self.answers.insert(asked, answer);
    }

    /// Hand on what every part said until nobody has anything more to say.
    fn pump(&mut self) {
        loop {
            for (id, link) in self.links.iter_mut() {
                for out in link.take_outputs() {
                    self.work.push_back(Work::Link(*id, out));
                }
            }
            for out in self.twins.take_outputs() {
                self.work.push_back(Work::Twin(out));
            }
            for e in self.missions.take_effects() {
                self.work.push_back(Work::Missions(e));
            }
            let Some(w) = self.work.pop_front() else {
                return;
            };
            match w {
                Work::Link(id, out) => self.on_link(id, out),
                Work::Twin(out) => self.on_twin(out),
                Work::Missions(e) => self.on_effect(e),
            }
        }
    }

    fn on_link(&mut self, id: FishId, out: LinkOutput) {
        let now = self.clock.now();
        let t = self.t();
        match out {
            LinkOutput::Write(bytes) => {
                if let Some(f) = self.fish.get_mut(&id) {
                    f.send_down(&bytes, t, &self.clock);
                }
            }
            LinkOutput::Reply(r, outcome) => {
                if let Some((mission, first)) = self.waiting_cmds.remove(&r) {
                    self.missions
                        .cmd_done(&mission, first, Ok(outcome), now.wall_s);
                }
            }
            LinkOutput::Event(e) => match e {
                LinkEvent::Servo(b) => {
                    self.put_json(self.keys.fish(id, Topic::Servo), &b);
                    self.twins.on_servo(&b, now);
                }
                LinkEvent::Telemetry(tm) => {
                    self.put_json(self.keys.fish(id, Topic::Telemetry), &tm);
                    self.twins.on_telemetry(&tm);
                }
                LinkEvent::Status(s) => {
                    self.put_json(self.keys.fish(id, Topic::Link), &s);
                    self.missions.link(s);
                }
                LinkEvent::Outcome(o) => self.put_json(self.keys.cmd_outcome(id), &o),
                LinkEvent::RadioRx(raw) => self.put_raw(self.keys.fish(id, Topic::RadioRx), raw),
                LinkEvent::RadioTx(raw) => self.put_raw(self.keys.fish(id, Topic::RadioTx), raw),
                // Liveliness is not a sample: nothing to log.
                LinkEvent::Alive(_) => {}
            },
        }
    }

    fn on_twin(&mut self, out: TwinOutput) {
        let now = self.clock.now();
        match out {
            TwinOutput::Params(id, p) => self.put_json(self.keys.twin_params(id), &p),
            TwinOutput::Twin(s) => {
                self.put_json(self.keys.fish(s.fish, Topic::Twin), &s);
                self.missions.twin(&s, now.wall_s);
                self.latest_twin.insert(s.fish, s);
            }
            TwinOutput::Confirmed(s) => self.put_json(self.keys.twin_confirmed(s.fish), &s),
            TwinOutput::Scene(id, scene) => {
                if self.record {
                    self.put_json(self.keys.fish(id, Topic::Scene), &scene);
                }
            }
            TwinOutput::Residual(r) => {
                self.measure.residual(&r);
                self.put_json(self.keys.twin_residual(r.fish), &r);
            }
            TwinOutput::Placed(id, p) => self.put_json(self.keys.twin_placed(id), &p),
            TwinOutput::Assimilated(id, a) => self.put_json(self.keys.twin_assimilated(id), &a),
        }
    }

    fn on_effect(&mut self, e: Effect) {
        let now = self.clock.now();
        match e {
            Effect::Publish(m) => {
                self.put_json(self.keys.fish(m.fish, Topic::Mission), &m);
                self.mission_states.insert(m.id.clone(), m.clone());
                self.happenings.push((self.t(), Happening::Mission(m)));
            }
            Effect::PublishLatch(l) => {
                self.put_json(self.keys.missions_estop(), &l);
                self.latch = l;
            }
            Effect::SaveJournal(list) => self.journal = list,
            Effect::Command {
                mission,
                fish,
                gait,
                first,
            } => match self.links.get_mut(&fish) {
                Some(link) => {
                    let r = self.next_reply;
                    self.next_reply += 1;
                    self.waiting_cmds.insert(r, (mission, first));
                    link.command(gait, Some(r), now);
                }
                None => self.missions.cmd_done(
                    &mission,
                    first,
                    Err(format!("no bridge answered for fish {fish}")),
                    now.wall_s,
                ),
            },
            Effect::Fly {
                ticket,
                mission,
                fish,
                avoid,
            } => {
                let flights = self.fly(mission, &fish, avoid, now);
                let at = self.t() + self.setup.predict_latency;
                self.in_flight.push((at, self.generation, ticket, flights));
            }
            Effect::Reply(ticket, answer) => {
                if let Some(asked) = self.tickets.remove(&(self.generation, ticket)) {
                    self.answered(asked, answer);
                }
            }
        }
    }

    /// The fence's question, answered as the twin service answers
    /// `twin/predict` (from the fish's live twin, projected to when the
    /// command lands), or from rest at its pose when it has no twin yet;
    /// the fish one after another, each clear of `avoid` and of the ones
    /// before it, as `shoal_missions::prediction::fly` asks them.
    fn fly(
        &self,
        mission: MissionRequest,
        fish: &[(FishId, Option<Pose>)],
        mut avoid: Vec<shoal_proto::messages::Reservation>,
        now: Now,
    ) -> Flights {
        let tank = self.setup.tank;
        let walls = self.twins.config().options.walls;
        let mut flights = Vec::new();
        for &(id, pose) in fish {
            let request = PredictRequest {
                mission: Some(mission),
                tank: Some(tank),
                avoid: avoid.clone(),
                ..PredictRequest::default()
            };
            let from_twin = self
                .twins
                .flight_from(id, now)
                .and_then(|from| shoal_twin_service::predict::predict_from(from, &request, walls));
            let flight = match (from_twin, pose) {
                (Ok(p), _) => Flight {
                    verdict: p.fence,
                    plan: p.plan,
                    planned: shoal_missions::prediction::planned(
                        &tank,
                        &p.path,
                        p.first_contact.is_some(),
                    ),
                },
                (Err(_), Some(pose)) => shoal_missions::prediction::from_rest(
                    pose,
                    mission,
                    &tank,
                    self.missions_config.control,
                    &avoid,
                )
                .map_err(|e| MissionError::bad("mission", format!("cannot fly it: {e}")))?,
                (Err(_), None) => {
                    flights.push(None);
                    continue;
                }
            };
            shoal_missions::prediction::reserve(&mut avoid, id, &flight);
            flights.push(Some(flight));
        }
        Ok(flights)
    }

    fn put(&mut self, key: String, payload: Vec<u8>) {
        self.record_at_now(key, payload, false);
    }

    fn put_json<T: serde::Serialize>(&mut self, key: String, value: &T) {
        if self.record {
            let payload = serde_json::to_vec(value).unwrap_or_default();
            self.put(key, payload);
        }
    }

    fn put_raw(&mut self, key: String, payload: Vec<u8>) {
        self.record_at_now(key, payload, true);
    }

    fn record_at_now(&mut self, key: String, payload: Vec<u8>, raw: bool) {
        if self.record {
            let t_ns = (self.now().wall_s * 1e9).round() as u64;
            self.log.push(Record {
                key,
                t_ns,
                payload,
                raw,
            });
        }
    }
}
