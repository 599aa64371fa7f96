//! shoal-track: the overhead camera's frames to `observed` poses.
//!
//! # Layout
//! - [`camera`]: the camera model (a homography from the tank's floor to the
//!   image, and the lens's radial distortion), fitted from clicked points, with
//!   its reprojection error in millimetres.
//! - [`markers`]: what each fish wears (two dots of its colour on the head).
//! - [`frame`]: frames, and the YUV4MPEG2 stream they arrive in (from ffmpeg,
//!   from a file, from the synthetic camera).
//! - [`v4l2`]: frames straight from a V4L2 camera (`/dev/video0`).
//! - [`tracker`]: frames to poses, fish by fish, or "lost".
//! - [`synth`]: the synthetic camera the simulator and the tests render the
//!   simulated world with.
//! - [`service`]: `shoal track`: a stream of frames in, `observed` out on Zenoh.
//!
//! Everything but [`service`] is pure (no I/O beyond the reader it is given),
//! and is tested on rendered frames against the poses they were rendered from.

pub mod camera;
pub mod frame;
pub mod markers;
pub mod service;
pub mod synth;
pub mod tracker;
pub mod v4l2;

pub use camera::{CameraCalibration, CameraModel};
pub use frame::{Frame, FrameReader, FrameWriter};
pub use markers::{MarkerLayout, PALETTE};
pub use synth::{BodyPose, Conditions, FishPicture, Occluder, SyntheticCamera};
pub use tracker::{FishMarkers, Seen, Tracker, TrackerConfig};
