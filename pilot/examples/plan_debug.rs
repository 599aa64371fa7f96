use shoal_pilot::plan::plan_mission;
use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::Pose;
use shoal_proto::messages::MissionRequest;
use shoal_proto::Tank;
use shoal_twin::{FishParams, TurnDirection};

fn main() {
    let p = FishParams::default();
    let setup = FlightSetup::default();
    let tank = Tank::default();
    for (x, y, h, ask) in [
        (0.3, 0.5, 0.0, MissionRequest::Goto { x_m: 1.0, y_m: 0.5 }),
        (1.0, 0.5, 0.0, MissionRequest::Goto { x_m: 0.5, y_m: 0.3 }),
        (1.0, 0.5, 0.0, MissionRequest::Goto { x_m: 1.5, y_m: 0.7 }),
        (
            1.0,
            0.5,
            90.0,
            MissionRequest::Goto {
                x_m: 1.0,
                y_m: 0.87,
            },
        ),
        (
            1.0,
            0.5,
            0.0,
            MissionRequest::Turn {
                direction: TurnDirection::Left,
                angle_deg: 180.0,
            },
        ),
        (
            1.0,
            0.5,
            0.0,
            MissionRequest::Turn {
                direction: TurnDirection::Right,
                angle_deg: 45.0,
            },
        ),
    ] {
        let start = FlightStart::at_rest(
            &p,
            Pose {
                x_m: x,
                y_m: y,
                heading_deg: h,
            },
        )
        .unwrap();
        eprintln!("from ({x}, {y}) {h}: {ask:?}");
        let (v, _, plan) = plan_mission(&start, ask, &tank, &setup);
        eprintln!(" -> {v:?} {:?}", plan.map(|p| (p.why, p.steps)));
        for aim in [1.0, 0.8, 0.72, 0.7] {
            let steps = [
                shoal_proto::messages::PlanStep::Mission {
                    mission: MissionRequest::Goto { x_m: aim, y_m: 0.5 },
                },
                shoal_proto::messages::PlanStep::Glide {
                    below_m_s: 0.02,
                    max_s: 30.0,
                },
            ];
            let f = shoal_pilot::predict::fly_plan(&start, &steps, &setup, |_, _| {});
            let e = f.end_point();
            eprintln!(
                "   aim {aim}: end {:?} {:?} rest ({:.3},{:.3}) t {:.1} least {:.3}",
                f.end, f.end_s, e.x_m, e.y_m, e.t_s, f.least_clearance_m
            );
            let g = shoal_pilot::predict::fly(
                &start,
                MissionRequest::Goto { x_m: aim, y_m: 0.5 },
                &setup,
                |_, _| {},
            );
            let e = g.end_point();
            eprintln!(
                "   goto alone {aim}: end {:?} {:?} rest ({:.3},{:.3}) t {:.1}",
                g.end, g.end_s, e.x_m, e.y_m, e.t_s
            );
        }
        break;
    }
}
#[allow(dead_code)]
fn shots() {}
