//! The HTTP server under the router: hyper's HTTP/1.1 connection driver with the
//! limits a gateway on a tank's LAN needs, which `axum::serve` does not expose.
//!
//! - **Half-closed clients are served.** A client that sends its request and
//!   closes its write side (or the whole socket) at once, as a panic button or
//!   `curl ... &` does, still has its request run: with hyper's default, the
//!   read EOF drops the request's future, sometimes before its first poll, and
//!   an e-stop sent that way was lost.
//! - **Header read timeout** ([`ServerLimits::header_read_timeout`]): a
//!   connection that does not deliver a whole request head in time (a slowloris,
//!   or an idle kept-alive connection) is closed.
//! - **Body read timeout and size** ([`buffer_bodies`]): every body is read whole
//!   before the handler runs, within a deadline and a size limit, so a handler
//!   never leaves a body unread (which used to end kept-alive connections without
//!   `Connection: close`), and both refusals are problem JSON (408, 413).
//! - **A connection limit** ([`ServerLimits::max_connections`]): beyond it a new
//!   connection is answered `503` with a problem body and closed, so a flood of
//!   half-open sockets cannot take every file descriptor.
//!
//! The e-stop route reads its own (optional) body, briefly, so that a slow body
//! never holds back a stop.
//!
//! # Known limitations
//! - HTTP/1.1 only (the dashboard and every client here speak it); no HTTP/2.

use std::sync::Arc;
use std::time::Duration;

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::problem::Problem;

/// The limits of the HTTP server.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServerLimits {
    /// How long a client has to send a whole request head (also the idle limit
    /// of a kept-alive connection).
    pub header_read_timeout: Duration,
    /// How long a client has to send a whole request body.
    pub body_read_timeout: Duration,
    /// The largest request body read (every request of the API is small JSON).
    pub max_body_bytes: usize,
    /// Connections served at once; more are answered 503 and closed.
    pub max_connections: usize,
}

impl Default for ServerLimits {
    fn default() -> Self {
        ServerLimits {
            header_read_timeout: Duration::from_secs(10),
            body_read_timeout: Duration::from_secs(10),
            max_body_bytes: 64 * 1024,
            max_connections: 1024,
        }
    }
}

/// How long open connections get to finish after shutdown.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

/// Serve `router` on `listener` until `shutdown`, each accepted connection
/// through `wrap` (plain TCP, or TLS: see `tls`).
pub async fn serve<W, Io, Fut>(
    router: Router,
    listener: TcpListener,
    limits: ServerLimits,
    shutdown: CancellationToken,
    wrap: W,
) -> std::io::Result<()>
where
    W: Fn(tokio::net::TcpStream) -> Fut + Clone + Send + 'static,
    Fut: std::future::Future<Output = std::io::Result<Io>> + Send + 'static,
    Io: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    let connections = TaskTracker::new();
    loop {
        let (tcp, peer) = tokio::select! {
            _ = shutdown.cancelled() => break,
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(e) => {
                    // EMFILE and the like: back off instead of spinning.
                    tracing::warn!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            tokio::spawn(refuse_busy(tcp, limits.max_connections));
            continue;
        };
        let _ = tcp.set_nodelay(true);
        let service = TowerToHyperService::new(router.clone());
        let wrap = wrap.clone();
        let stop = shutdown.clone();
        connections.spawn(async move {
            let _slot = slot;
            // A TLS handshake is a header read too: same deadline.
            let io = match tokio::time::timeout(limits.header_read_timeout, wrap(tcp)).await {
                Ok(Ok(io)) => io,
                Ok(Err(e)) => {
                    tracing::debug!(%peer, "connection refused: {e}");
                    return;
                }
                Err(_) => return,
            };
            let mut http = hyper::server::conn::http1::Builder::new();
            http.timer(TokioTimer::new())
                .header_read_timeout(limits.header_read_timeout)
                .half_close(true)
                .keep_alive(true);
            let conn = http
                .serve_connection(TokioIo::new(io), service)
                .with_upgrades();
            tokio::pin!(conn);
            let ended = tokio::select! {
                r = conn.as_mut() => r,
                _ = stop.cancelled() => {
                    // Finish the request in flight, then close.
                    conn.as_mut().graceful_shutdown();
                    conn.await
                }
            };
            if let Err(e) = ended {
                tracing::debug!(%peer, "connection ended: {e}");
            }
        });
    }
    drop(listener);
    connections.close();
    if tokio::time::timeout(SHUTDOWN_GRACE, connections.wait())
        .await
        .is_err()
    {
        tracing::warn!(
            "some HTTP connections did not finish within {} s of shutdown",
            SHUTDOWN_GRACE.as_secs()
        );
    }
    Ok(())
}

/// The answer to a connection over the limit: 503 problem JSON, then close.
async fn refuse_busy(mut tcp: tokio::net::TcpStream, limit: usize) {
    let body = serde_json::to_string(&Problem::unavailable(format!(
        "the gateway is serving its limit of {limit} connections: try again shortly"
    )))
    .unwrap_or_default();
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/problem+json\r\n\
         Retry-After: 1\r\nConnection: close\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), tcp.write_all(answer.as_bytes())).await;
    let _ = tcp.shutdown().await;
}

/// Middleware: read every request body whole, in time and within the size
/// limit, before the handler runs. The e-stop reads its own.
pub async fn buffer_bodies(
    State(limits): State<ServerLimits>,
    req: Request,
    next: Next,
) -> Response {
    if req.uri().path() == "/api/fleet/estop" {
        return next.run(req).await;
    }
    let (parts, body) = req.into_parts();
    let read = tokio::time::timeout(
        limits.body_read_timeout,
        axum::body::to_bytes(body, limits.max_body_bytes),
    )
    .await;
    let bytes = match read {
        Ok(Ok(b)) => b,
        Ok(Err(_)) => {
            return closing(Problem::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!(
                    "the request body is larger than {} bytes (or could not be read): \
                     every request of this API is a small JSON document",
                    limits.max_body_bytes
                ),
            ))
        }
        Err(_) => {
            return closing(Problem::new(
                StatusCode::REQUEST_TIMEOUT,
                format!(
                    "the request body did not arrive within {} s",
                    limits.body_read_timeout.as_secs()
                ),
            ))
        }
    };
    next.run(Request::from_parts(parts, Body::from(bytes)))
        .await
}

/// A refusal after which the connection cannot be reused (its body was not read
/// to the end): say so, so a kept-alive client does not send into a closed socket.
fn closing(p: Problem) -> Response {
    let mut r = p.into_response();
    r.headers_mut()
        .insert(header::CONNECTION, HeaderValue::from_static("close"));
    r
}
