//! `shoal record`: everything under the key root into MCAP files.

use std::path::PathBuf;
use std::time::Duration;

use shoal_proto::Keys;
use shoal_recorder::{RecorderConfig, RecorderState};
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  shoal record --dir logs --connect tcp/127.0.0.1:7447 --no-multicast-scouting\n  shoal record --dir logs --rotate-mb 100 --rotate-s 600 --flush-s 0.5\n\nFiles are named PREFIX-UTCTIME-N.mcap and sort in time order. SIGINT or\nSIGTERM finish the current file; after a SIGKILL, `shoal log recover FILE`."
)]
pub struct RecordArgs {
    /// Directory for the MCAP files (created if missing).
    #[arg(long, value_name = "DIR")]
    pub dir: PathBuf,
    /// Start a new file when this one reaches N MiB (0: never).
    #[arg(long, value_name = "N", default_value_t = 512)]
    pub rotate_mb: u64,
    /// Start a new file when this one is N seconds old (0: never).
    #[arg(long, value_name = "N", default_value_t = 3600.0)]
    pub rotate_s: f64,
    /// Finish the open chunk and flush the file every N seconds: what a crash loses.
    #[arg(long, value_name = "N", default_value_t = 1.0)]
    pub flush_s: f64,
    /// File name prefix.
    #[arg(long, default_value = "shoal")]
    pub prefix: String,
    /// Root of the Zenoh keys.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn seconds(flag: &str, v: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v)
        .map_err(|_| anyhow::anyhow!("{flag} {v} must be a number of seconds, 0 or more"))
}

/// The recorder's config from the flags.
pub fn config(args: &RecordArgs) -> anyhow::Result<RecorderConfig> {
    let mut c = RecorderConfig::new(&args.dir);
    c.keys = Keys::new(&args.key_root)?;
    c.rotate_bytes = (args.rotate_mb > 0).then(|| args.rotate_mb.saturating_mul(1024 * 1024));
    let rotate = seconds("--rotate-s", args.rotate_s)?;
    c.rotate_after = (!rotate.is_zero()).then_some(rotate);
    c.flush_every = seconds("--flush-s", args.flush_s)?;
    anyhow::ensure!(
        !c.flush_every.is_zero(),
        "--flush-s {} must be above 0",
        args.flush_s
    );
    c.prefix = args.prefix.clone();
    Ok(c)
}

pub async fn run(args: RecordArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let config = config(&args)?;
    let mut zc = args.zenoh.to_config()?;
    shoal_recorder::enable_timestamping(&mut zc)?;
    let session = zenoh::open(zc)
        .await
        .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))?;
    let status = shoal_recorder::run(config, session.clone(), shutdown).await?;
    let _ = session.close().await;
    tracing::info!(
        "recorded {} messages in {} files ({} bytes); dropped {}, lost to write errors {}",
        status.messages_written,
        status.files,
        status.bytes_written,
        status.dropped_queue_full,
        status.lost_write_error
    );
    println!("{}", serde_json::to_string(&status)?);
    if status.state == RecorderState::Error {
        anyhow::bail!(
            "the recorder ended in error: {}",
            status.error.unwrap_or_default()
        );
    }
    Ok(())
}
