//! The twin service end to end: simulated fish with physics and an overhead
//! tracker on PTYs, the real bridge, the twin service on another Zenoh peer.
//! What needs that I/O is here (the servo stream over Zenoh, a restart from
//! disk and a storage, the emulated Nano); the twin's behaviour (placement
//! where the camera sees the fish, the walls, prediction through a radio
//! silence, the estimator against open loop) runs on the virtual fleet over
//! several seeds (scenario/tests/fleet.rs).

use std::time::Duration;

use serde_json::json;
use shoal_e2e::{capture, wait_for, Rig, TwinService};
use shoal_proto::messages::{
    CmdState, LinkState, LinkStatus, ObservedPose, ServoBatch, Telemetry, TwinPlacement,
    TwinResidual, TwinSnapshot, TwinSource,
};
use shoal_proto::{FishId, Topic};
use shoal_sim::{ChannelConfig, Control};
use shoal_twin_service::{Lockstep, ServiceCheckpoint, TwinConfig};
use tokio::time::Instant;

const SECOND: Duration = Duration::from_secs(1);

/// Faster than the fish can swim: the prototype's best is 2.15 BL/s = 0.67 m/s
/// (3 Hz, 60 deg). Bounds every jump of the twin's published pose.
const V_MAX_M_S: f64 = 1.0;

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

async fn swim(rig: &Rig, frequency_hz: f64, amplitude_deg: f64) {
    let o = rig
        .command(
            1,
            json!({"kind": "swim", "frequency_hz": frequency_hz, "amplitude_deg": amplitude_deg}),
            5 * SECOND,
        )
        .await;
    assert_eq!(o.state, CmdState::Acked, "{o:?}");
}

async fn stop(rig: &Rig) {
    let o = rig.command(1, json!({"kind": "stop"}), 5 * SECOND).await;
    assert_eq!(o.state, CmdState::Acked, "{o:?}");
}

async fn link_up(rig: &Rig) {
    let link = rig.subscribe(1, Topic::Link).await;
    wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;
}

/// Everything on `sub` so far, decoded, without waiting.
fn drain<T: serde::de::DeserializeOwned>(sub: &shoal_e2e::Sub) -> Vec<T> {
    let mut v = Vec::new();
    while let Ok(Some(s)) = sub.try_recv() {
        if let Ok(t) = serde_json::from_slice(&s.payload().to_bytes()) {
            v.push(t);
        }
    }
    v
}

/// (a) The twin (default parameters) tracks a fish with 5% more surge drag, 4%
/// more cross-flow drag, a 4% stiffer tail and servo errors: with the same servo
/// stream that fish swims 3.8% less far (`shoal_sim::physics` unit test). The
/// tolerance, 10% of the distance plus 3 cm (tracker noise, heading drift from
/// the servo's errors), is about 2.5 times that model error: a twin that did not
/// track (a lost gait, a wrong gap fill, a 20% speed error) fails it.
/// 4.5 s at 2 Hz, 40 deg is ~1.5 m: the fish stays inside the 2 m tank.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_swim_moves_the_twin_about_as_far_as_the_fish_swam() {
    swim_and_track(shoal_e2e::FishKind::Rust).await
}

/// The same with the fish's real firmware on an emulated Nano: its servo
/// pulses step the same physics, its telemetry the twin.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_twin_tracks_an_emulated_nano_as_it_tracks_a_rust_fish() {
    swim_and_track(shoal_e2e::FishKind::Emulated).await
}

async fn swim_and_track(kind: shoal_e2e::FishKind) {
    let Some(rig) = Rig::start_kind(kind, 1, shoal_e2e::timing(), |_| {}).await else {
        return;
    };
    let twin = TwinService::start(TwinConfig::default(), rig.client.clone());
    let twin_sub = rig.subscribe(1, Topic::Twin).await;
    let observed = rig.subscribe(1, Topic::Observed).await;
    let residual =
        shoal_e2e::subscribe_key(&rig.client, rig.keys.twin_residual(FishId::new(1).unwrap()))
            .await;
    link_up(&rig).await;
    let t0 = wait_for::<TwinSnapshot>(&twin_sub, 5 * SECOND, |_| true).await;
    let o0 = wait_for::<ObservedPose>(&observed, 5 * SECOND, |_| true).await;

    swim(&rig, 2.0, 40.0).await;
    tokio::time::sleep(Duration::from_millis(4500)).await;
    stop(&rig).await;
    // Coast to rest (the speed decays in well under 2 s).
    tokio::time::sleep(Duration::from_millis(2000)).await;

    let t1 = drain::<TwinSnapshot>(&twin_sub).pop().expect("twin states");
    let o1 = drain::<ObservedPose>(&observed)
        .pop()
        .expect("observations");
    let truth = rig.pose(1);
    let d_twin = dist((t0.x_m, t0.y_m), (t1.x_m, t1.y_m));
    let d_obs = dist((o0.x_m, o0.y_m), (o1.x_m, o1.y_m));
    let residuals = drain::<TwinResidual>(&residual);
    let max_res = residuals
        .iter()
        .map(|r| r.position_error_m)
        .fold(0.0, f64::max);
    println!(
        "{kind:?}: twin swam {d_twin:.3} m, the fish (observed) {d_obs:.3} m (true end {:.3}, {:.3}); \
         twin end {:.3}, {:.3}; {} residuals, largest {max_res:.3} m",
        truth.x_m,
        truth.y_m,
        t1.x_m,
        t1.y_m,
        residuals.len()
    );
    assert_eq!(t1.source, TwinSource::Confirmed);
    assert!(d_obs > 0.5, "the fish swam: {d_obs} m");
    assert!(
        (d_twin - d_obs).abs() <= 0.10 * d_obs + 0.03,
        "twin {d_twin} m vs observed {d_obs} m"
    );
    assert!(
        residuals.len() > 100,
        "residuals published: {}",
        residuals.len()
    );
    twin.stop().await;
    rig.shutdown().await;
}

/// (b) Re-running the recorded servo and telemetry stream (captured from Zenoh
/// in arrival order, with 3% byte loss for a while so some reports are lost and
/// filled) through a fresh lockstep reproduces the published confirmed states
/// byte for byte. The fresh lockstep starts at the default pose and applies the
/// placement the service published (it put the twin where the tracker saw the
/// fish) before the batch it preceded, as `shoal replay --twin` does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_states_recomputed_from_the_servo_stream_are_bit_identical() {
    let rig = Rig::start_tracked(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let dir = tempfile::tempdir().unwrap();
    let servo_key = rig.keys.every_fish(Topic::Servo);
    let telemetry_key = rig.keys.every_fish(Topic::Telemetry);
    let twin_key = rig.keys.every_twin_confirmed();
    let placed_key = rig.keys.twin_placed(FishId::new(1).unwrap());
    let assimilated_key = rig.keys.twin_assimilated(FishId::new(1).unwrap());
    let (_subs, mut rx) = capture(
        &rig.client,
        &[
            telemetry_key.clone(),
            servo_key.clone(),
            twin_key.clone(),
            placed_key.clone(),
            assimilated_key.clone(),
        ],
    )
    .await;
    let config = TwinConfig {
        state_dir: Some(dir.path().to_path_buf()),
        ..TwinConfig::default()
    };
    let twin = TwinService::start(config.clone(), rig.client.clone());
    link_up(&rig).await;
    swim(&rig, 2.0, 30.0).await;
    tokio::time::sleep(1500 * Duration::from_millis(1)).await;
    let lossy = ChannelConfig {
        loss: 0.03,
        ..ChannelConfig::default()
    };
    rig.fish(1).control(Control::SetChannel(lossy));
    tokio::time::sleep(2 * SECOND).await;
    rig.fish(1)
        .control(Control::SetChannel(ChannelConfig::default()));
    tokio::time::sleep(SECOND).await;
    twin.stop().await;

    let saved: ServiceCheckpoint =
        serde_json::from_slice(&std::fs::read(dir.path().join("fish-1.json")).unwrap()).unwrap();
    let service = Lockstep::restore(saved.checkpoint).unwrap();
    let origin = service.origin_tick().expect("the service stepped samples");

    let mut replay = Lockstep::with_options(
        FishId::new(1).unwrap(),
        config.params.clone(),
        config.default_start,
        config.options,
    )
    .unwrap();
    // The placements first (a replay reads them from the whole log).
    let captured: Vec<(String, Vec<u8>)> = std::iter::from_fn(|| rx.try_recv().ok()).collect();
    let mut placements: std::collections::VecDeque<TwinPlacement> = captured
        .iter()
        .filter(|(k, _)| *k == placed_key)
        .map(|(_, b)| serde_json::from_slice(b).unwrap())
        .collect();
    assert!(!placements.is_empty(), "the tracker placed the twin");
    // The estimator's observations: recorded inputs too, applied at their ticks.
    let mut assimilations: std::collections::VecDeque<shoal_proto::messages::TwinAssimilation> =
        captured
            .iter()
            .filter(|(k, _)| *k == assimilated_key)
            .map(|(_, b)| serde_json::from_slice(b).unwrap())
            .collect();
    assert!(
        assimilations.len() > 30,
        "the tracker corrected the twin: {}",
        assimilations.len()
    );
    let mut started = false;
    let mut replayed = Vec::new();
    let mut published = Vec::new();
    for (key, bytes) in captured {
        if key.ends_with("/servo") {
            let b: ServoBatch = serde_json::from_slice(&bytes).unwrap();
            started |= b.first_tick == origin;
            if started {
                replay.apply_placements_before(&mut placements, &b);
                replay.apply_assimilations_before(&mut assimilations, &b);
                for s in replay.on_servo(&b).unwrap() {
                    replayed.push(serde_json::to_vec(&s).unwrap());
                }
            }
        } else if key.ends_with("/telemetry") {
            if started {
                replay.on_telemetry(&serde_json::from_slice::<Telemetry>(&bytes).unwrap());
            }
        } else if key == placed_key || key == assimilated_key {
            // applied at its tick, above
        } else {
            let s: TwinSnapshot = serde_json::from_slice(&bytes).unwrap();
            if s.source == TwinSource::Confirmed {
                published.push(bytes);
            }
        }
    }
    let (_, filled) = service.samples();
    assert_eq!(replay.placed(), service.placed(), "placed at the same pose");
    println!(
        "{} confirmed states published, {} replayed; {filled} samples filled in gaps",
        published.len(),
        replayed.len()
    );
    // 4.5 s at 25 Hz, less what the lossy second drops and the start-up: ~80.
    // 50 keeps the comparison meaningful without depending on timing.
    assert!(published.len() > 50, "published {}", published.len());
    assert!(replayed.len() >= published.len());
    for (i, (p, r)) in published.iter().zip(&replayed).enumerate() {
        assert!(
            p == r,
            "state {i} differs:\npublished {}\nreplayed  {}",
            String::from_utf8_lossy(p),
            String::from_utf8_lossy(r)
        );
    }
    rig.shutdown().await;
}

/// A stand-in for a Zenoh storage (zenohd's storage manager): keeps the last
/// sample of every twin checkpoint and answers queries with them.
fn storage(session: zenoh::Session, key: String) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let sub = session.declare_subscriber(&key).await.unwrap();
        let q = session.declare_queryable(&key).await.unwrap();
        let mut latest = std::collections::BTreeMap::new();
        loop {
            tokio::select! {
                s = sub.recv_async() => {
                    let Ok(s) = s else { break };
                    latest.insert(s.key_expr().as_str().to_string(), s.payload().to_bytes().to_vec());
                }
                query = q.recv_async() => {
                    let Ok(query) = query else { break };
                    for (k, v) in &latest {
                        let _ = query.reply(k.clone(), v.clone()).await;
                    }
                }
            }
        }
    })
}

/// (c) A restarted twin service resumes each fish from its last state: first
/// from its state directory, then (a service with no state directory) from a
/// Zenoh storage. It resumes where the last one stopped, bridged by the gait
/// generator over the downtime: never back at the start pose, and never further
/// than the fish could swim while no service ran.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_twin_service_resumes_from_its_last_state() {
    let rig = Rig::start_tracked(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let store = storage(rig.bridge_session.clone(), rig.keys.every_twin_checkpoint());
    let dir = tempfile::tempdir().unwrap();
    let with_dir = TwinConfig {
        state_dir: Some(dir.path().to_path_buf()),
        ..TwinConfig::default()
    };
    let twin_sub = rig.subscribe(1, Topic::Twin).await;
    let mut twin = TwinService::start(with_dir.clone(), rig.client.clone());
    link_up(&rig).await;
    swim(&rig, 2.0, 40.0).await;
    tokio::time::sleep(3 * SECOND).await;

    // The latest state seen (a restart's first may be the last before the next).
    let mut seen: Option<TwinSnapshot> = None;
    for (how, config) in [
        ("its state directory", with_dir.clone()),
        ("a Zenoh storage", TwinConfig::default()),
    ] {
        twin.stop().await;
        let stopped = Instant::now();
        let last = drain::<TwinSnapshot>(&twin_sub)
            .into_iter()
            .rfind(|s| s.source == TwinSource::Confirmed)
            .or(seen.take())
            .expect("states before the restart");
        tokio::time::sleep(Duration::from_millis(500)).await;
        twin = TwinService::start(config, rig.client.clone());
        let first = wait_for::<TwinSnapshot>(&twin_sub, 5 * SECOND, |_| true).await;
        let down_s = stopped.elapsed().as_secs_f64();
        let moved = dist((last.x_m, last.y_m), (first.x_m, first.y_m));
        println!(
            "resumed from {how}: last x {:.3} m at {:.2} s, first x {:.3} m at {:.2} s ({moved:.3} m in {down_s:.2} s down)",
            last.x_m, last.t_s, first.x_m, first.t_s
        );
        assert!(first.t_s > last.t_s, "twin time goes on ({how})");
        assert!(
            first.x_m > 0.3 + 0.2,
            "resumed from {how}, not from the start pose: x = {}",
            first.x_m
        );
        assert!(
            moved <= V_MAX_M_S * (down_s + 0.2),
            "moved {moved} m in {down_s} s ({how})"
        );
        seen = Some(first);
    }
    twin.stop().await;
    store.abort();
    rig.shutdown().await;
}
