//! The simulated fish publishes its true pose on `shoal/fish/{id}/sim/truth`
//! beside the tracker's noisy `observed`, over a real Zenoh session (two peers
//! on loopback, multicast scouting off).

use std::net::TcpListener;
use std::time::Duration;

use shoal_proto::messages::{ObservedPose, SimTruth};
use shoal_proto::{FishId, FishKey, Keys, Topic};
use shoal_sim::{ChannelConfig, FirmwareConfig, PhysicsConfig, SimFishConfig, Tracker};
use tokio_util::sync::CancellationToken;

fn peer(listen: Option<u16>, connect: Option<u16>) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", r#""peer""#).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("scouting/gossip/enabled", "false").unwrap();
    let listen = listen.map_or("[]".into(), |p| format!(r#"["tcp/127.0.0.1:{p}"]"#));
    c.insert_json5("listen/endpoints", &listen).unwrap();
    if let Some(p) = connect {
        c.insert_json5("connect/endpoints", &format!(r#"["tcp/127.0.0.1:{p}"]"#))
            .unwrap();
    }
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulated_fish_publishes_its_true_pose_beside_the_observed_one() {
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let sim_session = zenoh::open(peer(Some(port), None)).await.unwrap();
    let viewer = zenoh::open(peer(None, Some(port))).await.unwrap();
    let keys = Keys::default();
    let id = FishId::new(7).unwrap();
    let truth_sub = viewer.declare_subscriber(keys.sim_truth(id)).await.unwrap();
    let observed_sub = viewer
        .declare_subscriber(keys.fish(id, Topic::Observed))
        .await
        .unwrap();

    let dir = tempfile::tempdir().unwrap();
    let shutdown = CancellationToken::new();
    let physics = PhysicsConfig {
        start_x_m: 1.2,
        start_y_m: 0.4,
        start_heading_deg: 30.0,
        ..PhysicsConfig::default()
    };
    let fish = shoal_sim::fish::spawn_with_tracker(
        SimFishConfig {
            id,
            key: FishKey::from_bytes([9; 32]),
            port_link: dir.path().join("fish-7"),
            channel: ChannelConfig::default(),
            firmware: FirmwareConfig::default(),
            seed: 3,
        },
        physics,
        Some(Tracker {
            session: sim_session.clone(),
            keys: keys.clone(),
            scene: None,
        }),
        shutdown.child_token(),
    )
    .unwrap();

    // Two seconds of both streams (the tracker runs at 30 Hz).
    let mut truths = Vec::new();
    let mut observed = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
    loop {
        tokio::select! {
            s = truth_sub.recv_async() => {
                let s = s.unwrap();
                assert_eq!(s.encoding(), &zenoh::bytes::Encoding::APPLICATION_JSON);
                truths.push(serde_json::from_slice::<SimTruth>(&s.payload().to_bytes()).unwrap());
            }
            s = observed_sub.recv_async() => {
                let s = s.unwrap();
                observed.push(serde_json::from_slice::<ObservedPose>(&s.payload().to_bytes()).unwrap());
            }
            _ = tokio::time::sleep_until(deadline) => break,
        }
    }
    shutdown.cancel();
    fish.join().await;

    println!(
        "{} truths, {} observed in 2 s",
        truths.len(),
        observed.len()
    );
    assert!(truths.len() >= 30, "~30 Hz: {}", truths.len());
    assert!(truths.len().abs_diff(observed.len()) <= 3, "the same rate");
    for t in &truths {
        assert_eq!(t.fish, id);
        // An idle fish: exactly where it was put, no noise, at rest.
        assert!(
            (t.x_m - 1.2).abs() < 1e-6 && (t.y_m - 0.4).abs() < 1e-6,
            "{t:?}"
        );
        assert!((t.heading_deg - 30.0).abs() < 1e-4, "{t:?}");
        assert!(t.speed_m_s.abs() < 1e-4, "{t:?}");
        assert!(!t.wall_contact);
    }
    assert!(truths.windows(2).all(|w| w[1].sim_t_s >= w[0].sim_t_s));
    // The tracker's poses scatter around the truth by its noise (2 mm, 1 deg).
    let n = observed.len() as f64;
    let rms = (observed
        .iter()
        .map(|o| (o.x_m - 1.2).powi(2) + (o.y_m - 0.4).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    println!("observed rms position error against the truth {rms:.4} m");
    assert!(rms > 0.0005 && rms < 0.006, "{rms}");
    // The two are stamped on one clock, frame for frame.
    let paired = truths
        .iter()
        .filter(|t| observed.iter().any(|o| o.t_s == t.t_s))
        .count();
    assert!(paired + 3 >= truths.len(), "{paired} of {}", truths.len());
}
