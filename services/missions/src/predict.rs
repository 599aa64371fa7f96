//! A mission flown ahead of time on the twin: the executor's own controller
//! against the calibrated model, from rest at the fish's pose. The missions
//! service uses it to refuse a mission the twin says would drive the fish into
//! a wall (a 90 deg turn travels ~0.6 m forward and ~0.6 m sideways, so in a
//! 1 m wide tank most turns from near a wall do); the controller tests and the
//! `fly` example use it to fly missions in closed loop.
//!
//! Pure and cheap: the twin steps in ~2 us, so a 10 s mission is ~1 ms.

use shoal_proto::messages::MissionRequest;
use shoal_twin::gait::{GaitGenerator, SERVO_RATE_HZ};
use shoal_twin::{FishParams, Twin, TwinState};

use crate::control::{ControlParams, Controller, Pose, Step};

/// How a flown mission ended.
#[derive(Debug, Clone)]
pub struct Flight {
    /// The controller's last word (`Fail` "out of time" if `max_s` ran out).
    pub end: Step,
    /// Mission time at the end.
    pub t_s: f64,
    /// The twin 2 s after the end (its last gait on; a stopped fish glides).
    pub twin: Twin,
}

/// Fly `request` from rest at `start`: servo at 50 Hz, controller every other
/// frame (25 Hz) on the twin's pose, each new gait applied at once (a perfect
/// radio), for at most `max_s`. `on_state` sees every twin state, the coast to
/// rest after the end included.
pub fn fly(
    request: MissionRequest,
    start: Pose,
    control: ControlParams,
    params: &FishParams,
    max_s: f64,
    mut on_state: impl FnMut(f64, &TwinState),
) -> Result<Flight, String> {
    let mut twin = Twin::new(params.clone()).map_err(|e| e.to_string())?;
    twin.set_pose(start.x_m, start.y_m, start.heading_deg);
    let mut gen = GaitGenerator::new(params.active_body);
    let mut ctl = Controller::new(request, control);
    gen.set(ctl.first_gait());
    ctl.started_with(ctl.first_gait());
    let dt = 1.0 / f64::from(SERVO_RATE_HZ);
    let mut t = 0.0;
    let mut n = 0u64;
    let mut end = Step::Fail(format!("still running after {max_s} s"));
    while t < max_s {
        let s = twin.step(gen.next_servo_deg(), dt);
        t += dt;
        n += 1;
        on_state(t, s);
        if !n.is_multiple_of(2) {
            continue;
        }
        let pose = Pose {
            x_m: s.x_m,
            y_m: s.y_m,
            heading_deg: s.heading_deg,
        };
        match ctl.step(t, Some(pose)) {
            Step::Run(Some(g)) => gen.set(g),
            Step::Run(None) => {}
            done => {
                if let Step::Done(g) = &done {
                    gen.set(*g);
                }
                end = done;
                break;
            }
        }
    }
    let t_end = t;
    // Let the fish glide on after a stop, as it does.
    for _ in 0..(2 * SERVO_RATE_HZ) {
        t += dt;
        let s = twin.step(gen.next_servo_deg(), dt);
        on_state(t, s);
    }
    Ok(Flight {
        end,
        t_s: t_end,
        twin,
    })
}

/// Where a flown mission first leaves a rectangle, if it does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exit {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
}

/// Fly `request` and report the first instant the fish's head (O') or nose
/// goes beyond `[0, length] x [0, width]` by more than `tolerance_m` (the
/// model's error: a twin is not the fish) and further than it was at the start
/// (a fish already nosing a wall may still be turned away from it), or None.
pub fn first_exit(
    request: MissionRequest,
    start: Pose,
    control: ControlParams,
    params: &FishParams,
    tank: (f64, f64),
    tolerance_m: f64,
    max_s: f64,
) -> Result<Option<Exit>, String> {
    let (length, width) = tank;
    // How far a point is beyond the nearest wall (negative: inside).
    let beyond = |p: [f64; 2]| (-p[0]).max(p[0] - length).max(-p[1]).max(p[1] - width);
    let mut allowed: Option<f64> = None;
    let mut exit = None;
    fly(request, start, control, params, max_s, |t, s| {
        if exit.is_some() {
            return;
        }
        let head = [s.x_m, s.y_m];
        let nose = s.midline_m.first().copied().unwrap_or(head);
        let worst = beyond(head).max(beyond(nose));
        let allowed = *allowed.get_or_insert(worst.max(0.0) + tolerance_m);
        if worst > allowed {
            let p = if beyond(head) >= beyond(nose) {
                head
            } else {
                nose
            };
            exit = Some(Exit {
                t_s: t,
                x_m: p[0],
                y_m: p[1],
            });
        }
    })?;
    Ok(exit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_twin::TurnDirection;

    fn turn(direction: TurnDirection) -> MissionRequest {
        MissionRequest::Turn {
            direction,
            angle_deg: 90.0,
        }
    }

    #[test]
    fn a_turn_near_the_wall_is_seen_to_hit_it_and_one_mid_tank_is_not() {
        let p = FishParams::default();
        let c = ControlParams::default();
        // Heading +x along the bottom wall, turning right (towards it).
        let low = Pose {
            x_m: 0.5,
            y_m: 0.2,
            heading_deg: 0.0,
        };
        let hit = first_exit(
            turn(TurnDirection::Right),
            low,
            c,
            &p,
            (2.0, 1.0),
            0.02,
            30.0,
        )
        .unwrap()
        .expect("a right turn 0.2 m from the wall reaches it");
        assert!(hit.y_m < 0.0, "{hit:?}");
        // Near the top-left corner heading down, a left turn ends mid-tank
        // (the start of tests/missions.rs's closed-loop turn).
        let corner = Pose {
            x_m: 0.3,
            y_m: 0.9,
            heading_deg: -90.0,
        };
        let none = first_exit(
            turn(TurnDirection::Left),
            corner,
            c,
            &p,
            (2.0, 1.0),
            0.02,
            30.0,
        )
        .unwrap();
        assert_eq!(none, None);
        // Only going further out counts: a fish whose nose is already 7 cm past
        // the end wall (the twin knows no walls) and stays put is not refused.
        let at_wall = Pose {
            x_m: 1.95,
            y_m: 0.5,
            heading_deg: 0.0,
        };
        let stay = first_exit(MissionRequest::Stop, at_wall, c, &p, (2.0, 1.0), 0.02, 5.0);
        assert_eq!(stay.unwrap(), None);
        let on = MissionRequest::Swim {
            frequency_hz: 1.5,
            amplitude_deg: 30.0,
            bias_deg: 0.0,
            duration_s: Some(2.0),
            distance_m: None,
        };
        let further = first_exit(on, at_wall, c, &p, (2.0, 1.0), 0.02, 5.0).unwrap();
        assert!(further.is_some_and(|e| e.x_m > 2.09), "{further:?}");
    }

    #[test]
    fn a_flight_ends_with_the_controller_and_the_twin_at_rest() {
        let f = fly(
            turn(TurnDirection::Left),
            Pose {
                x_m: 1.0,
                y_m: 0.5,
                heading_deg: 0.0,
            },
            ControlParams::default(),
            &FishParams::default(),
            30.0,
            |_, _| {},
        )
        .unwrap();
        assert!(matches!(f.end, Step::Done(_)), "{:?}", f.end);
        // 2 s after the stop it is all but still (it glides ~0.2-0.3 m).
        assert!(f.twin.state().surge_m_s.abs() < 0.1, "{:?}", f.twin.state());
        assert!(f.t_s > 1.0 && f.t_s < 30.0);
    }
}
