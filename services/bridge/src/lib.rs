//! shoal-bridge: each fish's radio serial port <-> Zenoh.
//!
//! For every fish the bridge opens its serial port with tokio-serial (a real
//! radio on `/dev/ttyUSB0` or a simulated fish's PTY: the bridge cannot tell), and
//! - publishes what the fish says: `servo` (every commanded servo angle, for the
//!   twin), `telemetry`, `link` (state and counters), `radio/rx` and `radio/tx` (raw
//!   frames) and holds the liveliness token `alive` while it hears the fish;
//! - takes gait commands from `cmd` (a put: fire and forget; a query with the
//!   command as payload: answered with the outcome once acked or failed) and sends
//!   them with ack and retry; sends heartbeats; stops every fish on `fleet/estop`;
//! - reopens a port that vanishes, with backoff, reporting the link "lost".
//!
//! Keys never leave the bridge: not on Zenoh, not in logs, not in errors.
//!
//! # Layout
//! - [`config`]: fish, ports, keys (fleet file or key file), timing.
//! - [`link_core`]: one fish's link as a pure state machine (ack, retry,
//!   heartbeat, link loss, tick unwrapping): bytes, commands and the time in,
//!   bytes to write and news out. The virtual fleet runs it too.
//! - `link`: its shell, one task per fish: it opens its port through `port`
//!   (tokio-serial), owns the clock, and speaks through `sink` (Zenoh).
//! - [`run`]: the service: one link task per fish, Zenoh subscribers and queryables.
//!
//! # Known limitations
//! - One fish per serial port: the frame carries a fish id, but a shared radio
//!   channel (several fish on one APC220 frequency) would need a half-duplex
//!   transmit scheduler, which is not built.

pub mod config;
mod link;
pub mod link_core;
mod port;
pub mod port_lock;
mod sink;

use std::collections::BTreeMap;

use shoal_proto::messages::parse_cmd;
use shoal_proto::{FishId, Gait, Topic};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::Sample;
use zenoh::Session;

pub use config::{
    load_fleet_file, single_fish, BridgeConfig, ConfigError, FishLinkConfig, LinkTiming,
};
use link::{CmdRequest, Link};
use port::SerialOpener;
use sink::ZenohSink;

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("the bridge has no fish to serve")]
    NoFish,
    #[error("fish {0} is listed twice")]
    Duplicate(FishId),
    #[error("zenoh: {0}")]
    Zenoh(#[from] zenoh::Error),
}

/// Run the bridge until `shutdown` is cancelled.
pub async fn run(
    config: BridgeConfig,
    session: Session,
    shutdown: CancellationToken,
) -> Result<(), BridgeError> {
    if config.fish.is_empty() {
        return Err(BridgeError::NoFish);
    }
    let mut senders: BTreeMap<FishId, mpsc::Sender<CmdRequest>> = BTreeMap::new();
    let mut tasks = JoinSet::new();
    for fish in &config.fish {
        if senders.contains_key(&fish.id) {
            return Err(BridgeError::Duplicate(fish.id));
        }
        let (tx, rx) = mpsc::channel(16);
        senders.insert(fish.id, tx.clone());
        let sink = ZenohSink::new(fish.id, session.clone(), &config.keys).await?;
        let link = Link::new(fish.clone(), config.timing, SerialOpener, sink);
        // Declared here, not in the task: a declaration that fails fails the
        // bridge, rather than leave a fish that looks served and hears nothing.
        let key = config.keys.fish(fish.id, Topic::Cmd);
        let cmd = Cmd {
            sub: session.declare_subscriber(&key).await?,
            queryable: session.declare_queryable(&key).await?,
            key,
        };
        tasks.spawn(link.run(rx, shutdown.clone()));
        tasks.spawn(serve_commands(
            fish.id,
            tx,
            cmd,
            config.clone(),
            shutdown.clone(),
        ));
        tracing::info!(fish = %fish.id, port = %fish.port, baud = fish.baud, "serving");
    }
    // The e-stop above all: a bridge that cannot hear it does not run.
    let estop = session.declare_subscriber(config.keys.estop()).await?;
    tasks.spawn(serve_estop(senders, estop, shutdown.clone()));
    while let Some(r) = tasks.join_next().await {
        if let Err(e) = r {
            tracing::error!("a bridge task failed: {e}");
        }
    }
    Ok(())
}

/// One fish's `cmd` key: its subscriber (puts) and queryable (gets).
struct Cmd {
    key: String,
    sub: Subscriber<FifoChannelHandler<Sample>>,
    queryable: Queryable<FifoChannelHandler<Query>>,
}

/// `cmd` puts and queries for one fish.
async fn serve_commands(
    id: FishId,
    tx: mpsc::Sender<CmdRequest>,
    cmd: Cmd,
    config: BridgeConfig,
    shutdown: CancellationToken,
) {
    let Cmd {
        key,
        sub,
        queryable,
    } = cmd;
    let max_servo_deg = shoal_twin::gait::max_servo_deg(&config.body);
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            sample = sub.recv_async() => {
                let Ok(sample) = sample else { break };
                match parse_cmd(&sample.payload().to_bytes(), max_servo_deg) {
                    Ok(gait) => {
                        if tx.send(CmdRequest { gait, reply: None }).await.is_err() {
                            break;
                        }
                    }
                    Err(e) => tracing::warn!(fish = %id, "refused a cmd on {key}: {e}"),
                }
            }
            query = queryable.recv_async() => {
                let Ok(query) = query else { break };
                let payload = query.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                match parse_cmd(&payload, max_servo_deg) {
                    Ok(gait) => {
                        let (reply_tx, reply_rx) = oneshot::channel();
                        if tx.send(CmdRequest { gait, reply: Some(reply_tx) }).await.is_err() {
                            break;
                        }
                        // Answer when the fish has, without holding up the next command.
                        tokio::spawn(async move {
                            let answer = match reply_rx.await {
                                Ok(outcome) => serde_json::to_vec(&outcome).unwrap_or_default(),
                                Err(_) => br#"{"error":"the link task stopped"}"#.to_vec(),
                            };
                            let ke = query.key_expr().clone();
                            let _ = query.reply(ke, answer).encoding(Encoding::APPLICATION_JSON).await;
                        });
                    }
                    Err(e) => {
                        let body = serde_json::json!({ "error": e }).to_string();
                        let _ = query.reply_err(body).encoding(Encoding::APPLICATION_JSON).await;
                    }
                }
            }
        }
    }
}

/// `fleet/estop`: stop every fish this bridge serves, whatever the payload.
async fn serve_estop(
    links: BTreeMap<FishId, mpsc::Sender<CmdRequest>>,
    sub: Subscriber<FifoChannelHandler<Sample>>,
    shutdown: CancellationToken,
) {
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            sample = sub.recv_async() => {
                let Ok(sample) = sample else { break };
                let who = String::from_utf8_lossy(&sample.payload().to_bytes()).chars().take(200).collect::<String>();
                tracing::warn!("E-STOP received ({who}): stopping {} fish", links.len());
                for tx in links.values() {
                    // try_send: an e-stop must not wait behind a full queue; the
                    // queue holds at most a few commands and the newest wins anyway.
                    if tx.try_send(CmdRequest { gait: Gait::Stop, reply: None }).is_err() {
                        let _ = tx.send(CmdRequest { gait: Gait::Stop, reply: None }).await;
                    }
                }
            }
        }
    }
}
