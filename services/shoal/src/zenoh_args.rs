//! The Zenoh flags every service shares (as the zenoh examples' `CommonArgs`).
//!
//! One door (DESIGN §10): Zenoh is a way around the REST API's tokens, since any
//! session that reaches a bridge can publish `cmd`. So a service opens no door it
//! was not told to open:
//!
//! - `--mode` overrides the config file's mode; with neither, a service told
//!   where to listen is a peer, any other a client (it used to be a peer
//!   always, overwriting a file's `mode: "client"`);
//! - a peer listens only where `--listen` or the config file says (Zenoh's own
//!   default for a peer is `tcp/[::]:0`, every interface, a random port);
//! - a client never listens: `--listen` with client mode is an error;
//! - UDP multicast scouting (which makes a peer connect to whoever answers on the
//!   LAN) is off unless `--multicast-scouting` or the config file turns it on.
//!
//! Flags override only what they name; everything else comes from the file.

use std::path::PathBuf;

use anyhow::Context;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Peer,
    Client,
}

#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable). Without it
    /// (and without `listen` in the config file) the service listens nowhere.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh session mode [default: the config file's; else peer with --listen,
    /// client without].
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Find (and connect to) peers and routers by UDP multicast. Off unless this
    /// flag or the config file turns it on: anyone on the LAN can answer a scout.
    #[arg(long, conflicts_with = "no_multicast_scouting")]
    pub multicast_scouting: bool,
    /// Do not use UDP multicast scouting (the default; kept for old scripts, and
    /// to turn off what a config file turns on).
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// A Zenoh JSON5 config file; the flags above override only what they name.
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
        let file_mode = c
            .get_json("mode")
            .ok()
            .and_then(|m| serde_json::from_str::<Option<String>>(&m).ok().flatten());
        let mode = match (self.mode, file_mode) {
            (Some(Mode::Peer), _) => "peer".to_string(),
            (Some(Mode::Client), _) => "client".to_string(),
            (None, Some(m)) => m,
            // Neither says: a service told where to listen is a peer (others
            // connect to it, as to `shoal replay --listen`); any other is a client
            // of the router or peer it connects to. A peer that does not listen
            // is worse than a client: two of them behind a router cannot reach
            // each other (the router does not broker between peers).
            (None, None) if !self.listen.is_empty() || listen_was_configured(&c) => {
                "peer".to_string()
            }
            (None, None) => "client".to_string(),
        };
        if mode == "router" {
            anyhow::bail!(
                "Zenoh config mode \"router\": a service is a peer or a client; \
                 run the router with `shoal router`"
            );
        }
        set(&mut c, "mode", mode.clone().into())?;

        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", self.listen.clone().into())?;
        } else if !listen_was_configured(&c) {
            // Not told where: nowhere (rather than Zenoh's every-interface default).
            set(&mut c, "listen/endpoints", serde_json::json!([]))?;
        }
        if mode == "client" && !configured_listeners(&c).is_empty() {
            anyhow::bail!(
                "a Zenoh client never listens, but listen endpoints {:?} were given: \
                 drop them, or use --mode peer",
                configured_listeners(&c)
            );
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", self.connect.clone().into())?;
        }
        if self.multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", true.into())?;
        } else if self.no_multicast_scouting || !multicast_was_configured(&c) {
            set(&mut c, "scouting/multicast/enabled", false.into())?;
        }
        let connects = c
            .get_json("connect/endpoints")
            .is_ok_and(|v| v.contains('/'));
        let scouts = c.get_json("scouting/multicast/enabled").ok().as_deref() == Some("true");
        if mode == "client" && !connects && !scouts {
            anyhow::bail!(
                "this service is a Zenoh client with nothing to connect to: give \
                 --connect ENDPOINT (the router, or `shoal up`'s tcp/127.0.0.1:7447), \
                 or --listen ENDPOINT to be a peer others connect to"
            );
        }
        // A client gives up on its first failed connect by default; a service
        // should wait for its router instead (started in any order, or a router
        // restarting), as the bridge waits for its serial port.
        let default_timeout = zenoh::Config::default().get_json("connect/timeout_ms").ok();
        if mode == "client" && c.get_json("connect/timeout_ms").ok() == default_timeout {
            set(&mut c, "connect/timeout_ms", (-1).into())?;
        }
        if mode == "peer" && configured_listeners(&c).is_empty() {
            tracing::warn!(
                "Zenoh peer mode without a listen endpoint: other peers cannot reach \
                 this service; through a router, use client mode"
            );
        }

        Ok(c)
    }

    pub async fn open(&self) -> anyhow::Result<zenoh::Session> {
        let config = self.to_config()?;
        if let Ok(to) = config.get_json("connect/endpoints") {
            if to.contains('/') {
                tracing::info!("joining Zenoh at {to} (waiting until it answers)");
            }
        }
        zenoh::open(config)
            .await
            .map_err(|e| anyhow::anyhow!("cannot open the Zenoh session: {e}"))
    }
}

/// A config file that names listen endpoints holds a plain list (or its own
/// per-mode table); one that does not holds Zenoh's built-in per-mode default.
fn listen_was_configured(c: &zenoh::Config) -> bool {
    let default = zenoh::Config::default().get_json("listen/endpoints").ok();
    c.get_json("listen/endpoints").ok() != default
}

/// The listen endpoints a config names for a peer or a client (a per-mode table
/// counts all its entries: any of them is a door).
fn configured_listeners(c: &zenoh::Config) -> Vec<String> {
    let Some(v) = c
        .get_json("listen/endpoints")
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
    else {
        return Vec::new();
    };
    let strings = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|e| e.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    };
    match &v {
        serde_json::Value::Array(_) => strings(&v),
        serde_json::Value::Object(m) => ["peer", "client"]
            .iter()
            .filter_map(|k| m.get(*k))
            .flat_map(strings)
            .collect(),
        _ => Vec::new(),
    }
}

/// Zenoh leaves `scouting/multicast/enabled` unset (null) unless a file sets it.
fn multicast_was_configured(c: &zenoh::Config) -> bool {
    c.get_json("scouting/multicast/enabled")
        .ok()
        .is_some_and(|v| v.trim() != "null")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json(c: &zenoh::Config, key: &str) -> serde_json::Value {
        serde_json::from_str(&c.get_json(key).unwrap()).unwrap()
    }

    fn file(text: &str) -> (tempfile::NamedTempFile, ZenohArgs) {
        let f = tempfile::Builder::new()
            .suffix(".json5")
            .tempfile()
            .unwrap();
        std::fs::write(f.path(), text).unwrap();
        let args = ZenohArgs {
            zenoh_config: Some(f.path().to_path_buf()),
            ..Default::default()
        };
        (f, args)
    }

    #[test]
    fn connect_only_is_a_client_that_listens_nowhere_and_does_not_scout() {
        let args = ZenohArgs {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..Default::default()
        };
        let c = args.to_config().unwrap();
        assert_eq!(json(&c, "mode"), "client");
        assert_eq!(json(&c, "listen/endpoints"), serde_json::json!([]));
        assert_eq!(json(&c, "scouting/multicast/enabled"), false);
    }

    #[test]
    fn a_client_with_nowhere_to_connect_is_told_what_to_give() {
        let e = ZenohArgs::default().to_config().unwrap_err().to_string();
        assert!(e.contains("--connect"), "{e}");
    }

    #[test]
    fn a_config_files_client_mode_survives_the_flags() {
        let (_f, mut args) =
            file(r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] } }"#);
        args.connect = vec!["tcp/127.0.0.1:7447".into()];
        let c = args.to_config().unwrap();
        assert_eq!(json(&c, "mode"), "client");
        assert_eq!(
            json(&c, "connect/endpoints"),
            serde_json::json!(["tcp/127.0.0.1:7447"])
        );
        assert!(configured_listeners(&c).is_empty());
    }

    #[test]
    fn the_shipped_client_config_is_a_client_without_listeners() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/zenoh-client.json5"
        );
        let args = ZenohArgs {
            zenoh_config: Some(path.into()),
            connect: vec!["tls/localhost:7447".into()],
            ..Default::default()
        };
        let c = args.to_config().unwrap();
        assert_eq!(json(&c, "mode"), "client");
        assert!(configured_listeners(&c).is_empty());
        assert_eq!(json(&c, "scouting/multicast/enabled"), false);
    }

    #[test]
    fn a_peer_listens_where_it_is_told_by_flag_or_file() {
        let args = ZenohArgs {
            listen: vec!["tcp/127.0.0.1:7448".into()],
            ..Default::default()
        };
        let c = args.to_config().unwrap();
        assert_eq!(configured_listeners(&c), ["tcp/127.0.0.1:7448"]);
        let (_f, args) = file(r#"{ listen: { endpoints: ["tcp/127.0.0.1:7449"] } }"#);
        assert_eq!(
            configured_listeners(&args.to_config().unwrap()),
            ["tcp/127.0.0.1:7449"]
        );
    }

    #[test]
    fn a_client_told_to_listen_is_refused_with_the_endpoint_named() {
        let args = ZenohArgs {
            mode: Some(Mode::Client),
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..Default::default()
        };
        let e = args.to_config().unwrap_err().to_string();
        assert!(
            e.contains("tcp/0.0.0.0:7447") && e.contains("never listens"),
            "{e}"
        );
    }

    #[test]
    fn multicast_scouting_only_when_asked() {
        let args = ZenohArgs {
            multicast_scouting: true,
            mode: Some(Mode::Peer),
            ..Default::default()
        };
        assert_eq!(
            json(&args.to_config().unwrap(), "scouting/multicast/enabled"),
            true
        );
        let (_f, args) = file(r#"{ mode: "peer", scouting: { multicast: { enabled: true } } }"#);
        assert_eq!(
            json(&args.to_config().unwrap(), "scouting/multicast/enabled"),
            true
        );
        let (_f, mut args) =
            file(r#"{ mode: "peer", scouting: { multicast: { enabled: true } } }"#);
        args.no_multicast_scouting = true;
        assert_eq!(
            json(&args.to_config().unwrap(), "scouting/multicast/enabled"),
            false
        );
    }
}
