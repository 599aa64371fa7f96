//! The Zenoh flags every service shares (as the zenoh examples' `CommonArgs`).

use std::path::PathBuf;

use anyhow::Context;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Peer,
    Client,
}

#[derive(Debug, Clone, clap::Args)]
pub struct ZenohArgs {
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh session mode.
    #[arg(long, value_enum, default_value_t = Mode::Peer)]
    pub mode: Mode,
    /// Do not look for peers by UDP multicast (slow and flaky in containers).
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// A Zenoh JSON5 config file; the flags above override it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

impl ZenohArgs {
    pub fn to_config(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("reading Zenoh config {}", path.display()))?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: serde_json::Value| {
            c.insert_json5(key, &value.to_string())
                .map_err(|e| anyhow::anyhow!("Zenoh config {key} = {value}: {e}"))
        };
        let mode = match self.mode {
            Mode::Peer => "peer",
            Mode::Client => "client",
        };
        set(&mut c, "mode", mode.into())?;
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", self.listen.clone().into())?;
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", self.connect.clone().into())?;
        }
        if self.no_multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", false.into())?;
        }
        Ok(c)
    }

    pub async fn open(&self) -> anyhow::Result<zenoh::Session> {
        let config = self.to_config()?;
        zenoh::open(config)
            .await
            .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))
    }
}
