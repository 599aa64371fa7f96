//! One query to a shoal queryable: the first reply's payload, or why there is
//! none, with one deadline for the whole ask.

use std::time::Duration;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use tokio::time::Instant;
use zenoh::bytes::Encoding;
use zenoh::Session;

/// How every shoal queryable refuses (`reply_err`): the missions service's
/// `MissionError`, the twin's prediction errors, the bridge's command errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    pub error: String,
    /// The field at fault, when one is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// The HTTP status it maps to (400 bad value, 404 unknown, 409 conflict,
    /// 503 unavailable).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<u16>,
    /// What to ask instead (the fence's advice, as a mission).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instead: Option<serde_json::Value>,
    /// Ask `instead` this many seconds from now, not at once.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instead_after_s: Option<f64>,
}

/// Why a query gave no answer to use. Each names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryError {
    #[error("cannot query {key} on Zenoh: {error}")]
    Send { key: String, error: String },
    #[error("nothing answered on {key} within {:.1} s", waited.as_secs_f64())]
    Unanswered { key: String, waited: Duration },
    #[error("{key} refused: {}", refusal.error)]
    Refused { key: String, refusal: Refusal },
    /// A refusal not in shoal's shape (its text, cut to 200 characters).
    #[error("{key} refused with an unreadable answer: {text}")]
    UnreadableRefusal { key: String, text: String },
    #[error("the answer on {key} is not {what}: {error}")]
    BadAnswer {
        key: String,
        what: &'static str,
        error: String,
    },
}

/// Whether to ask again while nothing answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Retry {
    /// One ask: no answer within the deadline is [`QueryError::Unanswered`]
    /// (a service that is not running is known at once).
    Once,
    /// Ask again every 50 ms until the deadline while no queryable answers:
    /// for a peer that may have just started (a command to a bridge).
    UntilAnswered,
}

const RETRY_EVERY: Duration = Duration::from_millis(50);

/// Ask `selector` (a key, with `?parameters` if any) with `payload` (JSON),
/// within `within` in all: the first reply's payload.
pub async fn query(
    session: &Session,
    selector: &str,
    payload: Option<&[u8]>,
    within: Duration,
    retry: Retry,
) -> Result<Vec<u8>, QueryError> {
    let key = selector.split('?').next().unwrap_or(selector).to_string();
    let started = Instant::now();
    let deadline = started + within;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let mut get = session.get(selector).timeout(left);
        if let Some(p) = payload {
            get = get.payload(p.to_vec()).encoding(Encoding::APPLICATION_JSON);
        }
        let replies = get.await.map_err(|e| QueryError::Send {
            key: key.clone(),
            error: e.to_string(),
        })?;
        if let Ok(reply) = replies.recv_async().await {
            return match reply.result() {
                Ok(sample) => Ok(sample.payload().to_bytes().to_vec()),
                // Zenoh's own word that the queryable was there but did not
                // answer in time (a busy service), not the service's refusal.
                Err(err) if is_zenoh_timeout(err) => Err(QueryError::Unanswered {
                    key,
                    waited: started.elapsed(),
                }),
                Err(err) => Err(refusal(key, &err.payload().to_bytes())),
            };
        }
        let again = retry == Retry::UntilAnswered && Instant::now() + RETRY_EVERY < deadline;
        if !again {
            return Err(QueryError::Unanswered {
                key,
                waited: started.elapsed(),
            });
        }
        tokio::time::sleep(RETRY_EVERY).await;
    }
}

/// [`query`], and the answer read as JSON of `T` (`what` names it in the
/// error: "a mission list").
pub async fn query_json<T: DeserializeOwned>(
    session: &Session,
    selector: &str,
    payload: Option<&[u8]>,
    within: Duration,
    retry: Retry,
    what: &'static str,
) -> Result<T, QueryError> {
    let bytes = query(session, selector, payload, within, retry).await?;
    serde_json::from_slice(&bytes).map_err(|e| QueryError::BadAnswer {
        key: selector.split('?').next().unwrap_or(selector).to_string(),
        what,
        error: e.to_string(),
    })
}

/// The reply error Zenoh itself gives a query whose deadline passed before
/// the queryable answered: "Timeout", as a Zenoh string.
fn is_zenoh_timeout(err: &zenoh::query::ReplyError) -> bool {
    *err.encoding() == Encoding::ZENOH_STRING && *err.payload().to_bytes() == *b"Timeout"
}

/// A `reply_err` payload read as a [`Refusal`], or kept as text.
fn refusal(key: String, bytes: &[u8]) -> QueryError {
    match serde_json::from_slice::<Refusal>(bytes) {
        Ok(refusal) => QueryError::Refused { key, refusal },
        Err(_) => QueryError::UnreadableRefusal {
            key,
            text: String::from_utf8_lossy(bytes).chars().take(200).collect(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A loopback-only peer (no scouting, no listening): queries reach the
    /// session's own queryables.
    async fn session() -> Session {
        let mut c = zenoh::Config::default();
        c.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        c.insert_json5("listen/endpoints", "[]").unwrap();
        c.insert_json5("connect/endpoints", "[]").unwrap();
        zenoh::open(c).await.unwrap()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn answers_refusals_and_silence_are_told_apart() {
        let s = session().await;
        let ok = s.declare_queryable("kit/ok").await.unwrap();
        let no = s.declare_queryable("kit/no").await.unwrap();
        let odd = s.declare_queryable("kit/odd").await.unwrap();
        let slow = s.declare_queryable("kit/slow").await.unwrap();
        let serve = tokio::spawn(async move {
            loop {
                tokio::select! {
                    Ok(q) = ok.recv_async() => {
                        let echo = q.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                        let params = q.parameters().to_string();
                        let body = serde_json::json!({"echo": String::from_utf8_lossy(&echo), "params": params});
                        q.reply(q.key_expr().clone(), body.to_string()).await.unwrap();
                    }
                    Ok(q) = no.recv_async() => {
                        q.reply_err(r#"{"error":"fish 3 is unknown","field":"fish","status":404}"#).await.unwrap();
                    }
                    Ok(q) = odd.recv_async() => {
                        q.reply_err("no such thing").await.unwrap();
                    }
                    // A service too busy to answer in time.
                    Ok(q) = slow.recv_async() => {
                        tokio::spawn(async move {
                            tokio::time::sleep(Duration::from_secs(1)).await;
                            let _ = q.reply(q.key_expr().clone(), "late").await;
                        });
                    }
                    else => break,
                }
            }
        });
        let within = Duration::from_secs(2);
        #[derive(Deserialize)]
        struct Echo {
            echo: String,
            params: String,
        }
        let e: Echo = query_json(
            &s,
            "kit/ok?fish=1",
            Some(b"{\"a\":1}"),
            within,
            Retry::Once,
            "an echo",
        )
        .await
        .unwrap();
        assert_eq!(
            (e.echo.as_str(), e.params.as_str()),
            ("{\"a\":1}", "fish=1")
        );

        let err = query(&s, "kit/no", None, within, Retry::Once)
            .await
            .unwrap_err();
        assert_eq!(
            err,
            QueryError::Refused {
                key: "kit/no".into(),
                refusal: Refusal {
                    error: "fish 3 is unknown".into(),
                    field: Some("fish".into()),
                    status: Some(404),
                    instead: None,
                    instead_after_s: None
                }
            }
        );
        let err = query(&s, "kit/odd", None, within, Retry::Once)
            .await
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "kit/odd refused with an unreadable answer: no such thing"
        );
        let err = query_json::<Vec<u8>>(&s, "kit/ok", None, within, Retry::Once, "a list")
            .await
            .unwrap_err();
        assert!(
            matches!(err, QueryError::BadAnswer { what: "a list", .. }),
            "{err}"
        );

        // There, but too slow for the deadline: unanswered, not a refusal
        // (Zenoh's own "Timeout" reply error is not the service's word).
        let err = query(
            &s,
            "kit/slow",
            None,
            Duration::from_millis(200),
            Retry::Once,
        )
        .await
        .unwrap_err();
        assert!(matches!(err, QueryError::Unanswered { .. }), "{err}");

        // Nothing there: once is told at once; retrying waits out the deadline.
        let t = Instant::now();
        let err = query(&s, "kit/nobody", None, within, Retry::Once)
            .await
            .unwrap_err();
        assert!(matches!(err, QueryError::Unanswered { .. }), "{err}");
        assert!(
            t.elapsed() < within,
            "no queryable: Zenoh says so before the deadline"
        );
        let short = Duration::from_millis(300);
        let err = query(&s, "kit/nobody", None, short, Retry::UntilAnswered)
            .await
            .unwrap_err();
        let QueryError::Unanswered { waited, .. } = err else {
            panic!("{err}")
        };
        assert!(
            waited >= Duration::from_millis(250),
            "retried until the deadline: {waited:?}"
        );
        serve.abort();
        s.close().await.unwrap();
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn retrying_finds_a_queryable_declared_after_the_first_ask() {
        let s = session().await;
        let late = s.clone();
        let server = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(200)).await;
            let q = late.declare_queryable("kit/late").await.unwrap();
            let query = q.recv_async().await.unwrap();
            query.reply("kit/late", "[1,2]").await.unwrap();
        });
        let got: Vec<u8> = query_json(
            &s,
            "kit/late",
            None,
            Duration::from_secs(5),
            Retry::UntilAnswered,
            "a list",
        )
        .await
        .unwrap();
        assert_eq!(got, [1, 2]);
        server.await.unwrap();
        s.close().await.unwrap();
    }
}
