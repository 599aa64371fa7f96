//! Recorder throughput (BENCHMARKS.md, "Recorder"):
//!
//! 1. the MCAP writer alone on one thread: a 100-fish traffic mix of real
//!    payloads, as fast as it goes: messages/s, payload MB/s, file MB/s;
//! 2. through Zenoh: two peers on loopback TCP, 100 fish at default rates for
//!    a few seconds, the recorder in the other session: published vs recorded
//!    (must be equal: zero loss), drops, and the recorder thread's CPU time;
//! 3. through Zenoh, flat out: one publisher as fast as it can, to see where
//!    the recorder drops (it counts drops rather than blocking Zenoh).
//!
//! `cargo bench -p shoal-recorder --bench record` (add `-- --seconds 10`).

use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::{Duration, Instant};

use shoal_proto::messages::{
    LinkState, LinkStatus, ServoBatch, Telemetry, TwinSnapshot, TwinSource,
};
use shoal_proto::wire::GaitKind;
use shoal_proto::{FishId, Keys, Topic};
use shoal_recorder::read::info;
use shoal_recorder::writer::{Incoming, Writer};
use shoal_recorder::RecorderConfig;
use zenoh::bytes::Encoding;

/// One fish's traffic at default rates, per second: (topic, rate, payload).
fn fish_traffic(id: FishId, tick: u64) -> Vec<(Topic, u32, Vec<u8>, bool)> {
    let servo = ServoBatch {
        fish: id,
        first_tick: tick,
        period_s: 0.02,
        servo_deg: vec![12.3, 14.1, 15.6, 16.8, 17.5],
        gap_ticks: 0,
    };
    let telemetry = Telemetry {
        fish: id,
        received_s: 1.7e9 + tick as f64 * 0.02,
        tick,
        gait: GaitKind::Swim,
        acked_gait: Some(shoal_proto::Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        }),
        failsafe: false,
        battery_v: 7.84,
        fish_crc_errors: 0,
        fish_mac_rejects: 0,
        fish_replay_rejects: 0,
        servo_deg: servo.servo_deg.clone(),
    };
    let link = LinkStatus {
        fish: id,
        state: LinkState::Up,
        reason: None,
        port: format!("/dev/ttyUSB{id}"),
        counters: shoal_proto::messages::LinkCounters {
            frames_rx: tick,
            frames_tx: tick / 2,
            bytes_rx: tick * 31,
            bytes_tx: tick * 9,
            frames_lost: 0,
            framing_errors: 0,
            crc_errors: 0,
            mac_rejects: 0,
            replay_rejects: 0,
            malformed: 0,
            cmds_sent: 3,
            cmds_acked: 3,
            cmds_failed: 0,
            retries: 0,
            port_opens: 1,
            hellos: 1,
        },
        last_heard_s: Some(1.7e9),
        last_hello_s: None,
        t_s: 1.7e9,
    };
    let twin = TwinSnapshot {
        fish: id,
        t_s: tick as f64 * 0.02,
        tick,
        x_m: 1.234_567_891,
        y_m: 0.456_789_123,
        heading_deg: 33.333_333,
        speed_m_s: 0.61,
        speed_bl_s: 1.97,
        yaw_rate_deg_s: 1.5,
        servo_deg: 17.5,
        phi_deg: 35.1,
        theta_deg: [3.1, 6.2, 9.3],
        midline_m: (0..10).map(|i| [1.0 + 0.03 * i as f64, 0.45]).collect(),
        strouhal: 0.41,
        reynolds: 2.1e5,
        froude_efficiency: 0.86,
        tail_amplitude_pp_m: 0.061,
        source: TwinSource::Confirmed,
        estimate: None,
        moment: None,
    };
    let j = |v: &dyn Erased| v.json();
    let frame: Vec<u8> = (0..29u8).map(|b| b.wrapping_mul(37) ^ tick as u8).collect();
    vec![
        (Topic::Servo, 10, j(&servo), true),
        (Topic::Telemetry, 10, j(&telemetry), true),
        (Topic::Link, 1, j(&link), true),
        (Topic::Twin, 10, j(&twin), true),
        (Topic::RadioRx, 10, frame.clone(), false),
        (Topic::RadioTx, 4, frame[..16].to_vec(), false),
    ]
}

trait Erased {
    fn json(&self) -> Vec<u8>;
}
impl<T: serde::Serialize> Erased for T {
    fn json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap()
    }
}

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn writer_alone(seconds: f64) {
    let dir = tempfile::tempdir().unwrap();
    let keys = Keys::default();
    let mut cfg = RecorderConfig::new(dir.path());
    cfg.rotate_bytes = None;
    let mut w = Writer::new(
        cfg,
        shoal_recorder::open_file(),
        Box::new(|_| {}),
        Arc::new(AtomicU64::new(0)),
    );
    let json = Encoding::APPLICATION_JSON;
    let raw = Encoding::APPLICATION_OCTET_STREAM;
    // One second of 100 fish, replayed in a loop with advancing times.
    let mut batch = Vec::new();
    for f in 1..=100u8 {
        let id = FishId::new(f).unwrap();
        for (topic, rate, payload, is_json) in fish_traffic(id, 1000 + u64::from(f)) {
            for _ in 0..rate {
                batch.push((keys.fish(id, topic), payload.clone(), is_json));
            }
        }
    }
    let t0 = Instant::now();
    let (mut n, mut bytes, mut t) = (0u64, 0u64, 1_700_000_000_000_000_000u64);
    while t0.elapsed().as_secs_f64() < seconds {
        let now = Instant::now();
        for (key, payload, is_json) in &batch {
            t += 10_000;
            w.on_sample(
                Incoming {
                    key,
                    encoding: if *is_json { &json } else { &raw },
                    payload,
                    timestamp_ns: Some(t),
                    received_ns: t,
                },
                now,
            );
            n += 1;
            bytes += payload.len() as u64;
        }
        w.tick(Instant::now());
    }
    let status = w.finish();
    let dt = t0.elapsed().as_secs_f64();
    let file = std::fs::read_dir(dir.path())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let on_disk = std::fs::metadata(&file).unwrap().len();
    assert_eq!(status.messages_written, n);
    println!(
        "writer alone (one thread, zstd, 100-fish mix, {} msgs per fish-second): {:.0} msg/s, payload {:.1} MB/s, file {:.1} MB/s (compression {:.1}x)",
        batch.len() / 100,
        n as f64 / dt,
        bytes as f64 / dt / 1e6,
        on_disk as f64 / dt / 1e6,
        bytes as f64 / on_disk as f64
    );
    println!(
        "{}",
        serde_json::json!({"bench": "writer_alone", "messages": n, "seconds": dt,
            "msg_per_s": n as f64 / dt, "payload_mb_per_s": bytes as f64 / dt / 1e6,
            "file_mb_per_s": on_disk as f64 / dt / 1e6})
    );
}

async fn pair() -> (zenoh::Session, zenoh::Session) {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let conf = |listen: bool| {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", r#""peer""#).unwrap();
        c.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        c.insert_json5("scouting/gossip/enabled", "false").unwrap();
        if listen {
            c.insert_json5("listen/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
                .unwrap();
            shoal_recorder::enable_timestamping(&mut c).unwrap();
        } else {
            c.insert_json5("listen/endpoints", "[]").unwrap();
            c.insert_json5("connect/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
                .unwrap();
        }
        c
    };
    let rec = zenoh::open(conf(true)).await.unwrap();
    let publ = zenoh::open(conf(false)).await.unwrap();
    (rec, publ)
}

fn thread_cpu_s(name: &str) -> f64 {
    // Sum utime+stime of this process's threads with that name (Linux /proc).
    let mut total = 0.0;
    let tick = 100.0; // USER_HZ
    if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
        for t in dir.flatten() {
            let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
            if comm.trim() != name {
                continue;
            }
            let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
            let after = stat.rsplit(')').next().unwrap_or("");
            let f: Vec<&str> = after.split_whitespace().collect();
            if f.len() > 13 {
                let u: f64 = f[11].parse().unwrap_or(0.0);
                let s: f64 = f[12].parse().unwrap_or(0.0);
                total += (u + s) / tick;
            }
        }
    }
    total
}

async fn through_zenoh(seconds: f64, flat_out: bool) {
    let dir = tempfile::tempdir().unwrap();
    let (rec_session, publ) = pair().await;
    let mut cfg = RecorderConfig::new(dir.path());
    cfg.rotate_bytes = None;
    let rec = shoal_recorder::start(cfg, rec_session.clone())
        .await
        .unwrap();
    while rec.received() == 0 {
        publ.put("shoal/bench/probe", "{}").await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let keys = Keys::default();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut published = 0u64;
    let received_before = rec.received();
    let t0 = Instant::now();
    let cpu0 = thread_cpu_s("shoal-recorder");
    if flat_out {
        let payload = fish_traffic(FishId::new(1).unwrap(), 7)[0].2.clone();
        let key = keys.fish(FishId::new(1).unwrap(), Topic::Servo);
        let p = publ
            .declare_publisher(key)
            .encoding(Encoding::APPLICATION_JSON)
            .await
            .unwrap();
        while t0.elapsed().as_secs_f64() < seconds {
            for _ in 0..1000 {
                p.put(payload.clone()).await.unwrap();
                published += 1;
            }
        }
    } else {
        // 100 fish at default rates, in 10 ms slots.
        let mut pubs = Vec::new();
        for f in 1..=100u8 {
            let id = FishId::new(f).unwrap();
            for (topic, rate, payload, is_json) in fish_traffic(id, 1000) {
                let enc = if is_json {
                    Encoding::APPLICATION_JSON
                } else {
                    Encoding::APPLICATION_OCTET_STREAM
                };
                let p = publ
                    .declare_publisher(keys.fish(id, topic))
                    .encoding(enc)
                    .await
                    .unwrap();
                pubs.push((p, rate, payload));
            }
        }
        let slots = (seconds * 100.0) as u64;
        for slot in 0..slots {
            for (i, (p, rate, payload)) in pubs.iter().enumerate() {
                // rate per second over 100 slots, staggered by publisher.
                let per = 100 / u64::from(*rate);
                if (slot + i as u64) % per == 0 {
                    p.put(payload.clone()).await.unwrap();
                    published += 1;
                }
            }
            let due = t0 + Duration::from_millis(10 * (slot + 1));
            tokio::time::sleep_until(due.into()).await;
        }
    }
    let pub_s = t0.elapsed().as_secs_f64();
    // Let the recorder drain.
    let want = received_before + published;
    let drain = Instant::now();
    while rec.received() < want && drain.elapsed() < Duration::from_secs(5) {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let cpu = thread_cpu_s("shoal-recorder") - cpu0;
    let status = rec.stop().await.unwrap();
    let file = std::fs::read_dir(dir.path())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let i = info(&file).unwrap();
    let recorded: u64 = i
        .channels
        .iter()
        .filter(|c| c.topic.starts_with("shoal/fish/"))
        .map(|c| c.messages)
        .sum();
    let name = if flat_out {
        "zenoh_flat_out"
    } else {
        "zenoh_100_fish"
    };
    println!(
        "{name}: published {published} in {pub_s:.1} s ({:.0} msg/s); recorded {recorded}; dropped (queue full) {}; lost {}; recorder thread CPU {:.2} s = {:.1}% of one core; file {:.2} MB",
        published as f64 / pub_s,
        status.dropped_queue_full,
        published - recorded.min(published),
        cpu,
        100.0 * cpu / pub_s,
        std::fs::metadata(&file).unwrap().len() as f64 / 1e6
    );
    println!(
        "{}",
        serde_json::json!({"bench": name, "published": published, "recorded": recorded,
            "seconds": pub_s, "msg_per_s": published as f64 / pub_s,
            "dropped_queue_full": status.dropped_queue_full,
            "recorder_thread_cpu_s": cpu})
    );
    let _ = publ.close().await;
    let _ = rec_session.close().await;
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` passes nothing useful.
    let seconds = arg("--seconds", 5.0);
    writer_alone(seconds);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(through_zenoh(seconds, false));
    rt.block_on(through_zenoh(seconds, true));
}
