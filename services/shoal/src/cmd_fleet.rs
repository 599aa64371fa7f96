//! `shoal fleet`: provisioning. Adds fish with fresh keys to a fleet file (mode
//! 0600) and writes the matching C header for the firmware build.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use shoal_proto::fleet::{FleetEntry, FleetFile, DEFAULT_BAUD};
use shoal_proto::FishId;

#[derive(Debug, clap::Subcommand)]
pub enum FleetCommand {
    /// Add a fish with a fresh random key.
    Add {
        #[arg(long, value_name = "PATH")]
        fleet_file: PathBuf,
        #[arg(long)]
        fish: FishId,
        /// Its radio's serial port (a stable udev link is best).
        #[arg(long, value_name = "DEVICE")]
        port: String,
        #[arg(long, default_value_t = DEFAULT_BAUD)]
        baud: u32,
        /// Also write the key as a C header for the firmware (mode 0600).
        #[arg(long, value_name = "FILE")]
        firmware_header: Option<PathBuf>,
    },
    /// List the fish of a fleet file (ids and ports; never keys).
    List {
        #[arg(long, value_name = "PATH")]
        fleet_file: PathBuf,
    },
}

#[derive(Debug, clap::Args)]
pub struct FleetArgs {
    #[command(subcommand)]
    pub command: FleetCommand,
}

fn load(path: &Path) -> anyhow::Result<FleetFile> {
    if !path.exists() {
        return Ok(FleetFile { fish: Vec::new() });
    }
    FleetFile::read(path).map_err(anyhow::Error::msg)
}

fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    shoal_proto::files::write_atomically(path, text.as_bytes(), shoal_proto::files::Access::Private)
        .with_context(|| format!("writing {}", path.display()))
}

pub fn run(args: FleetArgs) -> anyhow::Result<()> {
    match args.command {
        FleetCommand::Add {
            fleet_file,
            fish,
            port,
            baud,
            firmware_header,
        } => {
            let mut fleet = load(&fleet_file)?;
            if fleet.fish.iter().any(|f| f.id == fish) {
                bail!("--fish {fish}: {} already has fish {fish}; remove it first to give it a new key", fleet_file.display());
            }
            let key = shoal_proto::FishKey::generate()?;
            if let Some(path) = &firmware_header {
                let bytes: Vec<String> = (0..32)
                    .map(|i| format!("0x{}", &key.to_hex()[2 * i..2 * i + 2]))
                    .collect();
                let header = format!(
                    "// shoal: the secret key of fish {fish}. Flash it, then delete this file.\n\
                     #pragma once\n#include <stdint.h>\n#define SHOAL_FISH_ID {fish}\n\
                     static const uint8_t SHOAL_KEY[32] = {{ {} }};\n",
                    bytes.join(", ")
                );
                write_private(path, &header)?;
            }
            fleet.fish.push(FleetEntry {
                id: fish,
                port: port.clone(),
                baud,
                key,
            });
            fleet.fish.sort_by_key(|f| f.id);
            // Validate what we are about to write (baud, duplicates).
            FleetFile::parse(&fleet.to_toml()).map_err(|e| anyhow::anyhow!("{e}"))?;
            fleet
                .write(&fleet_file)
                .with_context(|| format!("writing {}", fleet_file.display()))?;
            println!(
                "fish {fish} on {port} added to {} (mode 0600)",
                fleet_file.display()
            );
            if let Some(path) = firmware_header {
                println!(
                    "firmware key header: {} (mode 0600; delete it after flashing)",
                    path.display()
                );
            }
            Ok(())
        }
        FleetCommand::List { fleet_file } => {
            let fleet = load(&fleet_file)?;
            for f in &fleet.fish {
                println!("fish {:3}  {}  {} baud", f.id, f.port, f.baud);
            }
            let list: Vec<_> = fleet
                .fish
                .iter()
                .map(|f| serde_json::json!({"id": f.id, "port": f.port, "baud": f.baud}))
                .collect();
            println!("{}", serde_json::json!({ "fish": list }));
            Ok(())
        }
    }
}
