//! One fish's radio link as a state machine: no I/O, no clock, no tokio.
//!
//! It is fed bytes from the port, commands and the time, and says what to do
//! as [`LinkOutput`]s (write these bytes, tell shoal this, answer that
//! command), in order. The bridge's shell ([`crate::link`]) carries them out
//! on a serial port and Zenoh; the virtual fleet (`shoal-scenario`) carries
//! them out on a simulated radio channel in virtual time. The same rules
//! (acks, retries, supersede, heartbeats, link loss, tick unwrapping) run in
//! both, which is the point: the code under test is the code that drives
//! real fish.
//!
//! Time comes in as [`Now`]: a monotonic instant (for the timers) and the
//! fleet's wall-clock seconds (for the stamps other services and people
//! read). The core never reads a clock.

use std::time::Instant;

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
use tokio_util::codec::Decoder;

pub use shoal_proto::clock::Now;

use crate::config::{FishLinkConfig, LinkTiming};
pub use crate::sink::LinkEvent;

/// Who waits for a command's outcome: a number the shell chose, handed back
/// with the outcome ([`LinkOutput::Reply`]).
pub type ReplyTo = u64;

/// What the link asks its shell to do, in this order.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkOutput {
    /// Write these bytes (one sealed frame, delimiter included) to the port.
    /// If the write fails, tell [`LinkCore::port_lost`].
    Write(Vec<u8>),
    /// Tell the rest of shoal (Zenoh in service).
    Event(LinkEvent),
    /// The outcome of the command sent with this [`ReplyTo`].
    Reply(ReplyTo, CmdOutcome),
}

/// The command on the air, waiting for its ack.
struct Pending {
    cmd_id: u8,
    gait: Gait,
    message: Message,
    attempts: u32,
    next_retry: Instant,
    deadline: Instant,
    reply: Option<ReplyTo>,
}

/// The timers that run while the port is open.
struct Open {
    next_heartbeat: Instant,
    next_status: Instant,
}

pub struct LinkCore {
    cfg: FishLinkConfig,
    timing: LinkTiming,
    opener: FrameOpener,
    sealer: FrameSealer,
    rx: BytesMut,
    status: LinkStatus,
    pending: Option<Pending>,
    next_cmd_id: u8,
    last_heard: Option<Instant>,
    last_tx: Instant,
    /// The fish's servo ticks on one forward timeline.
    ticks: TickTimeline,
    /// The epoch of the fish's last frame.
    fish_epoch: Option<u64>,
    /// Last raw (mod 256) fish counters and their running totals.
    fish_counters_raw: Option<[u8; 3]>,
    fish_counters: [u64; 3],
    acked_gait: Option<Gait>,
    /// Some while the port is open.
    open: Option<Open>,
    out: Vec<LinkOutput>,
}

impl LinkCore {
    /// A link whose ground frames are numbered from `epoch` (the bridge's
    /// start in UNIX seconds: a restarted bridge numbers its frames above any
    /// frame a previous run sent; docs/protocol.md, replay protection).
    pub fn new(cfg: FishLinkConfig, timing: LinkTiming, epoch: u32, now: Now) -> Self {
        let id = cfg.id;
        let status = LinkStatus {
            fish: id,
            state: LinkState::Lost,
            reason: Some("not opened yet".into()),
            port: cfg.port.clone(),
            counters: LinkCounters::default(),
            last_heard_s: None,
            last_hello_s: None,
            t_s: now.wall_s,
        };
        LinkCore {
            opener: FrameOpener::new(cfg.key.clone(), id, Direction::ToGround),
            sealer: FrameSealer::new(cfg.key.clone(), id, Direction::ToFish, epoch),
            rx: BytesMut::with_capacity(256),
            cfg,
            timing,
            status,
            pending: None,
            next_cmd_id: 1,
            last_heard: None,
            last_tx: now.mono,
            ticks: TickTimeline::default(),
            fish_epoch: None,
            fish_counters_raw: None,
            fish_counters: [0; 3],
            acked_gait: None,
            open: None,
            out: Vec::new(),
        }
    }

    /// What to do, in order, since the last call.
    pub fn take_outputs(&mut self) -> Vec<LinkOutput> {
        std::mem::take(&mut self.out)
    }

    pub fn status(&self) -> &LinkStatus {
        &self.status
    }

    pub fn timing(&self) -> &LinkTiming {
        &self.timing
    }

    pub fn is_open(&self) -> bool {
        self.open.is_some()
    }

    /// The port is open: say hello at once (the fish learns the ground is
    /// there before the first tick) and start the heartbeat and status timers.
    pub fn port_opened(&mut self, now: Now) {
        self.status.counters.port_opens += 1;
        if self.status.state != LinkState::Up {
            self.status.reason = Some("port open; nothing heard from the fish yet".into());
        }
        self.rx.clear();
        self.open = Some(Open {
            next_heartbeat: now.mono + self.timing.heartbeat,
            next_status: now.mono,
        });
        self.send(Message::Heartbeat, now);
        self.on_timer(now);
    }

    /// The port could not be opened (the shell retries with backoff).
    pub fn port_failed(&mut self, why: &str, now: Now) {
        if self.status.state == LinkState::Up
            || matches!(
                self.status.reason.as_deref(),
                Some("not opened yet" | "port open; nothing heard from the fish yet")
            )
        {
            self.set_lost(format!("cannot open port: {why}"), now);
        }
    }

    /// The open port went away (end of file, a read or write error).
    pub fn port_lost(&mut self, why: &str, now: Now) {
        if self.open.take().is_none() {
            return;
        }
        self.fail_pending("the serial port went away", now);
        self.set_lost(format!("port lost: {why}"), now);
    }

    /// The bridge stops: the waiting command fails and the link is dropped.
    pub fn shutdown(&mut self, now: Now) {
        self.open = None;
        self.fail_pending("the bridge is shutting down", now);
        self.set_lost("bridge stopped".into(), now);
    }

    /// A command for this fish: sent now (superseding the one waiting for
    /// its ack), or refused when the port is not open.
    pub fn command(&mut self, gait: Gait, reply: Option<ReplyTo>, now: Now) {
        if self.open.is_none() {
            self.refuse(gait, reply, "the serial port is not open");
            return;
        }
        if let Some(old) = self.pending.take() {
            // Gait commands set state: the newest one wins.
            self.finish(
                old,
                CmdState::Superseded,
                None,
                Some("a newer command replaced it".into()),
            );
        }
        let cmd_id = self.next_cmd_id;
        self.next_cmd_id = self.next_cmd_id.wrapping_add(1);
        let message = Message::command(cmd_id, &gait);
        // The gait as the fish will run it: rounded to the radio's units.
        let gait = message.commanded_gait().unwrap_or(gait);
        self.pending = Some(Pending {
            cmd_id,
            gait,
            message: message.clone(),
            attempts: 1,
            next_retry: now.mono + self.timing.retry,
            deadline: now.mono + self.timing.cmd_timeout,
            reply,
        });
        self.status.counters.cmds_sent += 1;
        self.send(message, now);
    }

    /// Bytes read from the port.
    pub fn on_bytes(&mut self, bytes: &[u8], now: Now) {
        self.status.counters.bytes_rx += bytes.len() as u64;
        self.rx.extend_from_slice(bytes);
        // The opener reports bad frames as items; it never fails.
        while let Ok(Some(inbound)) = self.opener.decode(&mut self.rx) {
            self.on_inbound(inbound, now);
        }
    }

    /// When [`LinkCore::on_timer`] next has something to do (None: nothing
    /// until an input comes).
    pub fn next_deadline(&self) -> Option<Instant> {
        let open = self.open.as_ref()?;
        let retry_at = self.pending.as_ref().map(|p| p.next_retry.min(p.deadline));
        let silent_at = self
            .last_heard
            .filter(|_| self.status.state == LinkState::Up)
            .map(|t| t + self.timing.link_timeout);
        [
            retry_at,
            silent_at,
            Some(open.next_heartbeat),
            Some(open.next_status),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    /// Do what is due at `now`: retries and command deadlines, heartbeats,
    /// the link's silence, the periodic status.
    pub fn on_timer(&mut self, now: Now) {
        if self.open.is_none() {
            return;
        }
        if self
            .pending
            .as_ref()
            .is_some_and(|p| now.mono >= p.next_retry.min(p.deadline))
        {
            self.retry(now);
        }
        if let Some(open) = &mut self.open {
            if now.mono >= open.next_heartbeat {
                // Like a tokio interval that delays a late tick: the next is a
                // period after this one.
                open.next_heartbeat = now.mono + self.timing.heartbeat;
                if now.mono.saturating_duration_since(self.last_tx)
                    >= self.timing.heartbeat.mul_f32(0.9)
                {
                    self.send(Message::Heartbeat, now);
                }
            }
        }
        let silent_at = self
            .last_heard
            .filter(|_| self.status.state == LinkState::Up)
            .map(|t| t + self.timing.link_timeout);
        if silent_at.is_some_and(|t| now.mono >= t) {
            let secs = self.timing.link_timeout.as_secs_f64();
            self.set_lost(format!("no valid frame for {secs} s"), now);
        }
        if let Some(open) = &mut self.open {
            if now.mono >= open.next_status {
                open.next_status = now.mono + self.timing.status_period;
                self.publish_status(now);
            }
        }
    }

    fn send(&mut self, msg: Message, now: Now) {
        let bytes = match self.sealer.seal(msg) {
            Ok(b) => b,
            Err(e) => {
                // Only a message too long for a frame: a bug, not the fish's fault.
                tracing::error!(fish = %self.cfg.id, "cannot seal a frame: {e}");
                return;
            }
        };
        self.last_tx = now.mono;
        self.status.counters.frames_tx += 1;
        self.status.counters.bytes_tx += bytes.len() as u64;
        // Forensics: the frame as sent, without its delimiter.
        let raw = bytes[..bytes.len() - 1].to_vec();
        self.out.push(LinkOutput::Write(bytes));
        self.out.push(LinkOutput::Event(LinkEvent::RadioTx(raw)));
    }

    fn retry(&mut self, now: Now) {
        let Some(mut p) = self.pending.take() else {
            return;
        };
        if now.mono >= p.deadline {
            let secs = self.timing.cmd_timeout.as_secs_f64();
            let why = format!(
                "no ack from fish {} after {} attempts in {secs} s",
                self.cfg.id, p.attempts
            );
            tracing::warn!(fish = %self.cfg.id, cmd_id = p.cmd_id, "{why}");
            self.finish(p, CmdState::Failed, None, Some(why));
            return;
        }
        p.attempts += 1;
        p.next_retry = now.mono + self.timing.retry;
        self.status.counters.retries += 1;
        let msg = p.message.clone();
        self.pending = Some(p);
        self.send(msg, now);
    }

    fn finish(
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
        self.answer(outcome, p.reply);
    }

    /// On `cmd/outcome`, for the log (a query's reply reaches only its
    /// asker), and to whoever waits for it.
    fn answer(&mut self, outcome: CmdOutcome, reply: Option<ReplyTo>) {
        self.out
            .push(LinkOutput::Event(LinkEvent::Outcome(outcome.clone())));
        if let Some(r) = reply {
            self.out.push(LinkOutput::Reply(r, outcome));
        }
    }

    fn fail_pending(&mut self, why: &str, _now: Now) {
        if let Some(p) = self.pending.take() {
            self.finish(p, CmdState::Failed, None, Some(why.to_string()));
        }
    }

    fn refuse(&mut self, gait: Gait, reply: Option<ReplyTo>, why: &str) {
        self.status.counters.cmds_failed += 1;
        let message = Message::command(0, &gait);
        let outcome = CmdOutcome {
            fish: self.cfg.id,
            cmd_id: 0,
            state: CmdState::Failed,
            code: None,
            attempts: 0,
            gait: message.commanded_gait().unwrap_or(gait),
            error: Some(why.to_string()),
        };
        self.answer(outcome, reply);
    }

    fn on_inbound(&mut self, inbound: Inbound, now: Now) {
        self.out
            .push(LinkOutput::Event(LinkEvent::RadioRx(inbound.raw.to_vec())));
        match inbound.verdict {
            Ok(accepted) => self.on_frame(accepted, now),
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

    fn on_frame(&mut self, accepted: Accepted, now: Now) {
        // The fish's epoch (its boot counter, also bumped when its 16-bit
        // index wraps): a Hello in a new epoch is a reboot.
        let epoch = accepted.frame.seq >> 16;
        let new_epoch = self.fish_epoch.is_some_and(|e| e != epoch);
        self.fish_epoch = Some(epoch);
        self.status.counters.frames_rx += 1;
        self.status.counters.frames_lost += accepted.missed;
        self.last_heard = Some(now.mono);
        self.status.last_heard_s = Some(now.wall_s);
        if self.status.state != LinkState::Up {
            self.set_up(now);
        }
        match accepted.frame.message {
            Message::Telemetry(t) => self.on_telemetry(t, now),
            Message::Ack { cmd_id, code } => {
                if self.pending.as_ref().is_some_and(|p| p.cmd_id == cmd_id) {
                    if let Some(p) = self.pending.take() {
                        if code == AckCode::Ok {
                            self.acked_gait = Some(p.gait);
                            self.finish(p, CmdState::Acked, Some(code), None);
                        } else {
                            let why = format!("fish {} refused the command: {code:?}", self.cfg.id);
                            self.finish(p, CmdState::Refused, Some(code), Some(why));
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
                // The fish runs no gait now. After a reboot (a new epoch) its
                // tick count starts again from 0: the servo timeline goes on
                // where it was, so the twin (which takes ticks only forwards)
                // keeps following it. Back from its failsafe, the count went
                // on and so does the timeline.
                if new_epoch {
                    self.ticks.restart();
                }
                self.acked_gait = Some(Gait::Stop);
                self.status.counters.hellos += 1;
                self.status.last_hello_s = Some(now.wall_s);
                self.publish_status(now);
            }
            other => {
                tracing::debug!(fish = %self.cfg.id, "unexpected {} from the fish", other.name());
                self.status.counters.malformed += 1;
            }
        }
    }

    fn on_telemetry(&mut self, t: TelemetryReport, now: Now) {
        let period_s = 1.0 / f64::from(SERVO_RATE_HZ);
        let (first_tick, gap_ticks) = self.ticks.unwrap(t.tick, t.servo_decideg.len());
        let raw = [t.crc_errors, t.mac_rejects, t.replay_rejects];
        if let Some(prev) = self.fish_counters_raw {
            for (i, r) in raw.iter().enumerate() {
                self.fish_counters[i] += u64::from(r.wrapping_sub(prev[i]));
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
            self.out.push(LinkOutput::Event(LinkEvent::Servo(batch)));
        }
        if t.failsafe {
            self.acked_gait = Some(Gait::Stop);
        }
        let telemetry = Telemetry {
            fish: id,
            received_s: now.wall_s,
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
        self.out
            .push(LinkOutput::Event(LinkEvent::Telemetry(telemetry)));
    }

    fn set_up(&mut self, now: Now) {
        self.status.state = LinkState::Up;
        self.status.reason = None;
        tracing::info!(fish = %self.cfg.id, port = %self.cfg.port, "link up");
        // Other services watch `alive` for presence: held while the fish is heard.
        self.out.push(LinkOutput::Event(LinkEvent::Alive(true)));
        self.publish_status(now);
    }

    fn set_lost(&mut self, reason: String, now: Now) {
        let was_up = self.status.state == LinkState::Up;
        self.status.state = LinkState::Lost;
        if was_up {
            tracing::warn!(fish = %self.cfg.id, "link lost: {reason}");
        }
        self.status.reason = Some(reason);
        if was_up {
            self.out.push(LinkOutput::Event(LinkEvent::Alive(false)));
        }
        self.last_heard = None;
        self.publish_status(now);
    }

    fn publish_status(&mut self, now: Now) {
        self.status.t_s = now.wall_s;
        self.out
            .push(LinkOutput::Event(LinkEvent::Status(self.status.clone())));
    }
}

/// The full servo tick of a report whose low 16 bits are `tick16`, given the tick
/// expected next; and how many ticks were skipped (lost reports).
/// The fish's 16-bit servo tick unwrapped onto one timeline that only goes
/// forward, across the fish's reboots (after which it counts from 0 again).
#[derive(Debug, Default)]
struct TickTimeline {
    /// The fish's own count (unwrapped) expected next, since its last boot.
    expected: Option<u64>,
    /// Added to the fish's count to give the timeline's.
    offset: u64,
    /// The timeline's next tick.
    next: u64,
}

impl TickTimeline {
    /// The fish counts from 0 again (it said hello, or its count went back).
    fn restart(&mut self) {
        self.expected = None;
        self.offset = self.next;
    }

    /// A report of `len` samples whose first has the fish's tick `tick16`:
    /// its first tick on the timeline, and the ticks missed before it.
    fn unwrap(&mut self, tick16: u16, len: usize) -> (u64, u64) {
        let started = self.next > 0 || self.expected.is_some();
        let (fish_tick, gap) = match unwrap_tick(self.expected, tick16) {
            Some(t) => t,
            None => {
                // Behind what we expected: the fish restarted its count
                // without a Hello reaching us.
                self.restart();
                (u64::from(tick16), 0)
            }
        };
        // Just after a restart, the ticks since the boot were missed (the
        // very first report of all has nothing before it to miss).
        let gap = if self.expected.is_none() && started {
            fish_tick
        } else {
            gap
        };
        self.expected = Some(fish_tick + len as u64);
        let first = fish_tick + self.offset;
        self.next = first + len as u64;
        (first, gap)
    }
}

/// The fish's unwrapped tick of a report, and the ticks missed before it;
/// None when the report is behind what was expected.
fn unwrap_tick(expected: Option<u64>, tick16: u16) -> Option<(u64, u64)> {
    let Some(expected) = expected else {
        return Some((u64::from(tick16), 0));
    };
    // The forward distance mod 2^16: reports only move forward, and 65,536 ticks
    // (22 minutes) of silence would have reset the link long before.
    let ahead = u64::from(tick16.wrapping_sub(expected as u16));
    if ahead >= 1 << 15 {
        return None;
    }
    Some((expected + ahead, ahead))
}

#[cfg(test)]
mod tick_tests {
    use super::{unwrap_tick, TickTimeline};

    #[test]
    fn ticks_unwrap_across_the_16_bit_wrap() {
        assert_eq!(unwrap_tick(None, 7), Some((7, 0)));
        assert_eq!(unwrap_tick(Some(65_530), 65_530), Some((65_530, 0)));
        assert_eq!(unwrap_tick(Some(65_535), 4), Some((65_540, 5)));
        assert_eq!(
            unwrap_tick(Some(200_000), (200_000u64 as u16).wrapping_add(10)),
            Some((200_010, 10))
        );
        assert_eq!(unwrap_tick(Some(100), 90), None);
    }

    #[test]
    fn the_timeline_goes_on_across_a_reboot() {
        let mut t = TickTimeline::default();
        assert_eq!(
            t.unwrap(500, 10),
            (500, 0),
            "the first report: nothing missed"
        );
        assert_eq!(t.unwrap(510, 10), (510, 0));
        // A hello: the fish counts from 0, and 7 ticks since its boot passed.
        t.restart();
        assert_eq!(t.unwrap(7, 10), (527, 7));
        assert_eq!(t.unwrap(17, 10), (537, 0));
        // No hello heard, but the count went back: a restart all the same.
        assert_eq!(t.unwrap(3, 10), (550, 3));
        assert_eq!(t.unwrap(13, 10), (560, 0));
    }
}
