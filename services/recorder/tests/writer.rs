//! The MCAP writer on its own (no Zenoh): rotation, sequence numbers, failures.

use std::io::{self, Seek, SeekFrom, Write};
use std::path::Path;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use shoal_recorder::read::{for_each_message, info};
use shoal_recorder::writer::{Incoming, WriteSeek, Writer};
use shoal_recorder::{RecorderConfig, RecorderState, RecorderStatus};
use zenoh::bytes::Encoding;

fn sample<'a>(key: &'a str, enc: &'a Encoding, payload: &'a [u8], t: u64) -> Incoming<'a> {
    Incoming {
        key,
        encoding: enc,
        payload,
        timestamp_ns: Some(t),
        received_ns: t + 1,
    }
}

fn collect_reports() -> (
    shoal_recorder::writer::Report,
    Arc<Mutex<Vec<RecorderStatus>>>,
) {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let s = Arc::clone(&seen);
    (
        Box::new(move |st: &RecorderStatus| s.lock().unwrap().push(st.clone())),
        seen,
    )
}

fn mcap_files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    v.sort();
    v
}

#[test]
fn rotation_by_size_splits_without_gap_or_duplicate() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = RecorderConfig::new(dir.path());
    cfg.rotate_bytes = Some(20_000);
    cfg.chunk_bytes = 4096;
    let (report, _) = collect_reports();
    let mut w = Writer::new(
        cfg,
        shoal_recorder::open_file(),
        report,
        Arc::new(AtomicU64::new(0)),
    );
    let json = Encoding::APPLICATION_JSON;
    let raw = Encoding::APPLICATION_OCTET_STREAM;
    let now = Instant::now();
    let n = 3000u64;
    for i in 0..n {
        // Varied payloads, so zstd cannot squash them to nothing.
        let telemetry = format!(
            r#"{{"i":{i},"h":"{:x}"}}"#,
            i.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        );
        w.on_sample(
            sample("shoal/fish/1/servo", &json, telemetry.as_bytes(), 1_000 + i),
            now,
        );
        let frame = i.wrapping_mul(0x2545_F491_4F6C_DD1D).to_le_bytes();
        w.on_sample(
            sample("shoal/fish/1/radio/rx", &raw, &frame, 1_000 + i),
            now,
        );
    }
    let status = w.finish();
    assert_eq!(status.messages_written, 2 * n);
    assert_eq!(status.state, RecorderState::Stopped);
    let files = mcap_files(dir.path());
    assert!(files.len() >= 3, "rotated into {} files", files.len());
    assert_eq!(status.files, files.len() as u64);

    // Across the files, in name order, each channel's sequence runs 1, 2, 3, ...
    let mut next = std::collections::HashMap::<String, u32>::new();
    let mut total = 0;
    for f in &files {
        let i = info(f).unwrap();
        assert!(i.complete, "{f:?} was finished: {:?}", i.error);
        assert_eq!(i.schema_version, Some(shoal_proto::SCHEMA_VERSION), "{f:?}");
        let cut = for_each_message(f, |m| {
            let e = next.entry(m.channel.topic.clone()).or_insert(1);
            assert_eq!(m.sequence, *e, "{} in {f:?}", m.channel.topic);
            *e += 1;
            total += 1;
        })
        .unwrap();
        assert_eq!(cut, None);
    }
    // A file cut mid-write (a crash) still says its schema version, and the
    // recovered copy keeps it.
    let bytes = std::fs::read(&files[0]).unwrap();
    let cut_file = dir.path().join("cut.mcap");
    std::fs::write(&cut_file, &bytes[..bytes.len() / 2]).unwrap();
    let cut_info = info(&cut_file).unwrap();
    assert!(!cut_info.complete);
    assert_eq!(cut_info.schema_version, Some(shoal_proto::SCHEMA_VERSION));
    let recovered = dir.path().join("recovered.mcap");
    shoal_recorder::read::recover(&cut_file, &recovered).unwrap();
    assert_eq!(
        info(&recovered).unwrap().schema_version,
        Some(shoal_proto::SCHEMA_VERSION)
    );
    assert_eq!(total, 2 * n);
    assert_eq!(next["shoal/fish/1/servo"], n as u32 + 1);
}

/// A file that takes `room` bytes and then fails as a full disk does.
struct Full {
    room: usize,
    pos: u64,
}

impl Write for Full {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if buf.len() > self.room {
            return Err(io::Error::from_raw_os_error(28)); // ENOSPC
        }
        self.room -= buf.len();
        self.pos += buf.len() as u64;
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Seek for Full {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        if let SeekFrom::Start(p) = to {
            self.pos = p;
        }
        Ok(self.pos)
    }
}

#[test]
fn a_full_disk_is_reported_and_the_recorder_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = RecorderConfig::new(dir.path());
    cfg.flush_every = Duration::from_millis(10);
    cfg.chunk_bytes = 512;
    let opens = Arc::new(AtomicU64::new(0));
    let o = Arc::clone(&opens);
    let open: shoal_recorder::OpenFile = Box::new(move |path: &Path| {
        let n = o.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if n == 0 {
            Ok(Box::new(Full { room: 2000, pos: 0 }) as Box<dyn WriteSeek>)
        } else {
            (shoal_recorder::open_file())(path)
        }
    });
    let (report, seen) = collect_reports();
    let mut w = Writer::new(cfg, open, report, Arc::new(AtomicU64::new(0)));
    let json = Encoding::APPLICATION_JSON;
    let t0 = Instant::now();
    let payload =
        br#"{"fish":1,"first_tick":0,"period_s":0.02,"servo_deg":[1,2,3,4,5],"gap_ticks":0}"#;
    let mut i = 0;
    while seen
        .lock()
        .unwrap()
        .iter()
        .all(|s| s.state != RecorderState::Error)
    {
        w.on_sample(sample("shoal/fish/1/servo", &json, payload, i), t0);
        i += 1;
        assert!(i < 10_000, "the full disk was never reported");
    }
    let err = seen.lock().unwrap().last().unwrap().clone();
    assert!(
        err.error
            .as_deref()
            .unwrap_or("")
            .contains("No space left on device"),
        "{err:?}"
    );
    assert!(err.lost_write_error >= 1);
    // After the retry interval a new file opens and recording resumes.
    let later = t0 + Duration::from_millis(20);
    w.tick(later);
    w.on_sample(sample("shoal/fish/1/servo", &json, payload, i), later);
    let status = w.finish();
    assert_eq!(status.files, 2);
    assert!(status.error.is_some(), "the last error is kept");
    let files = mcap_files(dir.path());
    assert_eq!(files.len(), 1, "the full 'disk' was not a real file");
    assert_eq!(info(&files[0]).unwrap().messages, 1);
}

/// A stand-in for the twin service's lockstep model: a deterministic function
/// of the servo samples (the real one is hooked up in `shoal replay --twin`).
struct FakeTwin {
    id: shoal_proto::FishId,
    x_m: f64,
    bias: f64,
    telemetry_seen: u64,
}

fn fake_state(id: shoal_proto::FishId, tick: u64, x_m: f64) -> shoal_proto::messages::TwinSnapshot {
    shoal_proto::messages::TwinSnapshot {
        fish: id,
        t_s: tick as f64 * 0.02,
        tick,
        x_m,
        y_m: 0.5,
        heading_deg: 0.0,
        speed_m_s: 0.0,
        speed_bl_s: 0.0,
        yaw_rate_deg_s: 0.0,
        servo_deg: 0.0,
        phi_deg: 0.0,
        theta_deg: [0.0; 3],
        midline_m: vec![[0.0, 0.5]],
        strouhal: 0.0,
        reynolds: 0.0,
        froude_efficiency: 0.0,
        tail_amplitude_pp_m: 0.0,
        source: shoal_proto::messages::TwinSource::Confirmed,
        estimate: None,
        moment: None,
    }
}

impl shoal_recorder::replay::FishTwin for FakeTwin {
    fn on_telemetry(&mut self, _: &shoal_proto::messages::Telemetry) {
        self.telemetry_seen += 1;
    }
    fn on_servo(
        &mut self,
        b: &shoal_proto::messages::ServoBatch,
    ) -> Result<Vec<shoal_proto::messages::TwinSnapshot>, String> {
        for s in &b.servo_deg {
            self.x_m += s.to_radians().sin() * 1e-3 + self.bias;
        }
        Ok(vec![fake_state(self.id, b.first_tick + 4, self.x_m)])
    }
}

#[test]
fn the_twin_rerun_compares_bit_for_bit_fish_by_fish() {
    use shoal_proto::messages::ServoBatch;
    use shoal_proto::{FishId, Keys, Topic};
    use shoal_recorder::replay::{rerun_twin, FishTwin};

    // A log as the live system would write it: servo batches and the twin
    // states computed from them, for two fish.
    let dir = tempfile::tempdir().unwrap();
    let (report, _) = collect_reports();
    let mut w = Writer::new(
        RecorderConfig::new(dir.path()),
        shoal_recorder::open_file(),
        report,
        Arc::new(AtomicU64::new(0)),
    );
    let keys = Keys::default();
    let json = Encoding::APPLICATION_JSON;
    let now = Instant::now();
    let mut live: Vec<FakeTwin> = (1..=2)
        .map(|i| FakeTwin {
            id: FishId::new(i).unwrap(),
            x_m: 0.0,
            bias: 0.0,
            telemetry_seen: 0,
        })
        .collect();
    let mut t = 1u64;
    for k in 0..50u64 {
        for twin in live.iter_mut() {
            let batch = ServoBatch {
                fish: twin.id,
                first_tick: 5 * k,
                period_s: 0.02,
                servo_deg: (0..5)
                    .map(|j| ((5 * k + j) as f64 * 0.7).sin() * 20.0)
                    .collect(),
                gap_ticks: 0,
            };
            let b = serde_json::to_vec(&batch).unwrap();
            w.on_sample(sample(&keys.fish(twin.id, Topic::Servo), &json, &b, t), now);
            t += 1;
            for s in twin.on_servo(&batch).unwrap() {
                let p = serde_json::to_vec(&s).unwrap();
                w.on_sample(sample(&keys.fish(twin.id, Topic::Twin), &json, &p, t), now);
                t += 1;
            }
        }
    }
    w.finish();
    let files = mcap_files(dir.path());

    let same = rerun_twin(&files, &keys, |id| {
        Ok(Box::new(FakeTwin {
            id,
            x_m: 0.0,
            bias: 0.0,
            telemetry_seen: 0,
        }) as Box<dyn FishTwin>)
    })
    .unwrap();
    assert!(same.reproduced, "{same:#?}");
    assert_eq!(same.fish.len(), 2);
    assert!(same
        .fish
        .iter()
        .all(|f| f.identical == 50 && f.logged_states == 50));

    // One ulp of difference per step in fish 2 is found, and named.
    let off = rerun_twin(&files, &keys, |id| {
        Ok(Box::new(FakeTwin {
            id,
            x_m: 0.0,
            bias: if id.get() == 2 { 1e-19 } else { 0.0 },
            telemetry_seen: 0,
        }) as Box<dyn FishTwin>)
    })
    .unwrap();
    assert!(!off.reproduced);
    assert!(off.fish[0].reproduced, "fish 1 is unaffected");
    let m = off.fish[1].first_mismatch.as_ref().expect("fish 2 differs");
    assert_eq!(m.field, "/x_m");

    // A twin that cannot be made is reported for its fish, not a panic.
    let broken = rerun_twin(&files, &keys, |id| {
        if id.get() == 1 {
            Err("no parameters".to_string())
        } else {
            Ok(Box::new(FakeTwin {
                id,
                x_m: 0.0,
                bias: 0.0,
                telemetry_seen: 0,
            }) as Box<dyn FishTwin>)
        }
    })
    .unwrap();
    assert!(!broken.reproduced);
    assert!(broken.fish[0]
        .error
        .as_deref()
        .unwrap()
        .contains("no parameters"));
    assert!(broken.fish[1].reproduced);
}
