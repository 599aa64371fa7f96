//! Logs back onto Zenoh with their original timing, and the twin re-run from a
//! log's servo samples.
//!
//! Republishing: files are read in the order given (rotated files of one
//! recording sort by name in time order), each in file order, on a blocking
//! thread; each message is put on its channel's topic when its log time, relative
//! to the first message's, has elapsed (divided by `speed`). A message whose log
//! time is before its predecessor's is sent at once.
//!
//! Re-running the twin ([`rerun_twin`]): the log's `servo` and `telemetry`
//! messages are fed, in log order, to one [`FishTwin`] per fish, and every twin
//! state it computes is compared with the logged `twin` state of the same fish
//! and tick, number by number, bit for bit (`f64::to_bits`).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;
use serde_json::Value;
use shoal_proto::messages::{ServoBatch, Telemetry, TwinSnapshot};
use shoal_proto::{FishId, Keys, Topic};
use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::Session;

use crate::catalog::JSON;
use crate::read::{for_each_message, ReadError};

#[derive(Debug, Clone)]
pub struct ReplayConfig {
    pub files: Vec<PathBuf>,
    /// Playback speed (2.0: twice as fast); None: as fast as possible.
    pub speed: Option<f64>,
}

/// What a replay did.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ReplayReport {
    pub messages: u64,
    /// Log time covered, seconds.
    pub log_s: f64,
    /// Wall time taken, seconds.
    pub wall_s: f64,
    /// Files that ended early (cut by a crash): what stopped them.
    pub cut: Vec<String>,
    /// Puts Zenoh refused.
    pub put_errors: u64,
    /// True when stopped by the shutdown token before the end.
    pub interrupted: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error("--speed {0} must be a positive number")]
    Speed(f64),
    #[error("the file reader thread failed: {0}")]
    Thread(String),
}

struct Out {
    topic: String,
    encoding: Encoding,
    data: Vec<u8>,
    log_time: u64,
}

/// The Zenoh encoding to replay a channel's messages with.
fn encoding_of(channel: &mcap::Channel<'_>) -> Encoding {
    if channel.message_encoding == JSON {
        return Encoding::APPLICATION_JSON;
    }
    match channel.metadata.get("zenoh_encoding") {
        Some(e) if !e.is_empty() => Encoding::from(e.as_str()),
        _ => Encoding::from(channel.message_encoding.as_str()),
    }
}

/// Republish `config.files` on `session`; `progress(messages sent)` after each.
pub async fn replay(
    config: ReplayConfig,
    session: Session,
    shutdown: CancellationToken,
    mut progress: impl FnMut(u64),
) -> Result<ReplayReport, ReplayError> {
    if let Some(s) = config.speed {
        if !(s > 0.0 && s.is_finite()) {
            return Err(ReplayError::Speed(s));
        }
    }
    let (tx, mut rx) = mpsc::channel::<Out>(4096);
    let files = config.files.clone();
    let stop = shutdown.clone();
    let reader = tokio::task::spawn_blocking(move || -> Result<Vec<String>, ReadError> {
        let mut cut = Vec::new();
        for f in &files {
            let mut closed = false;
            let err = for_each_message(f, |m| {
                if closed || stop.is_cancelled() {
                    return;
                }
                let out = Out {
                    topic: m.channel.topic.clone(),
                    encoding: encoding_of(&m.channel),
                    data: m.data.into_owned(),
                    log_time: m.log_time,
                };
                closed = tx.blocking_send(out).is_err();
            })?;
            if let Some(e) = err {
                cut.push(format!("{}: {e}", f.display()));
            }
        }
        Ok(cut)
    });

    let wall0 = Instant::now();
    let mut first: Option<u64> = None;
    let mut last = 0u64;
    let mut report = ReplayReport {
        messages: 0,
        log_s: 0.0,
        wall_s: 0.0,
        cut: vec![],
        put_errors: 0,
        interrupted: false,
    };
    loop {
        let m = tokio::select! {
            m = rx.recv() => m,
            _ = shutdown.cancelled() => { report.interrupted = true; None }
        };
        let Some(m) = m else { break };
        let t0 = *first.get_or_insert(m.log_time);
        last = last.max(m.log_time);
        if let Some(speed) = config.speed {
            let rel = Duration::from_nanos(m.log_time.saturating_sub(t0)).div_f64(speed);
            let due = wall0 + rel;
            if due > Instant::now() {
                tokio::select! {
                    _ = tokio::time::sleep_until(due) => {}
                    _ = shutdown.cancelled() => { report.interrupted = true; break; }
                }
            }
        }
        // Block, never drop: as fast as possible outruns the network, and a
        // replay that silently thins the log is worse than a slower one.
        if session
            .put(&m.topic, m.data)
            .encoding(m.encoding)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .is_err()
        {
            report.put_errors += 1;
        }
        report.messages += 1;
        progress(report.messages);
    }
    drop(rx);
    report.cut = reader
        .await
        .map_err(|e| ReplayError::Thread(e.to_string()))??;
    report.log_s = first.map_or(0.0, |f| (last - f) as f64 * 1e-9);
    report.wall_s = wall0.elapsed().as_secs_f64();
    Ok(report)
}

/// One fish's twin, re-run from its logged servo samples (the twin service's
/// lockstep model implements this; see the crate README).
pub trait FishTwin {
    /// A telemetry message of this fish, in log order.
    fn on_telemetry(&mut self, telemetry: &Telemetry);
    /// A servo batch of this fish, in log order: the twin states it yields, or
    /// why it refused the batch (reported, and the re-run goes on).
    fn on_servo(&mut self, batch: &ServoBatch) -> Result<Vec<TwinSnapshot>, String>;
    /// The first tick this re-run can reproduce (a re-run seeded from a
    /// checkpoint cannot reproduce the states before it); None: all of them.
    fn reproduces_from_tick(&self) -> Option<u64> {
        None
    }
    /// Where the re-run's parameters came from, for the report.
    fn params_from(&self) -> String {
        "the caller's".into()
    }
}

/// Where one fish's re-run first differs from its log.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Mismatch {
    pub tick: u64,
    /// JSON pointer of the first differing value, e.g. `/x_m`.
    pub field: String,
    pub logged: Value,
    pub recomputed: Value,
}

/// One fish's verdict.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FishVerdict {
    pub fish: FishId,
    pub logged_states: u64,
    pub recomputed_states: u64,
    /// Logged states with `source: predicted` (stepped by the service's clock,
    /// not by samples), which a re-run cannot reproduce and does not compare.
    pub predicted_skipped: u64,
    /// Logged states that had a recomputed state of the same tick.
    pub compared: u64,
    pub identical: u64,
    pub first_mismatch: Option<Mismatch>,
    /// The first error of the re-run (the twin could not be made, or refused
    /// a batch), if any.
    pub error: Option<String>,
    /// True when every logged state was recomputed, bit for bit.
    pub reproduced: bool,
    /// Where the re-run's model parameters came from: its checkpoint, the
    /// logged `twin/params`, or the defaults (said so when none was logged).
    pub params_from: String,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TwinReport {
    pub fish: Vec<FishVerdict>,
    /// True when every fish with logged twin states reproduced them all.
    pub reproduced: bool,
    /// Messages that could not be parsed (named by topic), skipped.
    pub unreadable: u64,
    pub cut: Vec<String>,
}

/// Re-run the twin of every fish in `files` with twins from `make` (called
/// once per fish, at its first servo or telemetry message) and compare with the
/// logged twin states. The logged twin states are read as JSON, so a field the
/// re-run does not produce counts as a mismatch.
pub fn rerun_twin(
    files: &[PathBuf],
    keys: &Keys,
    mut make: impl FnMut(FishId) -> Result<Box<dyn FishTwin>, String>,
) -> Result<TwinReport, ReadError> {
    let mut twins: BTreeMap<FishId, Box<dyn FishTwin>> = BTreeMap::new();
    let mut errors: BTreeMap<FishId, String> = BTreeMap::new();
    let mut recomputed: BTreeMap<FishId, BTreeMap<u64, Value>> = BTreeMap::new();
    let mut logged: BTreeMap<FishId, Vec<(u64, Value)>> = BTreeMap::new();
    let mut predicted: BTreeMap<FishId, u64> = BTreeMap::new();
    let mut unreadable = 0u64;
    let mut cut = Vec::new();
    for f in files {
        let err = for_each_message(f, |m| {
            // The twin's confirmed states: on `twin/confirmed`, or on `twin`
            // in logs from before the now-cast (the now-casts on `twin` say
            // their moment, and are a function of the service's clock).
            let Some((fish, topic)) = keys
                .parse_twin_confirmed(&m.channel.topic)
                .map(|fish| (fish, Topic::Twin))
                .or_else(|| keys.parse_fish_key(&m.channel.topic))
            else {
                return;
            };
            match topic {
                Topic::Servo | Topic::Telemetry => {
                    if errors.contains_key(&fish) && !twins.contains_key(&fish) {
                        return; // its twin could not be made
                    }
                    if !twins.contains_key(&fish) {
                        match make(fish) {
                            Ok(t) => {
                                twins.insert(fish, t);
                            }
                            Err(e) => {
                                errors.insert(fish, format!("cannot make its twin: {e}"));
                                return;
                            }
                        }
                    }
                    let Some(twin) = twins.get_mut(&fish) else {
                        return;
                    };
                    if topic == Topic::Telemetry {
                        match serde_json::from_slice::<Telemetry>(&m.data) {
                            Ok(t) => twin.on_telemetry(&t),
                            Err(_) => unreadable += 1,
                        }
                    } else {
                        match serde_json::from_slice::<ServoBatch>(&m.data) {
                            Ok(b) => match twin.on_servo(&b) {
                                Ok(states) => {
                                    let out = recomputed.entry(fish).or_default();
                                    for s in states {
                                        if let Ok(v) = serde_json::to_value(&s) {
                                            out.insert(s.tick, v);
                                        }
                                    }
                                }
                                Err(e) => {
                                    errors.entry(fish).or_insert(format!(
                                        "servo batch at tick {}: {e}",
                                        b.first_tick
                                    ));
                                }
                            },
                            Err(_) => unreadable += 1,
                        }
                    }
                }
                Topic::Twin => match serde_json::from_slice::<Value>(&m.data) {
                    // Now-casts and predicted states come from the twin
                    // service's clock: not a function of the log.
                    Ok(v) if v.get("moment").is_some() => {}
                    Ok(v) if v.get("source").and_then(Value::as_str) == Some("predicted") => {
                        *predicted.entry(fish).or_default() += 1;
                    }
                    Ok(v) => {
                        let tick = v.get("tick").and_then(Value::as_u64);
                        match tick {
                            Some(t) => logged.entry(fish).or_default().push((t, v)),
                            None => unreadable += 1,
                        }
                    }
                    Err(_) => unreadable += 1,
                },
                _ => {}
            }
        })?;
        if let Some(e) = err {
            cut.push(format!("{}: {e}", f.display()));
        }
    }
    let mut fish = Vec::new();
    let ids: std::collections::BTreeSet<FishId> = logged
        .keys()
        .chain(recomputed.keys())
        .chain(errors.keys())
        .copied()
        .collect();
    for id in ids {
        let from = twins.get(&id).and_then(|t| t.reproduces_from_tick());
        let mut log = logged.remove(&id).unwrap_or_default();
        if let Some(from) = from {
            log.retain(|(tick, _)| *tick >= from);
        }
        let re = recomputed.remove(&id).unwrap_or_default();
        let mut v = FishVerdict {
            fish: id,
            logged_states: log.len() as u64,
            recomputed_states: re.len() as u64,
            predicted_skipped: predicted.get(&id).copied().unwrap_or(0),
            compared: 0,
            identical: 0,
            first_mismatch: None,
            error: errors.remove(&id),
            reproduced: false,
            params_from: twins
                .get(&id)
                .map_or_else(|| "none: no twin was made".into(), |t| t.params_from()),
        };
        for (tick, state) in &log {
            let Some(r) = re.get(tick) else {
                if v.first_mismatch.is_none() {
                    v.first_mismatch = Some(Mismatch {
                        tick: *tick,
                        field: String::new(),
                        logged: Value::String("a twin state".into()),
                        recomputed: Value::Null,
                    });
                }
                continue;
            };
            v.compared += 1;
            match first_difference(state, r, String::new()) {
                None => v.identical += 1,
                Some((field, a, b)) => {
                    if v.first_mismatch.is_none() {
                        v.first_mismatch = Some(Mismatch {
                            tick: *tick,
                            field,
                            logged: a,
                            recomputed: b,
                        });
                    }
                }
            }
        }
        v.reproduced = v.error.is_none() && v.logged_states > 0 && v.identical == v.logged_states;
        fish.push(v);
    }
    let reproduced = !fish.is_empty()
        && fish
            .iter()
            .filter(|f| f.logged_states > 0)
            .all(|f| f.reproduced)
        && fish.iter().any(|f| f.logged_states > 0);
    Ok(TwinReport {
        fish,
        reproduced,
        unreadable,
        cut,
    })
}

/// The first place two JSON values differ, numbers compared bit for bit.
fn first_difference(a: &Value, b: &Value, at: String) -> Option<(String, Value, Value)> {
    let differ = || Some((at.clone(), a.clone(), b.clone()));
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let same = match (x.as_u64(), y.as_u64(), x.as_i64(), y.as_i64()) {
                (Some(p), Some(q), ..) => p == q,
                (_, _, Some(p), Some(q)) => p == q,
                _ => match (x.as_f64(), y.as_f64()) {
                    (Some(p), Some(q)) => p.to_bits() == q.to_bits(),
                    _ => false,
                },
            };
            if same {
                None
            } else {
                differ()
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return differ();
            }
            x.iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (p, q))| first_difference(p, q, format!("{at}/{i}")))
        }
        (Value::Object(x), Value::Object(y)) => {
            for (k, p) in x {
                match y.get(k) {
                    Some(q) => {
                        if let Some(d) = first_difference(p, q, format!("{at}/{k}")) {
                            return Some(d);
                        }
                    }
                    None => return Some((format!("{at}/{k}"), p.clone(), Value::Null)),
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| (format!("{at}/{k}"), Value::Null, y[k].clone()))
        }
        _ if a == b => None,
        _ => differ(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn numbers_are_compared_bit_for_bit() {
        let a = json!({"x_m": 0.1, "midline_m": [[0.0, 1.0]], "tick": 5});
        assert_eq!(first_difference(&a, &a.clone(), String::new()), None);
        let b = json!({"x_m": 0.1 + 1e-18, "midline_m": [[0.0, 1.0]], "tick": 5});
        assert_eq!(first_difference(&a, &b, String::new()), None, "same f64");
        let c = json!({"x_m": 0.1, "midline_m": [[0.0, 1.0000000000000002]], "tick": 5});
        let d = first_difference(&a, &c, String::new()).unwrap();
        assert_eq!(d.0, "/midline_m/0/1");
    }
}

/// Re-run every fish's twin with the twin service's lockstep model, from the
/// logged servo samples and telemetry, in log order.
///
/// Where a fish's re-run starts:
/// - **from its first sample**, when the log holds the servo batch with the
///   twin's first tick ever (`origin_tick` in its checkpoints): a log that
///   starts with the system. The live service made the twin at the first
///   batch *it* heard, which may come after the first the recorder heard, so
///   the re-run starts at the batch holding the tick of the first logged
///   confirmed state; the service's defaults (calibrated parameters, start
///   pose, options) and its recorded placements (`twin/placed`) and
///   assimilated observations (`twin/assimilated`) are applied.
/// - **from its first recorded checkpoint** (`twin/checkpoint`, ~1 Hz),
///   otherwise: a log that starts mid-run, a single rotated file, a fish the
///   service resumed. The checkpoint holds the twin's whole state and its own
///   parameters; the re-run restores it, steps the batches after it, and is
///   compared from the checkpoint's tick on.
///
/// A fish with neither is re-run from its first logged batch, and its states
/// differ if the log does not hold its start.
pub fn rerun_twin_service(files: &[PathBuf], keys: &Keys) -> Result<TwinReport, ReadError> {
    use shoal_proto::messages::{
        ServoBatch, Telemetry, TwinAssimilation, TwinPlacement, TwinSnapshot, TwinSource,
    };
    use shoal_proto::{FishId, Topic};
    use shoal_twin::lockstep::{Lockstep, LockstepOptions, Pose, ServiceCheckpoint};
    use std::collections::{BTreeMap, VecDeque};

    // Pass 1: the first confirmed tick of every fish's logged twin, the
    // placements the service made (inputs of the twin, applied at their ticks),
    // the first checkpoint, and the first logged servo tick.
    let mut first_tick: BTreeMap<FishId, u64> = BTreeMap::new();
    let mut placements: BTreeMap<FishId, VecDeque<TwinPlacement>> = BTreeMap::new();
    let mut assimilations: BTreeMap<FishId, VecDeque<TwinAssimilation>> = BTreeMap::new();
    let mut logged_params: BTreeMap<FishId, shoal_twin::FishParams> = BTreeMap::new();
    let mut first_checkpoint: BTreeMap<FishId, Lockstep> = BTreeMap::new();
    let mut first_servo_tick: BTreeMap<FishId, u64> = BTreeMap::new();
    for f in files {
        crate::read::for_each_message(f, |m| {
            if let Some(fish) = keys.parse_twin_checkpoint(&m.channel.topic) {
                if first_checkpoint.contains_key(&fish) {
                    return;
                }
                let restored = serde_json::from_slice::<ServiceCheckpoint>(&m.data)
                    .map_err(|e| e.to_string())
                    .and_then(|c| Lockstep::restore(c.checkpoint).map_err(|e| e.to_string()));
                if let Ok(l) = restored {
                    if l.id() == fish && l.next_tick().is_some() {
                        first_checkpoint.insert(fish, l);
                    }
                }
            } else if let Some((fish, Topic::Servo)) = keys.parse_fish_key(&m.channel.topic) {
                if let Ok(b) = serde_json::from_slice::<ServoBatch>(&m.data) {
                    let e = first_servo_tick.entry(fish).or_insert(b.first_tick);
                    *e = (*e).min(b.first_tick);
                }
            } else if let Some(fish) = keys.parse_twin_confirmed(&m.channel.topic).or_else(|| {
                match keys.parse_fish_key(&m.channel.topic) {
                    Some((fish, Topic::Twin)) => Some(fish),
                    _ => None,
                }
            }) {
                if let Ok(t) = serde_json::from_slice::<TwinSnapshot>(&m.data) {
                    if t.source == TwinSource::Confirmed && t.moment.is_none() {
                        let e = first_tick.entry(fish).or_insert(t.tick);
                        *e = (*e).min(t.tick);
                    }
                }
            } else if let Some(fish) = keys.parse_twin_placed(&m.channel.topic) {
                if let Ok(p) = serde_json::from_slice::<TwinPlacement>(&m.data) {
                    placements.entry(fish).or_default().push_back(p);
                }
            } else if let Some(fish) = keys.parse_twin_params(&m.channel.topic) {
                if let Ok(p) = serde_json::from_slice::<shoal_twin::FishParams>(&m.data) {
                    logged_params.entry(fish).or_insert(p);
                }
            } else if let Some(fish) = keys.parse_twin_assimilated(&m.channel.topic) {
                if let Ok(a) = serde_json::from_slice::<TwinAssimilation>(&m.data) {
                    assimilations.entry(fish).or_default().push_back(a);
                }
            }
        })?;
    }

    struct Rerun {
        lockstep: Lockstep,
        /// Skip batches until the one holding this tick (the service's first,
        /// or the checkpoint's next).
        start_at: Option<u64>,
        /// Seeded from a checkpoint: compare from this tick on.
        seeded_at: Option<u64>,
        /// The service's placements and assimilations still to apply, in order.
        placements: VecDeque<TwinPlacement>,
        assimilations: VecDeque<TwinAssimilation>,
        params_from: String,
    }
    impl FishTwin for Rerun {
        fn on_telemetry(&mut self, t: &Telemetry) {
            // Telemetry from before a checkpoint is older (by tick) than the
            // gait the checkpoint holds; the lockstep keeps the newest.
            self.lockstep.on_telemetry(t)
        }
        fn on_servo(&mut self, b: &ServoBatch) -> Result<Vec<TwinSnapshot>, String> {
            if let Some(start) = self.start_at {
                if b.first_tick + (b.servo_deg.len() as u64) <= start {
                    return Ok(Vec::new());
                }
                self.start_at = None;
            }
            self.lockstep
                .apply_placements_before(&mut self.placements, b);
            self.lockstep
                .apply_assimilations_before(&mut self.assimilations, b);
            self.lockstep.on_servo(b).map_err(|e| e.to_string())
        }
        fn reproduces_from_tick(&self) -> Option<u64> {
            self.seeded_at
        }
        fn params_from(&self) -> String {
            self.params_from.clone()
        }
    }
    rerun_twin(files, keys, |id| {
        let mut placements = placements.remove(&id).unwrap_or_default();
        let mut assimilations = assimilations.remove(&id).unwrap_or_default();
        let holds_the_start = match (first_checkpoint.get(&id), first_servo_tick.get(&id)) {
            (Some(c), Some(first)) => c.origin_tick().is_some_and(|o| *first <= o),
            (Some(_), None) => false,
            (None, _) => true,
        };
        if !holds_the_start {
            if let Some(lockstep) = first_checkpoint.remove(&id) {
                let next = lockstep.next_tick();
                // Placements before the checkpoint are in its state already.
                placements.retain(|p| p.before_tick.is_some_and(|t| Some(t) >= next));
                assimilations.retain(|a| a.before_tick.is_some_and(|t| Some(t) >= next));
                return Ok(Box::new(Rerun {
                    lockstep,
                    start_at: next,
                    seeded_at: next,
                    placements,
                    assimilations,
                    params_from: "its checkpoint".into(),
                }) as Box<dyn FishTwin>);
            }
        }
        // The parameters the service published for this fish (never silently
        // the defaults: the report says which), and the service's default
        // options (walls, estimator).
        let (params, params_from) = match logged_params.remove(&id) {
            Some(p) => (p, "the logged twin/params".to_string()),
            None => (
                shoal_twin::FishParams::default(),
                "the defaults: no twin/params or checkpoint in the log".to_string(),
            ),
        };
        Lockstep::with_options(id, params, Pose::default(), LockstepOptions::in_the_tank())
            .map(|lockstep| {
                Box::new(Rerun {
                    lockstep,
                    start_at: first_tick.get(&id).copied(),
                    seeded_at: None,
                    placements,
                    assimilations,
                    params_from,
                }) as Box<dyn FishTwin>
            })
            .map_err(|e| e.to_string())
    })
}
