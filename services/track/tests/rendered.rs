//! The tracker on frames nobody drew: fish swum by the twin's physics (the
//! tail bending at 2-3 Hz), rendered by the synthetic camera (tilted, rolled,
//! distorted lens, changing light, reflections, noise, motion blur, a hand over
//! the water), found again by the tracker through a calibration fitted from
//! clicked points. Scored against the poses the frames were rendered from.

use shoal_proto::stats::percentile;
use shoal_proto::FishId;
use shoal_track::markers::colour;
use shoal_track::{
    BodyPose, CameraModel, Conditions, FishMarkers, FishPicture, MarkerLayout, Occluder, Seen,
    SyntheticCamera, Tracker, TrackerConfig,
};
use shoal_twin::gait::GaitGenerator;
use shoal_twin::{FishParams, Gait, TurnDirection, Twin};

const TANK: [f64; 2] = [2.0, 1.0];

/// The camera as mounted (the truth), and the calibration an operator would
/// fit from it: the four corners, the four mid-edges and the middle, clicked
/// to within half a pixel.
fn cameras() -> (CameraModel, CameraModel) {
    let truth = CameraModel::overhead(1280, 720, TANK, 0.92, -2.0, 0.05, -0.08).unwrap();
    // The nine points where this camera shows them, then each clicked a
    // fraction of a pixel off.
    let mut cal = shoal_track::camera::calibration_of(&truth, TANK);
    let click = [0.4, -0.3, 0.2, -0.1, 0.3, -0.4, 0.1, 0.0, -0.2];
    for (p, e) in cal.points.iter_mut().zip(click) {
        p.px = [p.px[0] + e, p.px[1] - 0.5 * e];
    }
    let (fitted, fit) = shoal_track::camera::fit(&cal).unwrap();
    assert!(fit.rms_mm < 1.0, "calibration {fit:?}");
    (truth, fitted)
}

struct SimFish {
    id: FishId,
    colour: [u8; 3],
    twin: Twin,
    gait: GaitGenerator,
    program: Vec<(f64, Gait)>,
}

impl SimFish {
    fn new(
        id: u8,
        colour_name: &str,
        x: f64,
        y: f64,
        heading: f64,
        program: Vec<(f64, Gait)>,
    ) -> Self {
        let p = FishParams::default();
        let mut twin = Twin::new(p.clone()).unwrap();
        twin.set_pose(x, y, heading);
        Self {
            id: FishId::new(id).unwrap(),
            colour: colour(colour_name).unwrap(),
            twin,
            gait: GaitGenerator::new(p.active_body),
            program,
        }
    }

    fn pose(&self) -> BodyPose {
        let s = self.twin.state();
        BodyPose {
            x_m: s.x_m,
            y_m: s.y_m,
            heading_rad: s.heading_deg.to_radians(),
            midline_m: s.midline_m.clone(),
        }
    }
}

fn swim(f: f64, a: f64, bias: f64) -> Gait {
    Gait::Swim {
        frequency_hz: f,
        amplitude_deg: a,
        bias_deg: bias,
    }
}

#[test]
fn fish_are_tracked_to_millimetres_through_crossings_blur_and_a_hand() {
    fly_and_film(Conditions::default(), false);
}

/// A worse day: twice the sensor noise and more, the light flickering by a
/// third, five reflections, and the chroma at half resolution (4:2:0, what
/// most cameras and ffmpeg's default give).
#[test]
fn fish_are_tracked_on_a_bad_day_from_a_420_camera() {
    fly_and_film(
        Conditions {
            noise: 7.0,
            flicker: 0.3,
            caustics: 0.2,
            reflections: 5,
        },
        true,
    );
}

fn fly_and_film(conditions: Conditions, subsample: bool) {
    let (truth_camera, fitted) = cameras();
    let mut camera =
        SyntheticCamera::new(truth_camera, TANK, MarkerLayout::default(), conditions, 7);
    // Two fish swim towards each other and pass side by side; a third swims
    // across their path later and over one of them (fish swim over fish);
    // a fourth turns on the spot under a hand that sweeps over it.
    let mut fish = vec![
        SimFish::new(1, "red", 0.35, 0.52, 0.0, vec![(0.0, swim(3.0, 40.0, 0.0))]),
        SimFish::new(
            2,
            "green",
            1.65,
            0.45,
            180.0,
            vec![(0.0, swim(2.0, 45.0, 0.0))],
        ),
        SimFish::new(
            3,
            "blue",
            0.95,
            0.12,
            90.0,
            vec![(0.0, Gait::Stop), (1.2, swim(3.0, 50.0, 0.0))],
        ),
        SimFish::new(
            4,
            "cyan",
            1.6,
            0.8,
            -90.0,
            vec![(0.0, Gait::paper_turn(TurnDirection::Left))],
        ),
    ];
    let markers: Vec<FishMarkers> = fish
        .iter()
        .map(|f| FishMarkers {
            id: f.id,
            colour: f.colour,
        })
        .collect();
    let mut tracker = Tracker::new(fitted, &markers, TrackerConfig::default()).unwrap();

    // 25 frames a second for 4 s; the servo at 50 Hz, the physics in 5 ms
    // steps; each exposure is the last three 5 ms states (10 ms of blur), the
    // truth its middle one.
    let (mut pos_err, mut head_err) = (Vec::new(), Vec::new());
    let mut lost_while_hidden = 0;
    let mut hidden_frames = 0;
    let (mut by_hand, mut by_fish) = (0u32, 0u32);
    let mut lost_in_view = 0;
    let mut frames = 0;
    for servo_frame in 0..200u32 {
        let t = f64::from(servo_frame) * 0.02;
        let mut exposures: Vec<Vec<BodyPose>> = vec![Vec::new(); fish.len()];
        for (k, f) in fish.iter_mut().enumerate() {
            if let Some(&(_, g)) = f.program.iter().rev().find(|(from, _)| *from <= t + 1e-9) {
                if f.program.iter().any(|(from, _)| (from - t).abs() < 1e-9) {
                    f.gait.set(g);
                }
            }
            let servo = f.gait.next_servo_deg();
            for sub in 0..4 {
                f.twin.step(servo, 0.005);
                if sub >= 1 {
                    exposures[k].push(f.pose());
                }
            }
        }
        if servo_frame % 2 == 1 {
            continue;
        }
        frames += 1;
        let t_frame = t + 0.02 - 0.0075;
        // A hand sweeps over fish 4 from 1.5 s to 2.5 s (from 0.3 m on one
        // side of its head to 0.3 m on the other, wherever the fish is).
        let hand = (1.5..2.5).contains(&t).then(|| {
            let f4 = &exposures[3][1];
            Occluder {
                x_m: f4.x_m - 0.3 + 0.6 * (t - 1.5),
                y_m: f4.y_m + 0.04,
                radius_m: 0.09,
            }
        });
        let pictures: Vec<FishPicture> = fish
            .iter()
            .zip(&exposures)
            .map(|(f, e)| FishPicture {
                colour: f.colour,
                exposure: e.clone(),
            })
            .collect();
        let frame = camera.render(t_frame, &pictures, hand.as_slice());
        let frame = if subsample { frame.to_420() } else { frame };
        let seen = tracker.track(&frame, t_frame).unwrap();
        for (k, s) in seen.iter().enumerate() {
            let truth = &exposures[k][1];
            // What hides a fish's dots: the hand, or another fish's body
            // drawn over it (drawn later: fish 3 over fish 1 and 2).
            let dots = |p: &BodyPose| {
                let l = MarkerLayout::default();
                let (s, c) = p.heading_rad.sin_cos();
                [l.front_ahead_m, l.rear_ahead_m].map(|a| [p.x_m + c * a, p.y_m + s * a])
            };
            let covered_by_hand = hand.is_some_and(|h| {
                dots(truth)
                    .iter()
                    .any(|d| (d[0] - h.x_m).hypot(d[1] - h.y_m) < h.radius_m + 0.012)
            });
            let covered_by_fish = exposures[k + 1..].iter().any(|other| {
                let o = &other[1];
                dots(truth).iter().any(|d| {
                    o.midline_m.windows(2).any(|w| {
                        let (ax, ay, bx, by) = (w[0][0], w[0][1], w[1][0], w[1][1]);
                        let (dx, dy) = (bx - ax, by - ay);
                        let l2 = dx * dx + dy * dy;
                        let u = if l2 > 0.0 {
                            (((d[0] - ax) * dx + (d[1] - ay) * dy) / l2).clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                        (d[0] - ax - u * dx).hypot(d[1] - ay - u * dy) < 0.035
                    })
                })
            });
            let hidden = covered_by_hand || covered_by_fish;
            hidden_frames += u32::from(hidden);
            by_hand += u32::from(covered_by_hand);
            by_fish += u32::from(covered_by_fish);
            match *s {
                Seen::Found {
                    id,
                    x_m,
                    y_m,
                    heading_deg,
                    quality,
                } => {
                    assert_eq!(id, fish[k].id);
                    let e = 1000.0 * (x_m - truth.x_m).hypot(y_m - truth.y_m);
                    let h = ((heading_deg - truth.heading_rad.to_degrees() + 540.0)
                        .rem_euclid(360.0)
                        - 180.0)
                        .abs();
                    // Never a wrong pose: not another fish's, not a guess.
                    assert!(e < 10.0 && h < 5.0, "fish {id} at t {t_frame:.2}: {e:.1} mm, {h:.1} deg off (hidden: {hidden}, quality {quality:.2})");
                    assert!((0.0..=1.0).contains(&quality));
                    if !hidden {
                        pos_err.push(e);
                        head_err.push(h);
                    }
                }
                Seen::Lost { .. } => {
                    if hidden {
                        lost_while_hidden += 1;
                    } else {
                        // Past the wall (these fish have none) is out of view.
                        let inside = (0.05..TANK[0] - 0.05).contains(&truth.x_m)
                            && (0.05..TANK[1] - 0.05).contains(&truth.y_m);
                        lost_in_view += u32::from(inside);
                    }
                }
            }
        }
    }
    let n = pos_err.len();
    let (p50, p95) = (
        percentile(&mut pos_err, 0.5),
        percentile(&mut pos_err, 0.95),
    );
    let (h50, h95) = (
        percentile(&mut head_err, 0.5),
        percentile(&mut head_err, 0.95),
    );
    eprintln!(
        "{conditions:?}, 4:2:0 {subsample}: {frames} frames x {} fish: {n} poses in view, position p50/p95 {p50:.2}/{p95:.2} mm, heading {h50:.2}/{h95:.2} deg; \
         {hidden_frames} hidden, {lost_while_hidden} of them reported lost; {lost_in_view} lost in view",
        fish.len()
    );
    assert!(p95 <= 3.0, "position p95 {p95:.2} mm");
    assert!(h95 <= 2.0, "heading p95 {h95:.2} deg");
    // The hand and a fish swimming over another did hide dots (so the
    // crossing happened), and the tracker said so, never swapping them.
    assert!(
        by_hand >= 3 && by_fish >= 1,
        "hidden by the hand {by_hand}, by a fish {by_fish}"
    );
    assert!(
        hidden_frames >= 5 && lost_while_hidden >= 5,
        "{hidden_frames} hidden, {lost_while_hidden} lost"
    );
    // In plain view a fish is found nearly always.
    assert!(
        lost_in_view as usize * 50 <= n,
        "{lost_in_view} lost in view of {n}"
    );
}
