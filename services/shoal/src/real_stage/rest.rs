//! The operator's side of a scenario on the real stack: the REST API, as a
//! user's script or the dashboard calls it (ureq: a small, well-kept
//! blocking HTTP client; the player runs on a thread of its own).

use std::time::Duration;

use shoal_gateway::problem::Problem;
use shoal_missions::MissionError;
use shoal_proto::messages::{Mission, MissionRequest};
use shoal_proto::FishId;

/// A client of one gateway, with the operator's token.
#[derive(Clone)]
pub struct Rest {
    agent: ureq::Agent,
    base: String,
    bearer: String,
}

/// The fence can take a while to judge (it flies the mission on the twin);
/// anything slower than this is the stack's fault.
const TIMEOUT: Duration = Duration::from_secs(15);

impl Rest {
    pub fn new(http: std::net::SocketAddr, token: &str) -> Rest {
        let agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(TIMEOUT))
            .build()
            .into();
        Rest {
            agent,
            base: format!("http://{http}"),
            bearer: format!("Bearer {token}"),
        }
    }

    fn call(
        &self,
        method: &str,
        path: &str,
        body: Option<Vec<u8>>,
    ) -> Result<(u16, Vec<u8>), String> {
        let url = format!("{}{path}", self.base);
        let answer = match (method, body) {
            ("GET", _) => self
                .agent
                .get(&url)
                .header("authorization", &self.bearer)
                .call(),
            ("DELETE", _) => self
                .agent
                .delete(&url)
                .header("authorization", &self.bearer)
                .call(),
            (_, body) => self
                .agent
                .post(&url)
                .header("authorization", &self.bearer)
                .header("content-type", "application/json")
                .send(body.unwrap_or_default()),
        };
        let mut response = answer.map_err(|e| format!("{method} {path}: {e}"))?;
        let status = response.status().as_u16();
        let bytes = response
            .body_mut()
            .read_to_vec()
            .map_err(|e| format!("{method} {path}: reading the answer: {e}"))?;
        Ok((status, bytes))
    }

    /// `GET path`'s status (200: the gateway knows it).
    pub fn status_of(&self, path: &str) -> Result<u16, String> {
        self.call("GET", path, None).map(|(s, _)| s)
    }

    /// `POST /api/fish/{id}/missions` for one fish, `POST /api/fleet/missions`
    /// for several: the missions created, or the refusal as the missions
    /// service gave it (the problem's detail is its words).
    pub fn submit(
        &self,
        fish: &[FishId],
        mission: &MissionRequest,
    ) -> Result<Vec<Mission>, MissionError> {
        let mission_json = serde_json::to_value(mission).unwrap_or_default();
        let (path, body) = match fish {
            [one] => (format!("/api/fish/{one}/missions"), mission_json),
            many => (
                "/api/fleet/missions".to_string(),
                serde_json::json!({ "fish": many, "mission": mission_json }),
            ),
        };
        let body = serde_json::to_vec(&body).unwrap_or_default();
        let (status, bytes) = self.call("POST", &path, Some(body)).map_err(unavailable)?;
        if status == 201 {
            // One mission for a fish, a list for the fleet.
            if let Ok(m) = serde_json::from_slice::<Mission>(&bytes) {
                return Ok(vec![m]);
            }
            return serde_json::from_slice::<Vec<Mission>>(&bytes).map_err(|e| {
                unavailable(format!("POST {path}: the answer is not a mission: {e}"))
            });
        }
        Err(refusal(status, &bytes))
    }

    /// `POST /api/fleet/estop`.
    pub fn estop(&self, reason: &str) -> Result<(), String> {
        let body = serde_json::to_vec(&serde_json::json!({ "reason": reason })).unwrap_or_default();
        expect_2xx(
            self.call("POST", "/api/fleet/estop", Some(body)),
            "the e-stop",
        )
    }

    /// `POST /api/fleet/estop/reset`.
    pub fn release(&self) -> Result<(), String> {
        expect_2xx(
            self.call("POST", "/api/fleet/estop/reset", None),
            "the e-stop's reset",
        )
    }

    /// `DELETE /api/missions/{id}`.
    pub fn abort(&self, id: &str) -> Result<(), String> {
        expect_2xx(
            self.call("DELETE", &format!("/api/missions/{id}"), None),
            "the abort",
        )
    }
}

fn expect_2xx(r: Result<(u16, Vec<u8>), String>, what: &str) -> Result<(), String> {
    match r? {
        (s, _) if (200..300).contains(&s) => Ok(()),
        (s, body) => Err(format!(
            "{what} was answered {s}: {}",
            String::from_utf8_lossy(&body)
                .chars()
                .take(300)
                .collect::<String>()
        )),
    }
}

fn unavailable(error: String) -> MissionError {
    MissionError {
        error,
        field: None,
        status: 503,
        instead: None,
        instead_after_s: None,
    }
}

/// A problem+json answer as the missions service's refusal.
fn refusal(status: u16, bytes: &[u8]) -> MissionError {
    match serde_json::from_slice::<Problem>(bytes) {
        Ok(p) => MissionError {
            error: p.detail,
            field: p.field,
            status: p.status,
            instead: p
                .instead
                .and_then(|v| serde_json::from_value::<MissionRequest>(v).ok())
                .map(Box::new),
            instead_after_s: p.instead_after_s,
        },
        Err(_) => MissionError {
            error: String::from_utf8_lossy(bytes).chars().take(300).collect(),
            field: None,
            status,
            instead: None,
            instead_after_s: None,
        },
    }
}
