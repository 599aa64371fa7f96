//! The fence's question to the twin service: how would this mission fly from
//! where the fish is now? The twin service answers `shoal/fish/{id}/twin/predict`
//! from the fish's live twin (speed, yaw rate, tail, servo phase and its own
//! parameters); when no twin service answers, the same predictor
//! (`shoal_pilot`) flies it here from rest at the fish's last pose, and says so.

use std::time::Duration;

use shoal_kit::{self as kit, QueryError, Retry};
use shoal_pilot::predict::{FlightSetup, FlightStart};
use shoal_pilot::{ControlParams, Pose};
use shoal_proto::messages::{MissionRequest, PredictRequest, Prediction, Reservation};
use shoal_proto::{FishId, Keys, Tank};
use shoal_twin::{FishParams, Walls};
use zenoh::Session;

use crate::executor::{Envelope, Flight, Flights};
use crate::validate::MissionError;

/// What is asked of the fish's twins: the mission, in which tank, the
/// controller's parameters (for a flight from rest here) and how long to
/// wait for a twin.
#[derive(Debug, Clone, Copy)]
pub struct Asked {
    pub mission: MissionRequest,
    pub tank: Tank,
    pub control: ControlParams,
    pub timeout: Duration,
}

/// Fly the mission for every fish of a submission, each on its live twin,
/// or from rest at its `pose` when no twin answers (a fish with neither is
/// not judged: None). The fish are planned one after another, jointly: each
/// plan keeps clear of `avoid` (the other fish's reservations) and of the
/// plans of the submission's fish before it (a fleet swim is planned so
/// that no two of its fish meet).
pub async fn fly(
    session: &Session,
    keys: &Keys,
    asked: Asked,
    fish: &[(FishId, Option<Pose>)],
    mut avoid: Vec<Reservation>,
) -> Flights {
    let Asked {
        mission,
        tank,
        control,
        timeout,
    } = asked;
    let mut flights = Vec::new();
    for &(f, pose) in fish {
        let answer = ask_twin(session, keys, f, mission, tank, &avoid, timeout).await;
        let flight = match answer {
            Ok(p) => Flight {
                verdict: p.fence,
                plan: p.plan,
                planned: planned(&tank, &p.path, p.first_contact.is_some()),
            },
            Err(why) => {
                let Some(pose) = pose else {
                    tracing::warn!("fish {f}: {why}; no pose either, so not judged");
                    flights.push(None);
                    continue;
                };
                tracing::warn!("fish {f}: {why}; judged from rest at its pose");
                // A few to tens of milliseconds of model: off the async workers.
                let around = avoid.clone();
                tokio::task::spawn_blocking(move || {
                    from_rest(pose, mission, &tank, control, &around)
                })
                .await
                .map_err(|e| format!("the flight from rest did not finish: {e}"))
                .and_then(|r| r)
                .map_err(|e| MissionError::bad("mission", format!("cannot fly it: {e}")))?
            }
        };
        reserve(&mut avoid, f, &flight);
        flights.push(Some(flight));
    }
    Ok(flights)
}

/// The next fish of a submission keeps clear of this one's plan too.
pub fn reserve(avoid: &mut Vec<Reservation>, fish: FishId, flight: &Flight) {
    avoid.retain(|r| r.fish != fish);
    if let Some(plan) = &flight.plan {
        if !plan.path.is_empty() {
            avoid.push(Reservation::of_path(fish, &plan.path, 0.0));
        }
    }
}

/// Ask the fish's twin for a prediction of `mission` in `tank`, clear of
/// `avoid`.
pub async fn ask_twin(
    session: &Session,
    keys: &Keys,
    fish: FishId,
    mission: MissionRequest,
    tank: Tank,
    avoid: &[Reservation],
    timeout: Duration,
) -> Result<Prediction, String> {
    let key = keys.twin_predict(fish);
    let request = PredictRequest {
        mission: Some(mission),
        tank: Some(tank),
        avoid: avoid.to_vec(),
        ..PredictRequest::default()
    };
    let payload = serde_json::to_vec(&request).map_err(|e| e.to_string())?;
    let asked = kit::query_json(
        session,
        &key,
        Some(&payload),
        timeout,
        Retry::Once,
        "a prediction",
    );
    asked.await.map_err(|e| match e {
        QueryError::Unanswered { .. } => {
            format!("no twin service answered on {key} within {timeout:?}")
        }
        QueryError::Refused { refusal, .. } => {
            format!("the twin service refused the prediction: {}", refusal.error)
        }
        other => other.to_string(),
    })
}

/// The flight (the fence's verdict, the plan, its envelope) from rest at
/// `pose` with the default parameters, clear of `avoid`: what is left when
/// no twin answers (a fish that is moving will glide further than this
/// predicts).
pub fn from_rest(
    pose: Pose,
    mission: MissionRequest,
    tank: &Tank,
    control: ControlParams,
    avoid: &[Reservation],
) -> Result<Flight, String> {
    let start = FlightStart::at_rest(&FishParams::default(), pose)?;
    let setup = FlightSetup {
        control,
        walls: Some(Walls::new(tank.length_m, tank.width_m)),
        ..FlightSetup::default()
    };
    let (verdict, flight, plan) =
        shoal_pilot::plan::plan_among(&start, mission, tank, &setup, None, avoid);
    Ok(Flight {
        verdict,
        plan,
        planned: planned(tank, &flight.path, flight.first_contact.is_some()),
    })
}

/// What the running geofence allows a mission the fence accepted: how far
/// outside the tank's margin rectangle its predicted path takes O' (0:
/// never), and whether the flight touches a wall.
pub fn planned(
    tank: &Tank,
    path: &[shoal_proto::messages::PathPoint],
    touches_a_wall: bool,
) -> Envelope {
    Envelope {
        beyond_m: path
            .iter()
            .map(|p| tank.beyond_margin(p.x_m, p.y_m))
            .fold(0.0, f64::max),
        touches_a_wall,
    }
}
