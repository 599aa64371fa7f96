//! Where a link's news goes: Zenoh in service, a channel in the link's unit
//! tests. The link decides what to say; the sink only says it.

use shoal_proto::messages::{CmdOutcome, LinkStatus, ServoBatch, Telemetry};
use shoal_proto::{FishId, Keys, Topic};
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::Session;

/// One thing a link tells the rest of shoal.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    /// Every servo angle the fish reported (`servo`).
    Servo(ServoBatch),
    Telemetry(Telemetry),
    /// On every change and periodically (`link`).
    Status(LinkStatus),
    /// Every command's outcome, for the log (`cmd/outcome`).
    Outcome(CmdOutcome),
    /// A frame as received / as sent, without its delimiter (`radio/rx`, `radio/tx`).
    RadioRx(Vec<u8>),
    RadioTx(Vec<u8>),
    /// The fish is heard (`alive` held) or no longer.
    Alive(bool),
}

pub(crate) trait LinkSink: Send + 'static {
    fn emit(&mut self, event: LinkEvent) -> impl std::future::Future<Output = ()> + Send;
}

/// Zenoh publishers and the liveliness token of one fish.
pub(crate) struct ZenohSink {
    fish: FishId,
    session: Session,
    alive_key: String,
    servo: Publisher<'static>,
    telemetry: Publisher<'static>,
    link: Publisher<'static>,
    radio_rx: Publisher<'static>,
    radio_tx: Publisher<'static>,
    cmd_outcome: Publisher<'static>,
    alive: Option<LivelinessToken>,
}

impl ZenohSink {
    /// Declares the fish's publishers: a declaration that fails fails the bridge.
    pub(crate) async fn new(
        fish: FishId,
        session: Session,
        keys: &Keys,
    ) -> Result<ZenohSink, zenoh::Error> {
        let declare = |key: String, encoding: Encoding| {
            let session = session.clone();
            async move { session.declare_publisher(key).encoding(encoding).await }
        };
        let json = |t: Topic| declare(keys.fish(fish, t), Encoding::APPLICATION_JSON);
        let bin = |t: Topic| declare(keys.fish(fish, t), Encoding::APPLICATION_OCTET_STREAM);
        Ok(ZenohSink {
            servo: json(Topic::Servo).await?,
            telemetry: json(Topic::Telemetry).await?,
            link: json(Topic::Link).await?,
            radio_rx: bin(Topic::RadioRx).await?,
            radio_tx: bin(Topic::RadioTx).await?,
            cmd_outcome: declare(keys.cmd_outcome(fish), Encoding::APPLICATION_JSON).await?,
            alive_key: keys.fish(fish, Topic::Alive),
            alive: None,
            fish,
            session,
        })
    }

    async fn put_json<T: serde::Serialize>(&self, publisher: &Publisher<'static>, value: &T) {
        match serde_json::to_vec(value) {
            Ok(json) => {
                if let Err(e) = publisher.put(json).await {
                    tracing::warn!(fish = %self.fish, "cannot publish on {}: {e}", publisher.key_expr());
                }
            }
            Err(e) => {
                tracing::error!(fish = %self.fish, "cannot encode for {}: {e}", publisher.key_expr())
            }
        }
    }
}

impl LinkSink for ZenohSink {
    async fn emit(&mut self, event: LinkEvent) {
        match event {
            LinkEvent::Servo(b) => self.put_json(&self.servo, &b).await,
            LinkEvent::Telemetry(t) => self.put_json(&self.telemetry, &t).await,
            LinkEvent::Status(s) => self.put_json(&self.link, &s).await,
            LinkEvent::Outcome(o) => self.put_json(&self.cmd_outcome, &o).await,
            // Forensics only: a frame not published is not worth a warning.
            LinkEvent::RadioRx(raw) => {
                let _ = self.radio_rx.put(raw).await;
            }
            LinkEvent::RadioTx(raw) => {
                let _ = self.radio_tx.put(raw).await;
            }
            LinkEvent::Alive(true) if self.alive.is_none() => {
                match self
                    .session
                    .liveliness()
                    .declare_token(self.alive_key.clone())
                    .await
                {
                    Ok(token) => self.alive = Some(token),
                    Err(e) => tracing::warn!(fish = %self.fish, "cannot declare liveliness: {e}"),
                }
            }
            LinkEvent::Alive(true) => {}
            LinkEvent::Alive(false) => {
                if let Some(token) = self.alive.take() {
                    let _ = token.undeclare().await;
                }
            }
        }
    }
}
