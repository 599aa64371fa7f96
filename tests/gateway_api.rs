//! The REST API through `app(state).oneshot(request)`, every route with good and
//! bad input and auth. Two harnesses:
//!
//! - [`Harness::start`], for the gateway's read path: the gateway's state is fed
//!   through a real Zenoh session on loopback, the test publishing link, telemetry,
//!   observed and twin samples exactly as the bridge, the tracker and the twin
//!   service would (so the values it reads back are known). No missions service:
//!   mission routes answer 503.
//! - [`Harness::live`], for the mission routes and the event stream: everything
//!   real. Three simulated fish with physics and an overhead tracker on PTYs, the
//!   bridge, the twin service and the missions service (its fleet fish 1 and 2
//!   only, so that fish 3, which the gateway sees, is refused by the missions
//!   service itself), all on the rig's Zenoh sessions.
//!
//! The WebSocket tests run a real HTTP server on 127.0.0.1:0.

use std::time::Duration;

use axum::body::Body;
use axum::http::{header, Method, Request, StatusCode};
use futures::{SinkExt, StreamExt};
use http_body_util::BodyExt;
use serde_json::{json, Value};
use shoal_e2e::gateway_support::{link_status, put_json, twin_snapshot};
use shoal_e2e::{wait_fish, zenoh_pair, Rig, TwinService};
use shoal_gateway::{app, AppState, GatewayConfig, Token};
use shoal_proto::messages::{
    Estop, Mission, MissionRequest, MissionState, ObservedPose, Telemetry, TwinSnapshot,
};
use shoal_proto::wire::GaitKind;
use shoal_proto::{FishId, Gait, Keys, Topic};
use shoal_sim::ChannelConfig;
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;
use zenoh::Session;

const OPERATOR: &str = "operator-token-0123456789";
const VIEWER: &str = "viewer-token-0123456789ab";

struct Harness {
    state: AppState,
    feeder: Session,
    keys: Keys,
    /// The live system ([`Harness::live`]): sim fish, bridge, twin service.
    rig: Option<Rig>,
    twin: Option<TwinService>,
    shutdown: CancellationToken,
}

struct Reply {
    status: StatusCode,
    headers: axum::http::HeaderMap,
    body: Value,
    text: String,
}

fn gateway_config(reads_need_token: bool) -> GatewayConfig {
    let mut config = GatewayConfig::new(
        "127.0.0.1:0".parse().unwrap(),
        Token::new(OPERATOR).unwrap(),
    );
    config.auth.viewer = Some(Token::new(VIEWER).unwrap());
    config.auth.reads_need_token = reads_need_token;
    // A slow day: on a loaded machine the missions service's fence (its
    // flights on the twin, a debug build) took over the default 3 s, and a
    // test of the e-stop failed on its first mission. A missing service is
    // still told at once (no queryable), whatever this is.
    config.missions_timeout = Duration::from_secs(10);
    config
}

impl Harness {
    /// A gateway fed by three fish as the test publishes them (links for 1-3,
    /// twins for 1-2, telemetry and observed pose for 1), no missions service.
    async fn start(reads_need_token: bool) -> Harness {
        shoal_e2e::init_logs();
        let (gw, feeder) = zenoh_pair().await;
        let shutdown = CancellationToken::new();
        let state = AppState::connect(gateway_config(reads_need_token), gw, shutdown.clone())
            .await
            .unwrap();
        let h = Harness {
            state,
            feeder,
            keys: Keys::default(),
            rig: None,
            twin: None,
            shutdown,
        };
        // Declarations spread asynchronously: publish until the gateway has all three.
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        loop {
            h.feed().await;
            if h.state.fleet().ids().len() == 3
                && h.state.fleet().twin_json(fid(2)).flatten().is_some()
                && h.state.fleet().summary(fid(1)).is_some_and(|s| {
                    s.observed.is_some() && s.battery_v.is_some() && s.twin.is_some()
                })
            {
                break;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "gateway never saw the fish"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        h
    }

    /// The gateway in front of the real system: three tracked sim fish, the
    /// bridge, the twin service, and the missions service with fleet [1, 2].
    async fn live() -> Harness {
        let rig = Rig::start_tracked(3, ChannelConfig::default(), shoal_e2e::timing()).await;
        let shutdown = CancellationToken::new();
        let twin = TwinService::start(
            shoal_twin_service::TwinConfig::default(),
            rig.bridge_session.clone(),
        );
        let config = shoal_missions::MissionsConfig {
            fleet: Some(vec![fid(1), fid(2)]),
            ..Default::default()
        };
        let (session, stop) = (rig.bridge_session.clone(), shutdown.child_token());
        tokio::spawn(async move {
            shoal_missions::run(config, session, stop)
                .await
                .expect("missions service runs");
        });
        let state = AppState::connect(gateway_config(false), rig.client.clone(), shutdown.clone())
            .await
            .unwrap();
        let h = Harness {
            state,
            feeder: rig.bridge_session.clone(),
            keys: rig.keys.clone(),
            rig: Some(rig),
            twin: Some(twin),
            shutdown,
        };
        let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
        loop {
            let fleet = h.state.fleet();
            if fleet.ids().len() == 3
                && (1..=3).all(|i| {
                    fleet.summary(fid(i)).is_some_and(|s| {
                        s.observed.is_some() && s.battery_v.is_some() && s.twin.is_some()
                    })
                })
            {
                break;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "the gateway never saw three fish with twins, telemetry and observed poses"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        // ... and until the missions service's queryables are reachable.
        loop {
            let r = h
                .call(Method::GET, "/api/missions", Some(OPERATOR), None)
                .await;
            if r.status == StatusCode::OK {
                break;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "missions never answered: {}",
                r.text
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        h
    }

    fn rig(&self) -> &Rig {
        self.rig.as_ref().expect("a live harness")
    }

    /// Every mission the missions service holds, asked on Zenoh (not the gateway).
    async fn missions_known(&self) -> Vec<Mission> {
        self.rig().missions().await
    }

    /// Poll GET `uri` until `pred` holds on its body, within 10 s.
    async fn get_until(&self, uri: &str, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        loop {
            let r = self.get(uri).await;
            if r.status == StatusCode::OK && pred(&r.body) {
                return r.body;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "GET {uri}: not {what} within 10 s: {} {}",
                r.status,
                r.text
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Stop the live system (the gateway, missions and twin by the token).
    async fn close(mut self) {
        self.shutdown.cancel();
        if let Some(t) = self.twin.take() {
            t.stop().await;
        }
        if let Some(r) = self.rig.take() {
            r.shutdown().await;
        }
    }

    async fn feed(&self) {
        for id in 1..=3u8 {
            put_json(
                &self.feeder,
                &self.keys.fish(fid(id), Topic::Link),
                &link_status(id),
            )
            .await;
        }
        // Fish 1's telemetry and observed pose, before the twins (one session's
        // puts arrive in order, and start() waits for the last twin).
        let telemetry = Telemetry {
            fish: fid(1),
            received_s: 1.0,
            tick: 50,
            gait: GaitKind::Stop,
            acked_gait: None,
            failsafe: false,
            battery_v: 7.92,
            fish_crc_errors: 0,
            fish_mac_rejects: 0,
            fish_replay_rejects: 0,
            servo_deg: vec![0.0; 5],
        };
        put_json(
            &self.feeder,
            &self.keys.fish(fid(1), Topic::Telemetry),
            &telemetry,
        )
        .await;
        let observed = ObservedPose {
            fish: fid(1),
            t_s: 1.0,
            x_m: 0.52,
            y_m: 0.49,
            heading_deg: 88.0,
            source: "overhead-camera".into(),
            quality: None,
        };
        put_json(
            &self.feeder,
            &self.keys.fish(fid(1), Topic::Observed),
            &observed,
        )
        .await;
        for id in 1..=2u8 {
            let t = twin_snapshot(id, 0.5 * f64::from(id), 0.5, 90.0);
            put_json(&self.feeder, &self.keys.fish(fid(id), Topic::Twin), &t).await;
        }
    }

    async fn call(
        &self,
        method: Method,
        uri: &str,
        token: Option<&str>,
        body: Option<&str>,
    ) -> Reply {
        let mut req = Request::builder().method(method).uri(uri);
        if let Some(t) = token {
            req = req.header(header::AUTHORIZATION, format!("Bearer {t}"));
        }
        let req = match body {
            Some(b) => req
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from(b.to_string())),
            None => req.body(Body::empty()),
        }
        .unwrap();
        let resp = app(self.state.clone()).oneshot(req).await.unwrap();
        let status = resp.status();
        let headers = resp.headers().clone();
        let bytes = resp.into_body().collect().await.unwrap().to_bytes();
        let text = String::from_utf8_lossy(&bytes).to_string();
        let body = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
        Reply {
            status,
            headers,
            body,
            text,
        }
    }

    async fn post(&self, uri: &str, token: Option<&str>, body: &str) -> Reply {
        self.call(Method::POST, uri, token, Some(body)).await
    }

    async fn get(&self, uri: &str) -> Reply {
        self.call(Method::GET, uri, None, None).await
    }

    /// A slow, open-ended swim of fish 1 (live harness), once it runs: its id.
    async fn start_slow_swim_of_fish_1(&self) -> String {
        let r = self
            .post(
                "/api/fish/1/missions",
                Some(OPERATOR),
                r#"{"kind":"swim","frequency_hz":1,"amplitude_deg":20}"#,
            )
            .await;
        assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
        let id = r.body["id"].as_str().unwrap().to_string();
        self.get_until("/api/fish/1", "running its mission", |b| {
            b["mission"]["id"] == id.as_str() && b["mission"]["state"] == "running"
        })
        .await;
        id
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        self.shutdown.cancel();
    }
}

fn fid(id: u8) -> FishId {
    FishId::new(id).unwrap()
}

/// A problem+json answer with this status naming this field.
#[track_caller]
fn problem(r: &Reply, status: StatusCode, field: Option<&str>) {
    assert_eq!(r.status, status, "{}", r.text);
    assert_eq!(
        r.headers
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok()),
        Some("application/problem+json"),
        "{}",
        r.text
    );
    assert_eq!(r.body["status"], status.as_u16(), "{}", r.text);
    assert!(
        !r.body["detail"].as_str().unwrap_or("").is_empty(),
        "{}",
        r.text
    );
    if let Some(f) = field {
        assert_eq!(r.body["field"], f, "{}", r.text);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_fleet_and_twin_reads() {
    let h = Harness::start(false).await;
    let r = h.get("/api/health").await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.body["status"], "ok");
    assert_eq!(r.body["fish"], 3);

    let r = h.get("/api/fish").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    let fish = r.body.as_array().unwrap();
    assert_eq!(fish.len(), 3);
    for (i, f) in fish.iter().enumerate() {
        let id = i as u64 + 1;
        assert_eq!(f["fish"], id);
        assert_eq!(f["name"], format!("Fish {id}"));
        assert_eq!(f["link"]["state"], "up", "{f}");
        assert_eq!(f["link"]["frames_rx"], 100);
        assert_eq!(f["link"]["crc_errors"], 2);
        assert_eq!(f["link"]["frames_lost"], 5);
        assert!((f["link"]["packet_loss"].as_f64().unwrap() - 5.0 / 105.0).abs() < 1e-9);
        assert!(f["link"]["last_heard_s"].as_f64().unwrap() > 1e9);
        assert!(f["mission"].is_null());
    }
    assert_eq!(fish[0]["twin"]["x_m"], 0.5);
    assert_eq!(fish[0]["battery_v"], 7.92);
    assert_eq!(fish[0]["failsafe"], false);
    assert_eq!(fish[0]["observed"]["source"], "overhead-camera");
    assert!(fish[1]["observed"].is_null() && fish[1]["battery_v"].is_null());
    assert_eq!(fish[1]["twin"]["heading_deg"], 90.0);
    assert!(fish[2]["twin"].is_null(), "fish 3 has no twin: {}", fish[2]);

    let r = h.get("/api/fish/2").await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.body["fish"], 2);
    problem(
        &h.get("/api/fish/9").await,
        StatusCode::NOT_FOUND,
        Some("id"),
    );
    let r = h.get("/api/fish/0").await;
    problem(&r, StatusCode::BAD_REQUEST, Some("id"));
    assert!(
        r.body["detail"].as_str().unwrap().contains("1..=250"),
        "{}",
        r.text
    );
    problem(
        &h.get("/api/fish/abc").await,
        StatusCode::BAD_REQUEST,
        Some("id"),
    );

    let r = h.get("/api/fish/1/twin").await;
    assert_eq!(r.status, StatusCode::OK);
    let twin: TwinSnapshot = serde_json::from_value(r.body.clone()).unwrap();
    assert_eq!(twin, twin_snapshot(1, 0.5, 0.5, 90.0));
    let r = h.get("/api/fish/3/twin").await;
    problem(&r, StatusCode::NOT_FOUND, Some("id"));
    assert!(
        r.body["detail"].as_str().unwrap().contains("twin"),
        "{}",
        r.text
    );
    problem(
        &h.get("/api/fish/77/twin").await,
        StatusCode::NOT_FOUND,
        Some("id"),
    );

    // The camera tracker: none yet, then what it says.
    let r = h.get("/api/tracker").await;
    problem(&r, StatusCode::NOT_FOUND, None);
    assert!(r.text.contains("shoal track"), "{}", r.text);
    let status = shoal_proto::messages::TrackerStatus {
        frames: 250,
        fps: 25.0,
        latency_ms_p50: 6.5,
        latency_ms_max: 11.0,
        dropped: 0,
        fish: vec![shoal_proto::messages::FishTrackStatus {
            fish: fid(1),
            state: "lost".into(),
            lost_frames: 12,
            quality: Some(0.9),
        }],
        calibration_rms_mm: Some(0.4),
        ended: None,
        t_s: 1.0,
    };
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    let r = loop {
        put_json(&h.feeder, &h.keys.tracker_status(), &status).await;
        let r = h.get("/api/tracker").await;
        if r.status == StatusCode::OK || std::time::Instant::now() > deadline {
            break r;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    };
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["status"]["fish"][0]["state"], "lost", "{}", r.text);
    assert_eq!(r.body["status"]["calibration_rms_mm"], 0.4);
    assert!(r.body["age_s"].as_f64().unwrap() < 5.0);

    // Unknown routes and methods are problems too.
    problem(&h.get("/api/nope").await, StatusCode::NOT_FOUND, None);
    problem(
        &h.call(Method::PUT, "/api/fish", Some(OPERATOR), Some("{}"))
            .await,
        StatusCode::METHOD_NOT_ALLOWED,
        None,
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fish_missions_validate_authorise_and_reach_the_missions_service() {
    let h = Harness::live().await;
    // Slow enough that 10 s of it stays in the tank (the missions service flies
    // it on the twin first, and refuses a mission that would hit a wall).
    let swim = r#"{"kind":"swim","frequency_hz":1,"amplitude_deg":30,"duration_s":10}"#;

    // Auth: 401 without a token (and says how), 401 with a wrong one, 403 for a viewer.
    let r = h.post("/api/fish/1/missions", None, swim).await;
    problem(&r, StatusCode::UNAUTHORIZED, Some("Authorization"));
    assert!(r.headers.contains_key(header::WWW_AUTHENTICATE));
    problem(
        &h.post(
            "/api/fish/1/missions",
            Some("not-the-token-0123456789"),
            swim,
        )
        .await,
        StatusCode::UNAUTHORIZED,
        Some("Authorization"),
    );
    problem(
        &h.post("/api/fish/1/missions", Some(VIEWER), swim).await,
        StatusCode::FORBIDDEN,
        Some("Authorization"),
    );
    assert!(h.missions_known().await.is_empty());

    // Good: 201, the mission as the missions service created it: queued until
    // the bridge has the fish's ack, then running, and the fish swims.
    let r = h.post("/api/fish/1/missions", Some(OPERATOR), swim).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    let m: Mission = serde_json::from_value(r.body.clone()).unwrap();
    assert_eq!(m.fish, fid(1));
    assert_eq!(m.state, MissionState::Queued, "{}", r.text);
    assert_eq!(r.body["kind"], "swim");
    assert_eq!(r.body["amplitude_deg"], 30.0);
    assert_eq!(
        r.headers.get(header::LOCATION).unwrap().to_str().unwrap(),
        format!("/api/missions/{}", m.id)
    );
    let known = h.missions_known().await;
    assert_eq!(known.len(), 1, "{known:?}");
    assert_eq!(known[0].id, m.id);
    assert_eq!(known[0].fish, fid(1));
    assert_eq!(
        known[0].request,
        serde_json::from_str::<MissionRequest>(swim).unwrap()
    );
    h.get_until(&format!("/api/missions/{}", m.id), "running", |b| {
        b["state"] == "running"
    })
    .await;
    wait_fish(h.rig().fish(1), Duration::from_secs(10), "swimming", |s| {
        matches!(s.firmware.gait, Some(Gait::Swim { .. }))
    })
    .await;
    // The fleet shows it as fish 1's current mission.
    h.get_until("/api/fish/1", "showing the mission", |b| {
        b["mission"]["id"] == m.id.as_str() && b["mission"]["state"] == "running"
    })
    .await;

    for (body, field, words) in [
        (
            r#"{"kind":"swim","frequency_hz":2,"amplitude_deg":120}"#,
            "amplitude_deg",
            vec!["120", "80"],
        ),
        (
            r#"{"kind":"swim","frequency_hz":5,"amplitude_deg":30}"#,
            "frequency_hz",
            vec!["5", "3.5"],
        ),
        (
            r#"{"kind":"swim","frequency_hz":-1,"amplitude_deg":30}"#,
            "frequency_hz",
            vec!["-1"],
        ),
        (
            r#"{"kind":"swim","frequency_hz":"fast","amplitude_deg":30}"#,
            "frequency_hz",
            vec!["fast", "number"],
        ),
        (
            r#"{"kind":"swim","amplitude_deg":30}"#,
            "frequency_hz",
            vec!["missing"],
        ),
        (
            r#"{"kind":"swim","frequency_hz":1,"amplitude_deg":30,"duration_s":-2}"#,
            "duration_s",
            vec!["-2"],
        ),
        (
            r#"{"kind":"dance"}"#,
            "kind",
            vec!["dance", "swim, turn, goto, stop"],
        ),
        (r#"{"frequency_hz":1}"#, "kind", vec!["missing"]),
        (
            r#"{"kind":"turn","direction":"up","angle_deg":90}"#,
            "direction",
            vec!["up", "left"],
        ),
        (
            r#"{"kind":"turn","direction":"left","angle_deg":720}"#,
            "angle_deg",
            vec!["720", "360"],
        ),
        (
            r#"{"kind":"goto","x_m":2.5,"y_m":0.5}"#,
            "x_m",
            vec!["2.5", "tank"],
        ),
        (r#"{"kind":"goto","x_m":1,"y_m":-0.1}"#, "y_m", vec!["-0.1"]),
        (
            r#"{"kind":"stop","speed":3}"#,
            "speed",
            vec!["speed", "stop"],
        ),
    ] {
        let r = h.post("/api/fish/1/missions", Some(OPERATOR), body).await;
        problem(&r, StatusCode::BAD_REQUEST, Some(field));
        let detail = r.body["detail"].as_str().unwrap();
        for w in words {
            assert!(detail.contains(w), "{body}: {detail:?} should say {w:?}");
        }
    }
    // Malformed JSON, an empty body, a JSON array.
    for body in ["{\"kind\":\"swim\",", "", "[1,2]"] {
        problem(
            &h.post("/api/fish/1/missions", Some(OPERATOR), body).await,
            StatusCode::BAD_REQUEST,
            None,
        );
    }
    // Unknown fish: 404 naming it; a bad id: 400.
    let r = h.post("/api/fish/9/missions", Some(OPERATOR), swim).await;
    problem(&r, StatusCode::NOT_FOUND, Some("id"));
    assert!(
        r.body["detail"].as_str().unwrap().contains("fish 9"),
        "{}",
        r.text
    );
    problem(
        &h.post("/api/fish/300/missions", Some(OPERATOR), swim).await,
        StatusCode::BAD_REQUEST,
        Some("id"),
    );
    // Nothing invalid became a mission.
    assert_eq!(h.missions_known().await.len(), 1);

    // A refusal by the missions service comes back with its status, field and
    // words: fish 3 is heard by the gateway but not in the missions service's fleet.
    let r = h.post("/api/fish/3/missions", Some(OPERATOR), swim).await;
    problem(&r, StatusCode::NOT_FOUND, Some("fish"));
    assert!(
        r.body["detail"]
            .as_str()
            .unwrap()
            .contains("fish 3 is unknown"),
        "{}",
        r.text
    );
    assert_eq!(h.missions_known().await.len(), 1);

    // Turn, goto and stop are accepted (a 30 deg turn: from (0.3, 0.5) m a 90
    // deg one would reach the wall, and the missions service refuses it).
    for body in [
        r#"{"kind":"turn","direction":"left","angle_deg":30}"#,
        r#"{"kind":"goto","x_m":1.0,"y_m":0.5}"#,
        r#"{"kind":"stop"}"#,
    ] {
        let r = h.post("/api/fish/2/missions", Some(OPERATOR), body).await;
        assert_eq!(r.status, StatusCode::CREATED, "{body}: {}", r.text);
        assert_eq!(r.body["fish"], 2, "{}", r.text);
    }
    // The stop replaced the goto, which replaced the turn; it ends at once.
    h.get_until("/api/missions?fish=2", "turn, goto, stop ended", |b| {
        let states: Vec<&str> = b
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["state"].as_str().unwrap())
            .collect();
        states == ["aborted", "aborted", "succeeded"]
    })
    .await;
    h.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mission_list_get_abort_and_fleet_missions() {
    let h = Harness::live().await;
    let swim = r#"{"kind":"swim","frequency_hz":1.5,"amplitude_deg":30}"#;
    let r = h.post("/api/fish/1/missions", Some(OPERATOR), swim).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    let m1 = r.body["id"].as_str().unwrap().to_string();

    // Fleet mission: one per fish, one group.
    let fleet = r#"{"fish":[1,2],"mission":{"kind":"swim","frequency_hz":2,"amplitude_deg":40}}"#;
    problem(
        &h.post("/api/fleet/missions", None, fleet).await,
        StatusCode::UNAUTHORIZED,
        None,
    );
    problem(
        &h.post("/api/fleet/missions", Some(VIEWER), fleet).await,
        StatusCode::FORBIDDEN,
        None,
    );
    let r = h.post("/api/fleet/missions", Some(OPERATOR), fleet).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    let ms: Vec<Mission> = serde_json::from_value(r.body.clone()).unwrap();
    assert_eq!(
        ms.iter().map(|m| m.fish).collect::<Vec<_>>(),
        vec![fid(1), fid(2)]
    );
    assert!(ms[0].group.is_some() && ms[0].group == ms[1].group);
    for (body, status, field) in [
        (
            r#"{"fish":[],"mission":{"kind":"stop"}}"#,
            StatusCode::BAD_REQUEST,
            "fish",
        ),
        (
            r#"{"fish":[1,1],"mission":{"kind":"stop"}}"#,
            StatusCode::BAD_REQUEST,
            "fish[1]",
        ),
        (
            r#"{"fish":[1,"x"],"mission":{"kind":"stop"}}"#,
            StatusCode::BAD_REQUEST,
            "fish[1]",
        ),
        (
            r#"{"fish":[1,9],"mission":{"kind":"stop"}}"#,
            StatusCode::NOT_FOUND,
            "fish[1]",
        ),
        (r#"{"fish":[1]}"#, StatusCode::BAD_REQUEST, "mission"),
        (
            r#"{"fish":[1],"mission":{"kind":"swim","frequency_hz":1,"amplitude_deg":99}}"#,
            StatusCode::BAD_REQUEST,
            "mission.amplitude_deg",
        ),
        (
            r#"{"fish":[1],"mission":{"kind":"stop"},"when":"now"}"#,
            StatusCode::BAD_REQUEST,
            "when",
        ),
    ] {
        problem(
            &h.post("/api/fleet/missions", Some(OPERATOR), body).await,
            status,
            Some(field),
        );
    }
    problem(
        &h.post("/api/fleet/missions", Some(OPERATOR), "not json")
            .await,
        StatusCode::BAD_REQUEST,
        None,
    );

    // The list, filtered by fish and state (the fleet mission replaced m1).
    let r = h.get("/api/missions").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body.as_array().unwrap().len(), 3);
    let r = h.get("/api/missions?fish=2").await;
    assert_eq!(r.body.as_array().unwrap().len(), 1, "{}", r.text);
    // Running once the bridge has both acks.
    let running = h
        .get_until("/api/missions?fish=1&state=running", "one running", |b| {
            b.as_array().unwrap().len() == 1
        })
        .await;
    assert_eq!(running[0]["id"], ms[0].id.as_str());
    h.get_until("/api/missions?state=running", "two running", |b| {
        b.as_array().unwrap().len() == 2
    })
    .await;
    // The gateway's metrics count them (from the mission samples it heard), and
    // time the one 201 of the per-fish route.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    loop {
        let r = h.get("/metrics").await;
        assert_eq!(r.status, StatusCode::OK);
        if r.text
            .lines()
            .any(|l| l == "shoal_missions{state=\"running\"} 2")
            && r.text
                .lines()
                .any(|l| l == "shoal_missions{state=\"aborted\"} 1")
        {
            assert!(r.text.contains("shoal_http_request_duration_seconds_bucket{method=\"POST\",route=\"/api/fish/{id}/missions\",status=\"201\",le=\"+Inf\"} 1"), "{}", r.text);
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "/metrics does not count the missions:\n{}",
            r.text
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    problem(
        &h.get("/api/missions?state=bogus").await,
        StatusCode::BAD_REQUEST,
        Some("state"),
    );
    problem(
        &h.get("/api/missions?fish=0").await,
        StatusCode::BAD_REQUEST,
        Some("fish"),
    );
    problem(
        &h.get("/api/missions?colour=red").await,
        StatusCode::BAD_REQUEST,
        Some("colour"),
    );

    // One mission.
    let r = h.get(&format!("/api/missions/{m1}")).await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["state"], "aborted");
    problem(
        &h.get("/api/missions/nope").await,
        StatusCode::NOT_FOUND,
        Some("mission_id"),
    );
    problem(
        &h.get("/api/missions/a%20b").await,
        StatusCode::BAD_REQUEST,
        Some("mission_id"),
    );

    // Abort.
    let path = format!("/api/missions/{}", ms[1].id);
    problem(
        &h.call(Method::DELETE, &path, None, None).await,
        StatusCode::UNAUTHORIZED,
        None,
    );
    problem(
        &h.call(Method::DELETE, &path, Some(VIEWER), None).await,
        StatusCode::FORBIDDEN,
        None,
    );
    let r = h.call(Method::DELETE, &path, Some(OPERATOR), None).await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["state"], "aborted");
    assert_eq!(r.body["reason"], "aborted by the operator", "{}", r.text);
    // The missions service stops the fish of an aborted mission.
    wait_fish(h.rig().fish(2), Duration::from_secs(10), "stopped", |s| {
        s.firmware.gait == Some(Gait::Stop)
    })
    .await;
    // An unknown mission: the missions service's 404 and words, as the route's field.
    let r = h
        .call(Method::DELETE, "/api/missions/m999", Some(OPERATOR), None)
        .await;
    problem(&r, StatusCode::NOT_FOUND, Some("mission_id"));
    assert!(
        r.body["detail"].as_str().unwrap().contains("m999"),
        "{}",
        r.text
    );
    h.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estop_reaches_zenoh_and_needs_the_operator() {
    let h = Harness::live().await;
    let sub = h.feeder.declare_subscriber(h.keys.estop()).await.unwrap();
    let id = h.start_slow_swim_of_fish_1().await;

    problem(
        &h.post("/api/fleet/estop", None, "").await,
        StatusCode::UNAUTHORIZED,
        None,
    );
    problem(
        &h.post("/api/fleet/estop", Some(VIEWER), "").await,
        StatusCode::FORBIDDEN,
        None,
    );
    // An odd body never stops the stop: it is ignored, and the answer says so.
    let r = h
        .post("/api/fleet/estop", Some(OPERATOR), r#"{"why":1}"#)
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.text);
    assert!(r.body["body_ignored"].is_string(), "{}", r.text);
    let s = tokio::time::timeout(Duration::from_secs(5), sub.recv_async())
        .await
        .expect("the e-stop with an odd body reaches Zenoh")
        .unwrap();
    let e: Estop = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
    assert_eq!(e.reason.as_deref(), Some("e-stop from the REST API"));
    let r = h
        .post("/api/fleet/estop", Some(OPERATOR), r#"{"reason":"test"}"#)
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.text);
    assert_eq!(r.body["key"], "shoal/fleet/estop");
    assert_eq!(r.body["fish"], json!([1, 2, 3]));
    let s = tokio::time::timeout(Duration::from_secs(5), sub.recv_async())
        .await
        .expect("the e-stop reaches Zenoh")
        .unwrap();
    let e: Estop = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
    assert_eq!(e.source, "gateway");
    assert_eq!(e.reason.as_deref(), Some("test"));
    // With no body at all, too.
    let r = h.post("/api/fleet/estop", Some(OPERATOR), "").await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.text);
    // The missions service aborted the running mission; the gateway heard it.
    h.get_until("/api/fish/1", "without a current mission", |b| {
        b["mission"].is_null()
    })
    .await;
    let r = h.get(&format!("/api/missions/{id}")).await;
    assert_eq!(r.body["state"], "aborted", "{}", r.text);
    assert!(
        r.body["reason"].as_str().unwrap().contains("e-stop"),
        "{}",
        r.text
    );
    // ... and the bridge stopped the fish.
    wait_fish(h.rig().fish(1), Duration::from_secs(5), "stopped", |s| {
        s.firmware.gait == Some(Gait::Stop)
    })
    .await;

    // The e-stop latches: no mission but a stop starts until a reset.
    h.get_until("/api/health", "the latch", |b| {
        b["estop"]["latched"] == true
    })
    .await;
    let swim = r#"{"kind":"swim","frequency_hz":1,"amplitude_deg":20,"duration_s":2}"#;
    let r = h.post("/api/fish/1/missions", Some(OPERATOR), swim).await;
    problem(&r, StatusCode::CONFLICT, Some("mission"));
    assert!(
        r.text.contains("e-stopped") && r.text.contains("/api/fleet/estop/reset"),
        "{}",
        r.text
    );
    let r = h
        .post("/api/fish/1/missions", Some(OPERATOR), r#"{"kind":"stop"}"#)
        .await;
    assert_eq!(
        r.status,
        StatusCode::CREATED,
        "a stop is never refused: {}",
        r.text
    );
    problem(
        &h.post("/api/fleet/estop/reset", Some(VIEWER), "").await,
        StatusCode::FORBIDDEN,
        None,
    );
    let r = h.post("/api/fleet/estop/reset", Some(OPERATOR), "").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(
        r.body["latched"], true,
        "the answer is the latch as it was: {}",
        r.text
    );
    assert_eq!(r.body["source"], "gateway");
    let r = h.get("/api/health").await;
    assert_eq!(r.body["estop"]["latched"], false, "{}", r.text);
    let r = h.post("/api/fish/1/missions", Some(OPERATOR), swim).await;
    assert_eq!(r.status, StatusCode::CREATED, "after the reset: {}", r.text);
    h.close().await;
}

/// Raw HTTP/1.1 over a socket that the client closes (or half-closes) right after
/// sending, without reading the answer: what a panic button or `curl ... &` does.
async fn send_and_hang_up(addr: std::net::SocketAddr, request: &str, half_close: bool) {
    use tokio::io::AsyncWriteExt;
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(request.as_bytes()).await.unwrap();
    if half_close {
        s.shutdown().await.unwrap();
    }
    drop(s);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_or_abort_from_a_client_that_hangs_up_at_once_is_still_carried_out() {
    let h = Harness::live().await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(shoal_gateway::serve(
        h.state.clone(),
        listener,
        h.shutdown.child_token(),
    ));
    let auth = format!("Authorization: Bearer {OPERATOR}\r\n");

    // An abort sent by a client that closes at once still aborts the mission.
    let id = h.start_slow_swim_of_fish_1().await;
    send_and_hang_up(
        addr,
        &format!("DELETE /api/missions/{id} HTTP/1.1\r\nHost: x\r\n{auth}\r\n"),
        true,
    )
    .await;
    h.get_until(&format!("/api/missions/{id}"), "aborted", |b| {
        b["state"] == "aborted"
    })
    .await;

    // Every e-stop is published, whatever its body and however the client leaves.
    let sub = h.feeder.declare_subscriber(h.keys.estop()).await.unwrap();
    let bodies = [
        "",
        "null",
        r#"{"reason":5}"#,
        r#"{"why":"x"}"#,
        r#""stop""#,
        "pump failure",
        "reason=x",
        "[]",
        r#"["fire"]"#,
        r#"{"reason":"raw socket"}"#,
        "\u{1}\u{2}not json",
    ];
    let mut sent = 0;
    for round in 0..3 {
        for body in bodies {
            let request = format!(
                "POST /api/fleet/estop HTTP/1.1\r\nHost: x\r\n{auth}\
                 Content-Type: text/plain\r\nContent-Length: {}\r\n\r\n{body}",
                body.len()
            );
            send_and_hang_up(addr, &request, round % 2 == 1).await;
            sent += 1;
        }
    }
    // A body that is announced but never comes does not hold the stop either.
    send_and_hang_up(
        addr,
        &format!(
            "POST /api/fleet/estop HTTP/1.1\r\nHost: x\r\n{auth}Content-Length: 100\r\n\r\n{{"
        ),
        false,
    )
    .await;
    sent += 1;
    let mut heard = 0;
    while heard < sent {
        match tokio::time::timeout(Duration::from_secs(5), sub.recv_async()).await {
            Ok(Ok(_)) => heard += 1,
            _ => break,
        }
    }
    assert_eq!(
        heard, sent,
        "e-stops lost when their clients hung up at once"
    );
    wait_fish(h.rig().fish(1), Duration::from_secs(5), "stopped", |s| {
        s.firmware.gait == Some(Gait::Stop)
    })
    .await;
    h.close().await;
}

/// The tank has one source: the missions service's configuration, latched on
/// `shoal/config/tank`. The gateway serves it at /api/config and checks gotos
/// against it, not against a default.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_configured_tank_is_served_and_checked_against() {
    shoal_e2e::init_logs();
    let (gw, other) = zenoh_pair().await;
    let shutdown = CancellationToken::new();
    // The gateway first, with no missions service: the default, said so.
    let state = AppState::connect(gateway_config(false), gw.clone(), shutdown.clone())
        .await
        .unwrap();
    let h = Harness {
        state,
        feeder: other.clone(),
        keys: Keys::default(),
        rig: None,
        twin: None,
        shutdown: shutdown.clone(),
    };
    let r = h.get("/api/config").await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.text);
    assert_eq!(r.body["tank_source"], "default", "{}", r.text);
    assert_eq!(r.body["tank"]["length_m"], 2.0);
    assert_eq!(r.body["units"]["_deg"], "degree");
    // A missions service with a 3 m x 1.5 m tank joins later: the gateway learns it.
    let config = shoal_missions::MissionsConfig {
        tank: shoal_proto::Tank {
            length_m: 3.0,
            width_m: 1.5,
            margin_m: 0.05,
        },
        ..Default::default()
    };
    let stop = shutdown.child_token();
    tokio::spawn(shoal_missions::run(config, other.clone(), stop));
    let r = h
        .get_until("/api/config", "the missions service's tank", |b| {
            b["tank_source"] == "missions"
        })
        .await;
    assert_eq!(
        r["tank"],
        json!({"length_m": 3.0, "width_m": 1.5, "margin_m": 0.05})
    );
    // A fish the gateway knows of (its bridge reports it).
    let link = shoal_e2e::gateway_support::link_status(1);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while h.get("/api/fish/1").await.status != StatusCode::OK {
        put_json(&other, &h.keys.fish(fid(1), Topic::Link), &link).await;
        assert!(
            tokio::time::Instant::now() < deadline,
            "the gateway never heard of fish 1"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // A goto at x = 2.5 m fits this tank (it would not fit the default): the
    // gateway's own range check lets it through.
    let r = h
        .post(
            "/api/fish/1/missions",
            Some(OPERATOR),
            r#"{"kind":"goto","x_m":2.5,"y_m":1.2}"#,
        )
        .await;
    assert!(
        !(r.status == StatusCode::BAD_REQUEST && r.text.contains("x_m")),
        "a goto inside the configured tank was refused: {}",
        r.text
    );
    let r = h
        .post(
            "/api/fish/1/missions",
            Some(OPERATOR),
            r#"{"kind":"goto","x_m":2.99,"y_m":1.2}"#,
        )
        .await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST, "{}", r.text);
    assert!(
        r.text.contains("2.95"),
        "names the tank's limit: {}",
        r.text
    );
    h.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn missions_service_down_gives_503_but_validation_still_answers() {
    let h = Harness::start(false).await;
    let r = h
        .post("/api/fish/1/missions", Some(OPERATOR), r#"{"kind":"stop"}"#)
        .await;
    problem(&r, StatusCode::SERVICE_UNAVAILABLE, None);
    assert!(
        r.body["detail"]
            .as_str()
            .unwrap()
            .contains("missions service"),
        "{}",
        r.text
    );
    let r = h
        .post(
            "/api/fish/1/missions",
            Some(OPERATOR),
            r#"{"kind":"swim","frequency_hz":1,"amplitude_deg":120}"#,
        )
        .await;
    problem(&r, StatusCode::BAD_REQUEST, Some("amplitude_deg"));
    problem(
        &h.get("/api/missions").await,
        StatusCode::SERVICE_UNAVAILABLE,
        None,
    );
    problem(
        &h.get("/api/missions/m1").await,
        StatusCode::SERVICE_UNAVAILABLE,
        None,
    );
    problem(
        &h.call(Method::DELETE, "/api/missions/m1", Some(OPERATOR), None)
            .await,
        StatusCode::SERVICE_UNAVAILABLE,
        None,
    );
    problem(
        &h.post(
            "/api/fleet/missions",
            Some(OPERATOR),
            r#"{"fish":[1,2],"mission":{"kind":"stop"}}"#,
        )
        .await,
        StatusCode::SERVICE_UNAVAILABLE,
        None,
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reads_can_need_a_viewer_token() {
    let h = Harness::start(true).await;
    for uri in [
        "/api/fish",
        "/api/fish/1",
        "/api/fish/1/twin",
        "/api/missions",
        "/metrics",
    ] {
        problem(
            &h.get(uri).await,
            StatusCode::UNAUTHORIZED,
            Some("Authorization"),
        );
        let r = h
            .call(Method::GET, uri, Some("wrong-token-0123456789"), None)
            .await;
        problem(&r, StatusCode::UNAUTHORIZED, Some("Authorization"));
    }
    for t in [VIEWER, OPERATOR] {
        assert_eq!(
            h.call(Method::GET, "/api/fish", Some(t), None).await.status,
            StatusCode::OK
        );
        assert_eq!(
            h.call(Method::GET, "/api/fish/1/twin", Some(t), None)
                .await
                .status,
            StatusCode::OK
        );
    }
    // Health, the dashboard and the API document stay open (they hold no fleet data).
    assert_eq!(h.get("/api/health").await.status, StatusCode::OK);
    assert_eq!(h.get("/").await.status, StatusCode::OK);
    assert_eq!(h.get("/api/openapi.json").await.status, StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_metrics_and_dashboard_files() {
    // The fed harness: the link counters the metrics must show are known.
    // (Mission gauges are checked against the real missions service in
    // mission_list_get_abort_and_fleet_missions.)
    let h = Harness::start(false).await;
    let r = h
        .post("/api/fish/2/missions", Some(OPERATOR), r#"{"kind":"stop"}"#)
        .await;
    assert_eq!(r.status, StatusCode::SERVICE_UNAVAILABLE, "{}", r.text);

    let r = h.get("/api/openapi.json").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(
        r.body["openapi"].as_str().unwrap().starts_with("3."),
        "{}",
        r.text
    );
    let paths = r.body["paths"].as_object().unwrap();
    for (p, methods) in [
        ("/api/health", vec!["get"]),
        ("/api/fish", vec!["get"]),
        ("/api/fish/{id}", vec!["get"]),
        ("/api/fish/{id}/twin", vec!["get"]),
        ("/api/fish/{id}/missions", vec!["post"]),
        ("/api/missions", vec!["get"]),
        ("/api/missions/{mission_id}", vec!["get", "delete"]),
        ("/api/fleet/missions", vec!["post"]),
        ("/api/fleet/estop", vec!["post"]),
        ("/api/config", vec!["get"]),
        ("/api/logs", vec!["get"]),
        ("/api/logs/{name}/timeline", vec!["get"]),
    ] {
        for m in methods {
            assert!(
                paths.get(p).and_then(|x| x.get(m)).is_some(),
                "{m} {p} missing from the OpenAPI document"
            );
        }
    }
    let schemas = r.body["components"]["schemas"].as_object().unwrap();
    for s in [
        "TwinSnapshot",
        "Mission",
        "MissionRequest",
        "FishSummary",
        "Problem",
        "LinkSummary",
    ] {
        assert!(schemas.contains_key(s), "schema {s} missing");
    }
    assert!(schemas["TwinSnapshot"]["properties"]
        .get("midline_m")
        .is_some());
    assert!(r.body["components"]["securitySchemes"]
        .get("operator")
        .is_some());

    let r = h.get("/metrics").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(r.headers[header::CONTENT_TYPE]
        .to_str()
        .unwrap()
        .starts_with("text/plain"));
    for line in [
        "shoal_fish_known 3",
        "shoal_link_up{fish=\"1\"} 1",
        "shoal_link_frames_rx_total{fish=\"1\"} 100",
        "shoal_link_crc_errors_total{fish=\"3\"} 2",
        "shoal_stream_clients 0",
    ] {
        assert!(
            r.text.lines().any(|l| l == line),
            "/metrics lacks {line:?}:\n{}",
            r.text
        );
    }
    assert!(r.text.contains("shoal_http_request_duration_seconds_bucket{method=\"POST\",route=\"/api/fish/{id}/missions\",status=\"503\",le=\"+Inf\"} 1"), "{}", r.text);
    assert!(r
        .text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .all(|l| l.starts_with("shoal_")));

    let r = h.get("/").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(r.headers[header::CONTENT_TYPE]
        .to_str()
        .unwrap()
        .starts_with("text/html"));
    assert!(r.headers.contains_key(header::CONTENT_SECURITY_POLICY));
    assert!(r.text.contains("app.js") && r.text.contains("style.css"));
    assert!(
        !r.text.contains("http://") && !r.text.contains("https://"),
        "the dashboard loads nothing from outside"
    );
    let r = h.get("/app.js").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(r.headers[header::CONTENT_TYPE]
        .to_str()
        .unwrap()
        .contains("javascript"));
    assert_eq!(h.get("/style.css").await.status, StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_streams_events_and_closes_on_shutdown() {
    let h = Harness::live().await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server_stop = h.shutdown.clone();
    let server = tokio::spawn(shoal_gateway::serve(h.state.clone(), listener, server_stop));

    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/stream"))
        .await
        .expect("websocket connects");
    let mut next = async || -> Value {
        loop {
            let m = tokio::time::timeout(Duration::from_secs(5), ws.next())
                .await
                .expect("an event within 5 s")
                .expect("stream open")
                .expect("frame");
            if let tokio_tungstenite::tungstenite::Message::Text(t) = m {
                return serde_json::from_str(&t).unwrap();
            }
        }
    };
    let hello = next().await;
    assert_eq!(hello["type"], "hello");
    assert_eq!(hello["fish"].as_array().unwrap().len(), 3);
    // The latest twins follow at once.
    let first = next().await;
    assert_eq!(first["type"], "twin", "{first}");

    // Twin states (the twin service's), link statuses (the bridge's), telemetry,
    // observed poses (the tracker's) and a mission (the missions service's) arrive.
    let r = h
        .post("/api/fish/1/missions", Some(OPERATOR), r#"{"kind":"stop"}"#)
        .await;
    assert_eq!(r.status, StatusCode::CREATED);
    let (mut twin, mut link, mut telemetry, mut observed, mut mission) =
        (false, false, false, false, false);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while !(twin && link && telemetry && observed && mission) {
        assert!(
            tokio::time::Instant::now() < deadline,
            "twin {twin} link {link} telemetry {telemetry} observed {observed} mission {mission}"
        );
        let ev = next().await;
        match ev["type"].as_str().unwrap() {
            "twin" if ev["fish"] == 2 => {
                let t: TwinSnapshot = serde_json::from_value(ev["data"].clone()).unwrap();
                assert_eq!(t.fish, fid(2));
                twin = true
            }
            "link" => {
                assert_eq!(ev["data"]["state"], "up");
                link = true
            }
            "telemetry" if ev["data"]["battery_v"].as_f64().is_some() => telemetry = true,
            "observed" if ev["data"]["x_m"].as_f64().is_some() => observed = true,
            "mission" if ev["fish"] == 1 && ev["data"]["kind"] == "stop" => mission = true,
            _ => {}
        }
    }
    let _ = ws
        .send(tokio_tungstenite::tungstenite::Message::Ping(
            vec![1].into(),
        ))
        .await;

    // Shutdown: a Close frame (1001), and the server finishes promptly.
    h.shutdown.cancel();
    let closed = tokio::time::timeout(Duration::from_secs(5), async {
        let mut seen = Vec::new();
        while let Some(m) = ws.next().await {
            match m {
                Ok(tokio_tungstenite::tungstenite::Message::Close(Some(f))) => {
                    return Ok(u16::from(f.code))
                }
                Ok(tokio_tungstenite::tungstenite::Message::Text(_)) => {}
                other => seen.push(format!("{other:?}")),
            }
        }
        Err(seen)
    })
    .await
    .expect("the stream closes on shutdown");
    assert_eq!(closed, Ok(1001));
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .expect("graceful shutdown finishes")
        .unwrap()
        .unwrap();
    h.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_token_rides_in_a_subprotocol_when_reads_need_one() {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let h = Harness::start(true).await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(shoal_gateway::serve(
        h.state.clone(),
        listener,
        h.shutdown.clone(),
    ));
    let url = format!("ws://{addr}/api/stream");

    let refused = tokio_tungstenite::connect_async(&url).await;
    match refused {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
            assert_eq!(resp.status(), StatusCode::UNAUTHORIZED)
        }
        other => panic!("a stream without a token must be refused: {other:?}"),
    }
    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut().insert(
        header::SEC_WEBSOCKET_PROTOCOL,
        format!("shoal, shoal.bearer.{VIEWER}").parse().unwrap(),
    );
    let (mut ws, resp) = tokio_tungstenite::connect_async(req)
        .await
        .expect("viewer token accepted");
    assert_eq!(resp.headers()[header::SEC_WEBSOCKET_PROTOCOL], "shoal");
    let first = tokio::time::timeout(Duration::from_secs(5), ws.next())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    let v: Value = serde_json::from_str(first.to_text().unwrap()).unwrap();
    assert_eq!(v["type"], "hello");
    h.shutdown.cancel();
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
}
