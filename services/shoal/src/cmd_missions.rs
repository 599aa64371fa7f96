//! `shoal missions`: the mission executor as its own process.

use shoal_missions::{MissionsConfig, Tank};
use shoal_proto::{FishId, Keys};
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

#[derive(Debug, clap::Args)]
pub struct MissionsArgs {
    /// The fleet (repeatable); default: any fish a bridge reports.
    #[arg(long = "fish", value_name = "ID")]
    pub fish: Vec<FishId>,
    /// Tank length along x, m.
    #[arg(long, default_value_t = 2.0)]
    pub tank_length_m: f64,
    /// Tank width along y, m.
    #[arg(long, default_value_t = 1.0)]
    pub tank_width_m: f64,
    /// Geofence margin inside the walls, m.
    #[arg(long, default_value_t = 0.03)]
    pub tank_margin_m: f64,
    /// Keep the missions journal here (`missions.json`): a restart still lists
    /// the missions, and stops the fish a crash left on one.
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<std::path::PathBuf>,
    /// Root of the Zenoh keys.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

pub fn tank(length_m: f64, width_m: f64, margin_m: f64) -> anyhow::Result<Tank> {
    let tank = Tank {
        length_m,
        width_m,
        margin_m,
    };
    // The tank's own check, in the flags' names.
    tank.validate().map_err(|e| {
        let e = e
            .replace("tank length_m = ", "--tank-length-m ")
            .replace("tank width_m = ", "--tank-width-m ")
            .replace("tank margin_m = ", "--tank-margin-m ");
        anyhow::anyhow!(e)
    })?;
    Ok(tank)
}

pub async fn run(args: MissionsArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let config = MissionsConfig {
        keys: Keys::new(&args.key_root)?,
        tank: tank(args.tank_length_m, args.tank_width_m, args.tank_margin_m)?,
        fleet: (!args.fish.is_empty()).then_some(args.fish),
        state_dir: args.state_dir,
        ..MissionsConfig::default()
    };
    let session = args.zenoh.open().await?;
    shoal_missions::run(config, session.clone(), shutdown).await?;
    let _ = session.close().await;
    Ok(())
}
