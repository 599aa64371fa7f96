//! What the real stack is measured by while a scenario plays: the sim's
//! truth (each fish's status, in this process: true pose, midline, wall
//! contact, firmware state), and what the services publish on Zenoh (twin
//! states, residuals, missions' states; everything, for the MCAP file).
//! Times are since the scenario's t = 0 on the wall clock.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use shoal_missions::MissionError;
use shoal_proto::messages::{Mission, TwinResidual, TwinSnapshot};
use shoal_proto::{FishId, Keys, Topic};
use shoal_scenario::fleet::measure::Body;
use shoal_scenario::fleet::{Happening, Measurements, Record};
use shoal_scenario::Asked;
use shoal_sim::SimStatus;
use tokio::sync::watch;
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

/// Everything seen so far, shared by the watchers and the player.
#[derive(Default)]
pub struct Seen {
    pub answers: BTreeMap<Asked, Result<Vec<Mission>, MissionError>>,
    pub missions: BTreeMap<String, Mission>,
    pub happenings: Vec<(Duration, Happening)>,
    pub measure: Measurements,
    pub latest_twin: BTreeMap<FishId, TwinSnapshot>,
    pub log: Vec<Record>,
}

#[derive(Clone)]
pub struct Shared {
    pub seen: Arc<Mutex<Seen>>,
    pub t0: Instant,
}

impl Shared {
    pub fn lock(&self) -> MutexGuard<'_, Seen> {
        self.seen.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn t(&self) -> Duration {
        self.t0.elapsed()
    }
}

/// The camera's rate in the virtual fleet (the sim's tracker): the truth,
/// twin errors and gaps between fish are sampled as often here.
const FRAME: Duration = Duration::from_micros(33_333);

/// Start the watchers; they run until `stop`. `record`: keep every sample
/// for the MCAP file.
pub async fn start(
    shared: &Shared,
    session: &zenoh::Session,
    keys: &Keys,
    fish: BTreeMap<FishId, watch::Receiver<SimStatus>>,
    record: bool,
    stop: &CancellationToken,
    tasks: &mut JoinSet<()>,
) -> anyhow::Result<Vec<zenoh::pubsub::Subscriber<()>>> {
    for (&id, rx) in &fish {
        tasks.spawn(servo_frames(shared.clone(), id, rx.clone(), stop.clone()));
    }
    tasks.spawn(camera_frames(shared.clone(), fish, stop.clone()));
    let mut subs = Vec::new();
    let mut keys_watched = vec![
        keys.every_fish(Topic::Twin),
        keys.every_fish(Topic::Mission),
        keys.every_twin_residual(),
    ];
    if record {
        keys_watched = vec![keys.everything()];
    }
    for key in keys_watched {
        let (shared, keys) = (shared.clone(), keys.clone());
        let sub = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let key = sample.key_expr().as_str();
                let mut seen = shared.lock();
                let t = shared.t();
                on_sample(&mut seen, &keys, key, &bytes, t);
                if record {
                    let raw = sample.encoding() != &zenoh::bytes::Encoding::APPLICATION_JSON;
                    let t_ns = sample
                        .timestamp()
                        .map(|ts| ts.get_time().as_nanos())
                        .unwrap_or_else(|| (shoal_proto::now_s() * 1e9) as u64);
                    seen.log.push(Record {
                        key: key.to_string(),
                        t_ns,
                        payload: bytes.to_vec(),
                        raw,
                    });
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing {key}: {e}"))?;
        subs.push(sub);
    }
    Ok(subs)
}

fn on_sample(seen: &mut Seen, keys: &Keys, key: &str, bytes: &[u8], t: Duration) {
    if keys.parse_twin_residual(key).is_some() {
        if let Ok(r) = serde_json::from_slice::<TwinResidual>(bytes) {
            seen.measure.residual(&r);
        }
        return;
    }
    let Some((id, topic)) = keys.parse_fish_key(key) else {
        return;
    };
    match topic {
        Topic::Twin => {
            if let Ok(s) = serde_json::from_slice::<TwinSnapshot>(bytes) {
                seen.latest_twin.insert(id, s);
            }
        }
        Topic::Mission => {
            if let Ok(m) = serde_json::from_slice::<Mission>(bytes) {
                // A state is published again now and then: a happening is a change.
                let changed = seen
                    .missions
                    .get(&m.id)
                    .is_none_or(|old| old.state != m.state);
                if changed {
                    seen.happenings.push((t, Happening::Mission(m.clone())));
                }
                seen.missions.insert(m.id.clone(), m);
            }
        }
        _ => {}
    }
}

/// Each servo frame of a fish (its firmware ticked): wall contact, and the
/// firmware's state for e-stop latency.
async fn servo_frames(
    shared: Shared,
    id: FishId,
    mut rx: watch::Receiver<SimStatus>,
    stop: CancellationToken,
) {
    let mut last_tick = None;
    loop {
        tokio::select! {
            _ = stop.cancelled() => return,
            r = rx.changed() => if r.is_err() { return },
        }
        let (tick, contact, firmware) = {
            let s = rx.borrow_and_update();
            (s.firmware.tick, s.pose, s.firmware.clone())
        };
        if last_tick == Some(tick) {
            continue;
        }
        last_tick = Some(tick);
        let t = shared.t();
        shared
            .lock()
            .measure
            .servo_frame(t, id, &contact, &firmware);
    }
}

/// The camera's frames: every fish's truth against its latest twin state,
/// and the gaps between fish.
async fn camera_frames(
    shared: Shared,
    fish: BTreeMap<FishId, watch::Receiver<SimStatus>>,
    stop: CancellationToken,
) {
    let mut frames = tokio::time::interval(FRAME);
    frames.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = stop.cancelled() => return,
            _ = frames.tick() => {}
        }
        let statuses: BTreeMap<FishId, SimStatus> = fish
            .iter()
            .map(|(id, rx)| (*id, rx.borrow().clone()))
            .collect();
        let bodies: BTreeMap<FishId, Body<'_>> = statuses
            .iter()
            .map(|(id, s)| {
                (
                    *id,
                    Body {
                        pose: s.pose,
                        midline_m: &s.midline_m,
                    },
                )
            })
            .collect();
        let t = shared.t();
        let mut seen = shared.lock();
        let seen = &mut *seen;
        let wall = shoal_proto::now_s();
        for id in statuses.keys() {
            let twin = seen
                .latest_twin
                .get(id)
                .map(|s| (s, shoal_scenario::fleet::measure::twin_moment(s, t, wall)));
            seen.measure.camera_frame(t, *id, twin, &bodies);
        }
    }
}
