//! `shoal twin`: one twin per fish, in lockstep with its servo samples on Zenoh.

use std::path::PathBuf;

use anyhow::Context;
use shoal_proto::Keys;
use shoal_twin::FishParams;
use shoal_twin_service::TwinConfig;
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  shoal twin --connect tcp/127.0.0.1:7447 --no-multicast-scouting\n  shoal twin --params fish.toml --state-dir /var/lib/shoal/twin"
)]
pub struct TwinArgs {
    /// Model parameters (TOML, or JSON if the name ends in .json); only what
    /// differs from the calibrated default needs to be named.
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Keep checkpoints here (written atomically, read back at start).
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// Root of the Zenoh keys.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
    /// Keep each new twin at the configured start pose even when a tracker
    /// (`shoal/fish/{id}/observed`) sees the fish before it swims.
    #[arg(long)]
    pub no_start_from_observed: bool,
    /// Tank length along x, m: the walls each twin is held in (the same tank
    /// as the missions service's and the simulated world's).
    #[arg(long, default_value_t = 2.0)]
    pub tank_length_m: f64,
    /// Tank width along y, m.
    #[arg(long, default_value_t = 1.0)]
    pub tank_width_m: f64,
    /// Twins in open water: no walls (for a fish in a pool far larger than its
    /// swims).
    #[arg(long)]
    pub no_walls: bool,
    /// Open loop: never correct a twin by the tracker's observations (they
    /// still place a twin that has not swum, and give residuals).
    #[arg(long)]
    pub no_assimilation: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The walls of a tank given by `--tank-length-m` / `--tank-width-m`,
/// refused by the flag's name.
pub(crate) fn walls_of_flags(length_m: f64, width_m: f64) -> anyhow::Result<shoal_twin::Walls> {
    let walls = shoal_twin::Walls::new(length_m, width_m);
    walls.validate().map_err(|e| {
        anyhow::anyhow!(
            "{}",
            e.replace("tank length_m ", "--tank-length-m ")
                .replace("tank width_m ", "--tank-width-m ")
        )
    })?;
    Ok(walls)
}

/// A `FishParams` file (TOML, or JSON by its extension), validated.
pub(crate) fn load_params(path: &PathBuf) -> anyhow::Result<FishParams> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading parameters {}", path.display()))?;
    let params: FishParams = if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
    } else {
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
    };
    params
        .validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(params)
}

pub async fn run(args: TwinArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let mut config = TwinConfig {
        keys: Keys::new(&args.key_root)?,
        state_dir: args.state_dir.clone(),
        ..TwinConfig::default()
    };
    config.options.start_from_observed = !args.no_start_from_observed;
    if args.no_assimilation {
        config.options.estimator = None;
    }
    config.options.walls = if args.no_walls {
        None
    } else {
        Some(walls_of_flags(args.tank_length_m, args.tank_width_m)?)
    };
    if let Some(path) = &args.params {
        config.params = load_params(path)?;
    }
    let session = args.zenoh.open().await?;
    shoal_twin_service::run(config, session.clone(), shutdown).await?;
    let _ = session.close().await;
    Ok(())
}
