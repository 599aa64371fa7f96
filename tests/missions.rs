//! Missions through the real bridge and simulated fish on PTYs.

use std::time::Duration;

use serde_json::json;
use shoal_e2e::{wait_fish, wait_for, Rig};
use shoal_proto::messages::{LinkState, LinkStatus, Mission, MissionState};
use shoal_proto::Topic;
use shoal_sim::{ChannelConfig, Control};
use tokio::time::Instant;

const SECOND: Duration = Duration::from_secs(1);

async fn all_up(rig: &Rig, n: u8) {
    for id in 1..=n {
        let link = rig.subscribe(id, Topic::Link).await;
        wait_for::<LinkStatus>(&link, 5 * SECOND, |l| l.state == LinkState::Up).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_mission_starts_three_fish_together_and_ends_with_them_stopped() {
    let rig = Rig::start(3, ChannelConfig::default(), shoal_e2e::timing()).await;
    let missions = rig.start_missions().await;
    all_up(&rig, 3).await;
    let status = rig.subscribe(2, Topic::Mission).await;

    // When did each fish apply the command? Watch the firmware of each.
    let mut watchers = Vec::new();
    for id in 1..=3u8 {
        let mut w = rig.fish(id).watch();
        watchers.push(tokio::spawn(async move {
            loop {
                if w.borrow_and_update().firmware.commands_applied >= 1 {
                    return Instant::now();
                }
                w.changed().await.unwrap();
            }
        }));
    }
    let created = rig
        .submit(
            &[1, 2, 3],
            json!({"kind": "swim", "frequency_hz": 2.0, "amplitude_deg": 40.0, "duration_s": 2.0}),
        )
        .await
        .expect("accepted");
    assert_eq!(created.len(), 3);
    assert!(created
        .iter()
        .all(|m| m.state == MissionState::Queued && m.group.is_some()));
    let mut applied = Vec::new();
    for w in watchers {
        applied.push(
            tokio::time::timeout(3 * SECOND, w)
                .await
                .expect("every fish got the command")
                .unwrap(),
        );
    }
    let first = *applied.iter().min().unwrap();
    let spread = applied
        .iter()
        .map(|t| t.duration_since(first))
        .max()
        .unwrap();
    eprintln!("fleet start spread at the fish: {spread:?}");
    assert!(
        spread < Duration::from_millis(100),
        "fish started {spread:?} apart"
    );

    let running =
        wait_for::<Mission>(&status, 3 * SECOND, |m| m.state == MissionState::Running).await;
    assert!(running.started_s.is_some());
    let done = wait_for::<Mission>(&status, 5 * SECOND, |m| m.state.is_final()).await;
    assert_eq!(done.state, MissionState::Succeeded, "{done:?}");
    let swum = done.ended_s.unwrap() - done.started_s.unwrap();
    assert!((1.9..3.0).contains(&swum), "swam for {swum} s");
    for id in 1..=3 {
        wait_fish(rig.fish(id), 2 * SECOND, "stopped", |s| {
            s.firmware.servo_deg == 0.0
        })
        .await;
    }
    missions.stop().await;
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn e_stop_stops_every_fish_within_a_second_and_aborts_their_missions() {
    let rig = Rig::start(3, ChannelConfig::default(), shoal_e2e::timing()).await;
    let missions = rig.start_missions().await;
    all_up(&rig, 3).await;
    let status = rig.subscribe(3, Topic::Mission).await;
    rig.submit(
        &[1, 2, 3],
        json!({"kind": "swim", "frequency_hz": 1.5, "amplitude_deg": 60.0}),
    )
    .await
    .unwrap();
    wait_for::<Mission>(&status, 3 * SECOND, |m| m.state == MissionState::Running).await;
    for id in 1..=3 {
        wait_fish(rig.fish(id), 3 * SECOND, "swimming", |s| {
            s.firmware.servo_deg.abs() > 5.0
        })
        .await;
    }

    let pulled = Instant::now();
    rig.client
        .put(rig.keys.estop(), r#"{"source":"test","reason":"drill"}"#)
        .await
        .unwrap();
    for id in 1..=3 {
        wait_fish(rig.fish(id), 2 * SECOND, "straight", |s| {
            s.firmware.servo_deg == 0.0
        })
        .await;
    }
    let took = pulled.elapsed();
    eprintln!("e-stop: all tails straight after {took:?}");
    assert!(
        took < Duration::from_millis(1000),
        "tails straight only after {took:?}"
    );
    let aborted = wait_for::<Mission>(&status, 2 * SECOND, |m| m.state.is_final()).await;
    assert_eq!(aborted.state, MissionState::Aborted);
    assert!(
        aborted.reason.as_deref().unwrap_or("").contains("e-stop"),
        "{aborted:?}"
    );
    missions.stop().await;
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_loss_mid_mission_fails_it_and_the_failsafe_stops_the_fish() {
    let rig = Rig::start(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let missions = rig.start_missions().await;
    all_up(&rig, 1).await;
    let status = rig.subscribe(1, Topic::Mission).await;
    rig.submit(
        &[1],
        json!({"kind": "swim", "frequency_hz": 1.0, "amplitude_deg": 60.0, "duration_s": 30.0}),
    )
    .await
    .unwrap();
    wait_for::<Mission>(&status, 3 * SECOND, |m| m.state == MissionState::Running).await;
    wait_fish(rig.fish(1), 3 * SECOND, "swimming", |s| {
        s.firmware.servo_deg.abs() > 5.0
    })
    .await;

    // The radio goes quiet (the fish swims out of range).
    rig.fish(1).control(Control::Silence(true));
    let failed = wait_for::<Mission>(&status, 4 * SECOND, |m| m.state.is_final()).await;
    assert_eq!(failed.state, MissionState::Failed);
    assert!(
        failed.reason.as_deref().unwrap_or("").contains("link"),
        "{failed:?}"
    );
    let s = wait_fish(rig.fish(1), 3 * SECOND, "stopped by its failsafe", |s| {
        s.firmware.failsafe && s.firmware.servo_deg == 0.0
    })
    .await;
    assert!(s.firmware.failsafe);
    missions.stop().await;
    rig.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_are_refused_by_name_and_a_new_mission_replaces_the_running_one() {
    let rig = Rig::start(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let missions = rig.start_missions().await;
    all_up(&rig, 1).await;

    let e = rig
        .submit(
            &[1],
            json!({"kind": "swim", "frequency_hz": 2.0, "amplitude_deg": 120.0}),
        )
        .await
        .unwrap_err();
    assert_eq!(e["field"], "amplitude_deg");
    assert_eq!(e["status"], 400);
    assert!(e["error"].as_str().unwrap().contains("80"), "{e}");
    let e = rig
        .submit(
            &[1],
            json!({"kind": "swim", "frequency_hz": 9.0, "amplitude_deg": 20.0}),
        )
        .await
        .unwrap_err();
    assert_eq!(e["field"], "frequency_hz");
    let e = rig.submit(&[7], json!({"kind": "stop"})).await.unwrap_err();
    assert_eq!(
        (e["field"].as_str(), e["status"].as_u64()),
        (Some("fish"), Some(404))
    );
    let e = rig
        .submit(&[1], json!({"kind": "dance"}))
        .await
        .unwrap_err();
    assert!(e["error"].as_str().unwrap().contains("dance"), "{e}");
    let e = rig
        .submit(&[1], json!({"kind": "goto", "x_m": 3.0, "y_m": 0.5}))
        .await
        .unwrap_err();
    assert_eq!(e["field"], "x_m");

    let status = rig.subscribe(1, Topic::Mission).await;
    let first = rig
        .submit(
            &[1],
            json!({"kind": "swim", "frequency_hz": 1.0, "amplitude_deg": 30.0}),
        )
        .await
        .unwrap();
    wait_for::<Mission>(&status, 3 * SECOND, |m| {
        m.id == first[0].id && m.state == MissionState::Running
    })
    .await;
    let second = rig.submit(&[1], json!({"kind": "stop"})).await.unwrap();
    let replaced = wait_for::<Mission>(&status, 2 * SECOND, |m| {
        m.id == first[0].id && m.state.is_final()
    })
    .await;
    assert_eq!(replaced.state, MissionState::Aborted);
    assert!(
        replaced.reason.as_deref().unwrap().contains(&second[0].id),
        "{replaced:?}"
    );
    let stop = wait_for::<Mission>(&status, 3 * SECOND, |m| {
        m.id == second[0].id && m.state.is_final()
    })
    .await;
    assert_eq!(stop.state, MissionState::Succeeded);

    // The list queryable answers the history, filtered.
    let replies = rig
        .client
        .get(format!("{}?fish=1;state=aborted", rig.keys.missions_list()))
        .await
        .unwrap();
    let list: Vec<Mission> = serde_json::from_slice(
        &replies
            .recv_async()
            .await
            .unwrap()
            .result()
            .unwrap()
            .payload()
            .to_bytes(),
    )
    .unwrap();
    assert_eq!(list.len(), 1);
    assert_eq!(list[0].id, first[0].id);
    missions.stop().await;
    rig.shutdown().await;
}

/// A closed-loop mission on a simulated fish with its own (perturbed)
/// physics, seen by the overhead tracker, flown on its assimilated twin,
/// through the real processes' I/O: PTYs, Zenoh, the services' shells. The
/// behaviour of turns, turns mid-swim, the way back from the margin, gotos
/// and drives is tested on the virtual fleet (scenario/tests/behaviour.rs,
/// over several seeds, in virtual time); this one goto checks that the real
/// stack flies a closed loop as well.
mod closed_loop {
    use super::*;
    use shoal_e2e::TwinService;
    use shoal_proto::messages::ObservedPose;
    use shoal_twin_service::TwinConfig;

    /// The latest observed pose (drain what is queued, then one more).
    async fn latest(sub: &shoal_e2e::Sub) -> ObservedPose {
        while let Ok(Some(_)) = sub.try_recv() {}
        wait_for::<ObservedPose>(sub, 10 * SECOND, |_| true).await
    }

    /// A fresh subscriber to fish 1's sim/truth (30 Hz), declared for each
    /// look so that what it reads is from that look on.
    async fn truth_of_fish_1(rig: &Rig) -> shoal_e2e::Sub {
        shoal_e2e::subscribe_key(
            &rig.client,
            rig.keys.sim_truth(shoal_proto::FishId::new(1).unwrap()),
        )
        .await
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn goto_brings_the_fish_to_a_tank_point() {
        let rig = Rig::start_tracked(1, ChannelConfig::default(), shoal_e2e::timing()).await;
        let twin = TwinService::start(TwinConfig::default(), rig.client.clone());
        let missions = rig.start_missions().await;
        all_up(&rig, 1).await;
        let observed = rig.subscribe(1, Topic::Observed).await;
        let status = rig.subscribe(1, Topic::Mission).await;
        let start = latest(&observed).await;
        let (tx, ty) = (1.2, 0.7);

        let m = rig
            .submit(&[1], json!({"kind": "goto", "x_m": tx, "y_m": ty}))
            .await
            .unwrap();
        let done = wait_for::<Mission>(&status, 60 * SECOND, |s| {
            s.id == m[0].id && s.state.is_final()
        })
        .await;
        assert_eq!(done.state, MissionState::Succeeded, "{done:?}");
        // Where the sim's (perturbed) fish truly is when the goto has
        // succeeded, and how fast it goes.
        let truth = truth_of_fish_1(&rig).await;
        let end = wait_for::<shoal_proto::messages::SimTruth>(&truth, 5 * SECOND, |_| true).await;
        let miss = (end.x_m - tx).hypot(end.y_m - ty);
        eprintln!(
            "goto: ({:.2}, {:.2}) -> ({:.2}, {:.2}) at {:.3} m/s for ({tx}, {ty}), {:.3} m off, {:.1} s",
            start.x_m,
            start.y_m,
            end.x_m,
            end.y_m,
            end.speed_m_s,
            miss,
            done.ended_s.unwrap() - done.started_s.unwrap()
        );
        // Arrived: within 0.1 m, slower than 0.1 m/s on the controller's
        // pose (the twin's, corrected by the tracker: ~5 mm off the truth);
        // the truth is read a moment later.
        assert!(miss <= 0.12, "ended {miss:.3} m from the target");
        assert!(end.speed_m_s <= 0.12, "arrived at {:.3} m/s", end.speed_m_s);
        missions.stop().await;
        twin.stop().await;
        rig.shutdown().await;
    }
}

/// The missions' list after the service restarts on the same state directory
/// (asked again until the restarted service's queryable answers).
async fn list(rig: &Rig) -> Vec<Mission> {
    let key = rig.keys.missions_list();
    let asked = shoal_kit::query_json(
        &rig.client,
        &key,
        None,
        5 * SECOND,
        shoal_kit::Retry::UntilAnswered,
        "a mission list",
    );
    asked.await.expect("the restarted missions service's list")
}

/// A missions service that crashes while a fish is on a mission leaves that
/// fish swimming with nobody watching the walls. Restarted on the same state
/// directory, it lists every mission it had, fails the one left running (saying
/// why) and stops the fish; a finished mission keeps its verdict.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_missions_service_keeps_its_list_and_stops_what_a_crash_left_running() {
    let rig = Rig::start(1, ChannelConfig::default(), shoal_e2e::timing()).await;
    let dir = tempfile::tempdir().unwrap();
    let missions = rig.start_missions_in(Some(dir.path().to_path_buf())).await;
    all_up(&rig, 1).await;
    let status = rig.subscribe(1, Topic::Mission).await;

    let done = rig.submit(&[1], json!({"kind": "stop"})).await.unwrap();
    wait_for::<Mission>(&status, 3 * SECOND, |m| {
        m.id == done[0].id && m.state == MissionState::Succeeded
    })
    .await;
    let swim = rig
        .submit(
            &[1],
            json!({"kind": "swim", "frequency_hz": 1.5, "amplitude_deg": 40.0}),
        )
        .await
        .unwrap();
    wait_for::<Mission>(&status, 3 * SECOND, |m| {
        m.id == swim[0].id && m.state == MissionState::Running
    })
    .await;
    wait_fish(rig.fish(1), 3 * SECOND, "swimming", |s| {
        s.firmware.servo_deg.abs() > 5.0
    })
    .await;
    // A control tick writes the journal (every 40 ms): wait until it shows
    // the swim running, then crash.
    let journal = shoal_missions::journal::Journal::open(dir.path()).unwrap();
    let deadline = Instant::now() + 5 * SECOND;
    while !journal
        .load()
        .unwrap_or_default()
        .iter()
        .any(|m| m.id == swim[0].id && m.state == MissionState::Running)
    {
        assert!(
            Instant::now() < deadline,
            "the journal never showed the swim running"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    missions.crash().await;
    // Nobody stops the fish: its tail keeps flapping (the bridge's heartbeats
    // keep its failsafe away).
    tokio::time::sleep(Duration::from_millis(500)).await;
    wait_fish(rig.fish(1), SECOND, "still swimming", |s| {
        s.firmware.servo_deg.abs() > 5.0
    })
    .await;

    let missions = rig.start_missions_in(Some(dir.path().to_path_buf())).await;
    let failed = wait_for::<Mission>(&status, 5 * SECOND, |m| {
        m.id == swim[0].id && m.state.is_final()
    })
    .await;
    assert_eq!(failed.state, MissionState::Failed, "{failed:?}");
    let reason = failed.reason.clone().unwrap_or_default();
    assert!(
        reason.contains("restarted") && reason.contains("running"),
        "{reason}"
    );
    let stopped = Instant::now();
    wait_fish(rig.fish(1), 3 * SECOND, "stopped", |s| {
        s.firmware.servo_deg == 0.0
    })
    .await;
    eprintln!(
        "restart: the fish a crash left swimming stopped after {:?}",
        stopped.elapsed()
    );
    let list = list(&rig).await;
    let verdict = |id: &str| list.iter().find(|m| m.id == id).map(|m| m.state);
    assert_eq!(
        verdict(&done[0].id),
        Some(MissionState::Succeeded),
        "{list:?}"
    );
    assert_eq!(verdict(&swim[0].id), Some(MissionState::Failed), "{list:?}");
    // New missions get new ids, and go on as usual.
    let next = rig.submit(&[1], json!({"kind": "stop"})).await.unwrap();
    assert!(list.iter().all(|m| m.id != next[0].id));

    // An e-stop's latch outlives a restart: still refused until a reset.
    let latch = shoal_e2e::subscribe_key(&rig.bridge_session, rig.keys.missions_estop()).await;
    rig.bridge_session
        .put(rig.keys.estop(), r#"{"source":"test","reason":"drill"}"#)
        .await
        .unwrap();
    wait_for::<shoal_proto::messages::EstopLatch>(&latch, 3 * SECOND, |l| l.latched).await;
    missions.stop().await;
    let missions = rig.start_missions_in(Some(dir.path().to_path_buf())).await;
    let swim =
        json!({"kind": "swim", "frequency_hz": 1.0, "amplitude_deg": 20.0, "duration_s": 1.0});
    let refused = rig.submit(&[1], swim.clone()).await.unwrap_err();
    assert!(refused.to_string().contains("e-stopped"), "{refused}");
    let replies = rig
        .bridge_session
        .get(rig.keys.missions_estop_reset())
        .timeout(3 * SECOND)
        .await
        .unwrap();
    let was: shoal_proto::messages::EstopLatch = serde_json::from_slice(
        &replies
            .recv_async()
            .await
            .unwrap()
            .result()
            .unwrap()
            .payload()
            .to_bytes(),
    )
    .unwrap();
    assert!(
        was.latched && was.reason.as_deref() == Some("drill"),
        "{was:?}"
    );
    rig.submit(&[1], swim)
        .await
        .expect("accepted after the reset");
    missions.stop().await;
    rig.shutdown().await;
}

/// The missions service flies a turn on the twin before it starts it: a right
/// turn heading along the bottom wall 0.2 m from it would hit the wall, so it is
/// refused (409, saying where); a left turn, away from the wall, is run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_turn_the_twin_says_would_hit_the_wall_is_refused() {
    let physics = shoal_sim::PhysicsConfig {
        start_x_m: 0.5,
        start_y_m: 0.2,
        start_heading_deg: 0.0,
        ..Default::default()
    };
    let rig =
        Rig::start_tracked_with(1, ChannelConfig::default(), shoal_e2e::timing(), physics).await;
    let missions = rig.start_missions().await;
    all_up(&rig, 1).await;
    let observed = rig.subscribe(1, Topic::Observed).await;
    wait_for::<shoal_proto::messages::ObservedPose>(&observed, 10 * SECOND, |_| true).await;
    // The missions service has its own subscription: give it a few poses too.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let refused = rig
        .submit(
            &[1],
            json!({"kind": "turn", "direction": "right", "angle_deg": 90.0}),
        )
        .await
        .expect_err("a turn into the wall is refused");
    eprintln!("refused: {refused}");
    assert_eq!(refused["status"], 409, "{refused}");
    assert_eq!(refused["field"], "fish", "{refused}");
    let why = refused["error"].as_str().unwrap_or_default();
    assert!(why.contains("wall") && why.contains("fish 1"), "{why}");
    // Nothing was sent: the fish is still straight.
    assert_eq!(rig.fish(1).status().firmware.commands_applied, 0);
    let status = rig.subscribe(1, Topic::Mission).await;
    // (A 90 deg left turn reaches the far wall: it travels ~0.8 m sideways.)
    let away = rig
        .submit(
            &[1],
            json!({"kind": "turn", "direction": "left", "angle_deg": 45.0}),
        )
        .await
        .unwrap_or_else(|e| panic!("a turn away from the wall is run: {e}"));
    wait_for::<Mission>(&status, 3 * SECOND, |m| {
        m.id == away[0].id && m.state == MissionState::Running
    })
    .await;
    missions.stop().await;
    rig.shutdown().await;
}
