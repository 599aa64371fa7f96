//! The OpenAPI 3 document at `/api/openapi.json`, generated from the handlers'
//! `#[utoipa::path]` attributes and the types' `ToSchema` derives.

use serde_json::{json, Value};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use crate::api;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "shoal gateway",
        description = "Fleet controller and digital twin for wire-driven robot fish: REST API. \
            Writes need `Authorization: Bearer <operator token>`; reads are open unless the \
            gateway is configured to need a viewer token. Errors are application/problem+json \
            naming the field and value at fault. Also: GET /api/stream (WebSocket: twin, link, \
            telemetry, observed and mission events as {\"type\", \"fish\", \"data\"}), \
            GET /metrics (Prometheus), GET / (dashboard)."
    ),
    paths(
        api::health,
        api::list_fish,
        api::get_fish,
        api::get_twin,
        api::post_fish_mission,
        api::post_fish_predict,
        api::list_missions,
        api::get_mission,
        api::abort_mission,
        api::post_fleet_mission,
        api::estop,
        api::reset_estop,
        api::config,
        api::list_logs,
        api::tracker,
        api::camera_still,
        api::camera_calibration,
        api::log_timeline,
        api::download_log,
        api::openapi,
    ),
    components(schemas(
        crate::problem::Problem,
        api::Health,
        api::FishSummary,
        api::LinkSummary,
        api::TwinSummary,
        api::FleetMissionRequest,
        api::EstopRequest,
        api::EstopResponse,
        api::ConfigResponse,
        shoal_proto::messages::EstopLatch,
        shoal_proto::Tank,
        shoal_proto::messages::LogFile,
        api::TrackerReport,
        shoal_proto::messages::TrackerStatus,
        shoal_proto::messages::FishTrackStatus,
        shoal_proto::messages::CameraCalibration,
        shoal_proto::messages::CalibrationPoint,
        shoal_proto::messages::CalibrationFit,
        shoal_proto::messages::Timeline,
        shoal_proto::messages::TimelineTwin,
        shoal_proto::messages::TimelinePose,
        shoal_proto::messages::TimelineMission,
        shoal_proto::messages::TwinSnapshot,
        shoal_proto::messages::TwinMoment,
        shoal_proto::messages::TwinAt,
        shoal_proto::messages::TwinAtSource,
        shoal_proto::messages::Mission,
        shoal_proto::messages::MissionRequest,
        shoal_proto::messages::MissionState,
        shoal_proto::messages::Prediction,
        shoal_proto::messages::PathPoint,
        shoal_proto::messages::FlightEvent,
        shoal_proto::messages::FenceVerdict,
        shoal_proto::messages::TimedGait,
        shoal_proto::Gait,
        shoal_proto::TurnDirection,
        api::PredictBody,
        shoal_proto::messages::LinkStatus,
        shoal_proto::messages::Telemetry,
        shoal_proto::messages::ObservedPose,
    )),
    modifiers(&Security),
    tags(
        (name = "fleet", description = "Fish, their links and twins; the e-stop"),
        (name = "missions", description = "Swim, turn, goto, stop, drive; fleet missions"),
        (name = "logs", description = "The recorder's MCAP logs, and one on a timeline for the dashboard's replay"),
        (name = "camera", description = "The overhead camera's tracker: a still frame, and checking a calibration"),
    )
)]
struct ApiDoc;

struct Security;

impl Modify for Security {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "operator",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "The operator token (`shoal up` prints it in the dashboard URL)",
                    ))
                    .build(),
            ),
        );
    }
}

/// The document, as served: the generated one, with what every route shares
/// (the answers of the server layer, the id ranges) written in once here
/// rather than on each handler.
pub fn document() -> serde_json::Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).unwrap_or_default();
    complete(&mut doc);
    doc
}

fn problem_response(description: &str) -> Value {
    json!({
        "description": description,
        "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
    })
}

/// Add to every operation the answers any route can give, the fish and mission
/// id ranges, and type `Problem.value` as what it is: the refused value as sent.
fn complete(doc: &mut Value) {
    if let Some(value) = doc.pointer_mut("/components/schemas/Problem/properties/value") {
        // No type: any JSON value (OpenAPI 3.1 schemas are JSON Schema).
        *value = json!({"description": "The value refused, as sent (any JSON value)"});
    }
    if let Some(fish) = doc.pointer_mut("/components/schemas/FleetMissionRequest/properties/fish") {
        *fish = json!({
            "description": "The fish, each once (ids the gateway has seen)",
            "type": "array",
            "minItems": 1,
            "uniqueItems": true,
            "items": {"type": "integer", "minimum": 1, "maximum": 250}
        });
    }
    let Some(paths) = doc.get_mut("paths").and_then(Value::as_object_mut) else {
        return;
    };
    for (path, item) in paths.iter_mut() {
        let Some(item) = item.as_object_mut() else {
            continue;
        };
        for (method, op) in item.iter_mut() {
            let Some(op) = op.as_object_mut() else {
                continue;
            };
            let has_body = op.contains_key("requestBody");
            let writes = method != "get";
            if let Some(params) = op.get_mut("parameters").and_then(Value::as_array_mut) {
                for p in params {
                    match p.get("name").and_then(Value::as_str) {
                        Some("id") => {
                            p["schema"] = json!({"type": "integer", "minimum": 1, "maximum": 250});
                        }
                        Some("mission_id") => {
                            p["schema"] = json!({"type": "string", "minLength": 1, "maxLength": 128, "pattern": "^[A-Za-z0-9._-]+$"});
                        }
                        _ => {}
                    }
                }
            }
            let responses = op
                .entry("responses")
                .or_insert_with(|| json!({}))
                .as_object_mut();
            let Some(responses) = responses else { continue };
            let mut add = |status: &str, description: &str| {
                responses
                    .entry(status)
                    .or_insert_with(|| problem_response(description));
            };
            if path.contains("{id}") {
                add("400", "Not a fish id (an integer 1..=250)");
                add("404", "Fish never seen");
            }
            if path.contains("{mission_id}") {
                add("400", "Not a mission id");
            }
            if path != "/api/health" && path != "/api/openapi.json" {
                add(
                    "401",
                    if writes {
                        "No token, or a wrong one"
                    } else {
                        "This gateway needs a token for reads, or the one sent is wrong"
                    },
                );
            }
            if writes {
                add("403", "A viewer token: writes need the operator token");
            }
            // The e-stop takes any body, or none, and is never refused for it.
            if has_body && path != "/api/fleet/estop" {
                add("408", "The request body did not arrive in time");
                add("413", "The request body is too large");
                add(
                    "400",
                    "The body is not the JSON this route takes; names the field",
                );
            }
            add(
                "503",
                "The gateway is at its connection limit, or a service it needs is not answering",
            );
        }
    }
}
