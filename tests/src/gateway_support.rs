//! Support for the gateway and browser tests: synthetic samples as a bridge or
//! the twin service would publish them, and two stand-ins for services that are
//! built in parallel with the gateway:
//!
//! - [`StandInMissions`]: a tiny missions service answering the missions issue's
//!   contract on `{root}/missions/{new,list,abort}`, publishing status changes on
//!   `{root}/fish/{id}/mission`, sending the gait to the bridge on
//!   `{root}/fish/{id}/cmd`, and aborting running missions on `{root}/fleet/estop`.
//!   **A stand-in until the real missions service (services/missions) is merged**;
//!   then the tests should run the real one.
//! - [`StandInTwin`]: steps a real shoal-twin model from each fish's servo samples
//!   and publishes `{root}/fish/{id}/twin`, as the twin service will.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use shoal_proto::messages::{
    Estop, LinkState, LinkStatus, Mission, MissionRequest, MissionState, MissionSubmit, ServoBatch,
    TwinSnapshot, TwinSource,
};
use shoal_proto::{FishId, Gait, Keys, Topic};
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::Session;

pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// A plausible twin state of a fish at rest at (x, y), heading `heading_deg`.
pub fn twin_snapshot(id: u8, x_m: f64, y_m: f64, heading_deg: f64) -> TwinSnapshot {
    let (s, c) = heading_deg.to_radians().sin_cos();
    // Nose ahead of the head, then 11 points back along the body: 310 mm in all.
    let mut midline = vec![[x_m + 0.12 * c, y_m + 0.12 * s]];
    for i in 0..10 {
        let d = 0.019 * i as f64;
        midline.push([x_m - d * c, y_m - d * s]);
    }
    TwinSnapshot {
        id: FishId::new(id).unwrap(),
        t_s: 1.0,
        tick: 50,
        x_m,
        y_m,
        heading_deg,
        speed_m_s: 0.0,
        speed_bl_s: 0.0,
        yaw_rate_deg_s: 0.0,
        servo_deg: 0.0,
        phi_deg: 0.0,
        theta_deg: [0.0; 3],
        midline_m: midline,
        strouhal: 0.0,
        reynolds: 0.0,
        froude_efficiency: 0.0,
        tail_amplitude_pp_m: 0.0,
        source: TwinSource::Confirmed,
    }
}

/// A link status as a bridge publishes it, for a fish that is heard.
pub fn link_status(id: u8) -> LinkStatus {
    LinkStatus {
        fish: FishId::new(id).unwrap(),
        state: LinkState::Up,
        reason: None,
        port: format!("/dev/pts/fish-{id}"),
        frames_rx: 100,
        frames_tx: 40,
        bytes_rx: 3100,
        bytes_tx: 900,
        frames_lost: 5,
        framing_errors: 1,
        crc_errors: 2,
        mac_rejects: 0,
        replay_rejects: 0,
        malformed: 0,
        cmds_sent: 3,
        cmds_acked: 3,
        cmds_failed: 0,
        retries: 1,
        port_opens: 1,
        last_heard_s: Some(now_s()),
        t_s: now_s(),
    }
}

pub async fn put_json(session: &Session, key: &str, v: &impl serde::Serialize) {
    session
        .put(key, serde_json::to_vec(v).unwrap())
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .expect("put");
}

fn gait_of(m: &MissionRequest) -> Gait {
    match *m {
        MissionRequest::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg,
            ..
        } => Gait::Swim {
            frequency_hz,
            amplitude_deg,
            bias_deg,
        },
        MissionRequest::Turn { direction, .. } => Gait::paper_turn(direction),
        // The stand-in does not steer: a goto just swims.
        MissionRequest::Goto { .. } => Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        },
        MissionRequest::Stop => Gait::Stop,
    }
}

/// A stand-in for the missions service (see the module docs).
pub struct StandInMissions {
    pub missions: Arc<Mutex<Vec<Mission>>>,
    /// Submissions received (as the gateway sent them).
    pub submissions: Arc<Mutex<Vec<MissionSubmit>>>,
    stop: CancellationToken,
}

impl StandInMissions {
    /// Serve on `session`. Submissions for a fish in `refuse` are refused with 409
    /// ("link lost"), to show a refusal reaches the REST client.
    pub async fn start(session: Session, keys: Keys, refuse: Vec<u8>) -> StandInMissions {
        let missions: Arc<Mutex<Vec<Mission>>> = Arc::default();
        let submissions: Arc<Mutex<Vec<MissionSubmit>>> = Arc::default();
        let stop = CancellationToken::new();
        let new_q = session
            .declare_queryable(keys.missions_new())
            .await
            .unwrap();
        let list_q = session
            .declare_queryable(keys.missions_list())
            .await
            .unwrap();
        let abort_q = session
            .declare_queryable(keys.missions_abort())
            .await
            .unwrap();
        let estop = session.declare_subscriber(keys.estop()).await.unwrap();
        let (ms, subs, st) = (missions.clone(), submissions.clone(), stop.clone());
        tokio::spawn(async move {
            let mut next = 1u64;
            let publish = |m: &Mission| {
                let s = session.clone();
                let key = keys.fish(m.fish, Topic::Mission);
                let body = serde_json::to_vec(m).unwrap();
                async move {
                    let _ = s.put(key, body).encoding(Encoding::APPLICATION_JSON).await;
                }
            };
            let command = |fish: FishId, g: Gait| {
                let s = session.clone();
                let key = keys.fish(fish, Topic::Cmd);
                async move {
                    let _ = s
                        .put(key, serde_json::to_vec(&g).unwrap())
                        .encoding(Encoding::APPLICATION_JSON)
                        .await;
                }
            };
            loop {
                tokio::select! {
                    _ = st.cancelled() => break,
                    q = new_q.recv_async() => {
                        let Ok(q) = q else { break };
                        let payload = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                        let sub: MissionSubmit = match serde_json::from_slice(&payload) {
                            Ok(s) => s,
                            Err(e) => {
                                let err = serde_json::json!({"error": format!("bad submission: {e}"), "status": 400});
                                let _ = q.reply_err(err.to_string()).await;
                                continue;
                            }
                        };
                        subs.lock().unwrap().push(sub.clone());
                        if let Some(f) = sub.fish.iter().find(|f| refuse.contains(&f.get())) {
                            let err = serde_json::json!({"error": format!("fish {f}: the radio link is lost"), "field": "fish", "status": 409});
                            let _ = q.reply_err(err.to_string()).await;
                            continue;
                        }
                        let group = (sub.fish.len() > 1).then(|| format!("g{next}"));
                        let mut created = Vec::new();
                        for f in &sub.fish {
                            // A new mission supersedes the fish's running one.
                            let old: Vec<Mission> = {
                                let mut all = ms.lock().unwrap();
                                all.iter_mut()
                                    .filter(|m| m.fish == *f && !m.state.is_final())
                                    .map(|m| {
                                        m.state = MissionState::Aborted;
                                        m.reason = Some("superseded by a new mission".into());
                                        m.ended_s = Some(now_s());
                                        m.clone()
                                    })
                                    .collect()
                            };
                            for m in &old {
                                publish(m).await;
                            }
                            let m = Mission {
                                id: format!("m{next}"),
                                fish: *f,
                                request: sub.mission,
                                state: MissionState::Running,
                                reason: None,
                                created_s: now_s(),
                                started_s: Some(now_s()),
                                ended_s: None,
                                group: group.clone(),
                            };
                            next += 1;
                            ms.lock().unwrap().push(m.clone());
                            command(*f, gait_of(&sub.mission)).await;
                            publish(&m).await;
                            created.push(m);
                        }
                        let ke = q.key_expr().clone();
                        let _ = q.reply(ke, serde_json::to_vec(&created).unwrap()).encoding(Encoding::APPLICATION_JSON).await;
                    }
                    q = list_q.recv_async() => {
                        let Ok(q) = q else { break };
                        let fish = q.parameters().get("fish").and_then(|f| f.parse::<FishId>().ok());
                        let state = q.parameters().get("state").and_then(|s| serde_json::from_value::<MissionState>(serde_json::Value::String(s.into())).ok());
                        let list: Vec<Mission> = ms.lock().unwrap().iter()
                            .filter(|m| fish.is_none_or(|f| m.fish == f))
                            .filter(|m| state.is_none_or(|s| m.state == s))
                            .cloned().collect();
                        let ke = q.key_expr().clone();
                        let _ = q.reply(ke, serde_json::to_vec(&list).unwrap()).encoding(Encoding::APPLICATION_JSON).await;
                    }
                    q = abort_q.recv_async() => {
                        let Ok(q) = q else { break };
                        let payload = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                        let id = serde_json::from_slice::<serde_json::Value>(&payload).ok()
                            .and_then(|v| v.get("id").and_then(|i| i.as_str()).map(String::from))
                            .unwrap_or_default();
                        let found = {
                            let mut all = ms.lock().unwrap();
                            all.iter_mut().find(|m| m.id == id).map(|m| {
                                if !m.state.is_final() {
                                    m.state = MissionState::Aborted;
                                    m.reason = Some("aborted by the operator".into());
                                    m.ended_s = Some(now_s());
                                }
                                m.clone()
                            })
                        };
                        match found {
                            Some(m) => {
                                command(m.fish, Gait::Stop).await;
                                publish(&m).await;
                                let ke = q.key_expr().clone();
                                let _ = q.reply(ke, serde_json::to_vec(&m).unwrap()).encoding(Encoding::APPLICATION_JSON).await;
                            }
                            None => {
                                let err = serde_json::json!({"error": format!("mission {id} is unknown"), "status": 404});
                                let _ = q.reply_err(err.to_string()).await;
                            }
                        }
                    }
                    s = estop.recv_async() => {
                        let Ok(s) = s else { break };
                        let why = serde_json::from_slice::<Estop>(&s.payload().to_bytes()).ok()
                            .and_then(|e| e.reason).unwrap_or_else(|| "e-stop".into());
                        let aborted: Vec<Mission> = ms.lock().unwrap().iter_mut()
                            .filter(|m| !m.state.is_final())
                            .map(|m| {
                                m.state = MissionState::Aborted;
                                m.reason = Some(format!("e-stop: {why}"));
                                m.ended_s = Some(now_s());
                                m.clone()
                            })
                            .collect();
                        for m in &aborted {
                            publish(m).await;
                        }
                    }
                }
            }
        });
        StandInMissions {
            missions,
            submissions,
            stop,
        }
    }
}

impl Drop for StandInMissions {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

/// A stand-in for the twin service: a real shoal-twin model per fish, stepped by
/// exactly the servo samples the bridge publishes, its state published after
/// every batch. Fish start spread over the tank.
pub struct StandInTwin {
    stop: CancellationToken,
}

impl StandInTwin {
    pub async fn start(session: Session, keys: Keys, fish: &[u8]) -> StandInTwin {
        let stop = CancellationToken::new();
        let sub = session
            .declare_subscriber(keys.every_fish(Topic::Servo))
            .await
            .unwrap();
        let mut twins = BTreeMap::new();
        for (i, id) in fish.iter().enumerate() {
            let mut t = shoal_twin::Twin::new(shoal_twin::FishParams::calibrated()).unwrap();
            t.set_pose(0.4, 0.2 + 0.3 * i as f64, 0.0);
            twins.insert(FishId::new(*id).unwrap(), (t, 0u64));
        }
        let st = stop.clone();
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    _ = st.cancelled() => break,
                    s = sub.recv_async() => {
                        let Ok(s) = s else { break };
                        let Ok(batch) = serde_json::from_slice::<ServoBatch>(&s.payload().to_bytes()) else { continue };
                        let Some((twin, tick)) = twins.get_mut(&batch.fish) else { continue };
                        for a in &batch.servo_deg {
                            twin.step(*a, batch.period_s);
                        }
                        *tick = batch.first_tick + batch.servo_deg.len() as u64;
                        let t = twin.state();
                        let snap = TwinSnapshot {
                            id: batch.fish,
                            t_s: t.t_s,
                            tick: *tick,
                            x_m: t.x_m,
                            y_m: t.y_m,
                            heading_deg: t.heading_deg,
                            speed_m_s: t.speed_m_s,
                            speed_bl_s: t.speed_bl_s,
                            yaw_rate_deg_s: t.yaw_rate_deg_s,
                            servo_deg: t.servo_cmd_deg,
                            phi_deg: t.phi_deg,
                            theta_deg: t.theta_deg,
                            midline_m: t.midline_m.clone(),
                            strouhal: t.strouhal,
                            reynolds: t.reynolds,
                            froude_efficiency: t.froude_efficiency,
                            tail_amplitude_pp_m: t.tail_amplitude_pp_m,
                            source: TwinSource::Confirmed,
                        };
                        put_json(&session, &keys.fish(batch.fish, Topic::Twin), &snap).await;
                    }
                }
            }
        });
        StandInTwin { stop }
    }
}

impl Drop for StandInTwin {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}
