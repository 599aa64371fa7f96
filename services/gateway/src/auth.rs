//! Who may do what (DESIGN §10): writes need the operator token; reads are open,
//! or need the viewer (or operator) token when the gateway is configured so.
//! Tokens are compared in constant time, and neither tokens nor `Authorization`
//! headers are ever logged.

use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use axum::http::{header, StatusCode};
use subtle::ConstantTimeEq;

use crate::problem::Problem;
use crate::AppState;

/// A secret bearer token. Debug never shows it.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl Token {
    /// A token must be at least 16 characters of visible ASCII (no spaces), so that
    /// it fits in a header and a URL fragment and is not guessable by accident.
    pub fn new(s: impl Into<String>) -> Result<Token, String> {
        let s = s.into();
        if s.len() < 16 {
            return Err(format!(
                "a token must be at least 16 characters long (this one has {})",
                s.len()
            ));
        }
        if !s.bytes().all(|b| b.is_ascii_graphic()) {
            return Err("a token must be visible ASCII characters without spaces".into());
        }
        Ok(Token(s))
    }

    /// Constant-time comparison (the length is not secret).
    pub fn matches(&self, presented: &[u8]) -> bool {
        bool::from(self.0.as_bytes().ct_eq(presented))
    }

    /// A fresh random token (128 bits from the OS, as 32 hex digits), for
    /// `shoal up` to print in the dashboard URL.
    pub fn random() -> Token {
        use rand::RngCore;
        let mut b = [0u8; 16];
        rand::rngs::OsRng.fill_bytes(&mut b);
        Token(b.iter().map(|x| format!("{x:02x}")).collect())
    }

    /// The token itself, to print a dashboard URL once at startup.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(<redacted>)")
    }
}

/// What a request's credentials allow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    Viewer,
    Operator,
}

/// The WebSocket subprotocol that carries a token from a browser, which cannot
/// set headers on a WebSocket: `new WebSocket(url, ["shoal", "shoal.bearer." + token])`.
/// The server answers with plain `shoal`. Tokens never go in URLs, where proxies
/// and logs would keep them.
pub const WS_BEARER_PREFIX: &str = "shoal.bearer.";

/// The token a request presents: `Authorization: Bearer T`, or the WebSocket
/// subprotocol `shoal.bearer.T`.
fn presented(parts: &Parts) -> Result<Option<Vec<u8>>, Problem> {
    if let Some(h) = parts.headers.get(header::AUTHORIZATION) {
        let v = h.as_bytes();
        let unauthorized =
            |d: &str| Problem::new(StatusCode::UNAUTHORIZED, d).field("Authorization");
        if v.len() < 7 || !v[..7].eq_ignore_ascii_case(b"bearer ") {
            return Err(unauthorized(
                "the Authorization header must be \"Bearer <token>\"",
            ));
        }
        return Ok(Some(v[7..].trim_ascii().to_vec()));
    }
    for h in parts.headers.get_all(header::SEC_WEBSOCKET_PROTOCOL) {
        let Ok(list) = h.to_str() else { continue };
        for p in list.split(',') {
            if let Some(t) = p.trim().strip_prefix(WS_BEARER_PREFIX) {
                return Ok(Some(t.as_bytes().to_vec()));
            }
        }
    }
    Ok(None)
}

/// The role of a request, or a 401 for a token that matches nothing.
pub fn role(state: &AppState, parts: &Parts) -> Result<Option<Role>, Problem> {
    let Some(t) = presented(parts)? else {
        return Ok(None);
    };
    let auth = &state.inner.config.auth;
    // Check both, always, so timing does not tell which one nearly matched.
    let op = auth.operator.matches(&t);
    let viewer = auth.viewer.as_ref().is_some_and(|v| v.matches(&t));
    if op {
        Ok(Some(Role::Operator))
    } else if viewer {
        Ok(Some(Role::Viewer))
    } else {
        Err(Problem::new(
            StatusCode::UNAUTHORIZED,
            "the bearer token is not valid for this gateway",
        )
        .field("Authorization"))
    }
}

/// Extractor: the request carries the operator token (401 without, 403 with a
/// viewer token).
pub struct Operator;

impl FromRequestParts<AppState> for Operator {
    type Rejection = Problem;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Problem> {
        match role(state, parts)? {
            Some(Role::Operator) => Ok(Operator),
            Some(Role::Viewer) => Err(Problem::new(
                StatusCode::FORBIDDEN,
                "this token may only read: commanding fish needs the operator token",
            )
            .field("Authorization")),
            None => Err(Problem::new(
                StatusCode::UNAUTHORIZED,
                "commanding fish needs \"Authorization: Bearer <operator token>\"",
            )
            .field("Authorization")),
        }
    }
}

/// Extractor: the request may read (always, unless reads need a token).
pub struct Reader;

impl FromRequestParts<AppState> for Reader {
    type Rejection = Problem;
    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, Problem> {
        let role = role(state, parts)?;
        if role.is_some() || !state.inner.config.auth.reads_need_token {
            Ok(Reader)
        } else {
            Err(Problem::new(
                StatusCode::UNAUTHORIZED,
                "this gateway needs a token to read: \"Authorization: Bearer <viewer token>\"",
            )
            .field("Authorization"))
        }
    }
}
