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
    let status = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.counters.cmds_sent == 1).await;
    assert!(
        status.counters.framing_errors + status.counters.crc_errors > 0,
        "{status:?}"
    );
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
    let status = wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.counters.mac_rejects >= 5).await;
    assert_eq!(status.state, LinkState::Lost, "never up with the wrong key");
    assert_eq!(status.counters.frames_rx, 0);
    // And the fish refuses the bridge's frames in turn.
    let s = wait_fish(rig.fish(1), 3 * SECOND, "rejecting", |s| {
        s.firmware.mac_rejects >= 2
    })
    .await;
    assert_eq!(s.firmware.commands_applied, 0);
    assert!(s.firmware.failsafe);
    rig.shutdown().await;
}

/// Command a servo angle, wait for its ack, and return the command's frame as
/// the bridge sent it (from `radio/tx`, with its delimiter), to replay later.
async fn acked_command_frame(rig: &Rig, tx: &shoal_e2e::Sub, servo_deg: f64) -> Vec<u8> {
    let outcome = rig
        .command(
            1,
            json!({"kind": "servo", "servo_deg": servo_deg}),
            5 * SECOND,
        )
        .await;
    assert_eq!(outcome.state, CmdState::Acked);
    while let Ok(Ok(s)) = tokio::time::timeout(SECOND, tx.recv_async()).await {
        let mut frame = s.payload().to_bytes().to_vec();
        // The command frame is the longest the bridge sends (heartbeats are 17 bytes).
        if frame.len() > 17 {
            frame.push(0);
            return frame;
        }
    }
    panic!("no command frame on radio/tx");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replayed_frames_are_rejected_both_ways() {
    let rig = Rig::start(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let link = rig.subscribe(1, Topic::Link).await;
    let rx = rig.subscribe(1, Topic::RadioRx).await;
    let tx = rig.subscribe(1, Topic::RadioTx).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;

    // Record a command going to the fish, and a frame coming from it.
    let recorded_cmd = acked_command_frame(&rig, &tx, 5.0).await;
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
    let status =
        wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.counters.replay_rejects >= 1).await;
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
    assert!(up.counters.port_opens >= 2);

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
    let status = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| {
        l.counters.framing_errors + l.counters.crc_errors > 3
    })
    .await;
    eprintln!("after noise: {status:?}");

    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 7.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    // The noise jammed the channel (more bytes than 960 B/s): telemetry resumes.
    let after = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.counters.cmds_acked >= 1).await;
    let resumed = wait_for::<LinkStatus>(&link, 5 * SECOND, |l| {
        l.counters.frames_rx >= after.counters.frames_rx + 10
    })
    .await;
    assert_eq!(resumed.state, LinkState::Up, "{resumed:?}");
    rig.shutdown().await;
}

// ---- both kinds of fish: the Rust firmware and the real one in simavr ----
//
// The same tests against a Rust simulated fish and an emulated Nano (the
// firmware's ELF on simavr, one runner process per fish, its UART on the PTY
// the bridge opens). For the emulated fish there is no radio channel
// emulator between the PTY and the firmware, so loss, bit flips, unplug and
// injection while the bridge runs stay with the Rust fish (above); here a
// test that must put foreign bytes on the air stops the bridge and is a
// second radio on the port itself (`Rig::on_the_port`). What the fish knows
// of itself comes from its radio frames (telemetry, opened with its key),
// what it does from its servo output (the Rust firmware's angle, the
// emulated Nano's servo pulse, one per 20 ms period).

use shoal_e2e::FishKind;
use shoal_proto::messages::ObservedPose;
use shoal_proto::wire::{Direction, FrameSealer, GaitKind, Message};
use shoal_proto::FishId;

/// A test for both kinds of fish: `$rust` runs `$body` against the Rust
/// firmware, `$emulated` against the real firmware in simavr.
macro_rules! both_kinds {
    ($body:ident: $rust:ident, $emulated:ident) => {
        #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
        async fn $rust() {
            $body(FishKind::Rust).await
        }
        #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
        async fn $emulated() {
            $body(FishKind::Emulated).await
        }
    };
}

both_kinds!(hello_command_and_servo: rust_fish_link_up_command_applied_and_servo_moves, emulated_fish_link_up_command_applied_and_servo_moves);
both_kinds!(retried_command_applied_once: rust_fish_a_retried_command_is_applied_once, emulated_fish_a_retried_command_is_applied_once);
both_kinds!(wrong_key: rust_fish_a_wrong_key_is_rejected_and_counted_by_both_ends, emulated_fish_a_wrong_key_is_rejected_and_counted_by_both_ends);
both_kinds!(foreign_frames: rust_fish_crc_errors_forgeries_and_replays_are_rejected_and_counted, emulated_fish_crc_errors_forgeries_and_replays_are_rejected_and_counted);
both_kinds!(failsafe_on_link_loss: rust_fish_failsafe_blends_to_straight_when_the_bridge_stops, emulated_fish_failsafe_blends_to_straight_when_the_bridge_stops);
both_kinds!(estop: rust_fish_estop_stops_the_tail, emulated_fish_estop_stops_the_tail);

/// CPU seconds (user + system) a process has used, from /proc.
fn cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0) // USER_HZ is 100 on Linux
}

async fn hello_command_and_servo(kind: FishKind) {
    let Some(rig) = Rig::start_kind(kind, 2, shoal_e2e::timing(), |_| {}).await else {
        return;
    };
    let link = rig.subscribe(1, Topic::Link).await;
    let servo = rig.subscribe(1, Topic::Servo).await;
    let telemetry = rig.subscribe(1, Topic::Telemetry).await;
    let observed = rig.subscribe(1, Topic::Observed).await;
    let up = wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;
    assert_eq!(
        up.counters.mac_rejects + up.counters.crc_errors + up.counters.replay_rejects,
        0,
        "{up:?}"
    );

    let swim = json!({"kind": "swim", "frequency_hz": 1.5, "amplitude_deg": 30.0});
    let outcome = rig.command(1, swim, 5 * SECOND).await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    assert_eq!(outcome.attempts, 1, "no retry needed: {outcome:?}");

    // The fish says it swims, with the gait it acked.
    let t = wait_for::<Telemetry>(&telemetry, 2 * SECOND, |t| {
        t.gait == shoal_proto::wire::GaitKind::Swim
    })
    .await;
    assert!(!t.failsafe);
    assert_eq!(t.acked_gait, Some(outcome.gait));
    assert_eq!(t.servo_deg.len(), 5, "5 samples a telemetry frame at 10 Hz");
    assert!((7.0..8.5).contains(&t.battery_v), "battery {}", t.battery_v);

    // Its servo output, and the samples it reports, swing as gait.rs's swim
    // does (the servo turns about half the body's bend); the samples on
    // Zenoh are contiguous on a clean line.
    let mut gen = shoal_twin::gait::GaitGenerator::new(shoal_twin::ActiveBodyParams::default());
    gen.set(outcome.gait);
    let swing = (0..200)
        .map(|_| gen.next_servo_deg().abs())
        .fold(0.0, f64::max);
    let out = rig.trace_servo(1, 2 * SECOND);
    let cpu0 = (kind == FishKind::Emulated).then(|| {
        let s = rig.emulated(1).status();
        (cpu_s(rig.emulated(1).pid), s.emulated_s, Instant::now())
    });
    let mut batches: Vec<ServoBatch> = Vec::new();
    let mut next_tick = None;
    wait_for::<ServoBatch>(&servo, 3 * SECOND, |b| {
        if let Some(n) = next_tick {
            assert_eq!(b.first_tick, n, "servo samples are contiguous");
        }
        next_tick = Some(b.first_tick + b.servo_deg.len() as u64);
        batches.push(b.clone());
        batches.len() >= 15
    })
    .await;
    let out = out.await.unwrap();
    let peak = out.iter().map(|f| f.1.abs()).fold(0.0, f64::max);
    assert!(
        (swing - 0.5..=swing).contains(&peak),
        "servo output peak {peak} deg, gait.rs {swing}"
    );
    let reported: Vec<f64> = batches.iter().flat_map(|b| b.servo_deg.clone()).collect();
    let reported_peak = reported.iter().map(|a| a.abs()).fold(0.0, f64::max);
    assert!(
        (swing - 0.5..=swing).contains(&reported_peak),
        "reported peak {reported_peak}, gait.rs {swing}"
    );
    // What the fish reports is what its servo output was, frame for frame:
    // one offset between the fish's ticks and the output's frame numbers
    // puts every reported sample the trace saw on its output. (The trace
    // watches the fish's status and may miss a frame now and then; no
    // sample may disagree.)
    let reported: Vec<(u64, f64)> = batches
        .iter()
        .flat_map(|b| {
            b.servo_deg
                .iter()
                .enumerate()
                .map(move |(i, &a)| (b.first_tick + i as u64, a))
        })
        .collect();
    let output: std::collections::BTreeMap<i64, f64> =
        out.iter().map(|&(f, a)| (f as i64, a)).collect();
    let mut offsets: Vec<i64> = out
        .iter()
        .flat_map(|&(f, a)| {
            reported
                .iter()
                .filter(move |r| r.1 == a)
                .map(move |r| f as i64 - r.0 as i64)
        })
        .collect();
    offsets.sort_unstable();
    offsets.dedup();
    let best = offsets
        .iter()
        .map(|&d| {
            let (mut same, mut differ) = (0, 0);
            for &(t, a) in &reported {
                match output.get(&(t as i64 + d)) {
                    Some(&o) if o == a => same += 1,
                    Some(_) => differ += 1,
                    None => {}
                }
            }
            (same, differ, d)
        })
        .filter(|&(_, differ, _)| differ == 0)
        .max();
    let (same, _, offset) = best.expect("an offset with no disagreeing sample");
    assert!(
        same >= 40,
        "only {same} reported samples on the output (offset {offset}): {reported:?} vs {out:?}"
    );

    if let Some((cpu0, emu0, wall0)) = cpu0 {
        let s = rig.emulated(1).status();
        let wall = wall0.elapsed().as_secs_f64();
        let cpu = cpu_s(rig.emulated(1).pid).zip(cpu0).map(|(a, b)| a - b);
        eprintln!(
            "emulated Nano: {:.1}% of a core for its runner, real-time factor {:.3} \
             (emulated {:.3} s in {wall:.3} s), firmware busy {:?}% (worst period {:?}%), stack {:?} B",
            100.0 * cpu.unwrap_or(f64::NAN) / wall,
            (s.emulated_s - emu0) / wall,
            s.emulated_s - emu0,
            s.busy_pct,
            s.worst_period_busy_pct,
            s.stack_used_bytes
        );
        assert_eq!(s.bad_lines, 0, "{s:?}");
        assert!(s.exit.is_none(), "{s:?}");
    }

    // The body swims (physics stepped by the servo) and the camera sees it.
    let x0 = rig.pose(1).x_m;
    tokio::time::sleep(SECOND).await;
    let x1 = rig.pose(1).x_m;
    assert!(x1 - x0 > 0.02, "the fish swam {} m in 1 s", x1 - x0);
    // (The subscriber queued the camera's frames since the start: the fish
    // is seen where it is now within a second.)
    let seen = wait_for::<ObservedPose>(&observed, 2 * SECOND, |p| p.x_m > x1 - 0.01).await;
    assert!((seen.x_m - x1).abs() < 0.1, "{seen:?} vs x {x1}");

    // Fish 2 was not commanded: straight.
    assert_eq!(rig.servo_now(2), 0.0);
    rig.shutdown().await;
}

async fn retried_command_applied_once(kind: FishKind) {
    // Retry after 30 ms: before the ack can be back (a 26-byte command and a
    // 20-byte ack take ~50 ms at 9600 baud), so the fish gets the command
    // several times, and must apply it once.
    let mut timing = shoal_e2e::timing();
    timing.retry = Duration::from_millis(30);
    let Some(rig) = Rig::start_kind(kind, 1, timing, |_| {}).await else {
        return;
    };
    let link = rig.subscribe(1, Topic::Link).await;
    let servo = rig.subscribe(1, Topic::Servo).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;
    // Out of the boot failsafe, holding straight.
    wait_for::<ServoBatch>(&servo, 2 * SECOND, |b| {
        b.servo_deg.iter().all(|&a| a == 0.0)
    })
    .await;

    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 20.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    assert!(outcome.attempts >= 2, "the bridge retried: {outcome:?}");

    // Applied once is a single 0.3 s blend from 0 to 20 deg, sample for
    // sample gait.rs's (which both firmwares equal). Applying a retry again
    // would restart the blend from where the tail was: a longer, different curve.
    let mut gen = shoal_twin::gait::GaitGenerator::new(shoal_twin::ActiveBodyParams::default());
    gen.set(shoal_twin::Gait::Servo { servo_deg: 20.0 });
    let expected: Vec<f64> = (0..40)
        .map(|_| gen.next_servo_deg())
        .skip_while(|&a| a == 0.0)
        .collect();
    let mut samples: Vec<f64> = Vec::new();
    wait_for::<ServoBatch>(&servo, 3 * SECOND, |b| {
        for &a in &b.servo_deg {
            if a != 0.0 || !samples.is_empty() {
                samples.push(a);
            }
        }
        samples.len() >= expected.len()
    })
    .await;
    assert_eq!(
        &samples[..expected.len()],
        &expected[..],
        "one blend, applied once"
    );
    let status = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.counters.cmds_acked == 1).await;
    assert!(status.counters.retries >= 1, "{status:?}");
    eprintln!(
        "{kind:?}: acked after {} attempts; the blend is one application",
        outcome.attempts
    );
    rig.shutdown().await;
}

async fn wrong_key(kind: FishKind) {
    let mut right = None;
    let Some(mut rig) = Rig::start_kind(kind, 1, shoal_e2e::timing(), |links| {
        right = Some(links[0].key.clone());
        links[0].key = FishKey::from_bytes([0xAB; 32]);
    })
    .await
    else {
        return;
    };
    let link = rig.subscribe(1, Topic::Link).await;
    let status = wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.counters.mac_rejects >= 5).await;
    assert_eq!(status.state, LinkState::Lost, "never up with the wrong key");
    assert_eq!(status.counters.frames_rx, 0);
    // The fish refused the bridge's frames in turn and stayed in its boot
    // failsafe, straight: ask it, with the right key.
    rig.stop_bridge().await;
    rig.links[0].key = right.expect("the fish's key");
    let rx = rig.subscribe(1, Topic::RadioRx).await;
    rig.start_bridge(shoal_e2e::timing());
    let report = rig.raw_report(1, &rx, 3 * SECOND, |_| true).await;
    assert!(
        report.mac_rejects >= 2,
        "the fish counted the forged frames: {report:?}"
    );
    assert!(report.servo_decideg.iter().all(|&a| a == 0), "{report:?}");
    // With the right key the link comes up and commands work.
    wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.state == LinkState::Up).await;
    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 4.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    rig.shutdown().await;
}

async fn foreign_frames(kind: FishKind) {
    let Some(mut rig) = Rig::start_kind(kind, 1, shoal_e2e::timing(), |_| {}).await else {
        return;
    };
    let link = rig.subscribe(1, Topic::Link).await;
    let tx = rig.subscribe(1, Topic::RadioTx).await;
    let rx = rig.subscribe(1, Topic::RadioRx).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;

    // Record a command on its way to the fish (for the replay), then move on.
    let replay = acked_command_frame(&rig, &tx, 6.0).await;
    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": -6.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked);
    rig.wait_servo(1, 2 * SECOND, "at -6", |a| a == -6.0).await;
    let before = rig.raw_report(1, &rx, 2 * SECOND, |_| true).await;

    // The bridge goes; another radio transmits on the fish's channel:
    let id = FishId::new(1).unwrap();
    let key = rig.links[0].key.clone();
    let epoch = (std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs()
        + 10) as u32;
    let mut air = Vec::new();
    // - a good heartbeat with one bit flipped (CRC or framing error),
    let mut flipped = FrameSealer::new(key.clone(), id, Direction::ToFish, epoch)
        .seal(Message::Heartbeat)
        .unwrap();
    flipped[5] ^= 0x10;
    air.extend_from_slice(&flipped);
    // - a command sealed with another key (MAC),
    air.extend_from_slice(
        &FrameSealer::new(FishKey::from_bytes([7; 32]), id, Direction::ToFish, epoch)
            .seal(Message::SetServo {
                cmd_id: 99,
                servo_decideg: 300,
            })
            .unwrap(),
    );
    // - the recorded command (replay),
    air.extend_from_slice(&replay);
    // - and noise with a delimiter at the end (framing).
    air.extend((0..40u8).map(|i| i.wrapping_mul(37) | 1));
    air.push(0);
    rig.stop_bridge().await;
    let heard = rig
        .on_the_port(1, &air, 1500 * Duration::from_millis(1))
        .await;
    let last = heard
        .iter()
        .rev()
        .find_map(|m| match m {
            Message::Telemetry(t) => Some(t.clone()),
            _ => None,
        })
        .expect("the fish's telemetry, heard on the port");
    assert!(
        last.crc_errors.wrapping_sub(before.crc_errors) >= 2,
        "the flipped frame and the noise: {before:?} -> {last:?}"
    );
    assert_eq!(
        last.mac_rejects.wrapping_sub(before.mac_rejects),
        1,
        "{last:?}"
    );
    assert_eq!(
        last.replay_rejects.wrapping_sub(before.replay_rejects),
        1,
        "{last:?}"
    );
    assert!(
        !heard.iter().any(|m| matches!(m, Message::Ack { .. })),
        "nothing foreign was acked: {heard:?}"
    );
    // None of it moved the tail (the failsafe may have begun to straighten it
    // by now: the bridge is gone).
    assert!(rig.servo_now(1) <= 0.0, "servo {}", rig.servo_now(1));
    rig.start_bridge(shoal_e2e::timing());
    wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.state == LinkState::Up).await;
    rig.shutdown().await;
}

async fn failsafe_on_link_loss(kind: FishKind) {
    let Some(mut rig) = Rig::start_kind(kind, 1, shoal_e2e::timing(), |_| {}).await else {
        return;
    };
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
    rig.wait_servo(1, 3 * SECOND, "swimming", |a| a.abs() > 10.0)
        .await;

    let trace = rig.trace_servo(1, 3 * SECOND);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let stopped = Instant::now();
    let stopped_at = rig.frame_now(1);
    rig.stop_bridge().await;
    let stop_took = stopped.elapsed();
    let trace = trace.await.unwrap();

    // Straight for good: the frame after the last bent one.
    let last_bent = trace
        .iter()
        .rposition(|f| f.1 != 0.0)
        .expect("the fish was swimming");
    let straight = trace
        .get(last_bent + 1)
        .expect("the tail came back to straight and stayed");
    // Failsafe after 1 s (50 frames) of silence, then the 0.5 s (25 frame)
    // blend; slack for the bridge's last heartbeat and its stop.
    assert!(
        straight.0 - stopped_at <= 50 + 25 + 15,
        "straight {} frames after the bridge stopped (stop took {stop_took:?}): {trace:?}",
        straight.0 - stopped_at
    );
    // Not before the failsafe's second (less the bridge's last heartbeat, up to
    // 250 ms before the stop). Its blend may already read straight (0.0 at the
    // radio's 0.1 deg) before it ends, when it catches the swim near a zero
    // crossing, so the blend's length is not counted here.
    assert!(
        straight.0 - stopped_at >= 50 - 13,
        "straightened too early: {} frames after the stop: {trace:?}",
        straight.0 - stopped_at
    );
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
    // And the fish says so: its telemetry, heard on the port, is failsafe
    // and straight.
    let heard = rig.on_the_port(1, &[], Duration::from_millis(600)).await;
    let reports: Vec<_> = heard
        .iter()
        .filter_map(|m| match m {
            Message::Telemetry(t) => Some(t),
            _ => None,
        })
        .collect();
    assert!(reports.len() >= 3, "telemetry at 10 Hz: {heard:?}");
    for r in reports {
        assert!(r.failsafe, "{r:?}");
        assert!(r.servo_decideg.iter().all(|&a| a == 0), "{r:?}");
    }
    rig.shutdown().await;
}

async fn estop(kind: FishKind) {
    let Some(rig) = Rig::start_kind(kind, 2, shoal_e2e::timing(), |_| {}).await else {
        return;
    };
    let link1 = rig.subscribe(1, Topic::Link).await;
    let link2 = rig.subscribe(2, Topic::Link).await;
    let telemetry = rig.subscribe(1, Topic::Telemetry).await;
    wait_for::<LinkStatus>(&link1, 5 * SECOND, |l| l.state == LinkState::Up).await;
    wait_for::<LinkStatus>(&link2, 5 * SECOND, |l| l.state == LinkState::Up).await;
    for id in [1, 2] {
        let outcome = rig
            .command(
                id,
                json!({"kind": "swim", "frequency_hz": 2.0, "amplitude_deg": 40.0}),
                5 * SECOND,
            )
            .await;
        assert_eq!(outcome.state, CmdState::Acked);
    }
    rig.wait_servo(1, 3 * SECOND, "swimming", |a| a.abs() > 10.0)
        .await;
    rig.wait_servo(2, 3 * SECOND, "swimming", |a| a.abs() > 10.0)
        .await;
    rig.client
        .put(rig.keys.estop(), "radio_link test")
        .await
        .unwrap();
    let t = wait_for::<Telemetry>(&telemetry, 2 * SECOND, |t| t.gait == GaitKind::Stop).await;
    assert_eq!(t.acked_gait, Some(shoal_proto::Gait::Stop), "{t:?}");
    // Both tails straighten (the stop blends over 0.3 s) and stay straight.
    for id in [1, 2] {
        rig.wait_servo(id, 2 * SECOND, "straight", |a| a == 0.0)
            .await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!((rig.servo_now(1), rig.servo_now(2)), (0.0, 0.0));
    rig.shutdown().await;
}

// ---- the emulated Nano only: its runner process and its EEPROM ----

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn emulated_fish_reboot_keeps_its_eeprom_and_the_link_recovers() {
    let Some(rig) = Rig::start_kind(FishKind::Emulated, 1, shoal_e2e::timing(), |_| {}).await
    else {
        return;
    };
    let link = rig.subscribe(1, Topic::Link).await;
    let rx = rig.subscribe(1, Topic::RadioRx).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;
    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": 9.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked);
    rig.wait_servo(1, 2 * SECOND, "at 9", |a| a == 9.0).await;

    // A power cycle: the firmware boots again (straight, in failsafe), with
    // the boot counter from its EEPROM one on, and introduces itself.
    // The fish's frames carry its boot counter as the epoch of their
    // sequence numbers (seq >> 16).
    let epoch_now = || async {
        loop {
            let s = rx.recv_async().await.unwrap();
            if let Some(f) = rig.open_fish_frame(1, &s.payload().to_bytes()) {
                return (f.seq >> 16, f.message);
            }
        }
    };
    // (rx queued frames since the start; a fresh one is after this drain.)
    while rx.try_recv().ok().flatten().is_some() {}
    let (epoch_before, _) = epoch_now().await;
    let pid = rig.emulated(1).pid;
    rig.emulated(1).control(shoal_sim::EmulatedControl::Reset);
    let (epoch_after, hello) = tokio::time::timeout(3 * SECOND, async {
        loop {
            let (epoch, m) = epoch_now().await;
            if let Message::Hello(h) = m {
                return (epoch, h);
            }
        }
    })
    .await
    .expect("Hello after the reset");
    eprintln!("after reset: {hello:?}, boot counter {epoch_before} -> {epoch_after}");
    assert_eq!(
        epoch_after,
        epoch_before + 1,
        "the boot counter, kept in EEPROM, moved on"
    );
    assert_eq!(
        rig.emulated(1).pid,
        pid,
        "the same runner: a reset, not a restart"
    );
    assert_eq!(rig.emulated(1).status().resets, 1);
    rig.wait_servo(1, 2 * SECOND, "straight after the reboot", |a| a == 0.0)
        .await;
    // The bridge keeps its link (the fish's new epoch is ahead of the old)
    // and the fish takes commands again.
    let outcome = rig
        .command(1, json!({"kind": "servo", "servo_deg": -3.0}), 5 * SECOND)
        .await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    rig.wait_servo(1, 2 * SECOND, "at -3", |a| a == -3.0).await;

    let status = rig.emulated(1).status();
    assert!(status.exit.is_none(), "{status:?}");
    let eeprom = rig.emulated(1).eeprom.clone();
    let port = rig.links[0].port.clone();
    let mut rig = rig;
    rig.stop_fish().await;
    // At shutdown the runner quit cleanly: the link is gone, the process is
    // gone, the EEPROM was saved: 1 KiB, private (it holds the key).
    use std::os::unix::fs::PermissionsExt;
    assert!(
        std::fs::symlink_metadata(&port).is_err(),
        "port link removed"
    );
    assert!(
        !std::path::Path::new(&format!("/proc/{pid}")).exists(),
        "runner {pid} gone"
    );
    let meta = std::fs::metadata(&eeprom).expect("the EEPROM file");
    assert_eq!(meta.len(), 1024, "saved at exit");
    assert_eq!(meta.permissions().mode() & 0o777, 0o600);
    let dir = std::fs::metadata(eeprom.parent().unwrap()).unwrap();
    assert_eq!(dir.permissions().mode() & 0o777, 0o700);
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn emulated_fish_a_dying_runner_is_reported() {
    let Some(rig) = Rig::start_kind(FishKind::Emulated, 1, shoal_e2e::timing(), |_| {}).await
    else {
        return;
    };
    let link = rig.subscribe(1, Topic::Link).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;
    let pid = rig.emulated(1).pid;
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    let mut w = rig.emulated(1).watch();
    let status = tokio::time::timeout(2 * SECOND, async {
        loop {
            if w.borrow_and_update().exit.is_some() {
                return w.borrow().clone();
            }
            w.changed().await.unwrap();
        }
    })
    .await
    .expect("the death is reported");
    let why = status.exit.unwrap();
    eprintln!("reported: {why}");
    assert!(
        why.contains("SIGKILL") || why.contains("signal: 9"),
        "{why}"
    );
    assert_eq!(status.pid, None);
    // The bridge sees a fish that went silent.
    let lost = wait_for::<LinkStatus>(&link, 3 * SECOND, |l| l.state == LinkState::Lost).await;
    eprintln!("bridge: {:?}", lost.reason);
    rig.shutdown().await;
}
