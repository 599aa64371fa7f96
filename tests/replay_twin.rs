//! `shoal replay --twin`: a recorded session of simulated fish, the real bridge
//! and the real twin service (with parameters of its own, and its estimator
//! correcting the twins by the tracker), re-run from its logged servo samples,
//! parameters and assimilated observations, reproduces every logged confirmed
//! twin state bit for bit, fish by fish.

use std::time::Duration;

use serde_json::json;
use shoal_e2e::{wait_for, Rig, TwinService};
use shoal_proto::messages::{CmdState, LinkState, LinkStatus, TwinSnapshot};
use shoal_proto::Topic;
use shoal_recorder::RecorderConfig;
use shoal_sim::ChannelConfig;
use shoal_twin_service::TwinConfig;

const SECOND: Duration = Duration::from_secs(1);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_twin_reproduces_the_recorded_twin_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    // 2% byte loss: some telemetry frames are lost, so the re-run must fill the
    // same gaps the same way.
    let rig = Rig::start_tracked(
        2,
        ChannelConfig {
            loss: 0.02,
            ..ChannelConfig::default()
        },
        shoal_e2e::timing(),
    )
    .await;
    let recorder = shoal_recorder::start(RecorderConfig::new(dir.path()), rig.client.clone())
        .await
        .unwrap();
    // A twin service run with its own parameters (as `shoal twin --params`
    // would): the re-run must take them from the log, or it cannot agree.
    let mut config = TwinConfig::default();
    config.params.hydro.surge_drag_coefficient *= 1.1;
    let twin = TwinService::start(config, rig.client.clone());
    for id in 1..=2 {
        let link = rig.subscribe(id, Topic::Link).await;
        wait_for::<LinkStatus>(&link, 10 * SECOND, |l| l.state == LinkState::Up).await;
    }
    let twin_states = rig.subscribe(1, Topic::Twin).await;
    wait_for::<TwinSnapshot>(&twin_states, 5 * SECOND, |_| true).await;

    let swim = rig
        .command(
            1,
            json!({"kind": "swim", "frequency_hz": 2.0, "amplitude_deg": 40.0}),
            10 * SECOND,
        )
        .await;
    let turn = rig
        .command(
            2,
            json!({"kind": "turn", "direction": "right"}),
            10 * SECOND,
        )
        .await;
    assert!([swim.state, turn.state]
        .iter()
        .all(|s| *s != CmdState::Refused));
    tokio::time::sleep(2 * SECOND).await;
    // A second recorder joins mid-run, rotating its files every 2 s: its log
    // does not start with the system.
    let late_dir = tempfile::tempdir().unwrap();
    let mut late_config = RecorderConfig::new(late_dir.path());
    late_config.rotate_after = Some(2 * SECOND);
    let late = shoal_recorder::start(late_config, rig.client.clone())
        .await
        .unwrap();
    tokio::time::sleep(5 * SECOND).await;

    twin.stop().await;
    late.stop().await.unwrap();
    let status = recorder.stop().await.unwrap();
    assert!(
        status.messages_written > 100 && status.dropped_queue_full == 0,
        "{status:?}"
    );
    let files = mcap_files(dir.path());
    assert!(!files.is_empty());

    let report = shoal_recorder::replay::rerun_twin_service(&files, &rig.keys).unwrap();
    for f in &report.fish {
        eprintln!(
            "fish {}: {} logged, {} compared, {} identical, {} predicted skipped, first mismatch {:?}",
            f.fish, f.logged_states, f.compared, f.identical, f.predicted_skipped, f.first_mismatch
        );
    }
    assert_eq!(report.fish.len(), 2, "{report:?}");
    for f in &report.fish {
        assert!(
            f.compared > 50,
            "fish {}: too few states compared: {f:?}",
            f.fish
        );
        assert_eq!(f.identical, f.compared, "fish {}: {f:?}", f.fish);
        // Re-run on what the service published, never silently the defaults.
        assert_eq!(
            f.params_from, "the logged twin/params",
            "fish {}: {f:?}",
            f.fish
        );
    }
    assert!(report.reproduced, "{report:?}");

    // The late log, whole, and one rotated file of it on its own: each re-run
    // from its first recorded checkpoint, bit for bit from there.
    let late_files = mcap_files(late_dir.path());
    assert!(late_files.len() >= 2, "{} rotated files", late_files.len());
    // The whole late log holds seconds of states after its first checkpoint;
    // one 2 s file may hold its checkpoint near its end: at least one state.
    for (what, files, enough) in [
        ("the late log", late_files.clone(), 20),
        ("one rotated file", vec![late_files[1].clone()], 1),
    ] {
        let report = shoal_recorder::replay::rerun_twin_service(&files, &rig.keys).unwrap();
        assert_eq!(report.fish.len(), 2, "{what}: {report:?}");
        for f in &report.fish {
            eprintln!(
                "{what}: fish {}: {} logged from the checkpoint, {} identical",
                f.fish, f.logged_states, f.identical
            );
            assert!(
                f.compared >= enough,
                "{what}, fish {}: too few compared: {f:?}",
                f.fish
            );
            assert_eq!(
                f.identical, f.logged_states,
                "{what}, fish {}: {f:?}",
                f.fish
            );
            assert_eq!(f.params_from, "its checkpoint", "{what}, fish {}", f.fish);
        }
        assert!(report.reproduced, "{what}: {report:?}");
    }
    rig.shutdown().await;
}

fn mcap_files(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    files
}
