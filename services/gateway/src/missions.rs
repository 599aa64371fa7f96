//! The missions service, seen from the gateway: its Zenoh queryables
//! `{root}/missions/new`, `.../list`, `.../abort` (the missions issue's contract).
//! A refusal comes back as `reply_err` with `{"error", "field", "status"}`
//! (and `instead`, the fence's advice as a mission) and is passed on as a
//! problem with that status; no answer at all is a 503 that says
//! the missions service is not running.

use std::time::Duration;

use axum::http::StatusCode;
use serde::Deserialize;
use shoal_proto::messages::{EstopLatch, Mission, MissionSubmit};
use zenoh::bytes::Encoding;
use zenoh::Session;

use crate::problem::Problem;

/// What the missions service says when it refuses.
#[derive(Debug, Deserialize)]
struct Refusal {
    error: String,
    #[serde(default)]
    field: Option<String>,
    #[serde(default)]
    status: Option<u16>,
    /// The fence's advice as a mission request.
    #[serde(default)]
    instead: Option<serde_json::Value>,
}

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

/// [`query`] of any service (`who` names it in the errors).
pub async fn query_service(
    session: &Session,
    who: &str,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<u8>, Problem> {
    let mut get = session.get(selector).timeout(timeout);
    if let Some(p) = payload {
        get = get.payload(p).encoding(Encoding::APPLICATION_JSON);
    }
    let replies = get.await.map_err(|e| {
        Problem::new(
            StatusCode::BAD_GATEWAY,
            format!("cannot query {selector} on Zenoh: {e}"),
        )
    })?;
    let key = selector.split('?').next().unwrap_or(selector);
    let Ok(reply) = replies.recv_async().await else {
        // No reply: none is running (Zenoh says so at once), or it did not
        // answer in time.
        return Err(Problem::unavailable(format!(
            "{who} did not answer on {key}: is it running? (waited up to {:.1} s)",
            timeout.as_secs_f64()
        )));
    };
    match reply.result() {
        Ok(sample) => Ok(sample.payload().to_bytes().to_vec()),
        Err(err) => {
            let bytes = err.payload().to_bytes();
            Err(match serde_json::from_slice::<Refusal>(&bytes) {
                Ok(r) => {
                    let status = r
                        .status
                        .and_then(|s| StatusCode::from_u16(s).ok())
                        .filter(|s| s.is_client_error() || s.is_server_error())
                        .unwrap_or(StatusCode::BAD_REQUEST);
                    let mut p = Problem::new(status, r.error);
                    if let Some(f) = r.field {
                        p = p.field(f);
                    }
                    p.instead = r.instead;
                    p
                }
                Err(_) => Problem::new(
                    StatusCode::BAD_GATEWAY,
                    format!(
                        "{who} refused with an unreadable answer: {}",
                        String::from_utf8_lossy(&bytes)
                            .chars()
                            .take(200)
                            .collect::<String>()
                    ),
                ),
            })
        }
    }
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
