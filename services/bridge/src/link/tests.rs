//! The link's logic in virtual time (`tokio::time::pause`): the port is an
//! in-memory pipe to a fish scripted by each test, the sink a channel. What the
//! link does at 150 ms, 1 s or 5 s happens at exactly those virtual instants,
//! so the timing is asserted, not slept for. The PTY tests (tests/radio_link.rs
//! and the end-to-end suite) still run the same code against real ports.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use bytes::BytesMut;
use shoal_proto::messages::{CmdOutcome, CmdState, LinkState, LinkStatus};
use shoal_proto::wire::{
    AckCode, Direction, FrameOpener, FrameSealer, GaitKind, Message, TelemetryReport,
};
use shoal_proto::{FishId, FishKey, Gait};
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;
use tokio_util::codec::Decoder;
use tokio_util::sync::CancellationToken;

use super::{CmdRequest, Link};
use crate::config::{FishLinkConfig, LinkTiming};
use crate::port::PortOpener;
use crate::sink::{LinkEvent, LinkSink};

const KEY: [u8; 32] = [7; 32];

/// How long a test waits for what it expects, in virtual time: a link that
/// never does it fails the test in milliseconds of real time, not a CI hang.
const PATIENCE: Duration = Duration::from_secs(60);

fn fish_id() -> FishId {
    FishId::new(1).unwrap()
}

/// Ports the test hands out, one per open; none left: the port is not there.
#[derive(Clone, Default)]
struct Ports {
    ready: Arc<Mutex<VecDeque<DuplexStream>>>,
    plugged: Arc<Mutex<u32>>,
}

impl Ports {
    /// A new port for the link's next open, and the fish's end of it. Each
    /// plug is a fish that (re)booted: a new epoch, or the ground would take
    /// its frames for replays.
    fn plug(&self) -> Fish {
        let (link_end, fish_end) = tokio::io::duplex(4096);
        self.ready.lock().unwrap().push_back(link_end);
        let mut boots = self.plugged.lock().unwrap();
        *boots += 1;
        Fish::new(fish_end, *boots)
    }
}

impl PortOpener for Ports {
    type Port = DuplexStream;
    fn open(&mut self, path: &str, _baud: u32) -> Result<DuplexStream, String> {
        self.ready
            .lock()
            .unwrap()
            .pop_front()
            .ok_or_else(|| format!("{path}: no such port"))
    }
}

/// Every event, with the virtual instant it was emitted at.
struct Events(mpsc::UnboundedSender<(Instant, LinkEvent)>);

impl LinkSink for Events {
    async fn emit(&mut self, event: LinkEvent) {
        let _ = self.0.send((Instant::now(), event));
    }
}

/// The fish's end of the pipe: the frames the ground sent, and a sealer to answer.
struct Fish {
    port: DuplexStream,
    opener: FrameOpener,
    sealer: FrameSealer,
    rx: BytesMut,
    decoded: VecDeque<Message>,
    tick: u16,
}

impl Fish {
    fn new(port: DuplexStream, epoch: u32) -> Fish {
        let key = FishKey::from_bytes(KEY);
        Fish {
            port,
            opener: FrameOpener::new(key.clone(), fish_id(), Direction::ToFish),
            sealer: FrameSealer::new(key, fish_id(), Direction::ToGround, epoch),
            rx: BytesMut::new(),
            decoded: VecDeque::new(),
            tick: 0,
        }
    }

    /// The next frame the ground sent, as the fish's firmware opens it.
    async fn next(&mut self) -> Message {
        loop {
            if let Some(m) = self.decoded.pop_front() {
                return m;
            }
            let mut buf = [0u8; 512];
            let n = tokio::time::timeout(PATIENCE, self.port.read(&mut buf))
                .await
                .expect("the ground sent nothing for a minute")
                .expect("the link's end");
            assert!(n > 0, "the link closed its port");
            self.rx.extend_from_slice(&buf[..n]);
            while let Some(inbound) = self.opener.decode(&mut self.rx).unwrap() {
                let accepted = inbound.verdict.expect("a frame the fish accepts");
                self.decoded.push_back(accepted.frame.message);
            }
        }
    }

    /// The next command (heartbeats skipped), with when it arrived.
    async fn next_command(&mut self) -> (Instant, u8, Message) {
        loop {
            match self.next().await {
                Message::Heartbeat => continue,
                m @ Message::SetGait { cmd_id, .. } => return (Instant::now(), cmd_id, m),
                other => panic!("the ground sent {other:?}"),
            }
        }
    }

    async fn say(&mut self, message: Message) {
        let bytes = self.sealer.seal(message).unwrap();
        self.port.write_all(&bytes).await.unwrap();
    }

    async fn ack(&mut self, cmd_id: u8) {
        self.say(Message::Ack {
            cmd_id,
            code: AckCode::Ok,
        })
        .await;
    }

    /// One telemetry report of five servo samples (100 ms at 50 Hz), sent.
    async fn report(&mut self) {
        let report = self.next_report();
        self.say(report).await;
    }

    fn next_report(&mut self) -> Message {
        let report = TelemetryReport {
            tick: self.tick,
            gait: GaitKind::Stop,
            failsafe: false,
            battery_40mv: 180,
            crc_errors: 0,
            mac_rejects: 0,
            replay_rejects: 0,
            servo_decideg: vec![0; 5],
        };
        self.tick = self.tick.wrapping_add(5);
        Message::Telemetry(report)
    }
}

/// A link under test: its command queue, its events, its ports.
struct Rig {
    cmds: mpsc::Sender<CmdRequest>,
    events: mpsc::UnboundedReceiver<(Instant, LinkEvent)>,
    ports: Ports,
    shutdown: CancellationToken,
    task: tokio::task::JoinHandle<()>,
    timing: LinkTiming,
}

impl Rig {
    /// A link whose first open finds `first_port` plugged (or nothing).
    fn start(first_port: bool) -> (Rig, Option<Fish>) {
        let ports = Ports::default();
        let fish = first_port.then(|| ports.plug());
        let timing = LinkTiming::default();
        let cfg = FishLinkConfig {
            id: fish_id(),
            port: "/dev/mem-fish".into(),
            baud: 9600,
            key: FishKey::from_bytes(KEY),
        };
        let (tx, events) = mpsc::unbounded_channel();
        let link = Link::new(cfg, timing, ports.clone(), Events(tx));
        let (cmds, rx) = mpsc::channel(16);
        let shutdown = CancellationToken::new();
        let task = tokio::spawn(link.run(rx, shutdown.clone()));
        let rig = Rig {
            cmds,
            events,
            ports,
            shutdown,
            task,
            timing,
        };
        (rig, fish)
    }

    /// A link whose fish has reported: the link is up.
    async fn up() -> (Rig, Fish) {
        let (mut rig, fish) = Rig::start(true);
        let mut fish = fish.expect("a port");
        fish.report().await;
        rig.status(LinkState::Up).await;
        (rig, fish)
    }

    /// Ask for a gait; the outcome arrives on the receiver.
    async fn command(&self, gait: Gait) -> oneshot::Receiver<CmdOutcome> {
        let (reply, outcome) = oneshot::channel();
        self.cmds
            .send(CmdRequest {
                gait,
                reply: Some(reply),
            })
            .await
            .unwrap();
        outcome
    }

    /// The next event that `pick` takes, with its instant; the others skipped.
    async fn wait_for<T>(&mut self, mut pick: impl FnMut(&LinkEvent) -> Option<T>) -> (Instant, T) {
        loop {
            let (at, event) = tokio::time::timeout(PATIENCE, self.events.recv())
                .await
                .expect("no such event for a minute")
                .expect("the link is running");
            if let Some(t) = pick(&event) {
                return (at, t);
            }
        }
    }

    async fn status(&mut self, state: LinkState) -> (Instant, LinkStatus) {
        self.wait_for(|e| match e {
            LinkEvent::Status(s) if s.state == state => Some(s.clone()),
            _ => None,
        })
        .await
    }

    /// The next status, whatever its state (its counters, say).
    async fn next_status(&mut self) -> LinkStatus {
        self.wait_for(|e| match e {
            LinkEvent::Status(s) => Some(s.clone()),
            _ => None,
        })
        .await
        .1
    }

    async fn stop(self) -> Vec<LinkEvent> {
        self.shutdown.cancel();
        self.task.await.unwrap();
        let mut events = self.events;
        std::iter::from_fn(|| events.try_recv().ok().map(|(_, e)| e)).collect()
    }
}

/// A command's outcome, within [`PATIENCE`].
async fn answered(outcome: oneshot::Receiver<CmdOutcome>) -> CmdOutcome {
    tokio::time::timeout(PATIENCE, outcome)
        .await
        .expect("no outcome for a minute")
        .expect("the link dropped the command")
}

fn swim() -> Gait {
    Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 30.0,
        bias_deg: 0.0,
    }
}

#[tokio::test(start_paused = true)]
async fn a_report_brings_the_link_up_with_the_servo_angles_and_liveliness() {
    let (mut rig, fish) = Rig::start(true);
    let mut fish = fish.unwrap();
    // The link says hello at once: the fish learns the ground is there.
    assert_eq!(fish.next().await, Message::Heartbeat);
    fish.report().await;
    rig.wait_for(|e| matches!(e, LinkEvent::Alive(true)).then_some(()))
        .await;
    let (_, up) = rig.status(LinkState::Up).await;
    assert_eq!(up.counters.frames_rx, 1);
    let (_, batch) = rig
        .wait_for(|e| match e {
            LinkEvent::Servo(b) => Some(b.clone()),
            _ => None,
        })
        .await;
    assert_eq!((batch.first_tick, batch.servo_deg.len()), (0, 5));
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn a_command_is_sent_once_and_answered_with_the_ack() {
    let (mut rig, mut fish) = Rig::up().await;
    let outcome = rig.command(swim()).await;
    let (_, cmd_id, message) = fish.next_command().await;
    assert_eq!(message, Message::command(cmd_id, &swim()));
    fish.ack(cmd_id).await;
    let outcome = answered(outcome).await;
    assert_eq!(
        (outcome.state, outcome.attempts, outcome.code),
        (CmdState::Acked, 1, Some(AckCode::Ok))
    );
    // The outcome is on the log too (a query's reply reaches only its asker).
    let (_, logged) = rig
        .wait_for(|e| match e {
            LinkEvent::Outcome(o) => Some(o.clone()),
            _ => None,
        })
        .await;
    assert_eq!(logged, outcome);
    let s = rig.next_status().await;
    assert_eq!((s.counters.cmds_sent, s.counters.cmds_acked), (1, 1));
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn an_unacked_command_is_sent_again_with_its_id_every_retry_period() {
    let (rig, mut fish) = Rig::up().await;
    let outcome = rig.command(swim()).await;
    // The first two copies are lost on the air; the third is acked.
    let (t1, id1, m1) = fish.next_command().await;
    let (t2, id2, m2) = fish.next_command().await;
    let (t3, id3, _) = fish.next_command().await;
    assert_eq!((id1, id2, id3), (id1, id1, id1), "a retry keeps its cmd_id");
    assert_eq!(m1, m2);
    assert_eq!(t2 - t1, rig.timing.retry);
    assert_eq!(t3 - t2, rig.timing.retry);
    fish.ack(id3).await;
    let outcome = answered(outcome).await;
    assert_eq!((outcome.state, outcome.attempts), (CmdState::Acked, 3));
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn a_command_never_acked_fails_at_its_deadline_saying_so() {
    let (mut rig, mut fish) = Rig::up().await;
    let asked = Instant::now();
    let outcome = rig.command(swim()).await;
    // The fish hears every copy and never answers (it keeps reporting, so the
    // link stays up: the command fails, not the link).
    let fish_task = tokio::spawn(async move {
        let mut copies = 0u32;
        let mut report = tokio::time::interval(Duration::from_millis(100));
        loop {
            tokio::select! {
                m = fish.next() => if matches!(m, Message::SetGait { .. }) { copies += 1 },
                _ = report.tick() => fish.report().await,
            }
            if copies > 100 {
                return copies;
            }
        }
    });
    let outcome = answered(outcome).await;
    let took = Instant::now() - asked;
    assert_eq!(outcome.state, CmdState::Failed);
    assert_eq!(took, rig.timing.cmd_timeout, "failed at its deadline");
    let expected = (rig.timing.cmd_timeout.as_millis() / rig.timing.retry.as_millis()) as u32 + 1;
    assert_eq!(outcome.attempts, expected);
    let error = outcome.error.unwrap();
    assert!(
        error.contains(&format!(
            "no ack from fish 1 after {expected} attempts in 5 s"
        )),
        "{error}"
    );
    fish_task.abort();
    // The counters as of the failure: the first status after its outcome.
    rig.wait_for(|e| matches!(e, LinkEvent::Outcome(_)).then_some(()))
        .await;
    let s = rig.next_status().await;
    assert_eq!(s.counters.retries, u64::from(expected - 1));
    assert_eq!(s.counters.cmds_failed, 1);
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn a_newer_command_supersedes_the_one_waiting_for_its_ack() {
    let (rig, mut fish) = Rig::up().await;
    let first = rig.command(swim()).await;
    let (_, first_id, _) = fish.next_command().await;
    let second = rig.command(Gait::Stop).await;
    let first = answered(first).await;
    assert_eq!(first.state, CmdState::Superseded);
    assert_eq!(first.error.as_deref(), Some("a newer command replaced it"));
    let (_, second_id, message) = fish.next_command().await;
    assert_ne!(second_id, first_id);
    assert_eq!(message, Message::command(second_id, &Gait::Stop));
    // A late ack of the superseded command changes nothing ...
    fish.ack(first_id).await;
    fish.ack(second_id).await;
    let second = answered(second).await;
    assert_eq!((second.state, second.cmd_id), (CmdState::Acked, second_id));
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn heartbeats_go_out_when_nothing_else_is_sent() {
    let (rig, fish) = Rig::start(true);
    let mut fish = fish.unwrap();
    let start = Instant::now();
    let mut beats = Vec::new();
    while beats.len() < 9 {
        assert_eq!(fish.next().await, Message::Heartbeat);
        beats.push(Instant::now() - start);
    }
    // One at once, then one per period: the fish's 1 s failsafe never trips.
    assert_eq!(beats[0], Duration::ZERO);
    for w in beats.windows(2) {
        assert!(w[1] - w[0] <= rig.timing.heartbeat, "{beats:?}");
    }
    assert!(beats[8] >= 7 * rig.timing.heartbeat, "{beats:?}");
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn a_silent_fish_is_lost_after_the_link_timeout_and_found_again() {
    let (mut rig, fish) = Rig::start(true);
    let mut fish = fish.unwrap();
    fish.report().await;
    let (heard, _) = rig.status(LinkState::Up).await;
    // The fish says nothing more: liveliness goes, then the link is lost.
    let (gone, ()) = rig
        .wait_for(|e| (*e == LinkEvent::Alive(false)).then_some(()))
        .await;
    let (lost, status) = rig.status(LinkState::Lost).await;
    assert_eq!(lost - heard, rig.timing.link_timeout);
    assert_eq!(gone, lost);
    assert_eq!(status.reason.as_deref(), Some("no valid frame for 1 s"));
    // It speaks again: up again, on the same port.
    fish.report().await;
    rig.wait_for(|e| (*e == LinkEvent::Alive(true)).then_some(()))
        .await;
    let (_, up) = rig.status(LinkState::Up).await;
    assert_eq!(up.counters.port_opens, 1);
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn a_vanished_port_fails_the_waiting_command_and_is_reopened() {
    let (mut rig, mut fish) = Rig::up().await;
    let outcome = rig.command(swim()).await;
    fish.next_command().await;
    // The USB radio is pulled: its end of the pipe goes away.
    drop(fish);
    let outcome = answered(outcome).await;
    assert_eq!(outcome.state, CmdState::Failed);
    assert_eq!(outcome.error.as_deref(), Some("the serial port went away"));
    let (_, lost) = rig.status(LinkState::Lost).await;
    assert_eq!(lost.reason.as_deref(), Some("port lost: end of file"));
    // While it is away, commands fail at once, saying why.
    let refused = answered(rig.command(Gait::Stop).await).await;
    assert_eq!((refused.state, refused.attempts), (CmdState::Failed, 0));
    assert_eq!(
        refused.error.as_deref(),
        Some("the serial port is not open")
    );
    // Plugged back in: the link reopens it and says hello on it.
    let mut fish = rig.ports.plug();
    assert_eq!(fish.next().await, Message::Heartbeat);
    fish.report().await;
    let (_, up) = rig.status(LinkState::Up).await;
    assert_eq!(up.counters.port_opens, 2);
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn a_port_that_never_opens_is_reported_and_retried_with_backoff() {
    let (mut rig, _) = Rig::start(false);
    let (_, lost) = rig.status(LinkState::Lost).await;
    let reason = lost.reason.unwrap();
    assert!(
        reason.contains("cannot open port: /dev/mem-fish: no such port"),
        "{reason}"
    );
    // Opens are retried, doubling up to the cap: after 5 s the port is found.
    tokio::time::sleep(Duration::from_secs(5)).await;
    let mut fish = rig.ports.plug();
    let plugged = Instant::now();
    assert_eq!(fish.next().await, Message::Heartbeat);
    assert!(Instant::now() - plugged <= rig.timing.reopen_max);
    rig.stop().await;
}

#[tokio::test(start_paused = true)]
async fn stopping_the_bridge_fails_the_waiting_command_and_drops_the_link() {
    let (rig, mut fish) = Rig::up().await;
    let outcome = rig.command(swim()).await;
    fish.next_command().await;
    let events = rig.stop().await;
    let outcome = answered(outcome).await;
    assert_eq!(
        outcome.error.as_deref(),
        Some("the bridge is shutting down")
    );
    assert!(events.contains(&LinkEvent::Alive(false)), "{events:?}");
    let last = events.iter().rev().find_map(|e| match e {
        LinkEvent::Status(s) => Some(s.clone()),
        _ => None,
    });
    assert_eq!(
        last.and_then(|s| s.reason),
        Some("bridge stopped".to_string())
    );
}

#[tokio::test(start_paused = true)]
async fn frames_the_ground_must_not_trust_are_counted_not_acted_on() {
    let (mut rig, fish) = Rig::start(true);
    let mut fish = fish.unwrap();
    // A report sealed with another key: not this fish's.
    let mut stranger = FrameSealer::new(
        FishKey::from_bytes([9; 32]),
        fish_id(),
        Direction::ToGround,
        1,
    );
    let forged = stranger.seal(fish.next_report()).unwrap();
    fish.port.write_all(&forged).await.unwrap();
    // A report heard twice (a replay): taken once.
    let report = fish.next_report();
    let report = fish.sealer.seal(report).unwrap();
    fish.port.write_all(&report).await.unwrap();
    fish.port.write_all(&report).await.unwrap();
    let (_, up) = rig.status(LinkState::Up).await;
    assert_eq!(up.counters.frames_rx, 1, "only the genuine frame, once");
    let s = rig.next_status().await;
    assert_eq!(
        (s.counters.mac_rejects, s.counters.replay_rejects),
        (1, 1),
        "{s:?}"
    );
    rig.stop().await;
}
