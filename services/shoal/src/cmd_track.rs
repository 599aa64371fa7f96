//! `shoal track`: the overhead camera's frames to `observed` poses
//! (docs/tracking.md), and `shoal track calibrate` to fit and check a
//! calibration file.

use std::path::PathBuf;

use anyhow::Context;
use shoal_proto::{FishId, Keys};
use shoal_track::service::TrackServiceConfig;
use shoal_track::{FishMarkers, TrackerConfig};
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  shoal track --input /dev/video0 --calibration tank.toml --fish 3     (a V4L2 camera giving YUYV, UYVY, NV12 or YU12)\n  ffmpeg -f v4l2 -video_size 1280x720 -i /dev/video0 -pix_fmt yuv444p -f yuv4mpegpipe - \\\n    | shoal track --input - --calibration tank.toml --fish 1=red,2=yellow\n  shoal sim --fish 2 --fleet-file fleet.toml --camera /tmp/cam.y4m --camera-calibration cam.toml &\n  shoal track --input /tmp/cam.y4m --calibration cam.toml --fish 2\n  shoal track --calibration tank.toml --check     (fit the calibration, print its error, exit)"
)]
pub struct TrackArgs {
    /// The frames: a V4L2 camera (/dev/video0, uncompressed YUV), a
    /// YUV4MPEG2 file or FIFO, or - for standard input.
    #[arg(long, value_name = "PATH", default_value = "-")]
    pub input: PathBuf,
    /// The camera's calibration (TOML: image_px, points of known tank
    /// position, optional k1; docs/tracking.md).
    #[arg(long, value_name = "FILE")]
    pub calibration: PathBuf,
    /// The fish and their marker colours: `1=red,2=yellow`, or a count N for
    /// fish 1..=N in palette order (red, yellow, green, cyan, blue, magenta).
    #[arg(long, default_value = "1")]
    pub fish: String,
    /// Fit the calibration, print how well it fits, and exit.
    #[arg(long)]
    pub check: bool,
    /// Tracker tunables (TOML: min_chroma, hue_tolerance_deg, search_radius_m,
    /// min_dot_fraction, [layout]).
    #[arg(long, value_name = "FILE")]
    pub tracker_config: Option<PathBuf>,
    /// Root of the Zenoh keys.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `1=red,2=yellow` or `N`.
pub fn parse_fish(spec: &str) -> anyhow::Result<Vec<FishMarkers>> {
    if let Ok(n) = spec.trim().parse::<u8>() {
        anyhow::ensure!(n >= 1, "--fish {spec}: at least one fish");
        return (1..=n)
            .map(|i| {
                let id = FishId::new(i).map_err(|e| anyhow::anyhow!("--fish {spec}: {e}"))?;
                Ok(FishMarkers {
                    id,
                    colour: shoal_sim::world_camera::colour_of(id).1,
                })
            })
            .collect();
    }
    spec.split(',')
        .map(|item| {
            let (id, colour) = item
                .split_once('=')
                .with_context(|| format!("--fish {spec}: `{item}` is not ID=COLOUR"))?;
            let id: u8 = id
                .trim()
                .parse()
                .with_context(|| format!("--fish {spec}: `{id}` is not a fish id"))?;
            let id = FishId::new(id).map_err(|e| anyhow::anyhow!("--fish {spec}: {e}"))?;
            let colour = shoal_track::markers::colour(colour.trim()).with_context(|| {
                format!(
                    "--fish {spec}: `{colour}` is not a marker colour (one of {})",
                    shoal_track::PALETTE.map(|p| p.0).join(", ")
                )
            })?;
            Ok(FishMarkers { id, colour })
        })
        .collect()
}

pub async fn run(args: TrackArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let calibration = shoal_track::camera::load_calibration(&args.calibration)?;
    let (camera, fit) = shoal_track::camera::fit(&calibration)
        .with_context(|| format!("calibration {}", args.calibration.display()))?;
    eprintln!(
        "calibration {}: {} points, k1 {:.4}, reprojection rms {:.2} mm, worst {:.2} mm{}",
        args.calibration.display(),
        calibration.points.len(),
        fit.k1,
        fit.rms_mm,
        fit.max_mm,
        if fit.exact {
            " (4 points fit exactly: add mid-edge points to check it)"
        } else {
            ""
        }
    );
    if args.check {
        println!("{}", serde_json::to_string(&fit)?);
        return Ok(());
    }
    let tracker = match &args.tracker_config {
        None => TrackerConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("tracker config {}", p.display()))?
        }
    };
    let config = TrackServiceConfig {
        input: args.input.clone(),
        camera,
        fish: parse_fish(&args.fish)?,
        tracker,
        keys: Keys::new(&args.key_root)?,
        calibration_rms_mm: Some(fit.rms_mm),
    };
    let session = zenoh::open(args.zenoh.to_config()?)
        .await
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))?;
    let status = shoal_track::service::run(config, session.clone(), shutdown).await?;
    let _ = session.close().await;
    println!("{}", serde_json::to_string(&status)?);
    match &status.ended {
        Some(why) if why != "the stream of frames ended" => anyhow::bail!("{why}"),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fish_specs_are_read_or_named() {
        let f = parse_fish("1=red, 3=cyan").unwrap();
        assert_eq!(f.len(), 2);
        assert_eq!(f[1].id.get(), 3);
        assert_eq!(parse_fish("3").unwrap().len(), 3);
        assert!(parse_fish("1=mauve")
            .unwrap_err()
            .to_string()
            .contains("`mauve` is not a marker colour"));
        assert!(parse_fish("x=red")
            .unwrap_err()
            .to_string()
            .contains("`x` is not a fish id"));
        assert!(parse_fish("0").is_err());
    }
}
