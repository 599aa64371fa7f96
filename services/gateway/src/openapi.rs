//! The OpenAPI 3 document at `/api/openapi.json`, generated from the handlers'
//! `#[utoipa::path]` attributes and the types' `ToSchema` derives.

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
        api::list_missions,
        api::get_mission,
        api::abort_mission,
        api::post_fleet_mission,
        api::estop,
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
        shoal_proto::messages::TwinSnapshot,
        shoal_proto::messages::Mission,
        shoal_proto::messages::MissionRequest,
        shoal_proto::messages::MissionState,
        shoal_proto::messages::LinkStatus,
        shoal_proto::messages::Telemetry,
        shoal_proto::messages::ObservedPose,
    )),
    modifiers(&Security),
    tags(
        (name = "fleet", description = "Fish, their links and twins; the e-stop"),
        (name = "missions", description = "Swim, turn, goto, stop; fleet missions"),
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

/// The document, as served.
pub fn document() -> utoipa::openapi::OpenApi {
    ApiDoc::openapi()
}
