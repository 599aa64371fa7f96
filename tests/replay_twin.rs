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

/// `shoal calibrate` on a real recording: a simulated fish whose physics is
/// perturbed by known factors (on top of the sim's usual few per cent of
/// cross-flow drag, its servo's offsets and deadband, and the camera's
/// noise), swum through the real bridge by a sequence of swims, turns and
/// glides, recorded by the real recorder. Calibration, starting from the
/// twin's defaults, recovers each factor it calls identifiable within 5%, says
/// why of the others, and cuts the open-loop error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibration_recovers_a_perturbed_sim_fish_from_its_recording() {
    use shoal_recorder::calibrate::{self, Factor, FitOptions};
    let known = [
        (Factor::SurgeDrag, 1.15),
        // The sim's own cross-flow perturbation (PhysicsConfig::default).
        (Factor::CrossflowDrag, 1.04),
        (Factor::YawDamping, 0.8),
        (Factor::ServoRateLimit, 0.85),
        (Factor::TailStiffness, 1.1),
        (Factor::AddedMass, 1.0),
    ];
    let mut physics = shoal_sim::PhysicsConfig::default();
    let defaults = shoal_twin::FishParams::default();
    physics.params.hydro.surge_drag_coefficient = defaults.hydro.surge_drag_coefficient * 1.15;
    physics.params.hydro.yaw_damping_n_m_s = defaults.hydro.yaw_damping_n_m_s * 0.8;
    physics.params.servo.rate_limit_deg_s = defaults.servo.rate_limit_deg_s * 0.85;
    physics.params.tail.youngs_modulus_pa = defaults.tail.youngs_modulus_pa * 1.1;
    // A pool far larger than the swims, so the walls do not enter the fit.
    physics.walls = Some(shoal_twin::Walls::new(20.0, 20.0));
    (physics.start_x_m, physics.start_y_m) = (10.0, 10.0);
    let walls = physics.walls;
    let dir = tempfile::tempdir().unwrap();
    let rig =
        Rig::start_tracked_with(1, ChannelConfig::default(), shoal_e2e::timing(), physics).await;
    let recorder = shoal_recorder::start(RecorderConfig::new(dir.path()), rig.client.clone())
        .await
        .unwrap();
    let link = rig.subscribe(1, Topic::Link).await;
    wait_for::<LinkStatus>(&link, 10 * SECOND, |l| l.state == LinkState::Up).await;
    tokio::time::sleep(SECOND).await; // at rest first, as a session starts
    let swim = |f: f64, a: f64| json!({"kind": "swim", "frequency_hz": f, "amplitude_deg": a});
    let program = [
        (swim(2.5, 50.0), 4.0),
        (json!({"kind": "stop"}), 3.0),
        (json!({"kind": "turn", "direction": "left"}), 4.5),
        (swim(3.5, 60.0), 3.0),
        (json!({"kind": "stop"}), 3.0),
        (json!({"kind": "turn", "direction": "right"}), 4.5),
        (swim(1.5, 40.0), 3.0),
        (json!({"kind": "stop"}), 3.0),
    ];
    // Twice through: a minute of swimming (the estimates tighten, and one
    // slow moment of a loaded machine weighs less).
    for (gait, seconds) in program.iter().chain(program.iter()) {
        let (gait, seconds) = (gait.clone(), *seconds);
        let outcome = rig.command(1, gait.clone(), 5 * SECOND).await;
        assert_ne!(outcome.state, CmdState::Refused, "{gait}: {outcome:?}");
        tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    }
    let status = recorder.stop().await.unwrap();
    assert_eq!(status.dropped_queue_full, 0, "{status:?}");
    let files = mcap_files(dir.path());
    let fish = shoal_proto::FishId::new(1).unwrap();
    let rec = calibrate::load(&files, &rig.keys, fish).unwrap();
    assert!(rec.duration_s() > 55.0, "{} s", rec.duration_s());
    let options = FitOptions {
        walls,
        ..FitOptions::default()
    };
    let c = calibrate::calibrate(&rec, &options, &mut |_| {}).unwrap();
    eprintln!("{}", serde_json::to_string(&c).unwrap());
    for ((factor, truth), fit) in known.iter().zip(&c.factors) {
        assert_eq!(fit.factor, *factor);
        if fit.identifiable {
            assert!(
                (fit.scale / truth - 1.0).abs() <= 0.05,
                "{factor:?}: fitted x{:.3}, true x{truth}: {fit:?}",
                fit.scale
            );
        } else {
            // Said why; a weakly known factor keeps its best estimate (not
            // its prior: that would bias the others), a degenerate one is held.
            assert!(fit.why_not.is_some(), "{fit:?}");
            if fit.fitted {
                assert!(
                    (fit.scale / truth - 1.0).abs() <= (3.0 * fit.sd).max(0.15),
                    "{factor:?}: weakly fitted x{:.3}, true x{truth}: {fit:?}",
                    fit.scale
                );
            } else {
                assert_eq!(fit.value, fit.prior, "held at the session's value");
            }
        }
    }
    // The recording pins something down (in runs so far: the servo's limit
    // always, surge drag and added mass mostly, identifiable at +-2.5 %;
    // cross-flow drag, yaw damping and tail stiffness trade off with each
    // other and often come out weak, +-3-12 %). On a loaded machine the
    // camera's timing jitters and every sd widens: CI once saw the servo's
    // limit at +-2.8 %, just short of identifiable, and nothing else better.
    // So: at least one factor known to twice the identifiable bound.
    let bound = 2.0 * options.identifiable_sd;
    let pinned = c.factors.iter().filter(|f| f.sd <= bound).count();
    assert!(
        pinned >= 1,
        "no factor known to +-{:.0} %: {:?}",
        100.0 * bound,
        c.factors
    );
    assert!(
        c.after.rms_position_mm < 0.5 * c.before.rms_position_mm,
        "{:?} -> {:?}",
        c.before,
        c.after
    );
    rig.shutdown().await;
}
