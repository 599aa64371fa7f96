//! How much room a fish at rest facing a wall needs for a way back that
//! touches nothing: from poses facing the end wall (square, and at 45 deg)
//! and a side wall, with the body 0.03-0.40 m off the wall it faces, what
//! the fence makes of a 90 deg turn, and how long the mission it advises
//! instead (the least-touching way back) is predicted to touch a wall.
//! The numbers behind `fence::ROOM_AHEAD_M`.
//! `cargo run --release -p shoal-pilot --example wall_room`
use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::{judge, Pose};
use shoal_proto::messages::{FenceVerdict, MissionRequest};
use shoal_proto::Tank;
use shoal_twin::{FishParams, TurnDirection, Walls};

fn main() {
    let tank = Tank::default();
    let setup = FlightSetup::default();
    let walls = setup.walls.unwrap_or_default();
    let params = FishParams::default();
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 90.0,
    };
    // (what, where the fish is put before it is moved up to the wall, its
    // heading, which wall it faces: index into `Walls::gaps_m`)
    let places = [
        ("end wall, square", (1.0, 0.5), 0.0, 1),
        ("end wall, 0.2 m off a side", (1.0, 0.3), 0.0, 1),
        ("end wall, 45 deg", (1.0, 0.3), 45.0, 1),
        ("side wall, square", (1.0, 0.5), 90.0, 3),
    ];
    println!("where                       gap    verdict of a left 90   advice's contact  advice");
    for (what, (x0, y0), heading_deg, wall) in places {
        for want in [0.03, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4] {
            let Some(start) = facing(&params, &walls, (x0, y0), heading_deg, wall, want) else {
                continue;
            };
            let (v, f) = judge(&start, turn, &tank, &setup);
            let (verdict, contact, words) = match &v {
                FenceVerdict::Fits => ("fits", f.contact_s, String::new()),
                FenceVerdict::Refused {
                    instead: Some(instead),
                    advice,
                    ..
                } => {
                    let (_, g) = judge(&start, *instead, &tank, &setup);
                    ("refused", g.contact_s, advice.clone().unwrap_or_default())
                }
                FenceVerdict::Refused { .. } => ("refused", f64::NAN, "(none)".into()),
                FenceVerdict::CutShort { .. } => ("cut", f64::NAN, String::new()),
            };
            println!(
                "{what:27} {want:.2} m {verdict:>8}             {contact:5.2} s          {words}"
            );
        }
    }
}

/// The fish at rest heading `heading_deg`, moved along its heading from
/// `(x0, y0)` until its outline is `gap_m` from wall `wall` (None: it would
/// be nearer another wall first, or out of the tank).
fn facing(
    params: &FishParams,
    walls: &Walls,
    (x0, y0): (f64, f64),
    heading_deg: f64,
    wall: usize,
    gap_m: f64,
) -> Option<FlightStart> {
    let at = |x_m: f64, y_m: f64| {
        FlightStart::at_rest(
            params,
            Pose {
                x_m,
                y_m,
                heading_deg,
            },
        )
        .ok()
    };
    let here = at(x0, y0)?;
    let gaps = walls.gaps_m(&here.twin);
    // The gap to a wall faced shrinks by the move's component towards it.
    let (sin, cos) = heading_deg.to_radians().sin_cos();
    let towards = [-cos, cos, -sin, sin][wall];
    let d = (gaps[wall] - gap_m) / towards;
    let start = at(x0 + d * cos, y0 + d * sin)?;
    let gaps = walls.gaps_m(&start.twin);
    ((gaps[wall] - gap_m).abs() < 1e-3 && gaps.iter().all(|g| *g >= gap_m - 1e-3)).then_some(start)
}
