//! The recorder end to end: simulated fish, the real bridge, real Zenoh sessions
//! on loopback; a recorder in its own process for the crash tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{json, Value};
use shoal_e2e::{free_port, peer_connected_to, zenoh_pair, Rig};
use shoal_proto::messages::{
    CmdState, Estop, Mission, MissionRequest, MissionState, ObservedPose, TwinResidual,
    TwinSnapshot, TwinSource,
};
use shoal_proto::{FishId, Topic};
use shoal_recorder::read::{for_each_message, info, recover};
use shoal_recorder::replay::{replay, ReplayConfig};
use shoal_recorder::RecorderConfig;
use shoal_sim::ChannelConfig;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use zenoh::bytes::Encoding;
use zenoh::Session;

const SECOND: Duration = Duration::from_secs(1);

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    v.sort();
    v
}

async fn put_json(s: &Session, key: &str, v: &impl serde::Serialize) {
    s.put(key, serde_json::to_vec(v).unwrap())
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .unwrap();
}

fn twin_state(id: FishId, tick: u64) -> TwinSnapshot {
    TwinSnapshot {
        fish: id,
        t_s: tick as f64 * 0.02,
        tick,
        x_m: 0.5,
        y_m: 0.25,
        heading_deg: 12.0,
        speed_m_s: 0.1,
        speed_bl_s: 0.3,
        yaw_rate_deg_s: 0.0,
        servo_deg: 1.0,
        phi_deg: 2.0,
        theta_deg: [0.1, 0.2, 0.3],
        midline_m: vec![[0.5, 0.25], [0.4, 0.25]],
        strouhal: 0.4,
        reynolds: 2.0e5,
        froude_efficiency: 0.8,
        tail_amplitude_pp_m: 0.05,
        source: TwinSource::Confirmed,
        estimate: None,
        moment: None,
    }
}

/// Publish one message of every type the recorder has a schema for that the
/// bridge does not publish itself.
async fn publish_the_other_types(s: &Session, id: FishId) {
    let keys = shoal_proto::Keys::default();
    put_json(s, &keys.fish(id, Topic::Twin), &twin_state(id, 100)).await;
    let observed = ObservedPose {
        fish: id,
        t_s: 1.0,
        x_m: 0.5,
        y_m: 0.3,
        heading_deg: -170.0,
        source: "test".into(),
        quality: None,
    };
    put_json(s, &keys.fish(id, Topic::Observed), &observed).await;
    let residual = TwinResidual {
        fish: id,
        t_s: 1.0,
        position_error_m: 0.01,
        heading_error_deg: 1.5,
    };
    put_json(s, &keys.twin_residual(id), &residual).await;
    let mission = Mission {
        id: "m-1".into(),
        fish: id,
        request: MissionRequest::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
            duration_s: Some(3.0),
            distance_m: None,
        },
        state: MissionState::Running,
        reason: None,
        created_s: 1.0,
        started_s: Some(1.1),
        ended_s: None,
        group: None,
        plan: None,
        replans: 0,
    };
    put_json(s, &keys.fish(id, Topic::Mission), &mission).await;
    let scene = json!({"deletions": [], "entities": [{
        "timestamp": {"sec": 1, "nsec": 5}, "frame_id": "tank", "id": format!("fish-{id}"),
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [{"type": 0, "thickness": 0.01, "points": [{"x": 0, "y": 0, "z": 0}]}],
        "triangles": [], "texts": [], "models": []
    }]});
    put_json(s, &keys.fish(id, Topic::Scene), &scene).await;
    // A real checkpoint of a twin that has swum half a second.
    let mut lockstep = shoal_twin_service::lockstep::Lockstep::new(
        id,
        shoal_twin_service::TwinConfig::default().params,
        Default::default(),
    )
    .unwrap();
    let servo_deg = (0..25)
        .map(|i| 20.0 * (std::f64::consts::TAU * 2.0 * f64::from(i) * 0.02).sin())
        .collect();
    lockstep
        .on_servo(&shoal_proto::messages::ServoBatch {
            fish: id,
            first_tick: 100,
            period_s: 0.02,
            servo_deg,
            gap_ticks: 0,
        })
        .unwrap();
    let checkpoint = shoal_twin_service::service::ServiceCheckpoint {
        saved_s: 1.0,
        checkpoint: lockstep.checkpoint(),
    };
    put_json(s, &keys.twin_checkpoint(id), &checkpoint).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_multi_fish_session_holds_every_published_message() {
    let (mut rig, port) =
        Rig::start_listening(3, ChannelConfig::default(), shoal_e2e::timing()).await;
    // Restarted below, once the recorder and the source counter listen.
    rig.stop_bridge().await;
    let dir = tempfile::tempdir().unwrap();
    let rec_session = peer_connected_to(port, true).await;
    let mut cfg = RecorderConfig::new(dir.path());
    cfg.status_every = Duration::from_millis(500);
    let recorder = shoal_recorder::start(cfg, rec_session.clone())
        .await
        .unwrap();

    // The recorder hears the bridge's session once a probe reaches it.
    let deadline = Instant::now() + 10 * SECOND;
    while recorder.received() == 0 {
        rig.bridge_session
            .put("shoal/test/probe", "{}")
            .await
            .unwrap();
        assert!(
            Instant::now() < deadline,
            "the recorder never heard a probe"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    // Count at the source: a subscriber on the publishing session itself sees
    // every sample the bridge (and this test) publishes from now on.
    let counts = Arc::new(Mutex::new(BTreeMap::<String, u64>::new()));
    let c = Arc::clone(&counts);
    let counter = rig
        .bridge_session
        .declare_subscriber("shoal/**")
        .callback(move |s| {
            *c.lock()
                .unwrap()
                .entry(s.key_expr().as_str().to_string())
                .or_default() += 1;
        })
        .await
        .unwrap();
    rig.start_bridge(shoal_e2e::timing());
    tokio::time::sleep(SECOND).await;
    for id in 1..=3u8 {
        let key = rig.key(id, Topic::Cmd);
        rig.bridge_session
            .put(
                key,
                r#"{"kind":"swim","frequency_hz":2.0,"amplitude_deg":40.0}"#,
            )
            .await
            .unwrap();
    }
    // A command sent as a query (the missions service's way): its reply reaches
    // only the asker, but the bridge also puts the outcome, for the log.
    let asked = rig.command(2, json!({"kind": "stop"}), 5 * SECOND).await;
    assert_eq!(asked.state, CmdState::Acked, "{asked:?}");
    for i in 0..300 {
        put_json(&rig.bridge_session, "shoal/test/seq", &json!({"i": i})).await;
    }
    publish_the_other_types(&rig.bridge_session, FishId::new(2).unwrap()).await;
    tokio::time::sleep(2 * SECOND).await;
    let estop = Estop {
        source: "test".into(),
        reason: None,
    };
    put_json(&rig.bridge_session, "shoal/fleet/estop", &estop).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    rig.stop_bridge().await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    counter.undeclare().await.unwrap();
    let counted = counts.lock().unwrap().clone();
    // Let the last samples cross to the recorder, then finish the file.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let status = recorder.stop().await.unwrap();
    assert_eq!(status.dropped_queue_full, 0, "{status:?}");
    assert_eq!(status.lost_write_error, 0, "{status:?}");
    assert_eq!(
        status.without_timestamp, 0,
        "the recorder's session stamps every sample"
    );

    let files = mcap_files(dir.path());
    assert_eq!(files.len(), 1);
    let i = info(&files[0]).unwrap();
    assert!(i.complete, "{:?}", i.error);

    // Every message counted at the source is on record, key by key.
    let mut recorded = BTreeMap::<String, u64>::new();
    let mut validators = BTreeMap::<String, jsonschema::Validator>::new();
    let mut validated = BTreeMap::<String, u64>::new();
    let mut invalid = Vec::new();
    let mut last_time = BTreeMap::<String, u64>::new();
    let cut = for_each_message(&files[0], |m| {
        *recorded.entry(m.channel.topic.clone()).or_default() += 1;
        let t = last_time.entry(m.channel.topic.clone()).or_default();
        assert!(
            m.log_time >= *t,
            "log time goes forward on {}",
            m.channel.topic
        );
        *t = m.log_time;
        let Some(schema) = &m.channel.schema else {
            return;
        };
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let v = validators.entry(schema.name.clone()).or_insert_with(|| {
            let doc: Value = serde_json::from_slice(&schema.data).unwrap();
            jsonschema::validator_for(&doc).unwrap()
        });
        let msg: Value = serde_json::from_slice(&m.data).unwrap();
        if let Err(e) = v.validate(&msg) {
            invalid.push(format!(
                "{} on {}: {e}: {msg}",
                schema.name, m.channel.topic
            ));
        }
        *validated.entry(schema.name.clone()).or_default() += 1;
    })
    .unwrap();
    assert_eq!(cut, None);
    for (key, n) in &counted {
        if key == "shoal/recorder/status" || key == "shoal/test/probe" {
            continue;
        }
        assert_eq!(recorded.get(key), Some(n), "{key}: recorded vs published");
    }
    for fish in 1..=3 {
        for leaf in ["servo", "telemetry", "link", "radio/rx", "radio/tx"] {
            let key = format!("shoal/fish/{fish}/{leaf}");
            assert!(
                counted.get(&key).is_some_and(|n| *n > 3),
                "{key}: {counted:?}"
            );
        }
    }
    assert_eq!(recorded["shoal/test/seq"], 300);
    // Fish 2's outcomes: its swim (a put), superseded or acked, and the stop
    // asked as a query, acked; both on record with the CmdOutcome schema.
    assert!(
        recorded
            .get("shoal/fish/2/cmd/outcome")
            .is_some_and(|n| *n >= 2),
        "{recorded:?}"
    );

    // Schemas validate the messages they describe, for every type.
    assert!(invalid.is_empty(), "{invalid:#?}");
    for name in [
        "shoal.ServoBatch",
        "shoal.Telemetry",
        "shoal.LinkStatus",
        "shoal.Gait",
        "shoal.TwinSnapshot",
        "shoal.ObservedPose",
        "shoal.TwinResidual",
        "shoal.Mission",
        "shoal.Estop",
        "shoal.RecorderStatus",
        "shoal.CmdOutcome",
        "shoal.TwinCheckpoint",
        "foxglove.SceneUpdate",
    ] {
        assert!(
            validated.get(name).is_some_and(|n| *n > 0),
            "{name}: {validated:?}"
        );
    }
    // Radio frames are raw bytes on their own channels.
    let rx = i
        .channels
        .iter()
        .find(|c| c.topic == "shoal/fish/1/radio/rx")
        .unwrap();
    assert_eq!(rx.schema, None);
    assert_eq!(rx.message_encoding, "application/octet-stream");
    let _ = rec_session.close().await;
    rig.shutdown().await;
}

/// A Zenoh peer connecting to a recorder process listening on `port`.
async fn connect_to(port: u16) -> Session {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", r#""peer""#.to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("listen/endpoints", "[]".into()),
        ("connect/endpoints", format!(r#"["tcp/127.0.0.1:{port}"]"#)),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    zenoh::open(c).await.unwrap()
}

/// The recorder as a child process, and a session connected to it that has
/// seen its first status (so it is up and its subscriber declared). The caller
/// waits for the child.
#[allow(clippy::zombie_processes)]
async fn recorder_process(dir: &Path, flush_s: f64) -> (Child, Session) {
    let port = free_port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_shoal-test-record"))
        .args([
            dir.display().to_string(),
            port.to_string(),
            flush_s.to_string(),
        ])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + 15 * SECOND;
    loop {
        // The process may not listen yet: retry the connection.
        let s = connect_to(port).await;
        let status = s.declare_subscriber("shoal/recorder/status").await.unwrap();
        if tokio::time::timeout(SECOND, status.recv_async())
            .await
            .is_ok()
        {
            return (child, s);
        }
        let _ = s.close().await;
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the recorder process never reported");
        }
    }
}

/// Values of `i` on `shoal/test/seq` in `file`, in file order.
fn seq_values(file: &Path) -> (Vec<u64>, Option<String>) {
    let mut v = Vec::new();
    let cut = for_each_message(file, |m| {
        if m.channel.topic == "shoal/test/seq" {
            let j: Value = serde_json::from_slice(&m.data).unwrap();
            v.push(j["i"].as_u64().unwrap());
        }
    })
    .unwrap();
    (v, cut)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorder_killed_with_sigkill_keeps_all_but_the_last_flush_interval() {
    let dir = tempfile::tempdir().unwrap();
    let flush_s = 0.25;
    let (mut child, s) = recorder_process(dir.path(), flush_s).await;
    let t0 = Instant::now();
    let mut sent = Vec::new();
    let mut i = 0u64;
    while t0.elapsed() < Duration::from_millis(1500) {
        put_json(&s, "shoal/test/seq", &json!({"i": i})).await;
        sent.push(Instant::now());
        i += 1;
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    child.kill().unwrap(); // SIGKILL
    let killed = Instant::now();
    let _ = child.wait();
    let _ = s.close().await;

    let files = mcap_files(dir.path());
    assert_eq!(files.len(), 1);
    let (got, cut) = seq_values(&files[0]);
    assert!(cut.is_some(), "a killed recorder leaves no summary");
    assert!(!got.is_empty(), "flushed chunks survive the kill");
    // No hole: the messages read back are consecutive...
    let first = got[0];
    for (k, v) in got.iter().enumerate() {
        assert_eq!(*v, first + k as u64, "hole in the recovered messages");
    }
    // ... from the start (the recorder was up before the first put) ...
    assert!(first < 50, "first recovered message {first}");
    // ... to at most one flush interval (plus delivery slack) before the kill.
    let must = sent
        .iter()
        .filter(|t| **t + Duration::from_secs_f64(flush_s + 0.35) < killed)
        .count() as u64;
    let last = *got.last().unwrap();
    assert!(
        last + 1 >= must,
        "recovered up to {last}, but {must} were sent more than a flush interval before the kill"
    );

    // `log recover` rewrites them into a complete file.
    let out = dir.path().join("recovered.mcap.out");
    let r = recover(&files[0], &out).unwrap();
    assert!(r.input_error.is_some());
    let i = info(&out).unwrap();
    assert!(i.complete, "{:?}", i.error);
    assert_eq!(i.messages, r.messages);
    assert_eq!(seq_values(&out).0, got);
    assert!(recover(&files[0], &out).is_err(), "never overwrites");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_finishes_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (child, s) = recorder_process(dir.path(), 1.0).await;
    for i in 0..100 {
        put_json(&s, "shoal/test/seq", &json!({"i": i})).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{out:?}");
    let _ = s.close().await;
    let files = mcap_files(dir.path());
    let bytes = std::fs::read(&files[0]).unwrap();
    let summary = mcap::read::Summary::read(&bytes).unwrap();
    assert!(summary.is_some(), "summary and index written");
    let (got, cut) = seq_values(&files[0]);
    assert_eq!(cut, None);
    assert_eq!(got, (0..100).collect::<Vec<u64>>());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rotation_by_time_gives_consecutive_files_without_gap_or_duplicate() {
    let (a, b) = zenoh_pair().await;
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = RecorderConfig::new(dir.path());
    cfg.rotate_after = Some(Duration::from_millis(300));
    let rec = shoal_recorder::start(cfg, a.clone()).await.unwrap();
    let deadline = Instant::now() + 10 * SECOND;
    while rec.received() == 0 {
        b.put("shoal/test/probe", "{}").await.unwrap();
        assert!(Instant::now() < deadline);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let n = 600;
    for i in 0..n {
        put_json(&b, "shoal/test/seq", &json!({"i": i})).await;
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let status = rec.stop().await.unwrap();
    let files = mcap_files(dir.path());
    assert!(files.len() >= 3, "{} files", files.len());
    assert_eq!(status.files, files.len() as u64);
    let mut all = Vec::new();
    let mut seq = Vec::new();
    let mut prev_end = 0;
    for f in &files {
        let i = info(f).unwrap();
        assert!(i.complete);
        if let Some(start) = i.start_ns {
            assert!(start >= prev_end, "files follow each other in time");
            prev_end = i.end_ns.unwrap();
        }
        all.extend(seq_values(f).0);
        for_each_message(f, |m| {
            if m.channel.topic == "shoal/test/seq" {
                seq.push(m.sequence)
            }
        })
        .unwrap();
    }
    assert_eq!(all, (0..n).collect::<Vec<u64>>());
    assert_eq!(seq, (1..=n as u32).collect::<Vec<u32>>());
    let _ = a.close().await;
    let _ = b.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_republishes_with_the_original_timing() {
    // Record ten messages 100 ms apart.
    let (a, b) = zenoh_pair().await;
    let dir = tempfile::tempdir().unwrap();
    let rec = shoal_recorder::start(RecorderConfig::new(dir.path()), a.clone())
        .await
        .unwrap();
    let deadline = Instant::now() + 10 * SECOND;
    while rec.received() == 0 {
        b.put("shoal/test/probe", "{}").await.unwrap();
        assert!(Instant::now() < deadline);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for i in 0..10 {
        put_json(&b, "shoal/test/seq", &json!({"i": i})).await;
        b.put("shoal/fish/1/radio/rx", vec![0u8, 1, 2, i])
            .encoding(Encoding::APPLICATION_OCTET_STREAM)
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    rec.stop().await.unwrap();
    let files = mcap_files(dir.path());

    // Replay from a onto b at twice the speed, then as fast as possible.
    let sub = b.declare_subscriber("shoal/**").await.unwrap();
    let deadline = Instant::now() + 10 * SECOND;
    loop {
        a.put("shoal/test/probe", "{}").await.unwrap();
        if tokio::time::timeout(Duration::from_millis(50), sub.recv_async())
            .await
            .is_ok()
        {
            break;
        }
        assert!(Instant::now() < deadline, "b never heard a");
    }
    for speed in [Some(2.0), None] {
        while sub.try_recv().ok().flatten().is_some() {}
        let t0 = Instant::now();
        let report = replay(
            ReplayConfig {
                files: files.clone(),
                speed,
            },
            a.clone(),
            CancellationToken::new(),
            |_| {},
        )
        .await
        .unwrap();
        let wall = t0.elapsed().as_secs_f64();
        let (mut seq, mut frames) = (Vec::new(), Vec::new());
        while let Ok(Ok(s)) =
            tokio::time::timeout(Duration::from_millis(300), sub.recv_async()).await
        {
            match s.key_expr().as_str() {
                "shoal/test/seq" => {
                    assert_eq!(s.encoding(), &Encoding::APPLICATION_JSON);
                    let v: Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
                    seq.push(v["i"].as_u64().unwrap());
                }
                "shoal/fish/1/radio/rx" => {
                    assert_eq!(s.encoding(), &Encoding::APPLICATION_OCTET_STREAM);
                    frames.push(s.payload().to_bytes().to_vec());
                }
                _ => {}
            }
        }
        assert_eq!(seq, (0..10).collect::<Vec<u64>>(), "speed {speed:?}");
        let want: Vec<Vec<u8>> = (0..10u8).map(|i| vec![0, 1, 2, i]).collect();
        assert_eq!(frames, want, "raw frames byte for byte");
        match speed {
            // 0.9 s of log at 2x: 0.45 s.
            Some(_) => assert!((0.4..1.0).contains(&wall), "{wall} s, {report:?}"),
            None => assert!(wall < 0.35, "{wall} s"),
        }
    }
    let _ = a.close().await;
    let _ = b.close().await;
}

/// A recorder on `session` that has heard its first sample from `from`.
async fn recorder_hearing(
    dir: &Path,
    session: &Session,
    from: &Session,
) -> shoal_recorder::RecorderHandle {
    let rec = shoal_recorder::start(RecorderConfig::new(dir), session.clone())
        .await
        .unwrap();
    let deadline = Instant::now() + 10 * SECOND;
    while rec.received() == 0 {
        from.put("shoal/test/probe", "{}").await.unwrap();
        assert!(
            Instant::now() < deadline,
            "the recorder never heard the other session"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    rec
}

/// As fast as possible, a log of 12,000 messages arrives whole in a fresh
/// recorder, every run (replay's puts block on congestion instead of dropping).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_as_fast_as_possible_loses_nothing() {
    let (a, b) = zenoh_pair().await;
    let src = tempfile::tempdir().unwrap();
    let rec = recorder_hearing(src.path(), &a, &b).await;
    let n = 12_000u64;
    for i in 0..n {
        b.put(
            "shoal/test/seq",
            serde_json::to_vec(&json!({"i": i})).unwrap(),
        )
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    }
    let deadline = Instant::now() + 20 * SECOND;
    while rec.received() < n + 1 {
        assert!(
            Instant::now() < deadline,
            "the source log got {} of {n}",
            rec.received()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    rec.stop().await.unwrap();
    let files = mcap_files(src.path());
    let (logged, _) = seq_values(&files[0]);
    assert_eq!(
        logged,
        (0..n).collect::<Vec<u64>>(),
        "the source log is whole"
    );

    for run in 0..3 {
        let dst = tempfile::tempdir().unwrap();
        let rec = recorder_hearing(dst.path(), &b, &a).await;
        let before = rec.received();
        let report = replay(
            ReplayConfig {
                files: files.clone(),
                speed: None,
            },
            a.clone(),
            CancellationToken::new(),
            |_| {},
        )
        .await
        .unwrap();
        assert_eq!(report.put_errors, 0, "{report:?}");
        assert!(report.messages > n, "{report:?}");
        // The log's own recorder status is replayed too; wait for the data.
        let deadline = Instant::now() + 20 * SECOND;
        while rec.received() < before + n {
            assert!(
                Instant::now() < deadline,
                "run {run}: {} of {n} replayed messages arrived",
                rec.received() - before
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
        let status = rec.stop().await.unwrap();
        assert_eq!(status.dropped_queue_full, 0, "{status:?}");
        let (got, _) = seq_values(&mcap_files(dst.path())[0]);
        assert_eq!(
            got.len() as u64,
            n,
            "run {run}: replayed log has {} of {n}",
            got.len()
        );
        assert_eq!(got, logged, "run {run}: in order, none lost");
    }
    let _ = a.close().await;
    let _ = b.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_write_error_is_reported_on_zenoh() {
    let (a, b) = zenoh_pair().await;
    let status = b.declare_subscriber("shoal/recorder/status").await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = RecorderConfig::new(dir.path());
    cfg.flush_every = Duration::from_millis(200);
    // Every file open fails as on a full disk.
    let open: shoal_recorder::OpenFile =
        Box::new(|_: &Path| Err(std::io::Error::from_raw_os_error(28)));
    let rec = shoal_recorder::start_with(cfg, a.clone(), open)
        .await
        .unwrap();
    let deadline = Instant::now() + 10 * SECOND;
    let report = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let s = tokio::time::timeout(left, status.recv_async())
            .await
            .expect("an error status on Zenoh")
            .unwrap();
        let st: shoal_recorder::RecorderStatus =
            serde_json::from_slice(&s.payload().to_bytes()).unwrap();
        if st.state == shoal_recorder::RecorderState::Error {
            break st;
        }
    };
    let e = report.error.unwrap();
    assert!(e.contains("No space left on device"), "{e}");
    assert!(
        e.contains(&dir.path().display().to_string()),
        "names the file: {e}"
    );
    // Samples that cannot be written are counted, not silently dropped.
    for _ in 0..20 {
        b.put("shoal/test/seq", "{}").await.unwrap();
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let last = rec.stop().await.unwrap();
    assert_eq!(last.state, shoal_recorder::RecorderState::Error);
    assert!(last.lost_write_error > 0, "{last:?}");
    let _ = a.close().await;
    let _ = b.close().await;
}
