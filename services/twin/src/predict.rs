//! `shoal/fish/{id}/twin/predict`: a mission flown ahead from a fish's live
//! twin. Pure: the service calls [`predict`] off its loop and replies.
//!
//! The flight starts from the last confirmed state (the twin's full state and
//! the fish's own parameters, the gait generator in the phase of its last
//! samples), flies the missions' own controller in closed loop in the twin's
//! walls (`shoal_pilot`), and is judged by the fence against the request's
//! tank (its margin).

use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::Step;
use shoal_proto::messages::{PredictRequest, Prediction, Reservation};
use shoal_proto::Tank;
use shoal_twin::Walls;

use crate::lockstep::Lockstep;

/// Longest horizon a request may ask for.
pub const MAX_HORIZON_S: f64 = 600.0;

/// Fly `request` from where [`crate::twins::Twins::flight_from`] says a
/// prediction asked now starts: the twin projected ahead by its lead.
pub fn predict_from(
    from: crate::twins::FlightFrom,
    request: &PredictRequest,
    walls: Option<Walls>,
) -> Result<Prediction, String> {
    let mut projected = from.projected;
    projected.advance_to(from.lead_s);
    predict(
        projected.lockstep(),
        request,
        walls,
        from.mean_heading_deg,
        from.library.as_deref(),
    )
}

/// Fly `request` from `lockstep`'s fish. `walls` are the twin's (the
/// service's tank); the request's tank sets the margin (and, without walls of
/// the service's own, the walls). `mean_heading_deg`: the fish's heading
/// averaged over its last flapping cycles (the service's recent states), so a
/// turn is measured from the way it is going; None: from its head's heading.
/// `library`: the planner's primitives for the fish's model (its lattice).
pub fn predict(
    lockstep: &Lockstep,
    request: &PredictRequest,
    walls: Option<Walls>,
    mean_heading_deg: Option<f64>,
    library: Option<&shoal_pilot::plan::Library>,
) -> Result<Prediction, String> {
    let started = std::time::Instant::now();
    let horizon = request.horizon_s.unwrap_or(60.0);
    if !(horizon.is_finite() && horizon > 0.0 && horizon <= MAX_HORIZON_S) {
        return Err(format!(
            "horizon_s = {horizon} is out of range: 0 < horizon_s <= {MAX_HORIZON_S}"
        ));
    }
    let tank = match (request.tank, walls) {
        (Some(t), _) => t,
        (None, Some(w)) => Tank {
            length_m: w.length_m,
            width_m: w.width_m,
            ..Tank::default()
        },
        (None, None) => Tank::default(),
    };
    tank.validate()?;
    let walls = walls.or(Some(Walls::new(tank.length_m, tank.width_m)));
    let (twin, gait) = lockstep.flight_start();
    let latest = lockstep.latest();
    let start = FlightStart {
        twin,
        gait,
        mean_heading_deg,
    };
    let setup = FlightSetup {
        walls,
        max_s: horizon,
        ..FlightSetup::default()
    };
    let (fence, flight, plan) = match (&request.mission, request.gaits.as_slice()) {
        (Some(mission), []) => {
            if request.avoid.len() > Reservation::MAX_COUNT {
                return Err(format!(
                    "avoid: {} reservations, at most {}",
                    request.avoid.len(),
                    Reservation::MAX_COUNT
                ));
            }
            for r in &request.avoid {
                r.validate()?;
            }
            shoal_pilot::plan::plan_among(&start, *mission, &tank, &setup, library, &request.avoid)
        }
        (None, gaits) if !gaits.is_empty() => {
            PredictRequest::validate_gaits(
                gaits,
                shoal_twin::gait::max_servo_deg(&lockstep.twin().params().active_body),
            )?;
            let program: Vec<_> = gaits.iter().map(|g| (g.gait, g.duration_s)).collect();
            let (fence, flight) = shoal_pilot::fence::judge_gaits(&start, &program, &tank, &setup);
            (fence, flight, None)
        }
        (Some(_), _) => return Err("give a mission or gaits, not both".into()),
        (None, _) => return Err("give a mission or gaits to fly: neither was given".into()),
    };
    let outcome = match &flight.end {
        Step::Done(_) => "succeeded".to_string(),
        Step::Fail(why) => format!("failed: {why}"),
        Step::Run(_) => "running".to_string(),
    };
    let mut path = flight.path.clone();
    // At most 2,000 points (200 s at 10 Hz): thin a longer flight evenly.
    if path.len() > 2000 {
        let every = path.len().div_ceil(2000);
        let last = path[path.len() - 1];
        path = path.into_iter().step_by(every).collect();
        if path.last() != Some(&last) {
            path.push(last);
        }
    }
    Ok(Prediction {
        fish: lockstep.id(),
        from: "twin".into(),
        from_t_s: latest.t_s,
        from_tick: latest.tick,
        end: flight.end_point(),
        path,
        mission_end_s: flight.end_s,
        outcome,
        first_contact: flight.first_contact,
        least_clearance_m: flight.least_clearance_m,
        least_clearance_at: flight.least_clearance_at,
        fence,
        plan,
        avoided: match request.mission {
            Some(_) => request.avoid.iter().map(|r| r.fish).collect(),
            None => Vec::new(),
        },
        compute_ms: started.elapsed().as_secs_f64() * 1e3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lockstep::Pose;
    use shoal_proto::messages::{FenceVerdict, MissionRequest, ServoBatch};
    use shoal_proto::FishId;
    use shoal_twin::gait::GaitGenerator;
    use shoal_twin::{FishParams, Gait};

    fn swimming_twin(seconds: f64) -> Lockstep {
        let id = FishId::new(1).unwrap();
        let mut l = Lockstep::new(
            id,
            FishParams::default(),
            Pose {
                x_m: 0.3,
                y_m: 0.5,
                heading_deg: 0.0,
            },
        )
        .unwrap();
        let mut g = GaitGenerator::new(FishParams::default().active_body);
        g.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        });
        let n = (seconds * 50.0) as usize;
        let batch = ServoBatch {
            fish: id,
            first_tick: 0,
            period_s: 0.02,
            servo_deg: (0..n).map(|_| g.next_servo_deg()).collect(),
            gap_ticks: 0,
        };
        l.on_servo(&batch).unwrap();
        l
    }

    #[test]
    fn a_stop_asked_of_a_swimming_fish_predicts_its_glide() {
        let l = swimming_twin(1.0);
        let x0 = l.twin().state().x_m;
        let req = PredictRequest {
            mission: Some(MissionRequest::Stop),
            gaits: Vec::new(),
            horizon_s: None,
            tank: None,
            avoid: Vec::new(),
        };
        let p = predict(&l, &req, Some(Walls::default()), None, None).unwrap();
        assert_eq!(p.from, "twin");
        assert_eq!(p.from_tick, 49);
        assert_eq!(p.fence, FenceVerdict::Fits);
        assert!(p.end.x_m - x0 > 0.2, "it glides on: {:?}", p.end);
        assert!(p.compute_ms > 0.0);
        // A new swim is flown from the moving fish, not from a fish at rest
        // there: both are cut short, at different times.
        let swim = MissionRequest::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
            duration_s: Some(10.0),
            distance_m: None,
        };
        let moving = predict(
            &l,
            &PredictRequest {
                mission: Some(swim),
                ..req.clone()
            },
            None,
            None,
            None,
        )
        .unwrap();
        let FenceVerdict::CutShort {
            duration_s: d_moving,
            ..
        } = moving.fence
        else {
            panic!("{:?}", moving.fence);
        };
        let mut rest = Lockstep::new(
            l.id(),
            FishParams::default(),
            Pose {
                x_m: x0,
                y_m: l.twin().state().y_m,
                heading_deg: l.twin().state().heading_deg,
            },
        )
        .unwrap();
        rest.set_walls(Some(Walls::default()));
        let still = predict(
            &rest,
            &PredictRequest {
                mission: Some(swim),
                ..req
            },
            None,
            None,
            None,
        )
        .unwrap();
        let FenceVerdict::CutShort {
            duration_s: d_still,
            ..
        } = still.fence
        else {
            panic!("{:?}", still.fence);
        };
        assert!(moving.path[0].speed_m_s > 0.1, "{:?}", moving.path[0]);
        assert!(still.path[0].speed_m_s < 0.01, "{:?}", still.path[0]);
        assert!(
            (d_moving - d_still).abs() > 0.3,
            "moving {d_moving} s, at rest {d_still} s"
        );
    }

    #[test]
    fn a_bad_horizon_is_named() {
        let l = swimming_twin(0.1);
        let e = predict(
            &l,
            &PredictRequest {
                mission: Some(MissionRequest::Stop),
                gaits: Vec::new(),
                horizon_s: Some(-1.0),
                tank: None,
                avoid: Vec::new(),
            },
            None,
            None,
            None,
        )
        .unwrap_err();
        assert!(e.contains("horizon_s = -1"), "{e}");
    }

    /// A program of gaits is flown open loop: a 2 s swim then the tail
    /// straight glides as the 2 s swim mission does; bad programs are named.
    #[test]
    fn a_program_of_gaits_flies_like_the_mission_it_spells_out() {
        use shoal_proto::messages::TimedGait;
        let l = swimming_twin(0.1);
        let swim = Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        };
        let program = PredictRequest {
            mission: None,
            gaits: vec![TimedGait {
                gait: swim,
                duration_s: 2.0,
            }],
            horizon_s: None,
            tank: None,
            avoid: Vec::new(),
        };
        let p = predict(&l, &program, None, None, None).unwrap();
        let m = predict(
            &l,
            &PredictRequest {
                mission: Some(MissionRequest::Swim {
                    frequency_hz: 2.0,
                    amplitude_deg: 40.0,
                    bias_deg: 0.0,
                    duration_s: Some(2.0),
                    distance_m: None,
                }),
                gaits: Vec::new(),
                ..program.clone()
            },
            None,
            None,
            None,
        )
        .unwrap();
        assert_eq!(p.outcome, "succeeded");
        let (a, b) = (p.end, m.end);
        // The mission's controller starts a frame later: centimetres apart.
        assert!(
            (a.x_m - b.x_m).hypot(a.y_m - b.y_m) < 0.05,
            "{a:?} vs {b:?}"
        );
        assert!(a.x_m > 0.8, "it swam and glided: {a:?}");

        let bad = |r: PredictRequest| predict(&l, &r, None, None, None).unwrap_err();
        let e = bad(PredictRequest {
            gaits: vec![TimedGait {
                gait: swim,
                duration_s: -1.0,
            }],
            ..program.clone()
        });
        assert!(e.contains("gaits[0].duration_s = -1"), "{e}");
        let e = bad(PredictRequest {
            gaits: vec![TimedGait {
                gait: Gait::Swim {
                    frequency_hz: 9.0,
                    amplitude_deg: 40.0,
                    bias_deg: 0.0,
                },
                duration_s: 1.0,
            }],
            ..program.clone()
        });
        assert!(e.contains("gaits[0].gait") && e.contains("9"), "{e}");
        let e = bad(PredictRequest {
            mission: Some(MissionRequest::Stop),
            ..program.clone()
        });
        assert!(e.contains("not both"), "{e}");
        let e = bad(PredictRequest {
            gaits: Vec::new(),
            ..program
        });
        assert!(e.contains("neither"), "{e}");
    }
}
