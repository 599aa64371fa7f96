//! The simulated world's overhead camera (`shoal sim --camera PATH`): one
//! camera over the whole tank, rendering every fish's true body (its midline
//! from the physics, its marker dots) into YUV4MPEG2 frames through
//! [`shoal_track::SyntheticCamera`], for `shoal track` to find them in. Then
//! nothing in the loop knows where a fish is except by looking: the camera is
//! in the loop, and the sim's own per-fish noisy `observed` is off.
//!
//! Each fish's task leaves its latest physics state in the [`Scene`] after
//! every 20 ms step; the camera takes a frame at its own rate and moves each
//! fish rigidly (its velocity and yaw rate) from its last step to the frame's
//! instant, so a frame is one instant, as a real camera's is (the tail's
//! bending over those few milliseconds is not advanced). Each frame carries its
//! time (`XSHOAL_T`), the clock `sim/truth` is on.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use shoal_proto::FishId;
use shoal_track::{
    BodyPose, CameraModel, Conditions, FishPicture, FrameWriter, MarkerLayout, SyntheticCamera,
    PALETTE,
};
use tokio_util::sync::CancellationToken;

use crate::physics::Physics;

/// Where the camera writes and how.
#[derive(Debug, Clone)]
pub struct WorldCameraConfig {
    /// A file, or a FIFO `shoal track` reads (opening a FIFO waits for its reader).
    pub path: PathBuf,
    pub rate_hz: u32,
    pub camera: CameraModel,
    pub tank_m: [f64; 2],
    pub seed: u64,
}

/// The camera as the simulated world mounts it over a `tank_m` tank: 1280 x
/// 720, the tank filling 92 % of the frame, rolled 2 deg, tilted (the far end
/// 5 % smaller), a lens with barrel distortion k1 = -0.08: nothing a
/// calibration may assume away.
pub fn mounted(tank_m: [f64; 2]) -> CameraModel {
    CameraModel::overhead(1280, 720, tank_m, 0.92, -2.0, 0.05, -0.08)
        .expect("a fixed, valid camera")
}

/// The marker colour of fish `id` in the simulated world (and `shoal
/// track`'s default): the palette in order, from fish 1.
pub fn colour_of(id: FishId) -> (&'static str, [u8; 3]) {
    PALETTE[(usize::from(id.get()) - 1) % PALETTE.len()]
}

#[derive(Debug, Clone)]
struct Entry {
    t_s: f64,
    pose: BodyPose,
    /// Tank-frame velocity of O' (m/s) and yaw rate (rad/s).
    velocity: [f64; 3],
}

/// Every fish's latest state, shared by the fish's tasks and the camera.
#[derive(Debug, Clone, Default)]
pub struct Scene(Arc<Mutex<BTreeMap<FishId, Entry>>>);

impl Scene {
    /// Leave fish `id`'s state after a physics step.
    pub(crate) fn sample(&self, id: FishId, physics: &Physics) {
        let s = physics.body().state();
        let (sn, cs) = s.heading_deg.to_radians().sin_cos();
        let entry = Entry {
            t_s: crate::camera::now_s(),
            pose: BodyPose {
                x_m: s.x_m,
                y_m: s.y_m,
                heading_rad: s.heading_deg.to_radians(),
                midline_m: s.midline_m.clone(),
            },
            velocity: [
                cs * s.surge_m_s - sn * s.sway_m_s,
                sn * s.surge_m_s + cs * s.sway_m_s,
                s.yaw_rate_deg_s.to_radians(),
            ],
        };
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(id, entry);
    }

    /// Each fish as at `t_s`, moved rigidly from its last step.
    fn at(&self, t_s: f64) -> Vec<(FishId, BodyPose)> {
        let scene = self.0.lock().unwrap_or_else(|p| p.into_inner());
        scene
            .iter()
            .map(|(&id, e)| {
                let dt = (t_s - e.t_s).clamp(0.0, 0.1);
                let (dx, dy, dh) = (e.velocity[0] * dt, e.velocity[1] * dt, e.velocity[2] * dt);
                let (s, c) = dh.sin_cos();
                let (ox, oy) = (e.pose.x_m, e.pose.y_m);
                let moved = |p: [f64; 2]| {
                    let (rx, ry) = (p[0] - ox, p[1] - oy);
                    [ox + dx + c * rx - s * ry, oy + dy + s * rx + c * ry]
                };
                (
                    id,
                    BodyPose {
                        x_m: ox + dx,
                        y_m: oy + dy,
                        heading_rad: e.pose.heading_rad + dh,
                        midline_m: e.pose.midline_m.iter().map(|&p| moved(p)).collect(),
                    },
                )
            })
            .collect()
    }
}

/// Run the camera on a thread of its own until `shutdown` or its reader goes.
pub fn spawn(
    config: WorldCameraConfig,
    scene: Scene,
    shutdown: CancellationToken,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("sim-camera".into())
        .spawn(move || {
            if let Err(e) = film(&config, &scene, &shutdown) {
                tracing::error!("the simulated camera stopped: {e}");
            }
        })
}

fn film(
    config: &WorldCameraConfig,
    scene: &Scene,
    shutdown: &CancellationToken,
) -> Result<(), String> {
    let (w, h) = (config.camera.width as usize, config.camera.height as usize);
    let mut camera = SyntheticCamera::new(
        config.camera.clone(),
        config.tank_m,
        MarkerLayout::default(),
        Conditions::default(),
        config.seed,
    );
    let file = std::fs::File::create(&config.path)
        .map_err(|e| format!("cannot open {}: {e}", config.path.display()))?;
    // Unbuffered: a frame goes out as it is taken (four writes), so a tracker
    // reading the FIFO never waits for a buffer to fill.
    let mut out = FrameWriter::new(file, w, h, config.rate_hz).map_err(|e| e.to_string())?;
    let period = 1.0 / f64::from(config.rate_hz.max(1));
    let start = std::time::Instant::now();
    let mut n = 0u64;
    while !shutdown.is_cancelled() {
        n += 1;
        let due = start + Duration::from_secs_f64(n as f64 * period);
        let now = std::time::Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else if now - due > Duration::from_secs_f64(period) {
            // Fell behind (a loaded machine): skip frames, as a camera's
            // driver does, rather than film the past.
            continue;
        }
        let t_s = crate::camera::now_s();
        let pictures: Vec<FishPicture> = scene
            .at(t_s)
            .into_iter()
            .map(|(id, pose)| FishPicture {
                colour: colour_of(id).1,
                exposure: vec![pose],
            })
            .collect();
        let frame = camera.render(t_s, &pictures, &[]);
        out.write(&frame)
            .map_err(|e| format!("writing {}: {e}", config.path.display()))?;
    }
    Ok(())
}
