use super::*;
use crate::control::Pose;
use crate::predict::fly;
use shoal_proto::messages::Reservation;
use shoal_twin::{FishParams, Gait};

fn at(x_m: f64, y_m: f64, heading_deg: f64) -> FlightStart {
    FlightStart::at_rest(
        &FishParams::default(),
        Pose {
            x_m,
            y_m,
            heading_deg,
        },
    )
    .unwrap()
}

/// In the middle of the tank, a right 45 deg turn by the turn controller
/// alone travels 0.8 m (its sized beats are strokes, its coast is long) into
/// the side wall, and the fence refuses it; braked, it fits.
#[test]
fn a_turn_the_controller_alone_would_run_into_a_wall_is_planned_braked() {
    let (tank, setup) = (Tank::default(), FlightSetup::default());
    let start = at(1.0, 0.5, 0.0);
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Right,
        angle_deg: 45.0,
    };
    let (plain, _) = fence::judge(&start, turn, &tank, &setup);
    assert!(matches!(plain, FenceVerdict::Refused { .. }), "{plain:?}");
    let (verdict, flight, plan) = plan_mission(&start, turn, &tank, &setup, None);
    assert_eq!(verdict, FenceVerdict::Fits);
    let plan = plan.expect("a plan");
    println!("{}: {:?}", plan.why, plan.steps);
    assert!(plan.steps.iter().any(|s| matches!(
        s,
        PlanStep::Gait {
            gait: Gait::Servo { .. },
            ..
        }
    )));
    assert!(matches!(plan.steps.last(), Some(PlanStep::Glide { .. })));
    assert_eq!(flight.contact_s, 0.0);
    assert!(flight.least_clearance_m >= tank.margin_m - fence::TOLERANCE_M);
    let turned = plan.end.mean_heading_deg;
    assert!((turned + 45.0).abs() <= TURN_MET_DEG, "turned {turned:.1}");
    // The plan carries its predicted flight, to the millimetre, every 0.2 s.
    assert!(plan.path.windows(2).all(|w| w[1].t_s > w[0].t_s));
    assert_eq!(plan.path.last(), Some(&plan.end));
    assert!(plan.steps_end_s <= plan.end.t_s);
}

/// A plan's turns are measured from where the fish pointed when the plan
/// started: a held bend yaws it part of the way, the closing turn the rest.
#[test]
fn a_plans_turn_ends_on_the_heading_from_the_plans_start() {
    let open_water = FlightSetup {
        walls: None,
        ..FlightSetup::default()
    };
    for (servo_deg, direction, heading_deg) in [
        (45.0, TurnDirection::Left, 90.0),
        (-45.0, TurnDirection::Right, -60.0),
        // The hold overshoots a small turn: the closing turn goes back.
        (60.0, TurnDirection::Left, 10.0),
    ] {
        let steps = [
            PlanStep::Gait {
                gait: Gait::Servo { servo_deg },
                duration_s: 2.0,
            },
            PlanStep::Turn {
                direction,
                heading_deg,
                fine: true,
            },
            glide(&open_water),
        ];
        let f = fly_plan(&at(10.0, 10.0, 30.0), &steps, &open_water, |_, _| {});
        assert!(matches!(f.end, crate::Step::Done(_)), "{:?}", f.end);
        let turned = f.end_point().mean_heading_deg - 30.0;
        assert!(
            (turned - heading_deg).abs() <= TURN_MET_DEG,
            "hold {servo_deg}: turned {turned:.1} of {heading_deg}"
        );
    }
}

/// A goto's plan is aimed so that the fish comes to rest on the point: the
/// goto controller alone arrives slowed and glides on past it.
#[test]
fn a_goto_is_aimed_so_that_the_fish_comes_to_rest_on_the_point() {
    let (tank, setup) = (Tank::default(), FlightSetup::default());
    let start = at(0.3, 0.5, 0.0);
    let goto = MissionRequest::Goto { x_m: 1.0, y_m: 0.5 };
    let plain = fly(&start, goto, &setup, |_, _| {}).end_point();
    let plain_miss = (plain.x_m - 1.0).hypot(plain.y_m - 0.5);
    let (verdict, flight, plan) = plan_mission(&start, goto, &tank, &setup, None);
    assert_eq!(verdict, FenceVerdict::Fits);
    let plan = plan.expect("a plan");
    let e = flight.end_point();
    let miss = (e.x_m - 1.0).hypot(e.y_m - 0.5);
    println!(
        "{} ({} flown): rest {miss:.3} m off the point; the goto alone {plain_miss:.3} m",
        plan.why, plan.candidates
    );
    assert!(miss <= 0.06, "{miss:.3}");
    assert!(plain_miss > 0.1, "{plain_miss:.3}");
    // It has succeeded only once it has slowed: the glide is its last step.
    assert!(matches!(plan.steps.last(), Some(PlanStep::Glide { .. })));
}

/// A glide step ends once the fish is slower than asked over a second, and
/// a plan of one mission step runs that mission as it is.
#[test]
fn the_runner_runs_a_glide_until_slowed_and_a_single_mission_as_it_is() {
    let open_water = FlightSetup {
        walls: None,
        ..FlightSetup::default()
    };
    let swim = MissionRequest::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 0.0,
        duration_s: Some(2.0),
        distance_m: None,
    };
    let start = at(1.0, 1.0, 0.0);
    let alone = fly(&start, swim, &open_water, |_, _| {});
    let single = fly_plan(
        &start,
        &[PlanStep::Mission { mission: swim }],
        &open_water,
        |_, _| {},
    );
    assert_eq!(alone.end_s, single.end_s);
    assert_eq!(alone.end_point(), single.end_point());
    let glided = fly_plan(
        &start,
        &[
            PlanStep::Mission { mission: swim },
            PlanStep::Glide {
                below_m_s: 0.05,
                max_s: 30.0,
            },
        ],
        &open_water,
        |_, _| {},
    );
    let end_s = glided.end_s.expect("it ended");
    let at_end = glided.point_at(end_s).unwrap();
    assert!(end_s > 4.0, "the glide lasted until {end_s:.1} s");
    assert!(at_end.speed_m_s < 0.06, "{at_end:?}");
}

/// The lattice's primitives start and end at rest and move the fish the
/// same way wherever they start: a left 180 deg turn-around fits from
/// y = 0.25 m of the 1 m wide tank heading along it, alone; from y = 0.2 m
/// nearer the end wall only after a first primitive; from the middle of the
/// tank, y = 0.5 m, no chain of up to four fits (the turn-around's O'
/// circles ~0.52 m across: docs/planner.md).
#[test]
fn the_lattice_chains_primitives_to_where_a_turn_around_fits() {
    let setup = FlightSetup::default();
    let tank = Tank::default();
    let library = Library::new(&FishParams::default(), &setup).unwrap();
    let goal = lattice::Goal::Heading {
        heading_deg: 180.0,
        within_deg: TURN_MET_DEG,
    };
    let alone = lattice::search(&library, (0.5, 0.25, 0.0), goal, &tank, 2, 4);
    assert_eq!(alone[0].kinds.len(), 1, "{alone:?}");
    let chained = lattice::search(&library, (0.3, 0.2, 0.0), goal, &tank, 2, 4);
    assert!(
        !chained.is_empty() && chained.iter().all(|c| c.kinds.len() >= 2),
        "{chained:?}"
    );
    assert!(lattice::search(&library, (1.0, 0.5, 0.0), goal, &tank, 3, 4).is_empty());
    // And the planner's plan from (0.3, 0.2) m, flown whole, fits and ends
    // on the heading.
    let start = at(0.3, 0.2, 0.0);
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 180.0,
    };
    let (plain, _) = fence::judge(&start, turn, &tank, &setup);
    assert!(matches!(plain, FenceVerdict::Refused { .. }), "{plain:?}");
    let (verdict, flight, plan) = plan_mission(&start, turn, &tank, &setup, Some(&library));
    assert_eq!(verdict, FenceVerdict::Fits);
    let plan = plan.expect("a plan");
    println!("{}", plan.why);
    assert_eq!(flight.contact_s, 0.0);
    let turned = crate::control::wrap_deg(plan.end.mean_heading_deg - 180.0);
    assert!(turned.abs() <= TURN_MET_DEG, "{turned:.1} off");
}

fn swim_for(duration_s: f64) -> MissionRequest {
    MissionRequest::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 30.0,
        bias_deg: 0.0,
        duration_s: Some(duration_s),
        distance_m: None,
    }
}

/// Fish 2 swims across fish 1's lane at x = 0.9 m, from y = 0.1 to 0.9 m
/// over 8 s, then rests there. Fish 1, at rest at (0.5, 0.5) facing it,
/// is asked for a 2 s swim: now, it would meet fish 2 on the way; the plan
/// waits first (the fish held still), and its whole path, wait included,
/// keeps clear of fish 2's.
#[test]
fn a_swim_into_a_fish_crossing_its_lane_waits_for_it_to_pass() {
    let (tank, setup) = (Tank::default(), FlightSetup::default());
    let start = at(0.5, 0.5, 0.0);
    let swim = swim_for(2.0);
    let crossing = Reservation {
        fish: shoal_proto::FishId::new(2).unwrap(),
        path: (0..=40)
            .map(|i| PathPoint {
                t_s: i as f64 * 0.2,
                x_m: 0.9,
                y_m: 0.1 + 0.02 * i as f64,
                mean_heading_deg: 90.0,
                speed_m_s: 0.1,
            })
            .collect(),
    };
    let avoid = [crossing];
    let (alone, alone_flight, _) = plan_mission(&start, swim, &tank, &setup, None);
    assert_eq!(alone, FenceVerdict::Fits);
    let traffic = Traffic::new(&avoid, &start.twin);
    let meeting = traffic.first_meeting(&alone_flight.path, 0.0);
    assert!(meeting.is_some(), "as asked, it meets fish 2");
    let (verdict, flight, plan) = plan_among(&start, swim, &tank, &setup, None, &avoid);
    assert_eq!(verdict, FenceVerdict::Fits);
    let plan = plan.expect("a plan");
    assert!(
        matches!(
            plan.steps[0],
            PlanStep::Gait {
                gait: Gait::Stop,
                duration_s
            } if duration_s >= 1.0
        ),
        "{:?}",
        plan.steps
    );
    assert!(plan.why.contains("fish 2"), "{}", plan.why);
    assert_eq!(traffic.first_meeting(&flight.path, 0.0), None);
}

/// A fish resting right in the lane does not move away: no wait clears it.
/// The swim is cut short so that its coast stops short of the fish (as the
/// fence cuts one short of a wall), naming the fish; a swim from right
/// behind it is refused.
#[test]
fn a_swim_into_a_fish_at_rest_is_cut_short_of_it_or_refused_naming_it() {
    let (tank, setup) = (Tank::default(), FlightSetup::default());
    let start = at(0.5, 0.5, 0.0);
    let resting = [Reservation::at_rest(
        shoal_proto::FishId::new(3).unwrap(),
        1.3,
        0.5,
        90.0,
    )];
    let (verdict, flight, plan) = plan_among(&start, swim_for(2.0), &tank, &setup, None, &resting);
    match verdict {
        FenceVerdict::CutShort { duration_s, reason } => {
            assert!(duration_s < 2.0 && reason.contains("fish 3"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert!(plan.is_some());
    let traffic = Traffic::new(&resting, &start.twin);
    assert_eq!(traffic.first_meeting(&flight.path, 0.0), None);

    let behind = at(1.05, 0.5, 0.0);
    let (verdict, _, plan) = plan_among(&behind, swim_for(2.0), &tank, &setup, None, &resting);
    assert!(plan.is_none());
    match verdict {
        FenceVerdict::Refused { reason, .. } => {
            assert!(reason.contains("fish 3"), "{reason}");
            assert!(reason.contains("waiting up to 16 s"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
}

/// A right turn whose every way round passes a fish resting on that side is
/// refused, and the refusal advises what keeps clear of it: the same turn
/// the other way, which then plans clear.
#[test]
fn a_turn_into_a_resting_fish_is_refused_with_advice_that_keeps_clear_of_it() {
    let (tank, setup) = (Tank::default(), FlightSetup::default());
    let start = at(1.0, 0.5, 0.0);
    let resting = [Reservation::at_rest(
        shoal_proto::FishId::new(3).unwrap(),
        1.3,
        0.32,
        0.0,
    )];
    // Alone, the braked right 45 of the first test fits.
    let right = MissionRequest::Turn {
        direction: TurnDirection::Right,
        angle_deg: 45.0,
    };
    let (verdict, _, plan) = plan_among(&start, right, &tank, &setup, None, &resting);
    assert!(plan.is_none(), "{verdict:?}");
    let FenceVerdict::Refused {
        reason,
        advice,
        instead,
        ..
    } = verdict
    else {
        panic!("{verdict:?}")
    };
    assert!(reason.contains("fish 3"), "{reason}");
    let instead = instead.unwrap_or_else(|| panic!("no advice: {advice:?}"));
    assert!(
        advice
            .as_deref()
            .unwrap()
            .contains("clear of the walls and the other fish"),
        "{advice:?}"
    );
    let (verdict, flight, _) = plan_among(&start, instead, &tank, &setup, None, &resting);
    assert!(
        !matches!(verdict, FenceVerdict::Refused { .. }),
        "{instead:?}: {verdict:?}"
    );
    let traffic = Traffic::new(&resting, &start.twin);
    assert_eq!(traffic.first_meeting(&flight.path, 0.0), None);
}
