//! `shoal gateway`: the REST API, WebSocket stream and dashboard on their own,
//! joined to a running fleet over Zenoh.

use std::net::SocketAddr;

use anyhow::Context;
use shoal_gateway::{GatewayConfig, Token};
use shoal_proto::Keys;
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "The operator token comes from SHOAL_OPERATOR_TOKEN (never a flag: flags show in `ps`).\n\nExample:\n  SHOAL_OPERATOR_TOKEN=$(openssl rand -hex 16) shoal gateway --http 127.0.0.1:8080 --connect tcp/127.0.0.1:7447 --no-multicast-scouting\n  then open http://127.0.0.1:8080/#token=<the token>"
)]
pub struct GatewayArgs {
    /// Address the HTTP server listens on.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,
    /// Reads need a token too (the viewer token from SHOAL_VIEWER_TOKEN, or the
    /// operator token).
    #[arg(long)]
    pub reads_need_token: bool,
    /// Root of the Zenoh keys.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
    #[command(flatten)]
    pub tls: TlsArgs,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// HTTPS for the gateway, so the operator token never crosses a network in clear.
#[derive(Debug, Clone, clap::Args)]
pub struct TlsArgs {
    /// Serve HTTPS with this PEM certificate chain (with --tls-key).
    #[arg(long, value_name = "PEM", requires = "tls_key")]
    pub tls_cert: Option<std::path::PathBuf>,
    /// The certificate's PEM private key (mode 0600).
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    pub tls_key: Option<std::path::PathBuf>,
}

impl TlsArgs {
    pub fn files(&self) -> Option<shoal_gateway::tls::TlsFiles> {
        Some(shoal_gateway::tls::TlsFiles {
            cert: self.tls_cert.clone()?,
            key: self.tls_key.clone()?,
        })
    }
}

fn token_from_env(var: &str) -> anyhow::Result<Option<Token>> {
    match std::env::var(var) {
        Ok(t) if !t.is_empty() => Token::new(t)
            .map(Some)
            .map_err(|e| anyhow::anyhow!("{var}: {e}")),
        _ => Ok(None),
    }
}

pub async fn run(args: GatewayArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let operator = token_from_env("SHOAL_OPERATOR_TOKEN")?.context(
        "SHOAL_OPERATOR_TOKEN is not set: the gateway refuses to start without an operator token \
         (e.g. export SHOAL_OPERATOR_TOKEN=$(openssl rand -hex 16))",
    )?;
    let mut config = GatewayConfig::new(args.http, operator);
    config.auth.viewer = token_from_env("SHOAL_VIEWER_TOKEN")?;
    config.auth.reads_need_token = args.reads_need_token;
    config.keys = Keys::new(&args.key_root)?;
    config.tls = args.tls.files();
    let session = args.zenoh.open().await?;
    shoal_gateway::run(config, session.clone(), shutdown).await?;
    let _ = session.close().await;
    Ok(())
}
