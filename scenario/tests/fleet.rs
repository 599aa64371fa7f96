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
