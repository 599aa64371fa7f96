//! A mission flown ahead of time: the executor's own controller in closed loop
//! against a twin, from the fish as it is (its twin's full state and its gait
//! generator's phase, or a fish at rest), in the tank's walls, until the fish
//! has coasted to rest.
//!
//! The one predictor of the system: the twin service flies it from each fish's
//! live twin (`shoal/fish/{id}/twin/predict`), the missions service judges
//! every mission by it ([`crate::fence`]), the controller tests fly missions
//! with it.
//!
//! Pure and cheap: a twin step with walls is a few microseconds, so a 10 s
//! mission and its coast are a few milliseconds (`cargo bench -p shoal-pilot`).

use shoal_proto::messages::{FlightEvent, MissionRequest, PathPoint};
use shoal_twin::gait::{GaitGenerator, SERVO_RATE_HZ};
use shoal_twin::{FishParams, Gait, Twin, TwinState, Walls};

use crate::control::{ControlParams, Controller, Pose, Step};

/// Where a flight starts: the fish's twin and the waveform its servo is
/// running (a gait generator in the fish's phase, so a new gait cross-fades
/// from where the tail is, as the fish's own does).
#[derive(Debug, Clone)]
pub struct FlightStart {
    pub twin: Twin,
    pub gait: GaitGenerator,
    /// The fish's heading averaged over its last flapping cycles
    /// ([`crate::control::MeanHeading`]; None: its head's, right at rest): a
    /// turn is measured from the way the fish is going.
    pub mean_heading_deg: Option<f64>,
}

impl FlightStart {
    /// A fish at rest at `pose`, its tail straight.
    pub fn at_rest(params: &FishParams, pose: Pose) -> Result<Self, String> {
        let mut twin = Twin::new(params.clone()).map_err(|e| e.to_string())?;
        twin.set_pose(pose.x_m, pose.y_m, pose.heading_deg);
        Ok(Self {
            gait: GaitGenerator::new(params.active_body),
            twin,
            mean_heading_deg: None,
        })
    }

    /// A fish that was at rest at `pose` and then ran `program` (gaits and
    /// how long each ran, open loop, no walls), as it is at the end: moving
    /// starts for surveys and tests.
    pub fn after(params: &FishParams, pose: Pose, program: &[(Gait, f64)]) -> Result<Self, String> {
        let mut from = Self::at_rest(params, pose)?;
        let mut mean = crate::control::MeanHeading::default();
        let dt = 1.0 / f64::from(SERVO_RATE_HZ);
        let mut t = 0.0;
        for &(gait, seconds) in program {
            from.gait.set(gait);
            for _ in 0..(seconds / dt).round() as usize {
                let s = from.twin.step(from.gait.next_servo_deg(), dt);
                t += dt;
                mean.push(t, s.heading_deg);
            }
        }
        from.mean_heading_deg = mean.mean_deg();
        Ok(from)
    }

    /// This fish `seconds` later, left to run its gait as it is (a coast,
    /// when its tail is stopped) in `setup`'s walls: where a mission asked
    /// then would start. The mean heading is the last second's of the wait
    /// (kept from now if the wait is shorter than a flapping cycle).
    pub fn later(&self, seconds: f64, setup: &FlightSetup) -> FlightStart {
        let mut next = self.clone();
        let dt = 1.0 / f64::from(SERVO_RATE_HZ);
        let mut mean = crate::control::MeanHeading::default();
        let steps = (seconds / dt).round() as usize;
        for i in 0..steps {
            let s = next.twin.step(next.gait.next_servo_deg(), dt);
            mean.push(i as f64 * dt, s.heading_deg);
            if let Some(w) = &setup.walls {
                w.resolve(&mut next.twin);
            }
        }
        if seconds >= crate::control::MEAN_HEADING_WINDOW_S {
            next.mean_heading_deg = mean.mean_deg();
        }
        next
    }
}

/// How a flight is flown.
#[derive(Debug, Clone, Copy)]
pub struct FlightSetup {
    pub control: ControlParams,
    /// The tank's walls; None: open water.
    pub walls: Option<Walls>,
    /// Longest mission time flown; a controller still running then is cut off
    /// there (its last gait runs on into the coast).
    pub max_s: f64,
    /// Longest coast after the mission's end: the fish glides ~1 m over ~40 s
    /// after a fast swim.
    pub coast_max_s: f64,
    /// Slower than this (and turning slower than 1 deg/s), a coasting fish
    /// counts as at rest and the flight ends. The twin's drag is quadratic, so
    /// a glide never quite ends: from 2 cm/s (1/15 of a body length per
    /// second) the twin creeps on at under 2 cm/s for a minute or more, which
    /// no flight judges (the next mission is judged from wherever it crept).
    pub rest_speed_m_s: f64,
}

impl Default for FlightSetup {
    fn default() -> Self {
        Self {
            control: ControlParams::default(),
            walls: Some(Walls::default()),
            max_s: 60.0,
            coast_max_s: 60.0,
            rest_speed_m_s: 0.02,
        }
    }
}

/// Turning slower than this, a coasting fish may count as at rest.
const REST_YAW_DEG_S: f64 = 1.0;
/// The path's sample period (10 Hz).
const PATH_EVERY: u64 = (SERVO_RATE_HZ / 10) as u64;
/// The mean heading's window: a cycle at 2 Hz (see [`PathPoint`]).
const MEAN_HEADING_SAMPLES: usize = (SERVO_RATE_HZ / 2) as usize;

/// A flown mission.
#[derive(Debug, Clone)]
pub struct Flight {
    /// The controller's last word (`Run(None)` if `max_s` ran out first).
    pub end: Step,
    /// Mission time at the controller's end (None: it ran out of time).
    pub end_s: Option<f64>,
    /// Every 0.1 s, mission and coast.
    pub path: Vec<PathPoint>,
    /// The head's distance to the nearest wall at the start.
    pub start_clearance_m: f64,
    /// The head's least distance to a wall over the flight, and where.
    pub least_clearance_m: f64,
    pub least_clearance_at: FlightEvent,
    /// The first instant any part of the fish touched a wall.
    pub first_contact: Option<FlightEvent>,
    /// The fish's fastest speed (m/s, before the wall's push) in any step it
    /// touched a wall: a brush or an impact.
    pub fastest_contact_m_s: f64,
    /// How long any part of the fish touched a wall, over the flight (s).
    pub contact_s: f64,
    /// The head's clearance over time: (t, clearance), every servo frame.
    pub clearance: Vec<(f64, f64)>,
    /// The whole outline's distance to each wall at the end of the coast
    /// (x = 0, x = length, y = 0, y = width, as [`Walls::gaps_m`]; infinite:
    /// open water).
    pub end_gaps_m: [f64; 4],
    /// The twin at the end of the coast.
    pub twin: Twin,
}

impl Flight {
    /// The path's sample nearest mission time `t_s` (None: no path).
    pub fn point_at(&self, t_s: f64) -> Option<PathPoint> {
        self.path
            .iter()
            .min_by(|a, b| (a.t_s - t_s).abs().total_cmp(&(b.t_s - t_s).abs()))
            .copied()
    }

    /// The fish at the end of the coast.
    pub fn end_point(&self) -> PathPoint {
        self.path.last().copied().unwrap_or(PathPoint {
            t_s: 0.0,
            x_m: self.twin.state().x_m,
            y_m: self.twin.state().y_m,
            mean_heading_deg: self.twin.state().heading_unwrapped_deg,
            speed_m_s: self.twin.state().speed_m_s,
        })
    }
}

/// Fly `request` from `start`: servo at 50 Hz, controller every other frame
/// (25 Hz) on the twin's pose, each new gait applied at once (a perfect radio),
/// the walls after every step. After the controller ends, the fish coasts on its
/// last gait until at rest or `coast_max_s`. `on_state` sees every twin state.
pub fn fly(
    start: &FlightStart,
    request: MissionRequest,
    setup: &FlightSetup,
    on_state: impl FnMut(f64, &TwinState),
) -> Flight {
    let mut ctl = Controller::new(request, setup.control);
    if let Some(m) = start.mean_heading_deg {
        ctl.set_mean_heading(m);
    }
    let first = ctl.first_gait();
    ctl.started_with(first);
    fly_driven(
        start,
        first,
        setup,
        |t, pose| ctl.step(t, Some(pose)),
        on_state,
    )
}

/// Fly a plan's steps from `start` with the executor's own runner
/// ([`crate::plan::PlanRunner`]), then the coast, as [`fly`] flies a mission.
pub fn fly_plan(
    start: &FlightStart,
    steps: &[shoal_proto::messages::PlanStep],
    setup: &FlightSetup,
    on_state: impl FnMut(f64, &TwinState),
) -> Flight {
    let mut runner = crate::plan::PlanRunner::new(steps.to_vec(), setup.control);
    if let Some(m) = start.mean_heading_deg {
        runner.set_mean_heading(m);
    }
    let first = runner.first_gait();
    runner.started_with(first);
    fly_driven(
        start,
        first,
        setup,
        |t, pose| runner.step(t, Some(pose)),
        on_state,
    )
}

/// Fly a program of gaits, open loop: each gait for its duration, then the
/// tail straight (a `Stop`) while the fish coasts to rest. The flight's end
/// is `Done(Stop)` at the program's end (or `Run(None)` if `setup.max_s`
/// cuts it off first).
pub fn fly_gaits(
    start: &FlightStart,
    gaits: &[(Gait, f64)],
    setup: &FlightSetup,
    on_state: impl FnMut(f64, &TwinState),
) -> Flight {
    // When each gait ends, mission time.
    let mut ends = Vec::with_capacity(gaits.len());
    let mut t_end = 0.0;
    for &(g, d) in gaits {
        t_end += d;
        ends.push((g, t_end));
    }
    let first = ends.first().map_or(Gait::Stop, |e| e.0);
    let mut index = 0;
    fly_driven(
        start,
        first,
        setup,
        move |t, _pose| {
            let mut changed = false;
            while index < ends.len() && t >= ends[index].1 - 1e-9 {
                index += 1;
                changed = true;
            }
            match ends.get(index) {
                None => Step::Done(Gait::Stop),
                Some(&(g, _)) if changed => Step::Run(Some(g)),
                Some(_) => Step::Run(None),
            }
        },
        on_state,
    )
}

/// The flight loop: `first` at once, then `drive` every other servo frame
/// (25 Hz) on the twin's pose, until it is done and the fish has coasted.
fn fly_driven(
    start: &FlightStart,
    first: Gait,
    setup: &FlightSetup,
    mut drive: impl FnMut(f64, Pose) -> Step,
    mut on_state: impl FnMut(f64, &TwinState),
) -> Flight {
    let mut twin = start.twin.clone();
    let mut gen = start.gait.clone();
    gen.set(first);
    let dt = 1.0 / f64::from(SERVO_RATE_HZ);
    let walls = setup.walls;
    let head_clearance = |twin: &Twin| match &walls {
        Some(w) => w.head_clearance(twin),
        None => (f64::INFINITY, [twin.state().x_m, twin.state().y_m]),
    };
    let (c0, p0) = head_clearance(&twin);
    let mut flight = Flight {
        end: Step::Run(None),
        end_s: None,
        path: Vec::new(),
        start_clearance_m: c0,
        least_clearance_m: c0,
        least_clearance_at: FlightEvent {
            t_s: 0.0,
            x_m: p0[0],
            y_m: p0[1],
        },
        first_contact: None,
        fastest_contact_m_s: 0.0,
        contact_s: 0.0,
        clearance: Vec::new(),
        end_gaps_m: [f64::INFINITY; 4],
        twin: twin.clone(),
    };
    let mut headings = std::collections::VecDeque::with_capacity(MEAN_HEADING_SAMPLES);
    let mut t = 0.0;
    let mut n = 0u64;
    let mut coast_from: Option<f64> = None;
    let mut record = |t: f64, n: u64, twin: &Twin, flight: &mut Flight| {
        let s = twin.state();
        if headings.len() == MEAN_HEADING_SAMPLES {
            headings.pop_front();
        }
        headings.push_back(s.heading_unwrapped_deg);
        let (c, p) = head_clearance(twin);
        flight.clearance.push((t, c));
        if c < flight.least_clearance_m {
            flight.least_clearance_m = c;
            flight.least_clearance_at = FlightEvent {
                t_s: t,
                x_m: p[0],
                y_m: p[1],
            };
        }
        if n.is_multiple_of(PATH_EVERY) {
            flight.path.push(PathPoint {
                t_s: t,
                x_m: s.x_m,
                y_m: s.y_m,
                mean_heading_deg: headings.iter().sum::<f64>() / headings.len() as f64,
                speed_m_s: s.speed_m_s,
            });
        }
    };
    loop {
        let servo = gen.next_servo_deg();
        let s = twin.step(servo, dt);
        let speed = s.surge_m_s.hypot(s.sway_m_s);
        let touch = walls.as_ref().and_then(|w| w.resolve(&mut twin));
        if touch.is_some() {
            flight.fastest_contact_m_s = flight.fastest_contact_m_s.max(speed);
            flight.contact_s += dt;
        }
        t += dt;
        n += 1;
        if let (Some(touch), None) = (touch, flight.first_contact) {
            flight.first_contact = Some(FlightEvent {
                t_s: t,
                x_m: touch.point_m[0],
                y_m: touch.point_m[1],
            });
        }
        on_state(t, twin.state());
        record(t, n, &twin, &mut flight);
        match coast_from {
            None => {
                if t >= setup.max_s {
                    coast_from = Some(t);
                } else if n.is_multiple_of(2) {
                    let s = twin.state();
                    let pose = Pose {
                        x_m: s.x_m,
                        y_m: s.y_m,
                        heading_deg: s.heading_deg,
                    };
                    match drive(t, pose) {
                        Step::Run(Some(g)) => gen.set(g),
                        Step::Run(None) => {}
                        done => {
                            if let Step::Done(g) = &done {
                                gen.set(*g);
                            }
                            flight.end = done;
                            flight.end_s = Some(t);
                            coast_from = Some(t);
                        }
                    }
                }
            }
            Some(t0) => {
                let s = twin.state();
                let still = s.surge_m_s.hypot(s.sway_m_s) < setup.rest_speed_m_s
                    && s.yaw_rate_deg_s.abs() < REST_YAW_DEG_S
                    && t - t0 > 1.0;
                if still || t - t0 >= setup.coast_max_s {
                    break;
                }
            }
        }
    }
    if !n.is_multiple_of(PATH_EVERY) {
        // The last state is on the path too.
        let s = twin.state();
        flight.path.push(PathPoint {
            t_s: t,
            x_m: s.x_m,
            y_m: s.y_m,
            mean_heading_deg: s.heading_unwrapped_deg,
            speed_m_s: s.speed_m_s,
        });
    }
    if let Some(w) = &walls {
        flight.end_gaps_m = w.gaps_m(&twin);
    }
    flight.twin = twin;
    flight
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_twin::{Gait, TurnDirection};

    fn mid_tank() -> FlightStart {
        FlightStart::at_rest(
            &FishParams::default(),
            Pose {
                x_m: 1.0,
                y_m: 0.5,
                heading_deg: 0.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn a_fish_later_is_where_its_coast_flown_ahead_takes_it() {
        let setup = FlightSetup::default();
        let swim = Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        };
        let pose = Pose {
            x_m: 0.4,
            y_m: 0.5,
            heading_deg: 0.0,
        };
        let gliding = FlightStart::after(
            &FishParams::default(),
            pose,
            &[(swim, 2.0), (Gait::Stop, 0.5)],
        )
        .unwrap();
        let coast = fly(&gliding, MissionRequest::Stop, &setup, |_, _| {});
        for wait_s in [1.0, 3.0] {
            let later = gliding.later(wait_s, &setup);
            let s = later.twin.state();
            let p = coast.point_at(wait_s).unwrap();
            assert!((p.t_s - wait_s).abs() < 1e-6, "{p:?}");
            assert!(
                (s.x_m - p.x_m).hypot(s.y_m - p.y_m) < 1e-3,
                "{s:?} against {p:?}"
            );
            let mean = later.mean_heading_deg.unwrap();
            assert!(
                (mean - p.mean_heading_deg).abs() < 1.0,
                "{mean} against {p:?}"
            );
        }
    }

    #[test]
    fn a_flight_ends_with_the_controller_done_and_the_fish_at_rest() {
        let open_water = FlightSetup {
            walls: None,
            ..FlightSetup::default()
        };
        let f = fly(
            &mid_tank(),
            MissionRequest::Turn {
                direction: TurnDirection::Left,
                angle_deg: 45.0,
            },
            &open_water,
            |_, _| {},
        );
        assert!(matches!(f.end, Step::Done(_)), "{:?}", f.end);
        let s = f.twin.state();
        assert!(s.surge_m_s.hypot(s.sway_m_s) < 0.02, "{s:?}");
        let end = f.end_point();
        assert!(end.t_s > f.end_s.unwrap(), "the coast is flown");
        // 10 Hz path, first and last points included.
        let dts: Vec<f64> = f.path.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
        assert!(dts[..dts.len() - 1].iter().all(|d| (d - 0.1).abs() < 1e-9));
        assert!(f.first_contact.is_none(), "{:?}", f.first_contact);
    }

    #[test]
    fn a_swim_at_the_wall_is_held_by_it_and_its_contact_reported() {
        let start = FlightStart::at_rest(
            &FishParams::default(),
            Pose {
                x_m: 1.6,
                y_m: 0.5,
                heading_deg: 0.0,
            },
        )
        .unwrap();
        let f = fly(
            &start,
            MissionRequest::Swim {
                frequency_hz: 2.0,
                amplitude_deg: 40.0,
                bias_deg: 0.0,
                duration_s: Some(4.0),
                distance_m: None,
            },
            &FlightSetup::default(),
            |_, _| {},
        );
        let c = f.first_contact.expect("it reaches the end wall");
        assert!(c.x_m > 1.99 && c.t_s < 4.0, "{c:?}");
        assert!(f.path.iter().all(|p| p.x_m < 2.0), "held inside");
        assert!(f.least_clearance_m < 0.001);
    }

    #[test]
    fn a_flight_from_a_moving_fish_differs_from_one_at_rest() {
        // Swim 3 s, then ask for a stop: the moving fish glides on ~0.5 m.
        let mut start = mid_tank();
        start.twin.set_pose(0.3, 0.5, 0.0);
        start.gait.set(Gait::Swim {
            frequency_hz: 2.0,
            amplitude_deg: 40.0,
            bias_deg: 0.0,
        });
        for _ in 0..150 {
            let s = start.gait.next_servo_deg();
            start.twin.step(s, 0.02);
        }
        let x0 = start.twin.state().x_m;
        let moving = fly(
            &start,
            MissionRequest::Stop,
            &FlightSetup::default(),
            |_, _| {},
        );
        let glide = moving.end_point().x_m - x0;
        assert!(
            glide > 0.3,
            "a swimming fish told to stop glides on: {glide}"
        );
        let rest = FlightStart::at_rest(
            &FishParams::default(),
            Pose {
                x_m: x0,
                y_m: 0.5,
                heading_deg: 0.0,
            },
        )
        .unwrap();
        let still = fly(
            &rest,
            MissionRequest::Stop,
            &FlightSetup::default(),
            |_, _| {},
        );
        assert!((still.end_point().x_m - x0).abs() < 1e-6);
    }
}
