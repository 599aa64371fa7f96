//! One fish's radio link: opens its serial port (reopening it when it vanishes),
//! turns frames into events and commands into frames, with acks, retries and
//! heartbeats.
//!
//! The link knows neither Zenoh nor tokio-serial: it opens its port through a
//! [`PortOpener`] and says what happened through a [`LinkSink`]. In service
//! those are the serial port and the fish's Zenoh publishers; in the unit tests
//! (`link/tests.rs`) an in-memory pipe to a scripted fish and a channel, so the
//! ack, retry, heartbeat, supersede and link-loss logic runs in virtual time.

use std::time::{SystemTime, UNIX_EPOCH};

use bytes::BytesMut;
use shoal_proto::messages::{
    CmdOutcome, CmdState, LinkCounters, LinkState, LinkStatus, ServoBatch, Telemetry,
};
use shoal_proto::wire::{message::deg, Direction};
use shoal_proto::wire::{
    Accepted, AckCode, FrameOpener, FrameSealer, Inbound, Message, RejectKind, TelemetryReport,
};
use shoal_proto::Gait;
use shoal_twin::gait::SERVO_RATE_HZ;
use tokio::io::{AsyncReadExt, AsyncWriteExt, WriteHalf};
use tokio::sync::{mpsc, oneshot};
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::codec::Decoder;
use tokio_util::sync::CancellationToken;

use crate::config::{FishLinkConfig, LinkTiming};
use crate::port::PortOpener;
use crate::sink::{LinkEvent, LinkSink};

/// A command for this fish, from Zenoh (a put, or a query waiting for the outcome).
pub(crate) struct CmdRequest {
    pub gait: Gait,
    pub reply: Option<oneshot::Sender<CmdOutcome>>,
}

/// The command on the air, waiting for its ack.
struct Pending {
    cmd_id: u8,
    gait: Gait,
    message: Message,
    attempts: u32,
    next_retry: Instant,
    deadline: Instant,
    reply: Option<oneshot::Sender<CmdOutcome>>,
}

pub(crate) struct Link<O: PortOpener, S: LinkSink> {
    cfg: FishLinkConfig,
    timing: LinkTiming,
    ports: O,
    sink: S,
    opener: FrameOpener,
    sealer: FrameSealer,
    status: LinkStatus,
    pending: Option<Pending>,
    next_cmd_id: u8,
    last_heard: Option<Instant>,
    last_tx: Instant,
    /// Servo tick after the last sample reported, to unwrap the 16-bit tick.
    next_tick: Option<u64>,
    /// Last raw (mod 256) fish counters and their running totals.
    fish_counters_raw: Option<[u8; 3]>,
    fish_counters: [u64; 3],
    acked_gait: Option<Gait>,
}

use shoal_proto::now_s;

async fn sleep_until_opt(at: Option<Instant>) {
    match at {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

/// Why a port session ended.
enum PortEnd {
    Shutdown,
    Lost(String),
}

impl<O: PortOpener, S: LinkSink> Link<O, S> {
    pub(crate) fn new(cfg: FishLinkConfig, timing: LinkTiming, ports: O, sink: S) -> Self {
        let id = cfg.id;
        // The ground's epoch is the UNIX time: a restarted bridge numbers its frames
        // above any frame a previous run sent (docs/protocol.md, replay protection).
        let epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs() as u32)
            .unwrap_or(1);
        let status = LinkStatus {
            fish: id,
            state: LinkState::Lost,
            reason: Some("not opened yet".into()),
            port: cfg.port.clone(),
            counters: LinkCounters::default(),
            last_heard_s: None,
            t_s: now_s(),
        };
        Link {
            opener: FrameOpener::new(cfg.key.clone(), id, Direction::ToGround),
            sealer: FrameSealer::new(cfg.key.clone(), id, Direction::ToFish, epoch),
            cfg,
            timing,
            ports,
            sink,
            status,
            pending: None,
            next_cmd_id: 1,
            last_heard: None,
            last_tx: Instant::now(),
            next_tick: None,
            fish_counters_raw: None,
            fish_counters: [0; 3],
            acked_gait: None,
        }
    }

    /// Serve the link until shutdown: open, run, and reopen the port.
    pub(crate) async fn run(
        mut self,
        mut cmds: mpsc::Receiver<CmdRequest>,
        shutdown: CancellationToken,
    ) {
        let id = self.cfg.id;
        let mut backoff = self.timing.reopen_min;
        let mut failures: u64 = 0;
        loop {
            let opened = self.ports.open(&self.cfg.port, self.cfg.baud);
            match opened {
                Ok(port) => {
                    if failures > 0 {
                        tracing::info!(fish = %id, port = %self.cfg.port, "port is back after {failures} failed opens");
                    }
                    failures = 0;
                    backoff = self.timing.reopen_min;
                    self.status.counters.port_opens += 1;
                    if self.status.state != LinkState::Up {
                        self.status.reason =
                            Some("port open; nothing heard from the fish yet".into());
                    }
                    match self.serve_port(port, &mut cmds, &shutdown).await {
                        PortEnd::Shutdown => break,
                        PortEnd::Lost(why) => {
                            tracing::warn!(fish = %id, port = %self.cfg.port, "port lost: {why}");
                            self.fail_pending("the serial port went away").await;
                            self.set_lost(format!("port lost: {why}")).await;
                        }
                    }
                }
                Err(e) => {
                    failures += 1;
                    // One line per failure, thinning out while the port stays away.
                    if failures <= 3 || failures % 50 == 0 {
                        tracing::warn!(fish = %id, port = %self.cfg.port, attempt = failures, "cannot open port: {e}");
                    }
                    if self.status.state == LinkState::Up
                        || matches!(
                            self.status.reason.as_deref(),
                            Some("not opened yet" | "port open; nothing heard from the fish yet")
                        )
                    {
                        self.set_lost(format!("cannot open port: {e}")).await;
                    }
                }
            }
            // Wait before reopening, still answering commands (they fail: no port).
            let wake = Instant::now() + backoff;
            backoff = (backoff * 2).min(self.timing.reopen_max);
            loop {
                tokio::select! {
                    _ = shutdown.cancelled() => {
                        self.shutdown().await;
                        return;
                    }
                    _ = tokio::time::sleep_until(wake) => break,
                    Some(req) = cmds.recv() => self.refuse(req, "the serial port is not open").await,
                }
            }
        }
        self.shutdown().await;
    }

    async fn shutdown(&mut self) {
        self.fail_pending("the bridge is shutting down").await;
        self.set_lost("bridge stopped".into()).await;
    }

    async fn serve_port(
        &mut self,
        port: O::Port,
        cmds: &mut mpsc::Receiver<CmdRequest>,
        shutdown: &CancellationToken,
    ) -> PortEnd {
        let (mut rd, mut wr) = tokio::io::split(port);
        let mut rx = BytesMut::with_capacity(256);
        let mut buf = [0u8; 256];
        let mut heartbeat = tokio::time::interval(self.timing.heartbeat);
        heartbeat.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut status_tick = tokio::time::interval(self.timing.status_period);
        status_tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        // Say hello at once: the fish learns the ground is there before the first tick.
        if let Err(e) = self.send(&mut wr, Message::Heartbeat).await {
            return PortEnd::Lost(e.to_string());
        }
        loop {
            let retry_at = self.pending.as_ref().map(|p| p.next_retry.min(p.deadline));
            let silent_at = self.last_heard.map(|t| t + self.timing.link_timeout);
            tokio::select! {
                _ = shutdown.cancelled() => return PortEnd::Shutdown,
                r = rd.read(&mut buf) => match r {
                    Ok(0) => return PortEnd::Lost("end of file".into()),
                    Ok(n) => {
                        self.status.counters.bytes_rx += n as u64;
                        rx.extend_from_slice(&buf[..n]);
                        // The opener reports bad frames as items; it never fails.
                        while let Ok(Some(inbound)) = self.opener.decode(&mut rx) {
                            self.on_inbound(inbound).await;
                        }
                    }
                    Err(e) => return PortEnd::Lost(e.to_string()),
                },
                Some(req) = cmds.recv() => {
                    if let Err(e) = self.start_command(req, &mut wr).await {
                        return PortEnd::Lost(e.to_string());
                    }
                }
                _ = sleep_until_opt(retry_at) => {
                    if let Err(e) = self.retry(&mut wr).await {
                        return PortEnd::Lost(e.to_string());
                    }
                }
                _ = heartbeat.tick() => {
                    if self.last_tx.elapsed() >= self.timing.heartbeat.mul_f32(0.9) {
                        if let Err(e) = self.send(&mut wr, Message::Heartbeat).await {
                            return PortEnd::Lost(e.to_string());
                        }
                    }
                }
                _ = sleep_until_opt(silent_at.filter(|_| self.status.state == LinkState::Up)) => {
                    let secs = self.timing.link_timeout.as_secs_f64();
                    self.set_lost(format!("no valid frame for {secs} s")).await;
                }
                _ = status_tick.tick() => self.publish_status().await,
            }
        }
    }

    async fn send(&mut self, wr: &mut WriteHalf<O::Port>, msg: Message) -> std::io::Result<()> {
        let bytes = self
            .sealer
            .seal(msg)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()))?;
        wr.write_all(&bytes).await?;
        self.last_tx = Instant::now();
        self.status.counters.frames_tx += 1;
        self.status.counters.bytes_tx += bytes.len() as u64;
        // Forensics: the frame as sent, without its delimiter.
        self.sink
            .emit(LinkEvent::RadioTx(bytes[..bytes.len() - 1].to_vec()))
            .await;
        Ok(())
    }

    async fn start_command(
        &mut self,
        req: CmdRequest,
        wr: &mut WriteHalf<O::Port>,
    ) -> std::io::Result<()> {
        if let Some(old) = self.pending.take() {
            // Gait commands set state: the newest one wins.
            self.finish(
                old,
                CmdState::Superseded,
                None,
                Some("a newer command replaced it".into()),
            )
            .await;
        }
        let cmd_id = self.next_cmd_id;
        self.next_cmd_id = self.next_cmd_id.wrapping_add(1);
        let message = Message::command(cmd_id, &req.gait);
        // The gait as the fish will run it: rounded to the radio's units.
        let gait = message.commanded_gait().unwrap_or(req.gait);
        let now = Instant::now();
        self.pending = Some(Pending {
            cmd_id,
            gait,
            message: message.clone(),
            attempts: 1,
            next_retry: now + self.timing.retry,
            deadline: now + self.timing.cmd_timeout,
            reply: req.reply,
        });
        self.status.counters.cmds_sent += 1;
        self.send(wr, message).await
    }

    async fn retry(&mut self, wr: &mut WriteHalf<O::Port>) -> std::io::Result<()> {
        let Some(mut p) = self.pending.take() else {
            return Ok(());
        };
        let now = Instant::now();
        if now >= p.deadline {
            let secs = self.timing.cmd_timeout.as_secs_f64();
            let why = format!(
                "no ack from fish {} after {} attempts in {secs} s",
                self.cfg.id, p.attempts
            );
            tracing::warn!(fish = %self.cfg.id, cmd_id = p.cmd_id, "{why}");
            self.finish(p, CmdState::Failed, None, Some(why)).await;
            return Ok(());
        }
        p.attempts += 1;
        p.next_retry = now + self.timing.retry;
        self.status.counters.retries += 1;
        let msg = p.message.clone();
        self.pending = Some(p);
        self.send(wr, msg).await
    }

    async fn finish(
        &mut self,
        p: Pending,
        state: CmdState,
        code: Option<AckCode>,
        error: Option<String>,
    ) {
        match state {
            CmdState::Acked => self.status.counters.cmds_acked += 1,
            CmdState::Failed | CmdState::Refused => self.status.counters.cmds_failed += 1,
            CmdState::Superseded => {}
        }
        let outcome = CmdOutcome {
            fish: self.cfg.id,
            cmd_id: p.cmd_id,
            state,
            code,
            attempts: p.attempts,
            gait: p.gait,
            error,
        };
        self.publish_outcome(&outcome).await;
        if let Some(reply) = p.reply {
            let _ = reply.send(outcome);
        }
    }

    /// On `cmd/outcome`, for the log: a query's reply reaches only its asker.
    async fn publish_outcome(&mut self, outcome: &CmdOutcome) {
        self.sink.emit(LinkEvent::Outcome(outcome.clone())).await;
    }

    async fn fail_pending(&mut self, why: &str) {
        if let Some(p) = self.pending.take() {
            self.finish(p, CmdState::Failed, None, Some(why.to_string()))
                .await;
        }
    }

    async fn refuse(&mut self, req: CmdRequest, why: &str) {
        self.status.counters.cmds_failed += 1;
        let message = Message::command(0, &req.gait);
        let outcome = CmdOutcome {
            fish: self.cfg.id,
            cmd_id: 0,
            state: CmdState::Failed,
            code: None,
            attempts: 0,
            gait: message.commanded_gait().unwrap_or(req.gait),
            error: Some(why.to_string()),
        };
        self.publish_outcome(&outcome).await;
        if let Some(reply) = req.reply {
            let _ = reply.send(outcome);
        }
    }

    async fn on_inbound(&mut self, inbound: Inbound) {
        self.sink
            .emit(LinkEvent::RadioRx(inbound.raw.to_vec()))
            .await;
        match inbound.verdict {
            Ok(accepted) => self.on_frame(accepted).await,
            Err(e) => {
                tracing::debug!(fish = %self.cfg.id, "frame rejected: {e}");
                match e.kind() {
                    RejectKind::Framing => self.status.counters.framing_errors += 1,
                    RejectKind::Crc => self.status.counters.crc_errors += 1,
                    RejectKind::Mac => self.status.counters.mac_rejects += 1,
                    RejectKind::Replay => self.status.counters.replay_rejects += 1,
                    RejectKind::Malformed => self.status.counters.malformed += 1,
                }
            }
        }
    }

    async fn on_frame(&mut self, accepted: Accepted) {
        self.status.counters.frames_rx += 1;
        self.status.counters.frames_lost += accepted.missed;
        self.last_heard = Some(Instant::now());
        self.status.last_heard_s = Some(now_s());
        if self.status.state != LinkState::Up {
            self.set_up().await;
        }
        match accepted.frame.message {
            Message::Telemetry(t) => self.on_telemetry(t).await,
            Message::Ack { cmd_id, code } => {
                if self.pending.as_ref().is_some_and(|p| p.cmd_id == cmd_id) {
                    if let Some(p) = self.pending.take() {
                        if code == AckCode::Ok {
                            self.acked_gait = Some(p.gait);
                            self.finish(p, CmdState::Acked, Some(code), None).await;
                        } else {
                            let why = format!("fish {} refused the command: {code:?}", self.cfg.id);
                            self.finish(p, CmdState::Refused, Some(code), Some(why))
                                .await;
                        }
                    }
                }
                // An ack for an older command (a late duplicate) changes nothing.
            }
            Message::Hello(h) => {
                tracing::info!(
                    fish = %self.cfg.id,
                    firmware = h.firmware_version,
                    "fish says hello (boot or link restart): it runs no gait until commanded"
                );
                // The fish starts from rest with its own tick count.
                self.next_tick = None;
                self.acked_gait = Some(Gait::Stop);
            }
            other => {
                tracing::debug!(fish = %self.cfg.id, "unexpected {} from the fish", other.name());
                self.status.counters.malformed += 1;
            }
        }
    }

    async fn on_telemetry(&mut self, t: TelemetryReport) {
        let period_s = 1.0 / f64::from(SERVO_RATE_HZ);
        let (first_tick, gap_ticks) = unwrap_tick(self.next_tick, t.tick);
        self.next_tick = Some(first_tick + t.servo_decideg.len() as u64);
        let raw = [t.crc_errors, t.mac_rejects, t.replay_rejects];
        if let Some(prev) = self.fish_counters_raw {
            for i in 0..3 {
                self.fish_counters[i] += u64::from(raw[i].wrapping_sub(prev[i]));
            }
        }
        self.fish_counters_raw = Some(raw);
        let servo_deg: Vec<f64> = t.servo_decideg.iter().map(|&d| deg(d)).collect();
        let id = self.cfg.id;
        if !servo_deg.is_empty() {
            let batch = ServoBatch {
                fish: id,
                first_tick,
                period_s,
                servo_deg: servo_deg.clone(),
                gap_ticks,
            };
            self.sink.emit(LinkEvent::Servo(batch)).await;
        }
        if t.failsafe {
            self.acked_gait = Some(Gait::Stop);
        }
        let telemetry = Telemetry {
            fish: id,
            received_s: now_s(),
            tick: first_tick,
            gait: t.gait,
            acked_gait: self.acked_gait,
            failsafe: t.failsafe,
            battery_v: t.battery_v(),
            fish_crc_errors: self.fish_counters[0],
            fish_mac_rejects: self.fish_counters[1],
            fish_replay_rejects: self.fish_counters[2],
            servo_deg,
        };
        self.sink.emit(LinkEvent::Telemetry(telemetry)).await;
    }

    async fn set_up(&mut self) {
        self.status.state = LinkState::Up;
        self.status.reason = None;
        tracing::info!(fish = %self.cfg.id, port = %self.cfg.port, "link up");
        // Other services watch `alive` for presence: held while the fish is heard.
        self.sink.emit(LinkEvent::Alive(true)).await;
        self.publish_status().await;
    }

    async fn set_lost(&mut self, reason: String) {
        let was_up = self.status.state == LinkState::Up;
        self.status.state = LinkState::Lost;
        if was_up {
            tracing::warn!(fish = %self.cfg.id, "link lost: {reason}");
        }
        self.status.reason = Some(reason);
        if was_up {
            self.sink.emit(LinkEvent::Alive(false)).await;
        }
        self.last_heard = None;
        self.publish_status().await;
    }

    async fn publish_status(&mut self) {
        self.status.t_s = now_s();
        self.sink.emit(LinkEvent::Status(self.status.clone())).await;
    }
}

/// The full servo tick of a report whose low 16 bits are `tick16`, given the tick
/// expected next; and how many ticks were skipped (lost reports).
fn unwrap_tick(expected: Option<u64>, tick16: u16) -> (u64, u64) {
    let Some(expected) = expected else {
        return (u64::from(tick16), 0);
    };
    // The forward distance mod 2^16: reports only move forward, and 65,536 ticks
    // (22 minutes) of silence would have reset the link long before.
    let ahead = u64::from(tick16.wrapping_sub(expected as u16));
    if ahead >= 1 << 15 {
        // Behind what we expected: the fish restarted its count without a Hello
        // reaching us. Take the report at face value.
        return (u64::from(tick16), 0);
    }
    (expected + ahead, ahead)
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod tick_tests {
    use super::unwrap_tick;

    #[test]
    fn ticks_unwrap_across_the_16_bit_wrap() {
        assert_eq!(unwrap_tick(None, 7), (7, 0));
        assert_eq!(unwrap_tick(Some(65_530), 65_530), (65_530, 0));
        assert_eq!(unwrap_tick(Some(65_535), 4), (65_540, 5));
        assert_eq!(
            unwrap_tick(Some(200_000), (200_000u64 as u16).wrapping_add(10)),
            (200_010, 10)
        );
    }
}
