//! Closed-loop missions on the virtual fleet: a simulated fish with its own
//! (perturbed) physics, seen by the camera model, flown on its assimilated
//! twin by the missions executor, through the bridge's link core and the
//! radio channel. These ran in real time through Zenoh and PTYs
//! (tests/missions.rs) and were moved here: what they test is behaviour,
//! not I/O, and here each runs in milliseconds, the same every time, over
//! several seeds.

use std::time::Duration;

use shoal_proto::messages::{Mission, MissionRequest, MissionState};
use shoal_proto::{FishId, Gait, Tank};
use shoal_scenario::fleet::{Asked, Fleet, FleetSetup};

const SEEDS: [u64; 4] = [1, 2, 3, 4];

fn fish1() -> FishId {
    FishId::new(1).unwrap()
}

fn mission(json: serde_json::Value) -> MissionRequest {
    serde_json::from_value(json).unwrap()
}

/// One fish at a pose, its links up and its twin placed (1 s).
fn one_fish(seed: u64, x_m: f64, y_m: f64, heading_deg: f64, tank: Option<Tank>) -> Fleet {
    let mut setup = FleetSetup::like_shoal_up(1, seed);
    if let Some(t) = tank {
        setup.tank = t;
    }
    let f = &mut setup.fish[0];
    (f.x_m, f.y_m, f.heading_deg) = (x_m, y_m, heading_deg);
    let mut fleet = Fleet::new(setup, false).unwrap();
    fleet.run_for(Duration::from_secs(1));
    fleet
}

/// Ask and wait for the answer: the missions created (panics on a refusal).
fn ask_ok(fleet: &mut Fleet, m: MissionRequest) -> Vec<Mission> {
    let asked = fleet.ask(vec![fish1()], m);
    answer(fleet, asked).unwrap_or_else(|e| panic!("refused: {e:?}"))
}

fn answer(
    fleet: &mut Fleet,
    asked: Asked,
) -> Result<Vec<Mission>, shoal_proto::mission::MissionError> {
    for _ in 0..500 {
        if let Some(a) = fleet.answers.get(&asked) {
            return a.clone();
        }
        fleet.run_for(Duration::from_millis(10));
    }
    panic!("no answer in 5 s")
}

/// Run until the mission has ended (at most `within`).
fn until_done(fleet: &mut Fleet, id: &str, within: Duration) -> Mission {
    let end = fleet.t() + within;
    while fleet.t() < end {
        fleet.run_for(Duration::from_millis(100));
        if let Some(m) = fleet.missions().into_iter().find(|m| m.id == id) {
            if m.state.is_final() {
                return m;
            }
        }
    }
    panic!(
        "mission {id} did not end in {within:?}: {:?}",
        fleet.missions()
    );
}

use shoal_proto::angle::wrap_deg as wrap;

/// The true heading averaged (unwrapped) over the next `window`, as the
/// missions measure a turn: the way the fish goes, whatever its head does.
fn mean_true_heading(fleet: &mut Fleet, window: Duration) -> f64 {
    let end = fleet.t() + window;
    let (mut sum, mut n, mut last, mut unwrapped) = (0.0, 0.0, None::<f64>, 0.0);
    while fleet.t() < end {
        fleet.run_for(Duration::from_millis(20));
        let h = fleet.truth(fish1()).unwrap().heading_deg;
        unwrapped = match last {
            None => h,
            Some(l) => unwrapped + wrap(h - l),
        };
        last = Some(h);
        sum += unwrapped;
        n += 1.0;
    }
    sum / n
}

#[test]
fn a_90_degree_turn_ends_within_10_degrees_of_the_heading_asked() {
    for seed in SEEDS {
        // A left turn carries the fish ~0.5 m forward and ~0.8 m to its left:
        // from near the top-left wall heading down, it ends mid-tank.
        let mut fleet = one_fish(seed, 0.3, 0.9, -90.0, None);
        let before = mean_true_heading(&mut fleet, Duration::from_millis(500));
        let m = ask_ok(
            &mut fleet,
            mission(serde_json::json!({"kind": "turn", "direction": "left", "angle_deg": 90.0})),
        );
        let done = until_done(&mut fleet, &m[0].id, Duration::from_secs(30));
        assert_eq!(done.state, MissionState::Succeeded, "seed {seed}: {done:?}");
        let after = mean_true_heading(&mut fleet, Duration::from_secs(1));
        let turned = after - before;
        assert!(
            (turned - 90.0).abs() <= 10.0,
            "seed {seed}: turned {turned:.1} deg"
        );
    }
}

/// A turn asked of a fish that is swimming is measured from the way it was
/// going (its mean heading, not its head's swing) and ends within 10 deg of
/// the angle on the settled mean heading; in a 4 x 2 m pool, so that what is
/// tested is the turn from motion, not the paper's small tank.
#[test]
fn a_turn_asked_mid_swim_ends_within_10_degrees_of_the_way_the_fish_was_going() {
    let pool = Tank {
        length_m: 4.0,
        width_m: 2.0,
        ..Default::default()
    };
    for seed in SEEDS {
        let mut fleet = one_fish(seed, 0.6, 0.5, 20.0, Some(pool));
        ask_ok(
            &mut fleet,
            mission(
                serde_json::json!({"kind": "swim", "frequency_hz": 1.5, "amplitude_deg": 30.0}),
            ),
        );
        let mut waited = 0;
        while fleet.truth(fish1()).unwrap().speed_m_s <= 0.05 {
            fleet.run_for(Duration::from_millis(50));
            waited += 1;
            assert!(waited < 200, "seed {seed}: not under way in 10 s");
        }
        let before = mean_true_heading(&mut fleet, Duration::from_secs(1));
        let m = ask_ok(
            &mut fleet,
            mission(serde_json::json!({"kind": "turn", "direction": "left", "angle_deg": 60.0})),
        );
        let done = until_done(&mut fleet, &m[0].id, Duration::from_secs(40));
        assert_eq!(done.state, MissionState::Succeeded, "seed {seed}: {done:?}");
        // Settled: the twin no longer turns.
        let mut waited = 0;
        while fleet.twin(fish1()).unwrap().yaw_rate_deg_s.abs() >= 2.0 {
            fleet.run_for(Duration::from_millis(50));
            waited += 1;
            assert!(waited < 200, "seed {seed}: still turning 10 s on");
        }
        let after = mean_true_heading(&mut fleet, Duration::from_secs(1));
        let turned = after - before;
        assert!(
            (turned - 60.0).abs() <= 10.0,
            "seed {seed}: turned {turned:.1} deg"
        );
    }
}

/// A fish inside the margin, its nose 1.5 cm from the wall it faces, is not
/// trapped: a goto to the middle is accepted and brings it back, and the
/// running geofence does not fail it for starting in the margin.
#[test]
fn a_fish_in_the_margin_facing_the_wall_is_brought_back_to_the_middle() {
    let nose = shoal_twin::FishParams::default().head_length_m();
    for seed in SEEDS {
        let mut fleet = one_fish(seed, 2.0 - nose - 0.015, 0.3, 0.0, None);
        let m = ask_ok(
            &mut fleet,
            mission(serde_json::json!({"kind": "goto", "x_m": 1.0, "y_m": 0.5})),
        );
        let done = until_done(&mut fleet, &m[0].id, Duration::from_secs(100));
        let end = fleet.truth(fish1()).unwrap();
        assert_eq!(done.state, MissionState::Succeeded, "seed {seed}: {done:?}");
        assert!(
            end.x_m < 1.6,
            "seed {seed}: it came back: x = {:.2}",
            end.x_m
        );
    }
}

#[test]
fn goto_brings_the_fish_to_a_tank_point() {
    let (tx, ty) = (1.2, 0.7);
    for seed in SEEDS {
        let mut fleet = one_fish(seed, 0.3, 0.5, 0.0, None);
        let m = ask_ok(
            &mut fleet,
            mission(serde_json::json!({"kind": "goto", "x_m": tx, "y_m": ty})),
        );
        let done = until_done(&mut fleet, &m[0].id, Duration::from_secs(60));
        assert_eq!(done.state, MissionState::Succeeded, "seed {seed}: {done:?}");
        // Where the sim's (perturbed) fish truly is when the goto succeeded.
        let end = fleet.truth(fish1()).unwrap();
        let miss = (end.x_m - tx).hypot(end.y_m - ty);
        assert!(
            miss <= 0.12,
            "seed {seed}: ended {miss:.3} m from the target"
        );
        assert!(
            end.speed_m_s <= 0.12,
            "seed {seed}: arrived at {:.3} m/s",
            end.speed_m_s
        );
    }
}

/// Driving by hand: a drive renewed every 0.2 s stays one mission and swims
/// on, a renewal that steers changes the fish's gait, and when the renewals
/// stop the missions service stops the fish by itself (the 0.5 s lease).
#[test]
fn a_drive_swims_while_renewed_and_stops_when_let_go() {
    let drive = |bias: f64| {
        mission(serde_json::json!({
            "kind": "drive", "frequency_hz": 2.0, "amplitude_deg": 30.0, "bias_deg": bias
        }))
    };
    for seed in SEEDS {
        let mut fleet = one_fish(seed, 0.3, 0.5, 0.0, None);
        let first = ask_ok(&mut fleet, drive(0.0));
        let id = first[0].id.clone();
        let swimming = |f: &Fleet| f.sim(fish1()).unwrap().firmware.status().gait;
        for i in 0..10 {
            if i == 1 {
                assert!(
                    matches!(swimming(&fleet), Some(Gait::Swim { .. })),
                    "seed {seed}"
                );
            }
            fleet.run_for(Duration::from_millis(200));
            let r = ask_ok(&mut fleet, drive(if i >= 5 { 10.0 } else { 0.0 }));
            assert_eq!(r.len(), 1);
            assert_eq!(r[0].id, id, "seed {seed}: a renewal is the same mission");
            assert_eq!(r[0].state, MissionState::Running, "seed {seed}: {r:?}");
        }
        fleet.run_for(Duration::from_millis(200));
        assert!(
            matches!(swimming(&fleet), Some(Gait::Swim { bias_deg, .. }) if bias_deg == 10.0),
            "seed {seed}: the steering reached the fish: {:?}",
            swimming(&fleet)
        );
        // Let go: the lease runs out and the fish stops.
        let done = until_done(&mut fleet, &id, Duration::from_secs(5));
        assert_eq!(done.state, MissionState::Succeeded, "seed {seed}: {done:?}");
        fleet.run_for(Duration::from_secs(1));
        let fw = fleet.sim(fish1()).unwrap().firmware.status().clone();
        assert_eq!(fw.gait, Some(Gait::Stop), "seed {seed}");
        assert!(fw.servo_deg.abs() < 0.05, "seed {seed}: {fw:?}");
        assert_eq!(
            fleet.missions().len(),
            1,
            "seed {seed}: one drive, one mission"
        );
    }
}

/// A fish whose body is not the twin's (surge drag x1.15, yaw damping x0.8,
/// servo rate limit x0.85, tail stiffness x1.1, the sim's own cross-flow
/// x1.04), swum by raw gaits through the bridge's link for a minute in a
/// pool far larger than the swims and recorded as an MCAP file by the
/// recorder's writer. Calibration, from the twin's defaults, recovers each
/// factor it calls identifiable within 5 %, says why of the others, and
/// cuts the open-loop error. (Moved from a real-time run of the same
/// program: the minute of recording took a minute there, ~0.1 s here.)
#[test]
fn calibration_recovers_a_perturbed_fish_from_its_recording() {
    use shoal_proto::TurnDirection;
    use shoal_recorder::calibrate::{self, Factor, FitOptions};
    let known = [
        (Factor::SurgeDrag, 1.15),
        (Factor::CrossflowDrag, 1.04),
        (Factor::YawDamping, 0.8),
        (Factor::ServoRateLimit, 0.85),
        (Factor::TailStiffness, 1.1),
        (Factor::AddedMass, 1.0),
    ];
    let pool = Tank {
        length_m: 20.0,
        width_m: 20.0,
        margin_m: 0.03,
    };
    let mut setup = FleetSetup::like_shoal_up(1, 1);
    setup.tank = pool;
    setup.fence = false;
    let defaults = shoal_twin::FishParams::default();
    let f = &mut setup.fish[0];
    (f.x_m, f.y_m) = (10.0, 10.0);
    let p = &mut f.physics.params;
    p.hydro.surge_drag_coefficient = defaults.hydro.surge_drag_coefficient * 1.15;
    p.hydro.yaw_damping_n_m_s = defaults.hydro.yaw_damping_n_m_s * 0.8;
    p.servo.rate_limit_deg_s = defaults.servo.rate_limit_deg_s * 0.85;
    p.tail.youngs_modulus_pa = defaults.tail.youngs_modulus_pa * 1.1;
    let mut fleet = Fleet::new(setup, true).unwrap();
    fleet.run_for(Duration::from_secs(1)); // at rest first, as a session starts
    let swim = |frequency_hz, amplitude_deg| Gait::Swim {
        frequency_hz,
        amplitude_deg,
        bias_deg: 0.0,
    };
    let program = [
        (swim(2.5, 50.0), 4.0),
        (Gait::Stop, 3.0),
        (Gait::paper_turn(TurnDirection::Left), 4.5),
        (swim(3.5, 60.0), 3.0),
        (Gait::Stop, 3.0),
        (Gait::paper_turn(TurnDirection::Right), 4.5),
        (swim(1.5, 40.0), 3.0),
        (Gait::Stop, 3.0),
    ];
    // Twice through: a minute of swimming.
    for (gait, seconds) in program.iter().chain(program.iter()) {
        assert!(fleet.command(fish1(), *gait));
        fleet.run_for(Duration::from_secs_f64(*seconds));
    }
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("session.mcap");
    shoal_scenario::log::write_mcap(&fleet.log, &file).unwrap();
    let keys = shoal_proto::Keys::default();
    let rec = calibrate::load(&[file], &keys, fish1()).unwrap();
    assert!(rec.duration_s() > 55.0, "{} s", rec.duration_s());
    let options = FitOptions {
        walls: Some(shoal_sim::walls_of(&pool)),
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
    // The recording pins something down: with seed 1, the servo's limit
    // and surge drag to +-3 % (x0.848 and x1.111 of true x0.85 and x1.15),
    // just short of identifiable (+-2.5 %); cross-flow drag, yaw damping and
    // tail stiffness trade off with each other, +-8-14 %. So: at least one
    // factor known to twice the identifiable bound.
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
}
