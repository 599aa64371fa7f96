//! `GET /api/stream`: a WebSocket that pushes every twin, link, telemetry,
//! observed and mission event as text frames `{"type": ..., "fish": N, "data": {...}}`
//! (data is the Zenoh payload as published). It opens with
//! `{"type": "hello", "fish": [FishSummary...]}` and the latest twin of every fish,
//! so a dashboard draws at once. A client too slow for the event rate skips events
//! (and is told `{"type": "lagged", "missed": n}`) rather than slowing anyone else.
//! On shutdown the server sends a Close frame (1001, going away) and ends.

use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::Response;
use tokio::sync::broadcast::error::RecvError;

use crate::auth::Reader;
use crate::AppState;

/// How long shutdown waits for a client to answer our Close frame.
const CLOSE_WAIT: std::time::Duration = std::time::Duration::from_secs(1);

pub async fn stream(_: Reader, State(state): State<AppState>, ws: WebSocketUpgrade) -> Response {
    // Answer the browser's subprotocol list (see auth::WS_BEARER_PREFIX) with "shoal".
    ws.protocols(["shoal"])
        .on_upgrade(move |socket| serve(socket, state))
}

async fn serve(mut socket: WebSocket, state: AppState) {
    let fleet = &state.inner.fleet;
    // Subscribe before the snapshot so nothing falls between them.
    let mut events = fleet.subscribe();
    let hello = serde_json::json!({ "type": "hello", "fish": fleet.summaries() }).to_string();
    if socket.send(Message::Text(hello.into())).await.is_err() {
        return;
    }
    for id in fleet.ids() {
        if let Some(Some(twin)) = fleet.twin_json(id) {
            let ev = format!(
                r#"{{"type":"twin","fish":{id},"data":{}}}"#,
                String::from_utf8_lossy(&twin)
            );
            if socket.send(Message::Text(ev.into())).await.is_err() {
                return;
            }
        }
    }
    let shutdown = state.inner.shutdown.clone();
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => {
                let _ = socket
                    .send(Message::Close(Some(CloseFrame {
                        code: 1001,
                        reason: Utf8Bytes::from_static("the gateway is shutting down"),
                    })))
                    .await;
                // The closing handshake: wait (briefly) for the client's Close, so
                // the socket is not dropped under unread data (the kernel would
                // answer with a reset that can destroy our Close in flight).
                let _ = tokio::time::timeout(CLOSE_WAIT, async {
                    while let Some(Ok(m)) = socket.recv().await {
                        if matches!(m, Message::Close(_)) {
                            break;
                        }
                    }
                })
                .await;
                break;
            }
            ev = events.recv() => match ev {
                Ok(text) => {
                    if socket.send(Message::Text(text)).await.is_err() {
                        break;
                    }
                }
                Err(RecvError::Lagged(n)) => {
                    let msg = format!(r#"{{"type":"lagged","missed":{n}}}"#);
                    if socket.send(Message::Text(msg.into())).await.is_err() {
                        break;
                    }
                }
                Err(RecvError::Closed) => break,
            },
            msg = socket.recv() => match msg {
                // Pings are answered by axum; anything else a client sends is ignored.
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {}
            },
        }
    }
}
