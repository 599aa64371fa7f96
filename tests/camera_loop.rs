//! Camera in the loop (issue 17): simulated fish filmed by the simulated
//! world's overhead camera into a real FIFO, `shoal track`'s service reading
//! it and publishing `observed` on Zenoh, a fish commanded through the bridge
//! and swimming meanwhile. Nothing publishes `observed` but the tracker.

use std::time::{Duration, Instant};

use serde_json::json;
use shoal_e2e::{timing, wait_for, Rig};
use shoal_proto::messages::{CmdState, ObservedPose, SimTruth};
use shoal_proto::{Keys, Topic};
use shoal_sim::world_camera::{colour_of, mounted, WorldCameraConfig};
use shoal_sim::ChannelConfig;
use shoal_track::service::{TrackServiceConfig, TrackerStatus};
use shoal_track::{FishMarkers, TrackerConfig};
use tokio_util::sync::CancellationToken;

const TANK: [f64; 2] = [2.0, 1.0];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tracker_sees_swimming_fish_through_the_simulated_camera() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("camera.y4m");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success(), "mkfifo {}", fifo.display());
    let camera = mounted(TANK);
    let rig = Rig::start_filmed(
        2,
        ChannelConfig::default(),
        timing(),
        shoal_sim::PhysicsConfig::default(),
        WorldCameraConfig {
            path: fifo.clone(),
            rate_hz: 25,
            camera: camera.clone(),
            tank_m: TANK,
            seed: 5,
        },
    )
    .await;
    // The operator's calibration: the nine points where this camera shows them.
    let (fitted, fit) =
        shoal_track::camera::fit(&shoal_track::camera::calibration_of(&camera, TANK)).unwrap();
    assert!(fit.rms_mm < 0.5, "{fit:?}");
    let fish: Vec<FishMarkers> = [1u8, 2]
        .iter()
        .map(|&i| {
            let id = shoal_proto::FishId::new(i).unwrap();
            FishMarkers {
                id,
                colour: colour_of(id).1,
            }
        })
        .collect();
    let observed = rig.subscribe(1, Topic::Observed).await;
    let observed2 = rig.subscribe(2, Topic::Observed).await;
    let truth = shoal_e2e::subscribe_key(
        &rig.client,
        Keys::default().sim_truth(shoal_proto::FishId::new(1).unwrap()),
    )
    .await;
    let status = shoal_e2e::subscribe_key(&rig.client, Keys::default().tracker_status()).await;
    let stop = CancellationToken::new();
    let tracker = tokio::spawn(shoal_track::service::run(
        TrackServiceConfig {
            input: fifo.clone(),
            camera: fitted,
            fish,
            tracker: TrackerConfig::default(),
            keys: Keys::default(),
            calibration_rms_mm: Some(fit.rms_mm),
        },
        rig.client.clone(),
        stop.clone(),
    ));

    // Both fish are seen where they are, by the tracker.
    let first = wait_for::<ObservedPose>(&observed2, Duration::from_secs(20), |_| true).await;
    assert_eq!(first.source, "shoal-track");
    assert!(first.quality.is_some_and(|q| q > 0.5), "{first:?}");
    assert!(
        (first.x_m - 0.3).abs() < 0.01 && (first.y_m - 2.0 / 3.0).abs() < 0.01,
        "{first:?}"
    );

    let swim = json!({"kind": "swim", "frequency_hz": 2.0, "amplitude_deg": 40.0});
    let outcome = rig.command(1, swim, Duration::from_secs(5)).await;
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");

    // 3 s of swimming, and at least 50 frames seen: each observed pose
    // against the truth around its time (the truth is the physics at 30 Hz;
    // interpolated between the two samples that bracket the frame). On a
    // loaded machine the tracker keeps up with fewer frames (14 in 3 s was
    // seen), so it is given up to 20 s to see 50.
    let mut truths: Vec<SimTruth> = Vec::new();
    let mut seen: Vec<ObservedPose> = Vec::new();
    let start = Instant::now();
    let enough =
        |seen: &Vec<ObservedPose>| start.elapsed() >= Duration::from_secs(3) && seen.len() >= 50;
    while !enough(&seen) && start.elapsed() < Duration::from_secs(20) {
        tokio::select! {
            s = truth.recv_async() => if let Ok(s) = s {
                if let Ok(t) = serde_json::from_slice::<SimTruth>(&s.payload().to_bytes()) { truths.push(t); }
            },
            s = observed.recv_async() => if let Ok(s) = s {
                if let Ok(o) = serde_json::from_slice::<ObservedPose>(&s.payload().to_bytes()) { seen.push(o); }
            },
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
        }
    }
    let mut errors = Vec::new();
    for o in &seen {
        let Some(k) = truths
            .windows(2)
            .position(|w| w[0].t_s <= o.t_s && o.t_s <= w[1].t_s)
        else {
            continue;
        };
        let (a, b) = (&truths[k], &truths[k + 1]);
        let u = (o.t_s - a.t_s) / (b.t_s - a.t_s).max(1e-6);
        let (x, y) = (a.x_m + u * (b.x_m - a.x_m), a.y_m + u * (b.y_m - a.y_m));
        errors.push(1000.0 * (o.x_m - x).hypot(o.y_m - y));
    }
    errors.sort_by(f64::total_cmp);
    let moved = truths.last().unwrap().x_m - truths.first().unwrap().x_m;
    assert!(moved > 0.2, "fish 1 swam {moved:.2} m");
    assert!(
        errors.len() >= 40,
        "{} poses paired with the truth of {} seen",
        errors.len(),
        seen.len()
    );
    let p95 = errors[(errors.len() * 95) / 100 - 1];
    eprintln!(
        "camera in the loop: {} poses while swimming {moved:.2} m; against the truth p50 {:.1} mm, p95 {p95:.1} mm",
        errors.len(),
        errors[errors.len() / 2]
    );
    // The sim stamps its truth with the time it was published, not the time
    // of the step it shows (up to 20 ms before): at 0.3 m/s that alone is
    // up to 6 mm. The tracker's own error is in services/track/tests.
    assert!(p95 < 10.0, "p95 {p95:.1} mm");

    let s = wait_for::<TrackerStatus>(&status, Duration::from_secs(3), |s| s.frames > 10).await;
    assert!(s.fish.iter().all(|f| f.state == "tracked"), "{s:?}");
    // It is tracking (the rate it keeps up is a benchmark's, not a test's:
    // BENCHMARKS.md, "The overhead camera").
    assert!(s.fps > 0.5, "{s:?}");
    stop.cancel();
    let last = tokio::time::timeout(Duration::from_secs(5), tracker)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    // Every pose seen came from a frame it read (the loop above waited for 50).
    assert!(last.frames >= seen.len() as u64, "{last:?}");
    rig.shutdown().await;
}
