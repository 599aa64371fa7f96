//! The scenario files as users run them: every example under `scenarios/`
//! passes, the known failures still fail, the same seed plays the same run
//! and writes the same MCAP byte for byte, and what the MCAP holds reads
//! back with the recorder's own reader.

use std::path::{Path, PathBuf};
use std::time::Duration;

use shoal_scenario::file::read;
use shoal_scenario::fleet::{Fleet, FleetSetup, Service};
use shoal_scenario::log::write_mcap;
use shoal_scenario::play::play;
use shoal_scenario::suite::{self, SuiteConfig};

use shoal_proto::messages::{MissionRequest, MissionState};
use shoal_proto::FishId;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn suite_of(dir: &Path) -> SuiteConfig {
    SuiteConfig {
        paths: vec![dir.to_path_buf()],
        seeds: None,
        jobs: 2,
        mcap_dir: None,
    }
}

#[test]
fn every_example_scenario_passes() {
    let runs = suite::run(&suite_of(&repo().join("scenarios")), &|_| {}).unwrap();
    assert!(runs.len() >= 6, "the examples: {}", runs.len());
    let failed: Vec<String> = runs
        .iter()
        .filter(|r| !r.passed())
        .map(shoal_scenario::report::lines)
        .collect();
    assert!(failed.is_empty(), "{}", failed.join("\n"));
    for r in &runs {
        assert!(!r.verdicts.is_empty(), "{}: expects something", r.path);
    }
}

/// A known failure is kept as a test of the limit it shows: when a change
/// makes it pass, this says so, and the file moves up to `scenarios/`.
#[test]
fn the_known_failures_still_fail() {
    let runs = suite::run(&suite_of(&repo().join("scenarios/known_failing")), &|_| {}).unwrap();
    assert!(!runs.is_empty());
    for r in &runs {
        assert!(r.error.is_none(), "{}: {:?}", r.path, r.error);
        assert!(
            !r.passed(),
            "{} passes now: move it up to scenarios/ and say so in the README",
            r.path
        );
    }
}

#[test]
fn the_same_seed_plays_the_same_run_and_writes_the_same_mcap() {
    let s = read(&repo().join("scenarios/fleet_lanes.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    let mut verdicts = Vec::new();
    for (n, seed) in [(0, 3), (1, 3), (2, 4)] {
        let played = play(&s, seed, true).unwrap();
        let path = dir.path().join(format!("run{n}.mcap"));
        write_mcap(&played.log, &path).unwrap();
        files.push(std::fs::read(&path).unwrap());
        verdicts.push(
            played
                .verdicts
                .iter()
                .map(|v| (v.pass, v.measured.clone()))
                .collect::<Vec<_>>(),
        );
    }
    assert_eq!(verdicts[0], verdicts[1], "seed 3 twice: the same verdicts");
    assert!(files[0] == files[1], "seed 3 twice: the same bytes");
    assert_ne!(verdicts[0], verdicts[2], "seed 4 is another run");
    assert!(files[0] != files[2]);

    // What was written reads back as a recording of the real stack.
    let info = shoal_recorder::read::info(&dir.path().join("run0.mcap")).unwrap();
    assert!(info.complete, "{info:?}");
    assert!(info.error.is_none());
    assert_eq!(info.schema_version, Some(shoal_proto::SCHEMA_VERSION));
    let secs = info.duration_s;
    assert!((19.0..=20.5).contains(&secs), "the scenario's 20 s: {secs}");
    let start = info.start_ns.unwrap() as f64 / 1e9;
    assert!(
        (start - shoal_scenario::fleet::START_WALL_S).abs() < 1.0,
        "virtual time: {start}"
    );
    let messages = |topic: &str| {
        info.channels
            .iter()
            .find(|c| c.topic == topic)
            .map_or(0, |c| c.messages)
    };
    for id in 1..=3 {
        let twin = messages(&format!("shoal/fish/{id}/twin"));
        let servo = messages(&format!("shoal/fish/{id}/servo"));
        let truth = messages(&format!("shoal/fish/{id}/sim/truth"));
        let missions = messages(&format!("shoal/fish/{id}/mission"));
        assert!(twin > 400, "fish {id} twin states: {twin}");
        assert!(servo > 150, "fish {id} servo batches: {servo}");
        assert!(truth > 500, "fish {id} truth: {truth}");
        assert!(
            missions >= 4,
            "fish {id}: a swim and a stop, queued to done: {missions}"
        );
    }
}

fn fish(n: u8) -> FishId {
    FishId::new(n).unwrap()
}

fn swim(duration_s: f64) -> MissionRequest {
    serde_json::from_value(serde_json::json!({
        "kind": "swim", "frequency_hz": 2.0, "amplitude_deg": 25.0, "duration_s": duration_s
    }))
    .unwrap()
}

/// A restarted missions service finds, in its journal, the mission a crash
/// left running: it fails it and stops the fish; new missions run.
#[test]
fn a_missions_restart_fails_what_was_running_and_stops_the_fish() {
    let mut fleet = Fleet::new(FleetSetup::like_shoal_up(1, 7), false).unwrap();
    fleet.run_for(Duration::from_secs(1));
    let asked = fleet.ask(vec![fish(1)], swim(8.0));
    fleet.run_for(Duration::from_secs(2));
    let id = fleet.missions()[0].id.clone();
    assert_eq!(
        fleet.missions()[0].state,
        MissionState::Running,
        "{asked:?}"
    );
    fleet.restart(Service::Missions);
    fleet.run_for(Duration::from_secs(1));
    let m = fleet.missions().into_iter().find(|m| m.id == id).unwrap();
    assert_eq!(m.state, MissionState::Failed, "{m:?}");
    let speed_then = fleet.truth(fish(1)).unwrap().speed_m_s;
    fleet.run_for(Duration::from_secs(6));
    let truth = fleet.truth(fish(1)).unwrap();
    assert!(
        truth.speed_m_s < speed_then * 0.6,
        "the fish was stopped: {speed_then:.3} -> {:.3} m/s",
        truth.speed_m_s
    );
    fleet.ask(vec![fish(1)], MissionRequest::Stop);
    fleet.run_for(Duration::from_secs(1));
    let last = fleet.missions().into_iter().last().unwrap();
    assert_ne!(last.id, id, "new ids go on");
    assert_eq!(last.state, MissionState::Succeeded, "{last:?}");
}

/// A restarted bridge opens its port again; the link comes back up and the
/// fish takes missions.
#[test]
fn a_bridge_restart_brings_the_link_back() {
    let mut fleet = Fleet::new(FleetSetup::like_shoal_up(2, 11), false).unwrap();
    fleet.run_for(Duration::from_secs(2));
    let up = |f: &Fleet, n| {
        f.link(fish(n))
            .is_some_and(|l| l.state == shoal_proto::messages::LinkState::Up)
    };
    assert!(up(&fleet, 1) && up(&fleet, 2));
    fleet.restart(Service::Bridge);
    fleet.run_for(Duration::from_secs(2));
    assert!(up(&fleet, 1) && up(&fleet, 2), "{:?}", fleet.link(fish(1)));
    fleet.ask(vec![fish(1), fish(2)], swim(2.0));
    fleet.run_for(Duration::from_secs(4));
    let states: Vec<_> = fleet.missions().iter().map(|m| m.state).collect();
    assert_eq!(states, [MissionState::Succeeded; 2]);
}
