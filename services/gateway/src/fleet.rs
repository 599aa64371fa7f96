//! What the gateway knows about the fleet: the latest twin, link, telemetry,
//! observed pose and missions of every fish, kept from Zenoh samples, and the
//! event stream the WebSocket clients read.
//!
//! A fish is known once any of its keys has been seen (a bridge publishes its link
//! status every second, so a served fish appears within a second).

use std::collections::BTreeMap;
use std::sync::{Mutex, RwLock};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::ws::Utf8Bytes;
use shoal_proto::messages::{
    LinkState, LinkStatus, Mission, MissionState, ObservedPose, Telemetry, TrackerStatus,
    TwinSnapshot,
};
use shoal_proto::{FishId, Topic};
use tokio::sync::broadcast;

use crate::api::{FishSummary, LinkSummary, TwinSummary};

/// Missions kept in memory for `mission` (current) and the metrics; the oldest
/// finished ones are forgotten beyond this (the missions service keeps history).
const MAX_MISSIONS: usize = 10_000;

pub use shoal_proto::now_s;

#[derive(Default)]
struct FishEntry {
    /// The latest twin state as received (valid JSON, served as is: the REST
    /// twin route must be cheap) and parsed (for summaries).
    twin_json: Option<Bytes>,
    twin: Option<TwinSnapshot>,
    twin_at: Option<Instant>,
    /// Seconds between the last two twin states (the twin's publishing interval).
    twin_interval_s: Option<f64>,
    twin_count: u64,
    link: Option<LinkStatus>,
    link_at: Option<Instant>,
    telemetry: Option<Telemetry>,
    observed: Option<ObservedPose>,
}

/// Shared state, updated by the Zenoh ingest tasks, read by the handlers.
pub struct Fleet {
    fish: RwLock<BTreeMap<FishId, FishEntry>>,
    missions: RwLock<BTreeMap<String, Mission>>,
    /// Pre-serialised events for the WebSocket clients (cheap to clone per client).
    events: broadcast::Sender<Utf8Bytes>,
    /// Link status older than this counts as lost (the bridge reports every second).
    link_stale: Duration,
    /// Samples received per topic, and samples refused as unreadable.
    pub samples: Mutex<BTreeMap<&'static str, (u64, u64)>>,
    /// The camera tracker's last status (`{root}/tracker/status`), and when.
    tracker: RwLock<Option<(Instant, TrackerStatus)>>,
}

impl Fleet {
    pub fn new(link_stale: Duration) -> Fleet {
        let (events, _) = broadcast::channel(1024);
        Fleet {
            fish: RwLock::default(),
            missions: RwLock::default(),
            events,
            link_stale,
            samples: Mutex::default(),
            tracker: RwLock::default(),
        }
    }

    /// A `{root}/tracker/status` sample: kept, and sent to the stream as
    /// `{"type": "tracker", "data": {...}}`. Unreadable ones are dropped.
    pub fn ingest_tracker(&self, payload: &[u8]) {
        let Ok(status) = serde_json::from_slice::<TrackerStatus>(payload) else {
            tracing::debug!("dropped an unreadable tracker status");
            return;
        };
        *self.tracker.write().unwrap_or_else(|e| e.into_inner()) = Some((Instant::now(), status));
        if self.events.receiver_count() > 0 {
            let s = format!(
                r#"{{"type":"tracker","data":{}}}"#,
                String::from_utf8_lossy(payload)
            );
            let _ = self.events.send(Utf8Bytes::from(s));
        }
    }

    /// The tracker's last status and how long ago it came (None: never).
    pub fn tracker(&self) -> Option<(f64, TrackerStatus)> {
        let t = self.tracker.read().unwrap_or_else(|e| e.into_inner());
        t.as_ref()
            .map(|(at, s)| (at.elapsed().as_secs_f64(), s.clone()))
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Utf8Bytes> {
        self.events.subscribe()
    }

    pub fn clients(&self) -> usize {
        self.events.receiver_count()
    }

    fn count(&self, topic: Topic, ok: bool) {
        let mut s = self.samples.lock().unwrap_or_else(|e| e.into_inner());
        let e = s.entry(topic.leaf()).or_default();
        if ok {
            e.0 += 1;
        } else {
            e.1 += 1;
        }
    }

    fn emit(&self, kind: &str, fish: FishId, data: &[u8]) {
        if self.events.receiver_count() == 0 {
            return;
        }
        // `data` is JSON we parsed already, so the event is valid JSON.
        let mut s = String::with_capacity(data.len() + 40);
        s.push_str(r#"{"type":""#);
        s.push_str(kind);
        s.push_str(r#"","fish":"#);
        s.push_str(&fish.to_string());
        s.push_str(r#","data":"#);
        s.push_str(&String::from_utf8_lossy(data));
        s.push('}');
        let _ = self.events.send(Utf8Bytes::from(s));
    }

    fn with_fish(&self, id: FishId, f: impl FnOnce(&mut FishEntry)) {
        let mut fish = self.fish.write().unwrap_or_else(|e| e.into_inner());
        f(fish.entry(id).or_default());
    }

    /// A sample on `{root}/fish/{id}/{topic}`. Unreadable payloads are counted and
    /// dropped (they never reach a client).
    pub fn ingest(&self, id: FishId, topic: Topic, payload: &[u8]) {
        let ok = match topic {
            Topic::Twin => match serde_json::from_slice::<TwinSnapshot>(payload) {
                Ok(t) => {
                    let now = Instant::now();
                    self.with_fish(id, |e| {
                        if let Some(prev) = e.twin_at {
                            e.twin_interval_s = Some(now.duration_since(prev).as_secs_f64());
                        }
                        e.twin = Some(t);
                        e.twin_json = Some(Bytes::copy_from_slice(payload));
                        e.twin_at = Some(now);
                        e.twin_count += 1;
                    });
                    self.emit("twin", id, payload);
                    true
                }
                Err(_) => false,
            },
            Topic::Link => match serde_json::from_slice::<LinkStatus>(payload) {
                Ok(l) => {
                    self.with_fish(id, |e| {
                        e.link = Some(l);
                        e.link_at = Some(Instant::now());
                    });
                    self.emit("link", id, payload);
                    true
                }
                Err(_) => false,
            },
            Topic::Telemetry => match serde_json::from_slice::<Telemetry>(payload) {
                Ok(t) => {
                    self.with_fish(id, |e| e.telemetry = Some(t));
                    self.emit("telemetry", id, payload);
                    true
                }
                Err(_) => false,
            },
            Topic::Observed => match serde_json::from_slice::<ObservedPose>(payload) {
                Ok(o) => {
                    self.with_fish(id, |e| e.observed = Some(o));
                    self.emit("observed", id, payload);
                    true
                }
                Err(_) => false,
            },
            Topic::Mission => match serde_json::from_slice::<Mission>(payload) {
                Ok(m) => {
                    self.with_fish(id, |_| {});
                    self.remember_missions(std::slice::from_ref(&m));
                    self.emit("mission", id, payload);
                    true
                }
                Err(_) => false,
            },
            _ => return,
        };
        self.count(topic, ok);
        if !ok {
            tracing::debug!(fish = %id, topic = topic.leaf(), "dropped an unreadable sample");
        }
    }

    /// Missions learned from the missions service (replies or status changes).
    pub fn remember_missions(&self, ms: &[Mission]) {
        let mut missions = self.missions.write().unwrap_or_else(|e| e.into_inner());
        for m in ms {
            match missions.get_mut(&m.id) {
                Some(known) if !m.supersedes(known) => {}
                Some(known) => *known = m.clone(),
                None => {
                    missions.insert(m.id.clone(), m.clone());
                }
            }
        }
        if missions.len() > MAX_MISSIONS {
            // Forget the oldest finished missions.
            let mut done: Vec<(f64, String)> = missions
                .values()
                .filter(|m| m.state.is_final())
                .map(|m| (m.created_s, m.id.clone()))
                .collect();
            done.sort_by(|a, b| a.0.total_cmp(&b.0));
            let excess = missions.len() - MAX_MISSIONS;
            for (_, id) in done.into_iter().take(excess) {
                missions.remove(&id);
            }
        }
    }

    pub fn is_known(&self, id: FishId) -> bool {
        self.fish
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .contains_key(&id)
    }

    pub fn ids(&self) -> Vec<FishId> {
        self.fish
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .keys()
            .copied()
            .collect()
    }

    /// The raw twin JSON of a fish: None if the fish is unknown, Some(None) if it
    /// has no twin state yet.
    pub fn twin_json(&self, id: FishId) -> Option<Option<Bytes>> {
        let fish = self.fish.read().unwrap_or_else(|e| e.into_inner());
        fish.get(&id).map(|e| e.twin_json.clone())
    }

    /// The current mission of a fish: the newest one not finished, running first.
    fn current_mission(&self, id: FishId) -> Option<Mission> {
        let missions = self.missions.read().unwrap_or_else(|e| e.into_inner());
        missions
            .values()
            .filter(|m| m.fish == id && !m.state.is_final())
            .max_by(|a, b| {
                let rank = |m: &Mission| u8::from(m.state == MissionState::Running);
                rank(a)
                    .cmp(&rank(b))
                    .then(a.created_s.total_cmp(&b.created_s))
            })
            .cloned()
    }

    /// Missions known, by state name (every state listed, zeros included).
    pub fn missions_by_state(&self) -> Vec<(&'static str, usize)> {
        let missions = self.missions.read().unwrap_or_else(|e| e.into_inner());
        use MissionState::*;
        [
            (Queued, "queued"),
            (Running, "running"),
            (Succeeded, "succeeded"),
            (Failed, "failed"),
            (Aborted, "aborted"),
        ]
        .into_iter()
        .map(|(s, name)| (name, missions.values().filter(|m| m.state == s).count()))
        .collect()
    }

    pub fn summary(&self, id: FishId) -> Option<FishSummary> {
        let mission = self.current_mission(id);
        let fish = self.fish.read().unwrap_or_else(|e| e.into_inner());
        let e = fish.get(&id)?;
        Some(self.summarise(id, e, mission))
    }

    pub fn summaries(&self) -> Vec<FishSummary> {
        self.ids()
            .into_iter()
            .filter_map(|id| self.summary(id))
            .collect()
    }

    fn summarise(&self, id: FishId, e: &FishEntry, mission: Option<Mission>) -> FishSummary {
        let now = now_s();
        let link = match (&e.link, e.link_at) {
            (Some(l), Some(at)) => {
                let stale = at.elapsed() > self.link_stale;
                LinkSummary {
                    state: if stale { LinkState::Lost } else { l.state },
                    reason: if stale {
                        Some(format!(
                            "the bridge has not reported this fish for {:.0} s",
                            at.elapsed().as_secs_f64()
                        ))
                    } else {
                        l.reason.clone()
                    },
                    port: Some(l.port.clone()),
                    counters: l.counters.clone(),
                    packet_loss: l.counters.packet_loss(),
                    last_heard_s: l.last_heard_s,
                    heard_ago_s: l.last_heard_s.map(|t| (now - t).max(0.0)),
                }
            }
            _ => LinkSummary::never_heard(),
        };
        let twin = e.twin.as_ref().map(|t| TwinSummary {
            t_s: t.t_s,
            x_m: t.x_m,
            y_m: t.y_m,
            heading_deg: t.heading_deg,
            speed_m_s: t.speed_m_s,
            speed_bl_s: t.speed_bl_s,
            servo_deg: t.servo_deg,
            phi_deg: t.phi_deg,
            source: t.source,
            age_s: e.twin_at.map(|a| a.elapsed().as_secs_f64()).unwrap_or(0.0),
        });
        FishSummary {
            fish: id,
            name: format!("Fish {id}"),
            link,
            battery_v: e.telemetry.as_ref().map(|t| t.battery_v),
            failsafe: e.telemetry.as_ref().map(|t| t.failsafe),
            mission,
            twin,
            observed: e.observed.clone(),
        }
    }

    /// Per-fish numbers for /metrics.
    pub fn metric_rows(&self) -> Vec<FishMetrics> {
        let fish = self.fish.read().unwrap_or_else(|e| e.into_inner());
        fish.iter()
            .map(|(id, e)| FishMetrics {
                id: *id,
                link: e.link.clone(),
                link_up: e.link.as_ref().is_some_and(|l| l.state == LinkState::Up)
                    && e.link_at.is_some_and(|a| a.elapsed() <= self.link_stale),
                battery_v: e.telemetry.as_ref().map(|t| t.battery_v),
                twin_count: e.twin_count,
                twin_age_s: e.twin_at.map(|a| a.elapsed().as_secs_f64()),
                twin_interval_s: e.twin_interval_s,
            })
            .collect()
    }
}

pub struct FishMetrics {
    pub id: FishId,
    pub link: Option<LinkStatus>,
    pub link_up: bool,
    pub battery_v: Option<f64>,
    pub twin_count: u64,
    pub twin_age_s: Option<f64>,
    pub twin_interval_s: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_proto::messages::MissionRequest;

    fn mission(state: MissionState) -> Mission {
        Mission {
            id: "m1-1".into(),
            fish: FishId::new(2).unwrap(),
            request: MissionRequest::Stop,
            state,
            reason: None,
            created_s: 1.0,
            started_s: None,
            ended_s: None,
            group: None,
            plan: None,
            replans: 0,
        }
    }

    /// The race the browser test found: a mission list read before an e-stop
    /// arrived after the abort and showed the fish still running.
    #[test]
    fn an_older_copy_does_not_bring_a_mission_back() {
        let fleet = Fleet::new(Duration::from_secs(3));
        let fish = FishId::new(2).unwrap();
        fleet.remember_missions(&[mission(MissionState::Running)]);
        assert!(fleet.current_mission(fish).is_some());
        fleet.remember_missions(&[mission(MissionState::Aborted)]);
        fleet.remember_missions(&[mission(MissionState::Running)]);
        fleet.remember_missions(&[mission(MissionState::Queued)]);
        assert_eq!(fleet.current_mission(fish), None);
        let missions = fleet.missions.read().unwrap();
        assert_eq!(missions["m1-1"].state, MissionState::Aborted);
    }

    #[test]
    fn a_mission_moves_forward() {
        let fleet = Fleet::new(Duration::from_secs(3));
        let fish = FishId::new(2).unwrap();
        fleet.remember_missions(&[mission(MissionState::Queued)]);
        fleet.remember_missions(&[mission(MissionState::Running)]);
        let now = fleet.current_mission(fish).unwrap();
        assert_eq!(now.state, MissionState::Running);
    }
}
