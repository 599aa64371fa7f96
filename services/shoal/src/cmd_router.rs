//! `shoal router`: a Zenoh router (the zenoh crate's router mode, the same code
//! as `zenohd` without plugins), for deployments where services run as separate
//! processes or on separate machines.

use std::path::PathBuf;

use anyhow::Context;
use tokio_util::sync::CancellationToken;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Example:\n  shoal router --listen tcp/0.0.0.0:7447\n  shoal bridge --fleet-file fleet.toml --mode client --connect tcp/ROUTER:7447"
)]
pub struct RouterArgs {
    /// Endpoint to listen on (repeatable).
    #[arg(
        long = "listen",
        value_name = "ENDPOINT",
        default_value = "tcp/127.0.0.1:7447"
    )]
    pub listen: Vec<String>,
    /// Do not answer or send UDP multicast scouting.
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// A Zenoh JSON5 config file (TLS, access control, ...); the flags override it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

pub async fn run(args: RouterArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let mut c = match &args.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("reading Zenoh config {}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("Zenoh config {k} = {v}: {e}"))
    };
    set(&mut c, "mode", r#""router""#.into())?;
    set(
        &mut c,
        "listen/endpoints",
        serde_json::to_string(&args.listen)?,
    )?;
    if args.no_multicast_scouting {
        set(&mut c, "scouting/multicast/enabled", "false".into())?;
    }
    let session = zenoh::open(c)
        .await
        .map_err(|e| anyhow::anyhow!("cannot start the router: {e}"))?;
    tracing::info!(
        "Zenoh router {} listening on {}",
        session.zid(),
        args.listen.join(", ")
    );
    shutdown.cancelled().await;
    let _ = session.close().await;
    Ok(())
}
