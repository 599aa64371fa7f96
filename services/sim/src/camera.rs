//! The overhead camera of one simulated fish, shared by both kinds of fish
//! (the Rust firmware in [`crate::fish`], the emulated Nano in
//! [`crate::emulated`]): the same tracker, so the twin service cannot tell
//! which firmware moved the body either.

use std::time::Duration;

use tokio::time::MissedTickBehavior;
use zenoh::pubsub::Publisher;

use crate::fish::Tracker;
use crate::physics::Physics;
use shoal_proto::FishId;

/// The publishers of `observed` (noisy) and `sim/truth` (exact), and the
/// camera's frame clock.
pub(crate) struct Camera {
    id: FishId,
    /// The world's camera films this fish instead (see [`crate::world_camera`]).
    scene: Option<crate::world_camera::Scene>,
    observed: Option<Publisher<'static>>,
    truth: Option<Publisher<'static>>,
    frames: Option<tokio::time::Interval>,
    /// A dropout: the camera does not see the fish (no `observed`).
    pub(crate) unseen: bool,
}

pub(crate) use shoal_proto::now_s;

impl Camera {
    /// Declare the publishers (none without a tracker: then [`Camera::frame`]
    /// never fires). A publisher that cannot be declared is logged and left
    /// out: the fish swims on without it.
    pub(crate) async fn new(tracker: Option<&Tracker>, id: FishId, rate_hz: f64) -> Camera {
        let Some(t) = tracker else {
            return Camera {
                id,
                scene: None,
                observed: None,
                truth: None,
                frames: None,
                unseen: false,
            };
        };
        let observed = match t.scene {
            // Filmed by the world's camera: `shoal track` publishes `observed`.
            Some(_) => None,
            None => match t
                .session
                .declare_publisher(t.keys.fish(id, shoal_proto::Topic::Observed))
                .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                .await
            {
                Ok(p) => Some(p),
                Err(e) => {
                    tracing::error!(fish = %id, "tracker cannot publish: {e}");
                    None
                }
            },
        };
        let truth = match t
            .session
            .declare_publisher(t.keys.sim_truth(id))
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .await
        {
            Ok(p) => Some(p),
            Err(e) => {
                tracing::error!(fish = %id, "cannot publish the true pose: {e}");
                None
            }
        };
        let frames = (observed.is_some() || truth.is_some()).then(|| {
            let rate = rate_hz.clamp(0.1, 1000.0);
            let mut t = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
            t.set_missed_tick_behavior(MissedTickBehavior::Skip);
            t
        });
        Camera {
            id,
            scene: t.scene.clone(),
            observed,
            truth,
            frames,
            unseen: false,
        }
    }

    /// After a physics step: leave the fish's body for the world's camera.
    pub(crate) fn sample(&self, physics: &Physics) {
        if let Some(scene) = &self.scene {
            scene.sample(self.id, physics);
        }
    }

    /// The next camera frame is due (pending for ever without a tracker).
    pub(crate) async fn frame(&mut self) {
        match self.frames.as_mut() {
            Some(t) => {
                t.tick().await;
            }
            None => std::future::pending().await,
        }
    }

    /// Take a frame of `physics`: publish the truth, then what the camera saw.
    /// `tick`: the servo tick of the last sample the physics stepped, if known.
    pub(crate) async fn publish(&self, physics: &mut Physics, tick: Option<u64>) {
        let id = self.id;
        let t_s = now_s();
        if let Some(p) = &self.truth {
            // The truth first: taken at the same instant as the camera's
            // frame, before it is published.
            let truth = physics.pose();
            let msg = truth.as_sim_truth(id, t_s, tick);
            if let Ok(json) = serde_json::to_vec(&msg) {
                if let Err(e) = p.put(json).await {
                    tracing::warn!(fish = %id, "cannot publish the true pose: {e}");
                }
            }
        }
        if let (Some(p), false) = (&self.observed, self.unseen) {
            let (x_m, y_m, heading_deg) = physics.observe();
            let pose = shoal_proto::messages::ObservedPose {
                fish: id,
                t_s,
                x_m,
                y_m,
                heading_deg,
                source: "sim-overhead-camera".into(),
                quality: None,
            };
            if let Ok(json) = serde_json::to_vec(&pose) {
                if let Err(e) = p.put(json).await {
                    tracing::warn!(fish = %id, "tracker cannot publish: {e}");
                }
            }
        }
    }
}
