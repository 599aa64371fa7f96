//! The missions service, seen from the gateway: its Zenoh queryables
//! `{root}/missions/new`, `.../list`, `.../abort` (the missions issue's contract).
//! A refusal comes back as `reply_err` with `{"error", "field", "status"}`
//! (and `instead`, the fence's advice as a mission, with `instead_after_s` when
//! it is to be sent later) and is passed on as a
//! problem with that status; no answer at all is a 503 that says
//! the missions service is not running.

use std::time::Duration;

use axum::http::StatusCode;
use shoal_kit::{self as kit, QueryError, Retry};
use shoal_proto::messages::{EstopLatch, Mission, MissionSubmit};
use zenoh::Session;

use crate::problem::Problem;

/// One query, the first reply's payload: Ok for a reply, Err(problem) for a
/// refusal or no answer.
async fn query(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<u8>, Problem> {
    query_service(session, "the missions service", selector, payload, timeout).await
}

/// [`query`] of any service (`who` names it in the errors). One ask: a
/// service that is not running is known at once.
pub async fn query_service(
    session: &Session,
    who: &str,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<u8>, Problem> {
    kit::query(session, selector, payload.as_deref(), timeout, Retry::Once)
        .await
        .map_err(|e| match e {
            QueryError::Send { .. } => Problem::new(StatusCode::BAD_GATEWAY, e.to_string()),
            QueryError::Unanswered { key, .. } => Problem::unavailable(format!(
                "{who} did not answer on {key}: is it running? (waited up to {:.1} s)",
                timeout.as_secs_f64()
            )),
            QueryError::Refused { refusal, .. } => {
                let status = refusal
                    .status
                    .and_then(|s| StatusCode::from_u16(s).ok())
                    .filter(|s| s.is_client_error() || s.is_server_error())
                    .unwrap_or(StatusCode::BAD_REQUEST);
                let mut p = Problem::new(status, refusal.error);
                if let Some(f) = refusal.field {
                    p = p.field(f);
                }
                p.instead = refusal.instead;
                p.instead_after_s = refusal.instead_after_s;
                p
            }
            QueryError::UnreadableRefusal { text, .. } => Problem::new(
                StatusCode::BAD_GATEWAY,
                format!("{who} refused with an unreadable answer: {text}"),
            ),
            QueryError::BadAnswer { .. } => Problem::new(StatusCode::BAD_GATEWAY, e.to_string()),
        })
}

fn parse<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, Problem> {
    serde_json::from_slice(bytes).map_err(|e| {
        Problem::new(
            StatusCode::BAD_GATEWAY,
            format!("the missions service answered {what} that is not readable: {e}"),
        )
    })
}

pub async fn submit(
    session: &Session,
    key: &str,
    submit: &MissionSubmit,
    timeout: Duration,
) -> Result<Vec<Mission>, Problem> {
    let payload = serde_json::to_vec(submit).unwrap_or_default();
    let bytes = query(session, key, Some(payload), timeout).await?;
    parse(&bytes, "a mission list")
}

/// `selector` carries the filters (`key?fish=1;state=running`).
pub async fn list(
    session: &Session,
    selector: &str,
    timeout: Duration,
) -> Result<Vec<Mission>, Problem> {
    let bytes = query(session, selector, None, timeout).await?;
    parse(&bytes, "a mission list")
}

pub async fn abort(
    session: &Session,
    key: &str,
    id: &str,
    timeout: Duration,
) -> Result<Mission, Problem> {
    let payload = serde_json::json!({ "id": id }).to_string().into_bytes();
    let bytes = query(session, key, Some(payload), timeout).await?;
    parse(&bytes, "a mission")
}

/// The e-stop latch as the missions service holds it (`key` is
/// `{root}/missions/estop`), or reset it (`{root}/missions/estop/reset`): the
/// latch as it was before.
pub async fn latch(session: &Session, key: &str, timeout: Duration) -> Result<EstopLatch, Problem> {
    let bytes = query(session, key, None, timeout).await?;
    parse(&bytes, "an e-stop latch")
}
