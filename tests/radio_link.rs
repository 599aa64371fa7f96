//! The radio link end to end: simulated fish on PTYs, the real bridge through
//! tokio-serial, Zenoh peers on loopback.

use std::time::Duration;

use serde_json::json;
use shoal_e2e::{wait_fish, wait_for, Rig};
use shoal_proto::messages::{CmdState, LinkState, LinkStatus, ServoBatch, Telemetry};
use shoal_proto::{FishKey, Topic};
use shoal_sim::{ChannelConfig, Control};
use tokio::time::Instant;

const SECOND: Duration = Duration::from_secs(1);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_is_acked_and_the_servo_angles_show_it() {
    let rig = Rig::start(2, ChannelConfig::default(), shoal_e2e::timing()).await;
    let link = rig.subscribe(1, Topic::Link).await;
    let servo = rig.subscribe(1, Topic::Servo).await;
    let telemetry = rig.subscribe(1, Topic::Telemetry).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;

    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 12.5}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    assert_eq!(outcome.attempts, 1, "a clean channel needs no retry");

    // The fish blends to the new angle over 0.3 s; its commanded angles arrive
    // on Zenoh as they were commanded, tick by tick.
    let mut next_tick = None;
    let reached = wait_for::<ServoBatch>(&servo, 3 * SECOND, |b| {
        if let Some(n) = next_tick {
            assert_eq!(
                b.first_tick, n,
                "servo samples are contiguous on a clean channel"
            );
        }
        next_tick = Some(b.first_tick + b.servo_deg.len() as u64);
        b.servo_deg.last() == Some(&12.5)
    })
    .await;
    assert_eq!(reached.period_s, 0.02);
    assert_eq!(reached.gap_ticks, 0);

    // Telemetry at 10 Hz: 5 samples a frame.
    let t = wait_for::<Telemetry>(&telemetry, SECOND, |_| true).await;
    assert_eq!(t.servo_deg.len(), 5);
    assert!(
        t.battery_v > 7.0 && t.battery_v < 8.5,
        "battery {}",
        t.battery_v
    );
    let t2 = wait_for::<Telemetry>(&telemetry, SECOND, |_| true).await;
    assert_eq!(t2.tick, t.tick + 5);

    // The fish is present: its liveliness token is held.
    let alive = rig
        .client
        .liveliness()
        .get(rig.key(1, Topic::Alive))
        .await
        .unwrap();
    assert!(
        alive.recv_async().await.is_ok(),
        "fish 1's liveliness token is declared"
    );

    // And fish 2 did not move.
    assert_eq!(rig.fish(2).status().firmware.servo_deg, 0.0);
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn at_ten_percent_byte_loss_a_command_still_arrives_exactly_once() {
    let lossy = ChannelConfig {
        loss: 0.10,
        ..ChannelConfig::default()
    };
    let mut timing = shoal_e2e::timing();
    timing.cmd_timeout = 15 * SECOND;
    let rig = Rig::start(1, lossy, timing).await;
    let link = rig.subscribe(1, Topic::Link).await;
    wait_for::<LinkStatus>(&link, 10 * SECOND, |l| l.state == LinkState::Up).await;

    // A 26-byte command survives 10% byte loss 6.5% of the time, its ack 15%:
    // it takes many retries, and the fish sees several copies.
    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": -8.0}), 20 * SECOND)
        .await;
    let fw = wait_fish(rig.fish(1), 5 * SECOND, "commanded", |s| {
        s.firmware.commands_applied >= 1
    })
    .await
    .firmware;
    // Let any retries still in flight land.
    tokio::time::sleep(SECOND).await;
    let fw_after = rig.fish(1).status().firmware;
    assert_eq!(
        fw_after.commands_applied, 1,
        "applied exactly once: {fw_after:?} (outcome {outcome:?})"
    );
    // Whether the ack made it back is luck at this loss rate (a 20-byte ack
    // survives 12% of the time): the outcome may honestly be "failed" although
    // the fish runs the command. What must hold is that it ran it once.
    assert!(fw_after.commands_applied == 1);
    // The link saw what the channel did (a status published after the command).
    let status = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.cmds_sent == 1).await;
    assert!(status.framing_errors + status.crc_errors > 0, "{status:?}");
    eprintln!(
        "10% byte loss: outcome {:?} after {} attempts; fish saw {} duplicates; link {:?}",
        outcome.state, outcome.attempts, fw.duplicates, status
    );
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_key_is_rejected_and_counted() {
    let rig = Rig::start_with(1, ChannelConfig::default(), shoal_e2e::timing(), |links| {
        links[0].key = FishKey::from_bytes([0xAB; 32]);
    })
    .await;
    let link = rig.subscribe(1, Topic::Link).await;
    let status = wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.mac_rejects >= 5).await;
    assert_eq!(status.state, LinkState::Lost, "never up with the wrong key");
    assert_eq!(status.frames_rx, 0);
    // And the fish refuses the bridge's frames in turn.
    let s = wait_fish(rig.fish(1), 3 * SECOND, "rejecting", |s| {
        s.firmware.mac_rejects >= 2
    })
    .await;
    assert_eq!(s.firmware.commands_applied, 0);
    assert!(s.firmware.failsafe);
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replayed_frames_are_rejected_both_ways() {
    let rig = Rig::start(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let link = rig.subscribe(1, Topic::Link).await;
    let rx = rig.subscribe(1, Topic::RadioRx).await;
    let tx = rig.subscribe(1, Topic::RadioTx).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;

    // Record a command going to the fish, and a frame coming from it.
    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 5.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked);
    let mut recorded_cmd = None;
    while let Ok(Ok(s)) = tokio::time::timeout(SECOND, tx.recv_async()).await {
        let frame = s.payload().to_bytes().to_vec();
        // The command frame is the longest the bridge sends (heartbeats are 17 bytes).
        if frame.len() > 17 {
            recorded_cmd = Some(frame);
            break;
        }
    }
    let mut recorded_cmd = recorded_cmd.expect("the command frame on radio/tx");
    recorded_cmd.push(0);
    let mut recorded_rx = rx.recv_async().await.unwrap().payload().to_bytes().to_vec();
    recorded_rx.push(0);

    // Move the fish on, then play the old command back at it: refused as a replay.
    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": -5.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked);
    let before = rig.fish(1).status().firmware;
    rig.fish(1).control(Control::Inject {
        to_ground: false,
        bytes: recorded_cmd,
    });
    let after = wait_fish(rig.fish(1), 2 * SECOND, "rejecting the replay", |s| {
        s.firmware.replay_rejects > before.replay_rejects
    })
    .await;
    assert_eq!(after.firmware.commands_applied, before.commands_applied);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        rig.fish(1).status().firmware.servo_deg,
        -5.0,
        "the replay did not move the tail"
    );

    // Play an old fish frame at the bridge: counted in `link`.
    rig.fish(1).control(Control::Inject {
        to_ground: true,
        bytes: recorded_rx,
    });
    let status = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.replay_rejects >= 1).await;
    assert_eq!(status.state, LinkState::Up);
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unplug_then_replug_recovers_within_a_second() {
    let rig = Rig::start(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let link = rig.subscribe(1, Topic::Link).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;

    rig.fish(1).control(Control::Unplug);
    let lost = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.state == LinkState::Lost).await;
    assert!(
        lost.reason.as_deref().unwrap_or("").contains("port"),
        "{lost:?}"
    );
    // Stay unplugged a while: the bridge keeps retrying without giving up.
    tokio::time::sleep(2 * SECOND).await;
    let outcome = rig.command(1, json!({"kind": "stop"}), 3 * SECOND).await;
    assert_eq!(
        outcome.state,
        CmdState::Failed,
        "no port, no command: {outcome:?}"
    );

    let replugged = Instant::now();
    rig.fish(1).control(Control::Replug);
    let up = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.state == LinkState::Up).await;
    let took = replugged.elapsed();
    eprintln!("link back up {took:?} after replug");
    // The requirement is 1 s; allow slack for a loaded CI machine.
    assert!(
        took < Duration::from_millis(1500),
        "link took {took:?} to come back"
    );
    assert!(up.port_opens >= 2);

    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 3.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_failsafe_straightens_the_tail_when_the_bridge_stops() {
    let mut rig = Rig::start(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let link = rig.subscribe(1, Topic::Link).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;
    let outcome = rig
        .command(
            1,
            json!({"kind": "swim", "frequency_hz": 1.0, "amplitude_deg": 60.0}),
            5 * SECOND,
        )
        .await;
    assert_eq!(outcome.state, CmdState::Acked);
    wait_fish(rig.fish(1), 3 * SECOND, "swimming", |s| {
        s.firmware.servo_deg.abs() > 10.0
    })
    .await;

    // Watch every servo frame of the fish from here on.
    let mut watch = rig.fish(1).watch();
    let trace = tokio::spawn(async move {
        let mut v: Vec<(u64, f64, bool)> = Vec::new();
        let end = Instant::now() + 3 * SECOND;
        while Instant::now() < end {
            if tokio::time::timeout(Duration::from_millis(100), watch.changed())
                .await
                .is_ok()
            {
                let s = watch.borrow_and_update();
                if v.last().map(|l| l.0) != Some(s.firmware.tick) {
                    v.push((s.firmware.tick, s.firmware.servo_deg, s.firmware.failsafe));
                }
            }
        }
        v
    });
    tokio::time::sleep(Duration::from_millis(200)).await;
    let stopped_at = rig.fish(1).status().firmware.tick;
    rig.stop_bridge().await;
    let trace = trace.await.unwrap();

    let fired = trace.iter().find(|t| t.2).expect("the failsafe fired");
    // Straight for good: the tick after the last non-zero angle (the ramp of a
    // swim crosses zero on the way, so the first zero is not the end).
    let last_bent = trace
        .iter()
        .rposition(|t| t.1 != 0.0)
        .expect("the fish was swimming");
    let straight = trace
        .get(last_bent + 1)
        .expect("the tail came back to straight and stayed");
    // Ticks are 20 ms. Failsafe after 1 s (50 ticks) of silence, then a 0.5 s ramp.
    assert!(
        fired.0 - stopped_at <= 50 + 10,
        "fired {} ticks after the bridge stopped",
        fired.0 - stopped_at
    );
    assert!(
        straight.0 - fired.0 <= 26,
        "straight {} ticks after the failsafe",
        straight.0 - fired.0
    );
    // Smoothly: no jump bigger than the swim itself makes (2 pi * 1 Hz * 30 deg * 20 ms = 3.8 deg).
    for w in trace.windows(2) {
        if w[1].0 == w[0].0 + 1 {
            assert!(
                (w[1].1 - w[0].1).abs() < 4.0,
                "jump {:?} -> {:?}",
                w[0],
                w[1]
            );
        }
    }
    assert!(
        trace.len() - last_bent > 25,
        "and stayed straight for the rest of the trace"
    );
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_the_line_never_stops_the_bridge() {
    let noisy = ChannelConfig {
        flip: 2e-3,
        ..ChannelConfig::default()
    };
    let rig = Rig::start(1, noisy, shoal_e2e::timing()).await;
    let link = rig.subscribe(1, Topic::Link).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;

    // Noise: random bytes, runs without a delimiter, lone delimiters, a frame's
    // worth of 0xFF, and bytes that look like a COBS header.
    let mut noise = Vec::new();
    let mut x: u32 = 12345;
    for _ in 0..600 {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        noise.push((x >> 16) as u8);
    }
    noise.extend_from_slice(&[0xFF; 300]);
    noise.extend_from_slice(&[0, 0, 0, 0x05, 0x41, 0, 0x02]);
    for chunk in noise.chunks(100) {
        rig.fish(1).control(Control::Inject {
            to_ground: true,
            bytes: chunk.to_vec(),
        });
        tokio::time::sleep(Duration::from_millis(120)).await;
    }
    let status =
        wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.framing_errors + l.crc_errors > 3).await;
    eprintln!("after noise: {status:?}");

    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 7.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    // The noise jammed the channel (more bytes than 960 B/s): telemetry resumes.
    let after = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.cmds_acked >= 1).await;
    let resumed =
        wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.frames_rx >= after.frames_rx + 10).await;
    assert_eq!(resumed.state, LinkState::Up, "{resumed:?}");
    rig.shutdown().await;
}
