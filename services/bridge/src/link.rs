//! One fish's radio link in service: opens its serial port (reopening it when
//! it vanishes) and carries out what the link's core ([`crate::link_core`])
//! says: bytes to the port, news to the sink, outcomes to whoever asked.
//!
//! The shell knows neither Zenoh nor tokio-serial: it opens its port through a
//! [`PortOpener`] and says what happened through a [`LinkSink`]. In service
//! those are the serial port and the fish's Zenoh publishers; in the unit tests
//! (`link/tests.rs`) an in-memory pipe to a scripted fish and a channel, so the
//! ack, retry, heartbeat, supersede and link-loss logic runs in virtual time.
//! The shell owns the clock: tokio's (so paused-time tests pause it) and the
//! wall clock for stamps.

use std::collections::HashMap;
use std::time::{SystemTime, UNIX_EPOCH};

use shoal_proto::messages::CmdOutcome;
use shoal_proto::Gait;
use tokio::io::{AsyncReadExt, AsyncWriteExt, WriteHalf};
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

use crate::config::{FishLinkConfig, LinkTiming};
use crate::link_core::{LinkCore, LinkOutput, Now, ReplyTo};
use crate::port::PortOpener;
use crate::sink::LinkSink;

/// A command for this fish, from Zenoh (a put, or a query waiting for the outcome).
pub(crate) struct CmdRequest {
    pub gait: Gait,
    pub reply: Option<oneshot::Sender<CmdOutcome>>,
}

pub(crate) struct Link<O: PortOpener, S: LinkSink> {
    core: LinkCore,
    timing: LinkTiming,
    port_path: String,
    baud: u32,
    ports: O,
    sink: S,
    /// Those waiting for a command's outcome, by the number the core hands back.
    replies: HashMap<ReplyTo, oneshot::Sender<CmdOutcome>>,
    next_reply: ReplyTo,
}

/// The shell's clock: tokio's monotonic instant (paused in tests) and the
/// wall clock for stamps.
fn now() -> Now {
    Now {
        mono: Instant::now().into_std(),
        wall_s: shoal_proto::now_s(),
    }
}

async fn sleep_until_opt(at: Option<std::time::Instant>) {
    match at {
        Some(t) => tokio::time::sleep_until(Instant::from_std(t)).await,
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
        // The ground's epoch is the UNIX time: a restarted bridge numbers its frames
        // above any frame a previous run sent (docs/protocol.md, replay protection).
        let epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs() as u32)
            .unwrap_or(1);
        Link {
            port_path: cfg.port.clone(),
            baud: cfg.baud,
            core: LinkCore::new(cfg, timing, epoch, now()),
            timing,
            ports,
            sink,
            replies: HashMap::new(),
            next_reply: 0,
        }
    }

    /// Serve the link until shutdown: open, run, and reopen the port.
    pub(crate) async fn run(
        mut self,
        mut cmds: mpsc::Receiver<CmdRequest>,
        shutdown: CancellationToken,
    ) {
        let id = self.core.status().fish;
        let mut backoff = self.timing.reopen_min;
        let mut failures: u64 = 0;
        loop {
            let opened = self.ports.open(&self.port_path, self.baud);
            match opened {
                Ok(port) => {
                    if failures > 0 {
                        tracing::info!(fish = %id, port = %self.port_path, "port is back after {failures} failed opens");
                    }
                    failures = 0;
                    backoff = self.timing.reopen_min;
                    match self.serve_port(port, &mut cmds, &shutdown).await {
                        PortEnd::Shutdown => break,
                        PortEnd::Lost(why) => {
                            tracing::warn!(fish = %id, port = %self.port_path, "port lost: {why}");
                            self.core.port_lost(&why, now());
                            self.carry_out_without_port().await;
                        }
                    }
                }
                Err(e) => {
                    failures += 1;
                    // One line per failure, thinning out while the port stays away.
                    if failures <= 3 || failures % 50 == 0 {
                        tracing::warn!(fish = %id, port = %self.port_path, attempt = failures, "cannot open port: {e}");
                    }
                    self.core.port_failed(&e, now());
                    self.carry_out_without_port().await;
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
                    Some(req) = cmds.recv() => {
                        self.command(req);
                        self.carry_out_without_port().await;
                    }
                }
            }
        }
        self.shutdown().await;
    }

    async fn shutdown(&mut self) {
        self.core.shutdown(now());
        self.carry_out_without_port().await;
    }

    /// Hand a command to the core, keeping its reply channel.
    fn command(&mut self, req: CmdRequest) {
        let reply = req.reply.map(|tx| {
            let n = self.next_reply;
            self.next_reply = self.next_reply.wrapping_add(1);
            self.replies.insert(n, tx);
            n
        });
        self.core.command(req.gait, reply, now());
    }

    async fn serve_port(
        &mut self,
        port: O::Port,
        cmds: &mut mpsc::Receiver<CmdRequest>,
        shutdown: &CancellationToken,
    ) -> PortEnd {
        let (mut rd, mut wr) = tokio::io::split(port);
        let mut buf = [0u8; 256];
        self.core.port_opened(now());
        loop {
            if let Err(e) = self.carry_out(&mut wr).await {
                return PortEnd::Lost(e.to_string());
            }
            let deadline = self.core.next_deadline();
            tokio::select! {
                _ = shutdown.cancelled() => return PortEnd::Shutdown,
                r = rd.read(&mut buf) => match r {
                    Ok(0) => return PortEnd::Lost("end of file".into()),
                    Ok(n) => self.core.on_bytes(&buf[..n], now()),
                    Err(e) => return PortEnd::Lost(e.to_string()),
                },
                Some(req) = cmds.recv() => self.command(req),
                _ = sleep_until_opt(deadline) => self.core.on_timer(now()),
            }
        }
    }

    /// Carry out the core's outputs in order; a write that fails ends the
    /// port (the rest is still said: the news is true either way).
    async fn carry_out(&mut self, wr: &mut WriteHalf<O::Port>) -> std::io::Result<()> {
        let mut result = Ok(());
        for out in self.core.take_outputs() {
            match out {
                LinkOutput::Write(bytes) => {
                    if result.is_ok() {
                        result = wr.write_all(&bytes).await;
                    }
                }
                other => self.say(other).await,
            }
        }
        result
    }

    /// Outputs while no port is open: there is nothing to write to.
    async fn carry_out_without_port(&mut self) {
        for out in self.core.take_outputs() {
            if !matches!(out, LinkOutput::Write(_)) {
                self.say(out).await;
            }
        }
    }

    async fn say(&mut self, out: LinkOutput) {
        match out {
            LinkOutput::Event(e) => self.sink.emit(e).await,
            LinkOutput::Reply(r, outcome) => {
                if let Some(tx) = self.replies.remove(&r) {
                    let _ = tx.send(outcome);
                }
            }
            LinkOutput::Write(_) => {}
        }
    }
}

#[cfg(test)]
mod tests;
