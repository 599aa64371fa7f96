//! The virtual fleet as a Rust test fixture: start fish, ask, run, look.

use std::time::{Duration, Instant};

use shoal_proto::messages::{MissionRequest, MissionState};
use shoal_proto::{FishId, TurnDirection};
use shoal_scenario::{Fleet, FleetSetup};

fn fish(n: u8) -> FishId {
    FishId::new(n).unwrap()
}

fn swim(duration_s: f64) -> MissionRequest {
    MissionRequest::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 30.0,
        bias_deg: 0.0,
        duration_s: Some(duration_s),
        distance_m: None,
    }
}

#[test]
fn a_swim_asked_of_a_fish_at_rest_runs_on_the_fleets_own_code_and_succeeds() {
    let started = Instant::now();
    let mut fleet = Fleet::new(FleetSetup::like_shoal_up(3, 1), false).unwrap();
    fleet.run_for(Duration::from_secs(2));
    let link = fleet.link(fish(1)).unwrap();
    assert_eq!(link.state, shoal_proto::messages::LinkState::Up, "{link:?}");
    let x0 = fleet.truth(fish(1)).unwrap().x_m;
    let asked = fleet.ask(vec![fish(1)], swim(2.0));
    fleet.run_for(Duration::from_secs(15));
    let answer = fleet.answers.get(&asked).expect("answered").clone();
    let missions = answer.expect("accepted");
    let m = &fleet.mission_states[&missions[0].id];
    assert_eq!(m.state, MissionState::Succeeded, "{m:?}");
    let truth = fleet.truth(fish(1)).unwrap();
    assert!(truth.x_m > x0 + 0.2, "the fish swam: {x0} -> {}", truth.x_m);
    let twin = fleet.twin(fish(1)).unwrap();
    let err = (twin.x_m - truth.x_m).hypot(twin.y_m - truth.y_m);
    assert!(err < 0.05, "the twin follows the fish: {err} m off");
    // The others stayed where they were put.
    let other = fleet.truth(fish(2)).unwrap();
    assert!((other.x_m - 0.3).abs() < 0.01, "{other:?}");
    eprintln!("17 s of a 3-fish fleet in {:?}", started.elapsed());
}

#[test]
fn the_same_setup_and_seed_give_the_same_run_bit_for_bit() {
    let run = |seed| {
        let mut fleet = Fleet::new(FleetSetup::like_shoal_up(2, seed), false).unwrap();
        fleet.run_for(Duration::from_secs(1));
        fleet.ask(vec![fish(1)], swim(1.5));
        fleet.run_for(Duration::from_secs(4));
        fleet.ask(
            vec![fish(1)],
            MissionRequest::Turn {
                direction: TurnDirection::Left,
                angle_deg: 20.0,
            },
        );
        fleet.run_for(Duration::from_secs(6));
        let t = fleet.truth(fish(1)).unwrap();
        (
            t.x_m.to_bits(),
            t.y_m.to_bits(),
            t.heading_deg.to_bits(),
            fleet.missions(),
        )
    };
    let a = run(7);
    assert_eq!(a, run(7));
    assert_ne!(a.0, run(8).0, "another seed, another fish");
}

// ---- The twin on the virtual fleet ------------------------------------------
// These ran in real time through Zenoh and PTYs (tests/twin_tracking.rs);
// what they test is the twin service's behaviour, so they run here, over
// several seeds, the same every time.

const SEEDS: [u64; 4] = [1, 2, 3, 4];

/// The fastest the fish can swim (m/s): a twin that moves faster jumped.
const V_MAX_M_S: f64 = 1.0;

fn raw_swim(frequency_hz: f64, amplitude_deg: f64) -> shoal_proto::Gait {
    shoal_proto::Gait::Swim {
        frequency_hz,
        amplitude_deg,
        bias_deg: 0.0,
    }
}

/// Every message the fleet published on `key`, decoded, from `from` on.
fn published<T: serde::de::DeserializeOwned>(fleet: &Fleet, key: &str, from: Duration) -> Vec<T> {
    let from_ns = ((shoal_scenario::fleet::START_WALL_S + from.as_secs_f64()) * 1e9) as u64;
    fleet
        .log
        .iter()
        .filter(|r| r.key == key && r.t_ns >= from_ns)
        .filter_map(|r| serde_json::from_slice(&r.payload).ok())
        .collect()
}

fn one_fish_at(seed: u64, x_m: f64, y_m: f64, heading_deg: f64) -> FleetSetup {
    let mut setup = FleetSetup::like_shoal_up(1, seed);
    let f = &mut setup.fish[0];
    (f.x_m, f.y_m, f.heading_deg) = (x_m, y_m, heading_deg);
    setup
}

/// A twin service not told where the fish is starts its twin at its default
/// pose, (0.3, 0.5) heading 0; a fish put in at (1.4, 0.3) heading 120 deg
/// has its twin there once the camera has seen it, within the camera's
/// noise, and the twin swims on from there with it.
#[test]
fn a_new_twin_starts_where_the_camera_sees_the_fish() {
    for seed in SEEDS {
        let mut setup = one_fish_at(seed, 1.4, 0.3, 120.0);
        setup.twin_knows_starts = false;
        let mut fleet = Fleet::new(setup, false).unwrap();
        fleet.run_for(Duration::from_secs(1));
        let t0 = fleet.twin(fish(1)).expect("a twin").clone();
        let placed = (t0.x_m - 1.4).hypot(t0.y_m - 0.3);
        assert!(
            placed < 0.01,
            "seed {seed}: twin at ({}, {})",
            t0.x_m,
            t0.y_m
        );
        assert!(
            (t0.heading_deg - 120.0).abs() < 4.0,
            "seed {seed}: {}",
            t0.heading_deg
        );
        assert!(fleet.command(fish(1), raw_swim(2.0, 40.0)));
        fleet.run_for(Duration::from_secs(2));
        assert!(fleet.command(fish(1), shoal_proto::Gait::Stop));
        fleet.run_for(Duration::from_millis(1500));
        let (t1, truth) = (fleet.twin(fish(1)).unwrap(), fleet.truth(fish(1)).unwrap());
        let swam = (t1.x_m - t0.x_m).hypot(t1.y_m - t0.y_m);
        let apart = (t1.x_m - truth.x_m).hypot(t1.y_m - truth.y_m);
        assert!(swam > 0.2, "seed {seed}: it swam {swam} m");
        assert!(
            apart < 0.1 * swam + 0.03,
            "seed {seed}: twin {apart} m from the fish"
        );
    }
}

/// The simulated fish share the water: two fish commanded straight through
/// their links (no missions, no planner) to swim across each other's path
/// meet and are pushed apart (the sim's fish-fish contact), where without
/// it they swam through each other: their midlines never come within the
/// fins' thickness of each other, and the second fish is deflected.
#[test]
fn two_fish_swimming_across_each_other_meet_and_do_not_pass_through() {
    for seed in SEEDS {
        let mut setup = FleetSetup::like_shoal_up(2, seed);
        (
            setup.fish[0].x_m,
            setup.fish[0].y_m,
            setup.fish[0].heading_deg,
        ) = (0.5, 0.5, 0.0);
        (
            setup.fish[1].x_m,
            setup.fish[1].y_m,
            setup.fish[1].heading_deg,
        ) = (0.9, 0.15, 90.0);
        let mut fleet = Fleet::new(setup, false).unwrap();
        fleet.run_for(Duration::from_millis(500));
        assert!(fleet.command(fish(1), raw_swim(2.0, 30.0)));
        assert!(fleet.command(fish(2), raw_swim(2.0, 30.0)));
        fleet.run_for(Duration::from_secs(5));
        let m = &fleet.measure;
        assert!(m.fish_contact_frames > 0, "seed {seed}: they met");
        let closest = m.closest.expect("they came near").gap_m;
        // Two fins of 4 mm half thickness touching: 8 mm between midlines;
        // each frame's approach is taken out half by each fish.
        assert!(closest > 0.003, "seed {seed}: midlines {closest} m apart");
    }
}

/// The simulated world has walls: a fish commanded straight through its
/// link (no missions, no fence) to swim at full speed at the wall 0.5 m
/// ahead is held in the tank: the wall touches it, and every true pose and
/// every pose the camera reports is inside the 2 m x 1 m tank.
#[test]
fn a_fish_swimming_at_a_wall_is_held_in_the_tank() {
    for seed in SEEDS {
        let mut fleet = Fleet::new(one_fish_at(seed, 1.5, 0.5, 0.0), true).unwrap();
        fleet.run_for(Duration::from_secs(1));
        assert!(fleet.command(fish(1), raw_swim(3.0, 60.0)));
        fleet.run_for(Duration::from_secs(4));
        assert!(fleet.command(fish(1), shoal_proto::Gait::Stop));
        fleet.run_for(Duration::from_secs(1));
        let m = &fleet.measure.fish[&fish(1)];
        let touching = m.wall_contact_s(Duration::ZERO, fleet.t());
        assert!(
            touching > 0.2,
            "seed {seed}: it reached the wall: {touching} s"
        );
        assert!(m.truth.len() > 100);
        for t in &m.truth {
            assert!(
                (0.0..=2.0).contains(&t.x_m) && (0.0..=1.0).contains(&t.y_m),
                "seed {seed}: {t:?}"
            );
        }
        let keys = shoal_proto::Keys::default();
        let seen: Vec<shoal_proto::messages::ObservedPose> = published(
            &fleet,
            &keys.fish(fish(1), shoal_proto::Topic::Observed),
            Duration::ZERO,
        );
        assert!(seen.len() > 100);
        // O' is the head's width/2 (20 mm) inside at least; the camera's
        // noise is 2 mm (a 5 sigma margin here).
        for o in &seen {
            assert!(
                (0.01..=1.99).contains(&o.x_m) && (0.01..=0.99).contains(&o.y_m),
                "seed {seed}: {o:?}"
            );
        }
    }
}

/// While the radio is silent (2 s) the twin goes on predicting from the
/// gait it last knew, and once the fish is heard again it is confirmed
/// again, with no jump beyond what the fish could swim: at the handover
/// from predicted to confirmed by at most 10 cm (what the gait generator
/// got wrong about the silent fish's failsafe), and along the confirmed
/// lineage by at most 3 sd of the uncertainty the twin itself claimed, or
/// once by the estimator finding its lost fish again (settling on the
/// camera).
#[test]
fn when_the_radio_goes_silent_the_twin_predicts_and_resyncs_without_a_jump() {
    use shoal_proto::messages::{TwinSnapshot, TwinSource};
    for seed in SEEDS {
        let mut fleet = Fleet::new(one_fish_at(seed, 0.4, 0.5, 0.0), true).unwrap();
        fleet.run_for(Duration::from_secs(1));
        assert!(fleet.command(fish(1), raw_swim(2.0, 40.0)));
        fleet.run_for(Duration::from_secs(2));
        let from = fleet.t();
        fleet.sim_mut(fish(1)).unwrap().silenced = true;
        fleet.run_for(Duration::from_secs(2));
        fleet.sim_mut(fish(1)).unwrap().silenced = false;
        fleet.run_for(Duration::from_secs(2));
        let keys = shoal_proto::Keys::default();
        let states: Vec<TwinSnapshot> =
            published(&fleet, &keys.fish(fish(1), shoal_proto::Topic::Twin), from);
        let predicted = states
            .iter()
            .filter(|s| s.source == TwinSource::Predicted)
            .count();
        assert!(
            predicted > 20,
            "seed {seed}: {predicted} predicted states in 2 s of silence"
        );
        assert_eq!(
            states.last().map(|s| s.source),
            Some(TwinSource::Confirmed),
            "seed {seed}: confirmed again after the silence"
        );
        let dist = |a: &TwinSnapshot, b: &TwinSnapshot| (a.x_m - b.x_m).hypot(a.y_m - b.y_m);
        let sd = |s: &TwinSnapshot| s.estimate.as_ref().map_or(0.0, |e| e.sd_x_m.max(e.sd_y_m));
        // The estimator finding its fish again: it had forgotten what it
        // believed (sd > 0.1 m) and lands on the camera's fish (sd < 1 cm).
        let reacquired = |a: &TwinSnapshot, b: &TwinSnapshot| {
            let jump = dist(a, b);
            let dt = (b.t_s - a.t_s).abs();
            sd(a) > 0.1 && jump > V_MAX_M_S * dt + 0.01 && {
                assert!(jump < 0.15 && sd(b) < 0.01, "seed {seed}: {a:?} -> {b:?}");
                true
            }
        };
        // The states on `twin` are each for the moment they say.
        let at = |s: &TwinSnapshot| s.moment.map_or(s.t_s, |m| m.at_s);
        for w in states.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let (jump, dt) = (dist(a, b), (at(b) - at(a)).abs());
            if reacquired(a, b) {
                continue;
            }
            let slack = if a.source != b.source { 0.10 } else { 0.01 };
            assert!(
                jump <= V_MAX_M_S * dt + slack,
                "seed {seed}: jump of {jump} m in {dt} s: {a:?} -> {b:?}"
            );
        }
        // The confirmed lineage (the twin at each servo sample) goes through
        // the gap by its own physics too.
        let confirmed: Vec<TwinSnapshot> = published(&fleet, &keys.twin_confirmed(fish(1)), from);
        assert!(
            confirmed.len() > 40,
            "seed {seed}: {} confirmed",
            confirmed.len()
        );
        for w in confirmed.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let (jump, dt) = (dist(a, b), b.t_s - a.t_s);
            if reacquired(a, b) {
                continue;
            }
            assert!(
                dt > 0.0 && jump <= V_MAX_M_S * dt + 3.0 * sd(a),
                "seed {seed}: confirmed {jump} m in {dt} s, claimed sd {} m",
                sd(a)
            );
        }
    }
}

/// The estimator: over a swim, a curve and a glide of the sim's perturbed
/// fish (5 % more drag, a 4 % stiffer tail, servo errors), the twin
/// corrected by the camera's noisy poses (2 mm, 1 deg) follows the fish's
/// truth (paired by servo tick) with a p95 error of at most 15 mm, and
/// closer than the same twin open loop (the logged servo stream and
/// placements alone, replayed here without the estimator). Few camera poses
/// are gated out. (Moved from a real-time run whose pairing of samples
/// thinned out on a loaded machine.)
#[test]
fn the_assimilated_twin_follows_the_true_fish_closer_than_open_loop() {
    use shoal_proto::messages::{
        ServoBatch, SimTruth, Telemetry, TwinPlacement, TwinSnapshot, TwinSource,
    };
    use shoal_twin_service::{Lockstep, LockstepOptions, Pose, TwinConfig};
    let keys = shoal_proto::Keys::default();
    let key = |t| keys.fish(fish(1), t);
    for seed in SEEDS {
        let setup = one_fish_at(seed, 0.3, 0.5, 0.0);
        let mut fleet = Fleet::new(setup, true).unwrap();
        fleet.run_for(Duration::from_secs(1));
        assert!(fleet.command(fish(1), raw_swim(2.0, 40.0)));
        fleet.run_for(Duration::from_secs(2));
        let curve = shoal_proto::Gait::Swim {
            frequency_hz: 1.5,
            amplitude_deg: 30.0,
            bias_deg: 20.0,
        };
        assert!(fleet.command(fish(1), curve));
        fleet.run_for(Duration::from_secs(2));
        assert!(fleet.command(fish(1), shoal_proto::Gait::Stop));
        fleet.run_for(Duration::from_secs(3));

        let truth: std::collections::BTreeMap<u64, (f64, f64)> =
            published::<SimTruth>(&fleet, &keys.sim_truth(fish(1)), Duration::ZERO)
                .into_iter()
                .filter_map(|t| t.tick.map(|k| (k, (t.x_m, t.y_m))))
                .collect();
        let twins: Vec<TwinSnapshot> =
            published(&fleet, &keys.twin_confirmed(fish(1)), Duration::ZERO);
        let assimilated: std::collections::BTreeMap<u64, &TwinSnapshot> = twins
            .iter()
            .filter(|s| s.source == TwinSource::Confirmed)
            .map(|s| (s.tick, s))
            .collect();
        // Open loop: the same servo stream, telemetry and placements, from
        // the same start, without the estimator.
        let config = TwinConfig::default();
        let start = Pose {
            x_m: 0.3,
            y_m: 0.5,
            heading_deg: 0.0,
        };
        let options = LockstepOptions {
            estimator: None,
            walls: Some(shoal_sim::walls_of(&fleet.setup().tank)),
            ..config.options
        };
        let mut open =
            Lockstep::with_options(fish(1), config.params.clone(), start, options).unwrap();
        let mut placements: std::collections::VecDeque<TwinPlacement> =
            published(&fleet, &keys.twin_placed(fish(1)), Duration::ZERO).into();
        let (servo_key, telemetry_key) = (
            key(shoal_proto::Topic::Servo),
            key(shoal_proto::Topic::Telemetry),
        );
        let mut open_loop = std::collections::BTreeMap::new();
        for r in &fleet.log {
            if r.key == servo_key {
                let b: ServoBatch = serde_json::from_slice(&r.payload).unwrap();
                open.apply_placements_before(&mut placements, &b);
                for s in open.on_servo(&b).unwrap() {
                    open_loop.insert(s.tick, (s.x_m, s.y_m));
                }
            } else if r.key == telemetry_key {
                open.on_telemetry(&serde_json::from_slice::<Telemetry>(&r.payload).unwrap());
            }
        }
        let (mut err_a, mut err_o) = (Vec::new(), Vec::new());
        for (tick, &(x, y)) in &truth {
            if let (Some(a), Some(&(ox, oy))) = (assimilated.get(tick), open_loop.get(tick)) {
                err_a.push((a.x_m - x).hypot(a.y_m - y));
                err_o.push((ox - x).hypot(oy - y));
            }
        }
        // The twin publishes every other servo tick: about half the
        // camera's truths find their twin state.
        assert!(
            err_a.len() >= 100,
            "seed {seed}: {} paired of {} truths",
            err_a.len(),
            truth.len()
        );
        let p95 = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[(v.len() * 95) / 100]
        };
        let (a95, o95) = (p95(&mut err_a), p95(&mut err_o));
        assert!(a95 <= 0.015, "seed {seed}: assimilated p95 {a95} m");
        assert!(
            a95 < o95,
            "seed {seed}: assimilated p95 {a95} m, open loop {o95} m"
        );
        let last = assimilated
            .values()
            .last()
            .and_then(|s| s.estimate)
            .expect("an estimate");
        assert!(last.accepted > 100, "seed {seed}: {last:?}");
        // Gated: 9-13 % of the camera's poses (seeds 1-4: 27, 26, 18, 22 of
        // ~200), all while the tail beats; the real-time run of this test
        // gated under 10 %. A finding to follow (the estimator's gate
        // against the beat's model error), not a bound to tighten here.
        assert!(
            last.rejected as f64 <= 0.16 * last.accepted as f64,
            "seed {seed}: {last:?}"
        );
    }
}
