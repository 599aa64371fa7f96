//! `shoal bridge`: serial radios <-> Zenoh.

use std::path::PathBuf;

use anyhow::bail;
use shoal_bridge::{load_fleet_file, single_fish, BridgeConfig};
use shoal_proto::{FishId, Keys};
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  shoal bridge --fleet-file fleet.toml --listen tcp/127.0.0.1:7447 --no-multicast-scouting\n  shoal bridge --port /dev/ttyUSB0 --baud 9600 --fish 1 --key-file fish1.key"
)]
pub struct BridgeArgs {
    /// Fleet file: every fish's id, port and key (must be mode 0600).
    #[arg(long, value_name = "PATH", conflicts_with_all = ["port", "fish", "key_file"])]
    pub fleet_file: Option<PathBuf>,
    /// One fish: its serial port.
    #[arg(long, value_name = "DEVICE", requires_all = ["fish", "key_file"])]
    pub port: Option<String>,
    /// One fish: its UART rate.
    #[arg(long)]
    pub baud: Option<u32>,
    /// One fish: its id (1..=250).
    #[arg(long)]
    pub fish: Option<FishId>,
    /// One fish: a file holding its key as 64 hex digits (must be mode 0600).
    #[arg(long, value_name = "PATH")]
    pub key_file: Option<PathBuf>,
    /// Root of the Zenoh keys.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

pub async fn run(args: BridgeArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let fish = match (&args.fleet_file, &args.port, args.fish, &args.key_file) {
        (Some(path), ..) => load_fleet_file(path)?,
        (None, Some(port), Some(id), Some(key)) => {
            vec![single_fish(id, port.clone(), args.baud, key)?]
        }
        _ => bail!("give either --fleet-file PATH, or --port DEVICE --fish ID --key-file PATH"),
    };
    let mut config = BridgeConfig::new(fish);
    config.keys = Keys::new(&args.key_root)?;
    let session = args.zenoh.open().await?;
    shoal_bridge::run(config, session.clone(), shutdown).await?;
    let _ = session.close().await;
    Ok(())
}
