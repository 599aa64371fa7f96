//! The REST routes of DESIGN §6, their request and response types, and their
//! OpenAPI description (each handler's `#[utoipa::path]`).

use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, RawQuery, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use shoal_proto::messages::{
    Estop, LinkState, Mission, MissionState, MissionSubmit, ObservedPose, TwinSource,
};
use shoal_proto::FishId;

use crate::auth::{Operator, Reader};
use crate::fleet::now_s;
use crate::problem::Problem;
use crate::validate;
use crate::AppState;

/// `GET /api/health`.
#[derive(Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Health {
    /// "ok" while the gateway serves.
    pub status: String,
    pub version: String,
    /// Fish seen so far.
    pub fish: usize,
    pub uptime_s: f64,
    /// WebSocket clients connected to /api/stream.
    pub stream_clients: usize,
    /// The e-stop latch, as the missions service last published it (None: it
    /// has not said).
    pub estop: Option<shoal_proto::messages::EstopLatch>,
}

/// The radio link of a fish as the gateway sees it.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LinkSummary {
    /// "lost" also when the bridge has stopped reporting the fish.
    pub state: LinkState,
    /// Why the link is lost, in words.
    pub reason: Option<String>,
    /// The fish's serial port, once a bridge has reported it.
    pub port: Option<String>,
    /// The bridge's counters, as it last reported them.
    #[serde(flatten)]
    pub counters: shoal_proto::messages::LinkCounters,
    /// frames_lost / (frames_rx + frames_lost), 0..1.
    pub packet_loss: f64,
    /// When the bridge last heard a valid frame (seconds since the UNIX epoch).
    pub last_heard_s: Option<f64>,
    /// Seconds since then.
    pub heard_ago_s: Option<f64>,
}

impl LinkSummary {
    pub fn never_heard() -> Self {
        LinkSummary {
            state: LinkState::Lost,
            reason: Some("no bridge has reported this fish's link yet".into()),
            port: None,
            counters: Default::default(),
            packet_loss: 0.0,
            last_heard_s: None,
            heard_ago_s: None,
        }
    }
}

/// The headline numbers of a twin state (the full state: `/api/fish/{id}/twin`).
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TwinSummary {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    pub speed_m_s: f64,
    pub speed_bl_s: f64,
    pub servo_deg: f64,
    pub phi_deg: f64,
    pub source: TwinSource,
    /// Seconds since the gateway received this state.
    pub age_s: f64,
}

/// One fish of `GET /api/fish`.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FishSummary {
    pub fish: FishId,
    /// "Fish N", as the dashboard labels it.
    pub name: String,
    pub link: LinkSummary,
    /// From the fish's telemetry, once heard.
    pub battery_v: Option<f64>,
    pub failsafe: Option<bool>,
    /// The mission running (or queued) on this fish, or null.
    pub mission: Option<Mission>,
    pub twin: Option<TwinSummary>,
    /// The pose a tank tracker saw, when there is one.
    pub observed: Option<ObservedPose>,
}

/// `POST /api/fleet/missions`: one mission for several fish, started together.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FleetMissionRequest {
    pub fish: Vec<FishId>,
    pub mission: shoal_proto::messages::MissionRequest,
}

/// `POST /api/fleet/estop` body (optional). The e-stop never depends on it: any
/// body, or none, or one that cannot be read, stops the fleet; a `reason` string
/// is kept for the log when the body carries one.
#[derive(Debug, Clone, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EstopRequest {
    /// Why, for the log.
    #[serde(default)]
    pub reason: Option<String>,
}

/// `POST /api/fleet/estop` answer.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EstopResponse {
    /// The key the e-stop was published on.
    pub key: String,
    /// Fish the gateway knows of, all of which the bridges stop.
    pub fish: Vec<FishId>,
    pub t_s: f64,
    /// The reason recorded with the stop.
    pub reason: String,
    /// What the gateway made of the body when it was not `{"reason": "..."}`
    /// (the stop went out all the same).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body_ignored: Option<String>,
}

fn json_response(status: StatusCode, body: &impl Serialize) -> Response {
    match serde_json::to_vec(body) {
        Ok(b) => (
            status,
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            )],
            b,
        )
            .into_response(),
        Err(e) => Problem::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("cannot encode the answer: {e}"),
        )
        .into_response(),
    }
}

/// A fish id from the path that the gateway has seen, or 400 / 404.
fn known_fish(state: &AppState, raw: &str) -> Result<FishId, Problem> {
    let id = validate::fish_id(raw, "id")?;
    if state.inner.fleet.is_known(id) {
        Ok(id)
    } else {
        Err(Problem::not_found(format!(
            "fish {id} is unknown: no bridge, twin or mission has mentioned it (known fish: {})",
            list_ids(&state.inner.fleet.ids())
        ))
        .field("id")
        .value(id.get()))
    }
}

fn list_ids(ids: &[FishId]) -> String {
    if ids.is_empty() {
        "none yet".into()
    } else {
        ids.iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

#[utoipa::path(get, path = "/api/health", tag = "fleet",
    responses((status = 200, description = "The gateway is serving", body = Health)))]
pub async fn health(State(state): State<AppState>) -> Response {
    json_response(
        StatusCode::OK,
        &Health {
            status: "ok".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            fish: state.inner.fleet.ids().len(),
            uptime_s: state.inner.started.elapsed().as_secs_f64(),
            stream_clients: state.inner.fleet.clients(),
            estop: state.latch(),
        },
    )
}

#[utoipa::path(get, path = "/api/fish", tag = "fleet",
    responses(
        (status = 200, description = "Every fish seen, by id", body = [FishSummary]),
        (status = 401, description = "Reads need a token here", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list_fish(_: Reader, State(state): State<AppState>) -> Response {
    json_response(StatusCode::OK, &state.inner.fleet.summaries())
}

#[utoipa::path(get, path = "/api/fish/{id}", tag = "fleet",
    params(("id" = u8, Path, description = "Fish id, 1..=250")),
    responses(
        (status = 200, body = FishSummary),
        (status = 400, description = "Not a fish id", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Fish never seen", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_fish(
    _: Reader,
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let id = known_fish(&state, &id)?;
    let summary = state.inner.fleet.summary(id);
    let summary = summary.ok_or_else(|| Problem::not_found(format!("fish {id} is unknown")))?;
    Ok(json_response(StatusCode::OK, &summary))
}

#[utoipa::path(get, path = "/api/fish/{id}/twin", tag = "fleet",
    params(("id" = u8, Path, description = "Fish id, 1..=250"),
        ("at" = Option<f64>, Query, description = "The twin at this moment (UNIX seconds): from the twin service's history (the last 10 min), or predicted with the fish's gait held if after its last servo sample (up to 60 s); answered as a TwinAt"),
        ("from" = Option<f64>, Query, description = "With to: the twin at every step from this moment (UNIX seconds); answered as a list of TwinAt"),
        ("to" = Option<f64>, Query, description = "With from: the last moment of the range (UNIX seconds)"),
        ("step" = Option<f64>, Query, description = "With from and to: seconds between moments, default 0.1, at most 10,000 moments", minimum = 0.001)),
    responses(
        (status = 200, description = "Without parameters: the twin now, as the twin service last published it (its `moment` says which). With at: the twin then (TwinAt); with from/to: a list of TwinAt", body = shoal_proto::messages::TwinSnapshot),
        (status = 400, description = "A parameter that is not a number, or a mix of at and from/to; names it", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Fish never seen, no twin state yet, or a moment outside what the twin knows (the detail names the range it knows)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "The twin service is not answering (with at, from/to)", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_twin(
    _: Reader,
    State(state): State<AppState>,
    Path(id): Path<String>,
    RawQuery(query): RawQuery,
) -> Result<Response, Problem> {
    let id = known_fish(&state, &id)?;
    if let Some(moments) = twin_moments(query.as_deref())? {
        return twin_at(&state, id, &moments).await;
    }
    let bytes = state.inner.fleet.twin_json(id).flatten().ok_or_else(|| {
        Problem::not_found(format!(
            "fish {id} has no twin state yet: is the twin service running?"
        ))
        .field("id")
        .value(id.get())
    })?;
    let json = HeaderValue::from_static("application/json");
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, json)],
        Body::from(bytes),
    )
        .into_response())
}

/// The `at`, `from`, `to`, `step` of a twin query, each a number (None:
/// none given, the latest is asked); what is not one is named.
fn twin_moments(query: Option<&str>) -> Result<Option<Vec<(&'static str, f64)>>, Problem> {
    let mut asked = Vec::new();
    for pair in query.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        let shown: String = v.chars().take(40).collect();
        let Some(name) = ["at", "from", "to", "step"].into_iter().find(|n| *n == k) else {
            let k: String = k.chars().take(40).collect();
            return Err(Problem::bad_request(format!(
                "{k} is not a parameter of /api/fish/{{id}}/twin: use at=, or from=, to= and step="
            ))
            .field(k));
        };
        match v.parse::<f64>() {
            Ok(x) if x.is_finite() => asked.push((name, x)),
            _ => {
                return Err(Problem::bad_request(format!(
                    "{name} = {shown} is not a number of {}",
                    if name == "step" {
                        "seconds"
                    } else {
                        "UNIX seconds"
                    }
                ))
                .field(name)
                .value(shown))
            }
        }
    }
    Ok((!asked.is_empty()).then_some(asked))
}

/// The twin of `fish` at the moments asked, from the twin service: one
/// `TwinAt` for `at`, a list for a range.
async fn twin_at(
    state: &AppState,
    fish: FishId,
    asked: &[(&str, f64)],
) -> Result<Response, Problem> {
    let inner = &state.inner;
    let params: Vec<String> = asked.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let selector = format!(
        "{}?{}",
        inner.config.keys.fish(fish, shoal_proto::Topic::Twin),
        params.join(";")
    );
    let bytes = crate::missions::query_service(
        &inner.session,
        "the twin service",
        &selector,
        None,
        inner.config.missions_timeout,
    )
    .await?;
    let mut states: Vec<shoal_proto::messages::TwinAt> =
        serde_json::from_slice(&bytes).map_err(|e| {
            Problem::new(
                StatusCode::BAD_GATEWAY,
                format!("the twin service's answer is not a list of twin states: {e}"),
            )
        })?;
    let single = asked.iter().any(|(k, _)| *k == "at");
    match (single, states.len()) {
        (true, 1) => Ok(json_response(StatusCode::OK, &states.remove(0))),
        (true, n) => Err(Problem::new(
            StatusCode::BAD_GATEWAY,
            format!("the twin service answered {n} states for one moment"),
        )),
        (false, _) => Ok(json_response(StatusCode::OK, &states)),
    }
}

/// Send a mission submission, remember what was created.
async fn submit(state: &AppState, sub: MissionSubmit) -> Result<Vec<Mission>, Problem> {
    let inner = &state.inner;
    let created = crate::missions::submit(
        &inner.session,
        &inner.config.keys.missions_new(),
        &sub,
        inner.config.missions_timeout,
    )
    .await?;
    inner.fleet.remember_missions(&created);
    tracing::info!(
        fish = %list_ids(&sub.fish),
        missions = %created.iter().map(|m| m.id.as_str()).collect::<Vec<_>>().join(","),
        "mission submitted"
    );
    Ok(created)
}

#[utoipa::path(post, path = "/api/fish/{id}/missions", tag = "missions",
    params(("id" = u8, Path, description = "Fish id, 1..=250")),
    request_body(content = shoal_proto::messages::MissionRequest, description = "What the fish should do",
        example = json!({"kind":"swim","frequency_hz":2,"amplitude_deg":40,"duration_s":10})),
    security(("operator" = [])),
    responses(
        (status = 201, description = "The mission, as the missions service created it", body = Mission),
        (status = 400, description = "Malformed or out of range; names the field and value", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "No or a wrong token", body = Problem, content_type = "application/problem+json"),
        (status = 403, description = "A viewer token", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Fish never seen", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The fence refuses it: the twin predicts the mission (its coast included) would bring the fish within the tank's margin of a wall; says where and what would fit. A swim that fits only shorter is not refused: it is created cut short, and says so in its reason when it succeeds", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "The missions service is not answering, or is stopping", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn post_fish_mission(
    _: Operator,
    State(state): State<AppState>,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<Response, Problem> {
    let id = known_fish(&state, &id)?;
    let v = validate::json_body(&body)?;
    let mission = validate::mission(&v, "", &state.tank().0)?;
    let mut created = submit(
        &state,
        MissionSubmit {
            fish: vec![id],
            mission,
        },
    )
    .await?;
    let m = created.pop().ok_or_else(|| {
        Problem::new(
            StatusCode::BAD_GATEWAY,
            "the missions service answered with no mission",
        )
    })?;
    let mut r = json_response(StatusCode::CREATED, &m);
    if let Ok(loc) = HeaderValue::from_str(&format!("/api/missions/{}", m.id)) {
        r.headers_mut().insert(header::LOCATION, loc);
    }
    Ok(r)
}

/// The body of `POST /api/fish/{id}/predict` (for the OpenAPI document).
#[derive(serde::Deserialize, utoipa::ToSchema)]
#[allow(dead_code)]
#[serde(untagged)]
pub enum PredictBody {
    Mission(shoal_proto::messages::MissionRequest),
    Gaits {
        gaits: Vec<shoal_proto::messages::TimedGait>,
    },
}

#[utoipa::path(post, path = "/api/fish/{id}/predict", tag = "missions",
    params(("id" = u8, Path, description = "Fish id, 1..=250"),
        ("horizon_s" = Option<f64>, Query, description = "Longest mission time flown (the coast to rest comes on top); default 60 s", minimum = 0.1, maximum = 600.0)),
    request_body(content = PredictBody, description = "The mission to fly ahead (the same body as a mission), or a program of gaits run open loop one after another, then the coast",
        example = json!({"kind":"swim","frequency_hz":2,"amplitude_deg":40,"duration_s":10})),
    responses(
        (status = 200, description = "The mission flown ahead from the fish's live twin, and the fence's verdict; nothing is sent to the fish", body = shoal_proto::messages::Prediction),
        (status = 400, description = "Malformed or out of range; names the field and value", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "No or a wrong token (when reads need one)", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Fish never seen", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The twin service cannot predict for this fish (no twin yet)", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "The twin service is not answering", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn post_fish_predict(
    _: Reader,
    State(state): State<AppState>,
    Path(id): Path<String>,
    RawQuery(query): RawQuery,
    body: Bytes,
) -> Result<Response, Problem> {
    let id = known_fish(&state, &id)?;
    let mut horizon_s = None;
    for pair in query
        .as_deref()
        .unwrap_or("")
        .split('&')
        .filter(|p| !p.is_empty())
    {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        let shown: String = v.chars().take(40).collect();
        match k {
            "horizon_s" => match v.parse::<f64>() {
                Ok(h) if h.is_finite() && (0.1..=600.0).contains(&h) => horizon_s = Some(h),
                _ => {
                    return Err(Problem::bad_request(format!(
                        "horizon_s = {shown} is out of range: a number of seconds, 0.1..=600"
                    ))
                    .field("horizon_s")
                    .value(shown))
                }
            },
            other => {
                return Err(Problem::bad_request(format!(
                    "{} is not a parameter of /api/fish/{{id}}/predict: use horizon_s=",
                    other.chars().take(40).collect::<String>()
                ))
                .field(other.chars().take(40).collect::<String>()))
            }
        }
    }
    let v = validate::json_body(&body)?;
    let tank = state.tank().0;
    // A mission, or a program of gaits: {"gaits": [{"gait": .., "duration_s": ..}]}.
    let (mission, gaits) = match v.get("gaits") {
        Some(program) => {
            if let Some(other) = v
                .as_object()
                .and_then(|o| o.keys().find(|k| k.as_str() != "gaits"))
            {
                return Err(Problem::bad_request(format!(
                    "{other} is not a field of a gait program: give {{\"gaits\": [...]}} alone, or a mission"
                ))
                .field(other.clone()));
            }
            let gaits: Vec<shoal_proto::messages::TimedGait> =
                serde_json::from_value(program.clone()).map_err(|e| {
                    Problem::bad_request(format!(
                        "gaits is not a list of {{\"gait\", \"duration_s\"}}: {e}"
                    ))
                    .field("gaits")
                })?;
            if gaits.is_empty() {
                return Err(
                    Problem::bad_request("gaits is empty: give at least one gait").field("gaits"),
                );
            }
            shoal_proto::messages::PredictRequest::validate_gaits(
                &gaits,
                shoal_twin::gait::max_servo_deg(&shoal_twin::ActiveBodyParams::default()),
            )
            .map_err(|e| Problem::bad_request(e).field("gaits"))?;
            (None, gaits)
        }
        None => (Some(validate::mission(&v, "", &tank)?), Vec::new()),
    };
    let inner = &state.inner;
    // A mission is planned clear of the other fish, as a submission would
    // be: their reservations come from the missions service, which keeps
    // them. Without it the prediction is planned as if alone (and says so:
    // its `avoided` is empty).
    let avoid = match mission {
        None => Vec::new(),
        Some(_) => traffic(inner, id).await,
    };
    let request = shoal_proto::messages::PredictRequest {
        mission,
        gaits,
        horizon_s,
        tank: Some(tank),
        avoid,
    };
    let payload = serde_json::to_vec(&request)
        .map_err(|e| Problem::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    let bytes = crate::missions::query_service(
        &inner.session,
        "the twin service",
        &inner.config.keys.twin_predict(id),
        Some(payload),
        inner.config.missions_timeout,
    )
    .await?;
    let prediction =
        serde_json::from_slice::<shoal_proto::messages::Prediction>(&bytes).map_err(|e| {
            Problem::new(
                StatusCode::BAD_GATEWAY,
                format!("the twin service's answer is not a prediction: {e}"),
            )
        })?;
    Ok(json_response(StatusCode::OK, &prediction))
}

/// Where the fish but `fish` are to be, from the missions service; none
/// (with a warning) when it does not answer.
async fn traffic(inner: &crate::Inner, fish: FishId) -> Vec<shoal_proto::messages::Reservation> {
    let selector = format!("{}?except={fish}", inner.config.keys.missions_traffic());
    let answer = crate::missions::query_service(
        &inner.session,
        "the missions service",
        &selector,
        None,
        // Answered from the executor's state at once when it runs: a gateway
        // without a missions service should not hold every prediction long.
        inner
            .config
            .missions_timeout
            .min(std::time::Duration::from_secs(1)),
    )
    .await
    .and_then(|bytes| {
        serde_json::from_slice(&bytes).map_err(|e| {
            Problem::new(
                StatusCode::BAD_GATEWAY,
                format!("the missions service's traffic is not a list of reservations: {e}"),
            )
        })
    });
    answer.unwrap_or_else(|p| {
        tracing::warn!("predicting fish {fish} as if alone: {}", p.detail);
        Vec::new()
    })
}

#[utoipa::path(post, path = "/api/fleet/missions", tag = "missions",
    request_body(content = FleetMissionRequest,
        example = json!({"fish":[1,2,3],"mission":{"kind":"swim","frequency_hz":2,"amplitude_deg":40}})),
    security(("operator" = [])),
    responses(
        (status = 201, description = "One mission per fish, sharing a group id", body = [Mission]),
        (status = 400, body = Problem, content_type = "application/problem+json"),
        (status = 401, body = Problem, content_type = "application/problem+json"),
        (status = 403, body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "A fish never seen", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The twin predicts the mission would take one of the fish into a wall", body = Problem, content_type = "application/problem+json"),
        (status = 503, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn post_fleet_mission(
    _: Operator,
    State(state): State<AppState>,
    body: Bytes,
) -> Result<Response, Problem> {
    let v = validate::json_body(&body)?;
    let obj = v.as_object().ok_or_else(|| {
        Problem::bad_request("the body must be a JSON object {\"fish\": [ids], \"mission\": {...}}")
    })?;
    if let Some(extra) = obj.keys().find(|k| *k != "fish" && *k != "mission") {
        return Err(Problem::bad_request(format!(
            "{extra} is not a field of a fleet mission: its fields are fish, mission"
        ))
        .field(extra.clone()));
    }
    let fish_v = obj.get("fish").ok_or_else(|| {
        Problem::bad_request("fish is missing: a list of fish ids, e.g. [1, 2, 3]").field("fish")
    })?;
    let list = fish_v.as_array().filter(|a| !a.is_empty()).ok_or_else(|| {
        Problem::bad_request(format!(
            "fish = {fish_v} is not valid: it must be a non-empty list of fish ids"
        ))
        .field("fish")
        .value(fish_v.clone())
    })?;
    let mut fish = Vec::with_capacity(list.len());
    for (i, f) in list.iter().enumerate() {
        let field = format!("fish[{i}]");
        let id = validate::fish_id(&f.to_string(), &field)?;
        if fish.contains(&id) {
            return Err(
                Problem::bad_request(format!("{field} = {id} is listed twice"))
                    .field(field)
                    .value(id.get()),
            );
        }
        if !state.inner.fleet.is_known(id) {
            return Err(Problem::not_found(format!(
                "{field} = {id}: fish {id} is unknown (known fish: {})",
                list_ids(&state.inner.fleet.ids())
            ))
            .field(field)
            .value(id.get()));
        }
        fish.push(id);
    }
    let mission_v = obj.get("mission").ok_or_else(|| {
        Problem::bad_request("mission is missing: e.g. {\"kind\":\"stop\"}").field("mission")
    })?;
    let mission = validate::mission(mission_v, "mission.", &state.tank().0)?;
    let ms = submit(&state, MissionSubmit { fish, mission }).await?;
    Ok(json_response(StatusCode::CREATED, &ms))
}

#[utoipa::path(get, path = "/api/missions", tag = "missions",
    params(
        ("fish" = Option<u8>, Query, description = "Only this fish's missions"),
        ("state" = Option<MissionState>, Query, description = "Only missions in this state"),
    ),
    responses(
        (status = 200, body = [Mission]),
        (status = 400, description = "A bad filter", body = Problem, content_type = "application/problem+json"),
        (status = 503, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list_missions(
    _: Reader,
    State(state): State<AppState>,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
) -> Result<Response, Problem> {
    // axum decodes the query (percent-escapes, `+`); the filters are checked here.
    let Query(pairs) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let mut params = Vec::new();
    for (k, v) in &pairs {
        let (k, v) = (k.as_str(), v.as_str());
        match k {
            "fish" => {
                let id = validate::fish_id(v, "fish")?;
                params.push(format!("fish={id}"));
            }
            "state" => {
                let s: MissionState = serde_json::from_value(serde_json::Value::String(v.into()))
                    .map_err(|_| {
                        Problem::bad_request(format!(
                            "state = \"{}\" is not a mission state: it must be one of queued, running, succeeded, failed, aborted",
                            v.chars().take(40).collect::<String>()
                        ))
                        .field("state")
                        .value(v.chars().take(40).collect::<String>())
                    })?;
                let name = serde_json::to_value(s)
                    .ok()
                    .and_then(|v| v.as_str().map(String::from))
                    .unwrap_or_default();
                params.push(format!("state={name}"));
            }
            other => {
                return Err(Problem::bad_request(format!(
                    "{} is not a filter of /api/missions: use fish= or state=",
                    other.chars().take(40).collect::<String>()
                ))
                .field(other.chars().take(40).collect::<String>()))
            }
        }
    }
    let mut selector = state.inner.config.keys.missions_list();
    if !params.is_empty() {
        selector.push('?');
        selector.push_str(&params.join(";"));
    }
    let ms = crate::missions::list(
        &state.inner.session,
        &selector,
        state.inner.config.missions_timeout,
    )
    .await?;
    state.inner.fleet.remember_missions(&ms);
    Ok(json_response(StatusCode::OK, &ms))
}

#[utoipa::path(get, path = "/api/missions/{mission_id}", tag = "missions",
    params(("mission_id" = String, Path)),
    responses(
        (status = 200, body = Mission),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 503, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn get_mission(
    _: Reader,
    State(state): State<AppState>,
    Path(mission_id): Path<String>,
) -> Result<Response, Problem> {
    let id = validate::mission_id(&mission_id)?;
    let ms = crate::missions::list(
        &state.inner.session,
        &state.inner.config.keys.missions_list(),
        state.inner.config.missions_timeout,
    )
    .await?;
    let m = ms.into_iter().find(|m| m.id == id).ok_or_else(|| {
        Problem::not_found(format!("mission {id} is unknown to the missions service"))
            .field("mission_id")
            .value(id)
    })?;
    Ok(json_response(StatusCode::OK, &m))
}

#[utoipa::path(delete, path = "/api/missions/{mission_id}", tag = "missions",
    params(("mission_id" = String, Path)),
    security(("operator" = [])),
    responses(
        (status = 200, description = "The mission, aborted (or as it ended)", body = Mission),
        (status = 401, body = Problem, content_type = "application/problem+json"),
        (status = 403, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"),
        (status = 503, body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn abort_mission(
    _: Operator,
    State(state): State<AppState>,
    Path(mission_id): Path<String>,
) -> Result<Response, Problem> {
    // Like the e-stop, an abort is not cancelled with the client's connection.
    let result = tokio::spawn(async move {
        let id = validate::mission_id(&mission_id)?;
        let m = crate::missions::abort(
            &state.inner.session,
            &state.inner.config.keys.missions_abort(),
            id,
            state.inner.config.missions_timeout,
        )
        .await
        .map_err(|p| {
            // The missions service names its payload's field ("id", or none):
            // on this route that is the path's mission_id.
            if p.status == 404 && p.field.as_deref().is_none_or(|f| f == "id") {
                p.field("mission_id").value(id)
            } else {
                p
            }
        })?;
        state
            .inner
            .fleet
            .remember_missions(std::slice::from_ref(&m));
        tracing::info!(mission = %m.id, "mission abort requested");
        Ok::<_, Problem>(m)
    })
    .await
    .map_err(|e| {
        Problem::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("the abort task failed: {e}"),
        )
    })?;
    Ok(json_response(StatusCode::OK, &result?))
}

#[utoipa::path(post, path = "/api/fleet/estop", tag = "fleet",
    request_body(content = Option<EstopRequest>, description = "Optional: why. Never refused: \
        any body (or none, or one that cannot be read) stops the fleet; a body that is not \
        {\"reason\": \"...\"} is ignored and the answer's body_ignored says so. Plain text reads as the reason."),
    security(("operator" = [])),
    responses(
        (status = 202, description = "Published: every bridge stops its fish, running missions abort, \
            and the fleet is latched: no mission but a stop starts until POST /api/fleet/estop/reset. \
            Once the token is read the stop goes out whatever the client does next (it may close at once).", body = EstopResponse),
        (status = 401, body = Problem, content_type = "application/problem+json"),
        (status = 403, body = Problem, content_type = "application/problem+json"),
        (status = 502, description = "Zenoh refused the publication", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn estop(
    _: Operator,
    State(state): State<AppState>,
    body: Body,
) -> Result<Response, Problem> {
    // The stop runs in a task of its own: a client that closes its socket right
    // after sending (a panic button, a shell one-liner) drops this handler's
    // future, and must not take the e-stop with it.
    let stop = tokio::spawn(publish_estop(state, body));
    let answer = stop.await.map_err(|e| {
        Problem::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("the e-stop task failed: {e}"),
        )
    })??;
    Ok(json_response(StatusCode::ACCEPTED, &answer))
}

/// How long the e-stop waits for its optional body before it goes out anyway.
const ESTOP_BODY_WAIT: Duration = Duration::from_millis(50);
/// The most of an e-stop body read for its reason.
const ESTOP_BODY_MAX: usize = 4096;

/// Read the reason (briefly, leniently), then publish the e-stop on Zenoh.
async fn publish_estop(state: AppState, body: Body) -> Result<EstopResponse, Problem> {
    let (reason, body_ignored) =
        match tokio::time::timeout(ESTOP_BODY_WAIT, axum::body::to_bytes(body, ESTOP_BODY_MAX))
            .await
        {
            Ok(Ok(bytes)) => estop_reason(&bytes),
            Ok(Err(e)) => (None, Some(format!("the body could not be read ({e})"))),
            Err(_) => (
                None,
                Some(format!(
                    "the body had not arrived {} ms after the headers",
                    ESTOP_BODY_WAIT.as_millis()
                )),
            ),
        };
    let reason = reason.unwrap_or_else(|| "e-stop from the REST API".into());
    let payload = Estop {
        source: "gateway".into(),
        reason: Some(reason.clone()),
    };
    let key = state.inner.config.keys.estop();
    state
        .inner
        .session
        .put(&key, serde_json::to_vec(&payload).unwrap_or_default())
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .await
        .map_err(|e| {
            Problem::new(
                StatusCode::BAD_GATEWAY,
                format!("cannot publish the e-stop on {key}: {e}"),
            )
        })?;
    tracing::warn!(reason = %reason, "E-STOP published on {key}");
    Ok(EstopResponse {
        key,
        fish: state.inner.fleet.ids(),
        t_s: now_s(),
        reason,
        body_ignored,
    })
}

/// The reason an e-stop body gives, and a note when the body was not the
/// documented `{"reason": "..."}` (empty, `null` and `{}` are documented too).
fn estop_reason(body: &[u8]) -> (Option<String>, Option<String>) {
    let clip = |r: &str| r.chars().take(200).collect::<String>();
    if body.iter().all(|b| b.is_ascii_whitespace()) {
        return (None, None);
    }
    match serde_json::from_slice::<serde_json::Value>(body) {
        Ok(serde_json::Value::Null) => (None, None),
        Ok(serde_json::Value::Object(m)) => match (m.get("reason"), m.len()) {
            (Some(serde_json::Value::String(r)), 1) => (Some(clip(r)), None),
            (Some(serde_json::Value::String(r)), _) => (
                Some(clip(r)),
                Some("fields other than \"reason\" were ignored".into()),
            ),
            (None, 0) | (Some(serde_json::Value::Null), 1) => (None, None),
            _ => (
                None,
                Some("the body is not {\"reason\": \"...\"} with a string reason".into()),
            ),
        },
        Ok(serde_json::Value::String(r)) => (Some(clip(&r)), None),
        Ok(_) => (None, Some("the body is not a JSON object".into())),
        Err(_) => match std::str::from_utf8(body) {
            // Plain text (curl -d "pump failure") reads as the reason.
            Ok(t) if !t.trim().is_empty() => (Some(clip(t.trim())), None),
            _ => (None, Some("the body is neither JSON nor text".into())),
        },
    }
}

#[utoipa::path(post, path = "/api/fleet/estop/reset", tag = "fleet",
    security(("operator" = [])),
    responses(
        (status = 200, description = "The latch is reset: missions may start again. \
            The answer is the latch as it was (latched: false if there was nothing to reset).", body = shoal_proto::messages::EstopLatch),
        (status = 401, body = Problem, content_type = "application/problem+json"),
        (status = 403, body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "The missions service is not answering", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn reset_estop(_: Operator, State(state): State<AppState>) -> Result<Response, Problem> {
    let key = state.inner.config.keys.missions_estop_reset();
    let timeout = state.inner.config.missions_timeout;
    let was = crate::missions::latch(&state.inner.session, &key, timeout).await?;
    tracing::warn!(was_latched = was.latched, "e-stop reset by the operator");
    state.set_latch(shoal_proto::messages::EstopLatch::default());
    Ok(json_response(StatusCode::OK, &was))
}

/// `GET /api/config`: what the numbers mean.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ConfigResponse {
    /// The tank missions keep the fish in, and the geofence margin.
    pub tank: shoal_proto::Tank,
    /// "missions": published by the missions service on `{root}/config/tank`;
    /// "default": it has not said (yet), the paper's 2 m x 1 m with 0.03 m.
    pub tank_source: String,
    /// The frame: where x, y and heading are measured from.
    pub frame: String,
    /// Units of every field, by the suffix of its name.
    pub units: std::collections::BTreeMap<String, String>,
}

#[utoipa::path(get, path = "/api/config", tag = "fleet",
    responses((status = 200, description = "The tank, its frame and the units", body = ConfigResponse)))]
pub async fn config(_: Reader, State(state): State<AppState>) -> Json<ConfigResponse> {
    let (tank, from_missions) = state.tank();
    let units = [
        ("_m", "metre"),
        ("_m_s", "metre per second"),
        ("_deg", "degree"),
        ("_deg_s", "degree per second"),
        (
            "_s",
            "second (t_s, *_s: UNIX seconds or durations, as documented)",
        ),
        ("_hz", "hertz"),
        ("_bl_s", "body lengths per second"),
        ("_v", "volt"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    Json(ConfigResponse {
        tank,
        tank_source: if from_missions { "missions" } else { "default" }.into(),
        frame: "the tank frame, seen from above: x along the length from the wall at x = 0, \
                y along the width from the wall at y = 0; heading from +x, counter-clockwise"
            .into(),
        units,
    })
}

/// `GET /api/tracker`: the camera tracker's last status.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TrackerReport {
    /// Seconds since the gateway heard it (it is published once a second:
    /// over ~3 s, the tracker has stopped).
    pub age_s: f64,
    pub status: shoal_proto::messages::TrackerStatus,
}

#[utoipa::path(get, path = "/api/tracker", tag = "fleet",
    responses(
        (status = 200, description = "What the overhead camera's tracker (`shoal track`) last said: each fish tracked or lost, frame rate, latency, the calibration's error", body = TrackerReport),
        (status = 404, description = "No tracker has reported", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Reads need a token here", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn tracker(
    _: Reader,
    State(state): State<AppState>,
) -> Result<Json<TrackerReport>, Problem> {
    let (age_s, status) = state.inner.fleet.tracker().ok_or_else(|| {
        Problem::new(
            StatusCode::NOT_FOUND,
            format!(
                "no camera tracker has reported on {} (is `shoal track` running?)",
                state.inner.config.keys.tracker_status()
            ),
        )
    })?;
    Ok(Json(TrackerReport { age_s, status }))
}

#[utoipa::path(get, path = "/api/camera/still", tag = "camera",
    responses(
        (status = 200, description = "The overhead camera's latest frame, as the tracker has it (24-bit BMP): to click calibration points on", content_type = "image/bmp"),
        (status = 503, description = "No camera tracker answers, or it has no frame yet", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Reads need a token here", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn camera_still(_: Reader, State(state): State<AppState>) -> Result<Response, Problem> {
    let inner = &state.inner;
    let bmp = crate::missions::query_service(
        &inner.session,
        "the camera tracker (shoal track)",
        &inner.config.keys.tracker_still(),
        None,
        inner.config.missions_timeout.max(Duration::from_secs(5)),
    )
    .await?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/bmp"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        bmp,
    )
        .into_response())
}

#[utoipa::path(post, path = "/api/camera/calibration", tag = "camera",
    request_body = shoal_proto::messages::CameraCalibration,
    responses(
        (status = 200, description = "How well the camera model fits the points: each point's residual on the tank (mm), the rms and worst, the lens's k1 (given, or fitted from 6+ points)", body = shoal_proto::messages::CalibrationFit),
        (status = 400, description = "The points cannot calibrate a camera (too few, on a line, not numbers): which, and why", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Reads need a token here", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn camera_calibration(
    _: Reader,
    body: Bytes,
) -> Result<Json<shoal_proto::messages::CalibrationFit>, Problem> {
    let cal: shoal_proto::messages::CameraCalibration = serde_json::from_slice(&body).map_err(|e| {
        Problem::new(
            StatusCode::BAD_REQUEST,
            format!("not a camera calibration ({{\"image_px\": [w, h], \"points\": [{{\"px\": [u, v], \"tank_m\": [x, y]}}...]}}): {e}"),
        )
    })?;
    // A pure computation (an SVD per k1 tried): off the async workers.
    let fitted = tokio::task::spawn_blocking(move || shoal_track::camera::fit(&cal))
        .await
        .map_err(|e| Problem::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    match fitted {
        Ok((_, fit)) => Ok(Json(fit)),
        Err(e) => Err(Problem::new(StatusCode::BAD_REQUEST, e.to_string())),
    }
}

#[utoipa::path(get, path = "/api/openapi.json", tag = "fleet",
    responses((status = 200, description = "This document")))]
pub async fn openapi() -> impl IntoResponse {
    Json(crate::openapi::document())
}

/// The recorder's answer, checked to be what it says it is, passed on as JSON.
async fn ask_recorder<T: serde::de::DeserializeOwned + Serialize>(
    state: &AppState,
    key: &str,
    payload: Option<Vec<u8>>,
    what: &str,
) -> Result<Response, Problem> {
    let inner = &state.inner;
    // A long log takes a while to read: more than a mission's answer.
    let bytes = crate::missions::query_service(
        &inner.session,
        "the recorder (start shoal with --record DIR)",
        key,
        payload,
        inner.config.missions_timeout.max(Duration::from_secs(20)),
    )
    .await?;
    let v: T = serde_json::from_slice(&bytes).map_err(|e| {
        Problem::new(
            StatusCode::BAD_GATEWAY,
            format!("the recorder's answer is not {what}: {e}"),
        )
    })?;
    Ok(json_response(StatusCode::OK, &v))
}

#[utoipa::path(get, path = "/api/logs", tag = "logs",
    responses(
        (status = 200, description = "The recorder's MCAP files, newest first", body = [shoal_proto::messages::LogFile]),
        (status = 401, description = "Reads need a token here", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "No recorder answers", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn list_logs(_: Reader, State(state): State<AppState>) -> Result<Response, Problem> {
    let key = state.inner.config.keys.recorder_logs();
    ask_recorder::<Vec<shoal_proto::messages::LogFile>>(&state, &key, None, "a list of logs").await
}

#[utoipa::path(get, path = "/api/logs/{name}/timeline", tag = "logs",
    params(("name" = String, Path, description = "A log's file name, as GET /api/logs lists it")),
    responses(
        (status = 200, description = "The log's fleet on a timeline: twins and camera poses at 10 Hz, every mission update", body = shoal_proto::messages::Timeline),
        (status = 400, description = "Not a log name", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such log", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Reads need a token here", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "No recorder answers", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn log_timeline(
    _: Reader,
    State(state): State<AppState>,
    Path(name): Path<String>,
) -> Result<Response, Problem> {
    let key = state.inner.config.keys.recorder_timeline();
    let payload = serde_json::to_vec(&serde_json::json!({ "name": name }))
        .map_err(|e| Problem::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    ask_recorder::<shoal_proto::messages::Timeline>(&state, &key, Some(payload), "a timeline").await
}

/// A log is streamed in chunks of this size, each one Zenoh query.
const LOG_CHUNK_BYTES: u64 = 1 << 20;

#[utoipa::path(get, path = "/api/logs/{name}", tag = "logs",
    params(("name" = String, Path, description = "A log's file name, as GET /api/logs lists it")),
    responses(
        (status = 200, description = "The MCAP file as it was when asked (a log still being written, up to then): open it in Foxglove", content_type = "application/octet-stream"),
        (status = 401, description = "Reads need a token here", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such log", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "No recorder answers", body = Problem, content_type = "application/problem+json"),
    ))]
pub async fn download_log(
    _: Reader,
    State(state): State<AppState>,
    Path(name): Path<String>,
) -> Result<Response, Problem> {
    const WHO: &str = "the recorder (start shoal with --record DIR)";
    let inner = &state.inner;
    let timeout = inner.config.missions_timeout;
    // Its size, from the list: a name not listed is not a log.
    let listed = crate::missions::query_service(
        &inner.session,
        WHO,
        &inner.config.keys.recorder_logs(),
        None,
        timeout,
    )
    .await?;
    let files: Vec<shoal_proto::messages::LogFile> =
        serde_json::from_slice(&listed).map_err(|e| {
            Problem::new(
                StatusCode::BAD_GATEWAY,
                format!("the recorder's list is not a list of logs: {e}"),
            )
        })?;
    let Some(file) = files.into_iter().find(|f| f.name == name) else {
        let shown: String = name.chars().take(80).collect();
        return Err(Problem::not_found(format!(
            "there is no log {shown:?}: GET /api/logs lists them"
        ))
        .field("name")
        .value(shown));
    };
    let size = file.bytes;
    let session = inner.session.clone();
    let key = inner.config.keys.recorder_log_bytes();
    let chunks = futures_util::stream::unfold(0u64, move |offset| {
        let (session, key, name) = (session.clone(), key.clone(), file.name.clone());
        async move {
            if offset >= size {
                return None;
            }
            let len = LOG_CHUNK_BYTES.min(size - offset);
            let ask = serde_json::json!({ "name": name, "offset": offset, "len": len });
            let got = crate::missions::query_service(
                &session,
                WHO,
                &key,
                serde_json::to_vec(&ask).ok(),
                timeout,
            )
            .await;
            match got {
                Ok(b) if !b.is_empty() => {
                    let next = offset + b.len() as u64;
                    Some((Ok(Bytes::from(b)), next))
                }
                // Shorter than listed (it was rotated away?): end the body
                // with an error, so the client sees a cut download.
                Ok(_) => Some((Err(std::io::Error::other("the log ended early")), size)),
                Err(p) => Some((Err(std::io::Error::other(p.detail)), size)),
            }
        }
    });
    Response::builder()
        .status(StatusCode::OK)
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .header(header::CONTENT_LENGTH, size)
        .header(
            header::CONTENT_DISPOSITION,
            format!("attachment; filename=\"{name}\""),
        )
        .body(Body::from_stream(chunks))
        .map_err(|e| Problem::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))
}
