//! One shoal config file for every service (TOML), with environment overrides.
//!
//! Precedence: a flag on the command line, then the environment
//! (`SHOAL_OPERATOR_TOKEN`, `SHOAL_VIEWER_TOKEN`, `SHOAL_KEY_ROOT`,
//! `SHOAL_FLEET_FILE`), then the config file (`--config FILE` before the
//! subcommand, or `SHOAL_CONFIG`), then the built-in defaults. The file is turned
//! into the flags it stands for and placed before the user's own, skipping any
//! flag the user gave, so `--help` documents every setting and clap checks every
//! value the same way whatever its source.
//!
//! ```toml
//! key_root = "shoal"
//! [zenoh]                      # every service
//! mode = "client"
//! connect = ["tls/router.tank.lan:7447"]
//! multicast_scouting = false
//! config_file = "/etc/shoal/zenoh-client.json5"
//! [bridge]
//! fleet_file = "/etc/shoal/fleet.toml"
//! [tank]                       # missions: the geofence; sim, twin, calibrate: the walls; up: all
//! length_m = 2.0
//! width_m = 1.0
//! margin_m = 0.03
//! [gateway]
//! http = "0.0.0.0:8080"
//! operator_token = "..."       # a file holding a token must be mode 0600
//! reads_need_token = false
//! tls_cert = "/etc/shoal/tls/gateway.pem"  # HTTPS: the token never crosses the LAN in clear
//! tls_key = "/etc/shoal/tls/gateway.key"   # mode 0600
//! [missions]
//! state_dir = "/var/lib/shoal/missions"  # the journal: a restart keeps the list
//! [twin]
//! state_dir = "/var/lib/shoal/twin"
//! start_from_observed = true  # a new twin starts where the tracker sees the fish
//! [recorder]
//! dir = "/var/lib/shoal/logs"
//! rotate_mb = 512
//! ```

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Deserialize;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShoalConfig {
    pub key_root: Option<String>,
    pub zenoh: ZenohSection,
    pub bridge: BridgeSection,
    pub tank: TankSection,
    pub gateway: GatewaySection,
    pub twin: TwinSection,
    pub missions: MissionsSection,
    pub recorder: RecorderSection,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionsSection {
    /// Where the missions journal lives (`--state-dir`).
    pub state_dir: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSection {
    pub mode: Option<String>,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub multicast_scouting: Option<bool>,
    pub config_file: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeSection {
    pub fleet_file: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TankSection {
    pub length_m: Option<f64>,
    pub width_m: Option<f64>,
    pub margin_m: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GatewaySection {
    pub http: Option<String>,
    pub operator_token: Option<String>,
    pub viewer_token: Option<String>,
    pub reads_need_token: Option<bool>,
    /// HTTPS: the PEM certificate chain and its key (`--tls-cert`, `--tls-key`).
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwinSection {
    pub state_dir: Option<PathBuf>,
    pub params: Option<PathBuf>,
    /// false: new twins stay at the configured start pose even when a tracker
    /// sees the fish (`--no-start-from-observed`).
    pub start_from_observed: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderSection {
    pub dir: Option<PathBuf>,
    pub rotate_mb: Option<u64>,
    pub rotate_s: Option<u64>,
    pub flush_s: Option<f64>,
}

impl ShoalConfig {
    pub fn load(path: &Path) -> anyhow::Result<ShoalConfig> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        let config: ShoalConfig = toml::from_str(&text).map_err(|e| {
            // toml's message quotes the line, which could be a token: give the field only.
            let line = e
                .span()
                .map(|s| text[..s.start].matches('\n').count() + 1)
                .unwrap_or(0);
            anyhow::anyhow!("config {} line {line}: {}", path.display(), e.message())
        })?;
        let holds_secret =
            config.gateway.operator_token.is_some() || config.gateway.viewer_token.is_some();
        if holds_secret {
            // It holds a token.
            shoal_proto::files::check_private(path).map_err(|e| anyhow::anyhow!("config {e}"))?;
        }
        Ok(config)
    }

    /// The `[tank]` values the file sets, as flags: the walls, and with
    /// `with_margin` the geofence margin (the missions service's alone).
    fn tank_flags(&self, with_margin: bool) -> Vec<(&'static str, f64)> {
        let t = &self.tank;
        [
            ("--tank-length-m", t.length_m),
            ("--tank-width-m", t.width_m),
            ("--tank-margin-m", t.margin_m.filter(|_| with_margin)),
        ]
        .into_iter()
        .filter_map(|(flag, v)| v.map(|v| (flag, v)))
        .collect()
    }

    /// The flags this config stands for, for `subcommand`.
    fn flags_for(&self, subcommand: &str) -> Vec<(String, Vec<String>)> {
        let mut f: Vec<(String, Vec<String>)> = Vec::new();
        let mut one = |flag: &str, v: String| f.push((flag.to_string(), vec![v]));
        let zenoh_services = [
            "sim", "bridge", "twin", "missions", "gateway", "record", "replay",
        ];
        let keyed = [
            "bridge",
            "twin",
            "missions",
            "gateway",
            "record",
            "replay",
            "calibrate",
        ];
        let key_root = std::env::var("SHOAL_KEY_ROOT")
            .ok()
            .or_else(|| self.key_root.clone());
        if keyed.contains(&subcommand) {
            if let Some(k) = key_root {
                one("--key-root", k);
            }
        }
        if zenoh_services.contains(&subcommand) {
            let z = &self.zenoh;
            if let Some(m) = &z.mode {
                one("--mode", m.clone());
            }
            if let Some(c) = &z.config_file {
                one("--zenoh-config", c.display().to_string());
            }
            match z.multicast_scouting {
                Some(true) => f.push(("--multicast-scouting".into(), vec![])),
                Some(false) => f.push(("--no-multicast-scouting".into(), vec![])),
                None => {}
            }
            if !z.listen.is_empty() {
                f.push(("--listen".into(), z.listen.clone()));
            }
            if !z.connect.is_empty() {
                f.push(("--connect".into(), z.connect.clone()));
            }
        }
        let mut one = |flag: &str, v: String| f.push((flag.to_string(), vec![v]));
        match subcommand {
            "bridge" => {
                let fleet = std::env::var_os("SHOAL_FLEET_FILE")
                    .map(PathBuf::from)
                    .or_else(|| self.bridge.fleet_file.clone());
                if let Some(p) = fleet {
                    one("--fleet-file", p.display().to_string());
                }
            }
            "sim" | "calibrate" => {
                // The simulated world has the missions' tank's walls, and
                // calibration flies the twin in them.
                for (flag, v) in self.tank_flags(false) {
                    one(flag, v.to_string());
                }
            }
            "missions" => {
                for (flag, v) in self.tank_flags(true) {
                    one(flag, v.to_string());
                }
                if let Some(d) = &self.missions.state_dir {
                    one("--state-dir", d.display().to_string());
                }
            }
            "gateway" | "up" => {
                if subcommand == "up" {
                    // One tank for the simulated world, the twins and the fence.
                    for (flag, v) in self.tank_flags(true) {
                        one(flag, v.to_string());
                    }
                    if let Some(p) = &self.twin.params {
                        one("--twin-params", p.display().to_string());
                    }
                }
                if let Some(h) = &self.gateway.http {
                    one("--http", h.clone());
                }
                if let Some(c) = &self.gateway.tls_cert {
                    one("--tls-cert", c.display().to_string());
                }
                if let Some(k) = &self.gateway.tls_key {
                    one("--tls-key", k.display().to_string());
                }
                if subcommand == "gateway" && self.gateway.reads_need_token == Some(true) {
                    f.push(("--reads-need-token".into(), vec![]));
                }
            }
            "twin" => {
                // The twins are held in the missions' tank's walls.
                for (flag, v) in self.tank_flags(false) {
                    one(flag, v.to_string());
                }
                if let Some(d) = &self.twin.state_dir {
                    one("--state-dir", d.display().to_string());
                }
                if let Some(p) = &self.twin.params {
                    one("--params", p.display().to_string());
                }
                if self.twin.start_from_observed == Some(false) {
                    f.push(("--no-start-from-observed".into(), vec![]));
                }
            }
            "record" => {
                let r = &self.recorder;
                if let Some(d) = &r.dir {
                    one("--dir", d.display().to_string());
                }
                if let Some(v) = r.rotate_mb {
                    one("--rotate-mb", v.to_string());
                }
                if let Some(v) = r.rotate_s {
                    one("--rotate-s", v.to_string());
                }
                if let Some(v) = r.flush_s {
                    one("--flush-s", v.to_string());
                }
            }
            _ => {}
        }
        f
    }
}

/// Take `--config FILE` (or `SHOAL_CONFIG`) out of `argv` and put the flags the
/// file stands for after the subcommand, before the user's own flags, leaving
/// out every flag the user gave. Tokens go to the environment (where the gateway
/// reads them) unless the environment already has them.
pub fn apply(argv: Vec<OsString>) -> anyhow::Result<Vec<OsString>> {
    let mut args: Vec<OsString> = Vec::with_capacity(argv.len());
    let mut config_path = std::env::var_os("SHOAL_CONFIG").map(PathBuf::from);
    let mut it = argv.into_iter();
    args.extend(it.next()); // the program
                            // Global options come before the subcommand.
    let mut rest: Vec<OsString> = Vec::new();
    while let Some(a) = it.next() {
        if a == "--config" {
            let Some(p) = it.next() else {
                bail!("--config needs a FILE")
            };
            config_path = Some(PathBuf::from(p));
        } else if let Some(p) = a.to_str().and_then(|s| s.strip_prefix("--config=")) {
            config_path = Some(PathBuf::from(p));
        } else {
            rest.push(a);
            rest.extend(it.by_ref());
            break;
        }
    }
    let Some(path) = config_path else {
        args.extend(rest);
        return Ok(args);
    };
    let config = ShoalConfig::load(&path)?;
    for (var, value) in [
        ("SHOAL_OPERATOR_TOKEN", &config.gateway.operator_token),
        ("SHOAL_VIEWER_TOKEN", &config.gateway.viewer_token),
    ] {
        if let (Some(v), None) = (value, std::env::var_os(var)) {
            // Still single-threaded: no runtime has started yet.
            std::env::set_var(var, v);
        }
    }
    let Some(sub) = rest.first().and_then(|s| s.to_str()).map(str::to_string) else {
        args.extend(rest);
        return Ok(args);
    };
    let given: Vec<String> = rest
        .iter()
        .filter_map(|a| a.to_str())
        .map(|a| a.split('=').next().unwrap_or(a).to_string())
        .collect();
    args.push(rest.remove(0));
    for (flag, values) in config.flags_for(&sub) {
        // A switch and its `--no-` twin are one setting: the user's wins.
        let twin = match flag.strip_prefix("--no-") {
            Some(f) => format!("--{f}"),
            None => format!("--no-{}", flag.trim_start_matches("--")),
        };
        if given.contains(&flag) || given.contains(&twin) {
            continue;
        }
        if values.is_empty() {
            args.push(flag.clone().into());
        }
        // `--flag=value`: a value such as -1 must not read as a flag.
        for v in values {
            args.push(format!("{flag}={v}").into());
        }
    }
    args.extend(rest);
    Ok(args)
}
