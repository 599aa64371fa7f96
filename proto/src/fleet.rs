//! The fleet file: which fish exist, where their radios are, and their keys.
//!
//! ```toml
//! # shoal fleet file: holds secret keys; keep it mode 0600.
//! [[fish]]
//! id = 1
//! port = "/dev/ttyUSB0"
//! baud = 9600
//! key = "<64 hex digits>"
//! ```
//!
//! `shoal fleet`, `shoal sim` and `shoal up` write it ([`FleetFile::write`]:
//! 0600, atomically); the bridge reads it ([`FleetFile::read`]) and refuses one
//! that others can read.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::ids::FishId;
use crate::secret::FishKey;

/// Default UART rate of the APC220 radio.
pub const DEFAULT_BAUD: u32 = 9600;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetFile {
    #[serde(default)]
    pub fish: Vec<FleetEntry>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetEntry {
    pub id: FishId,
    /// Serial port of this fish's radio (a device path, or a simulated fish's PTY link).
    pub port: String,
    #[serde(default = "default_baud")]
    pub baud: u32,
    #[serde(serialize_with = "key_to_hex", deserialize_with = "key_from_hex")]
    pub key: FishKey,
}

fn default_baud() -> u32 {
    DEFAULT_BAUD
}

fn key_to_hex<S: Serializer>(key: &FishKey, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&key.to_hex())
}

fn key_from_hex<'de, D: Deserializer<'de>>(d: D) -> Result<FishKey, D::Error> {
    let s = String::deserialize(d)?;
    FishKey::from_hex(&s).map_err(serde::de::Error::custom)
}

#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error("fleet file is not valid: {0}")]
    Parse(String),
    #[error("fleet file lists fish {0} twice")]
    Duplicate(FishId),
    #[error("fish {id}: baud rate {baud} is not one the APC220 speaks (1200, 2400, 4800, 9600, 19200, 38400, 57600)")]
    Baud { id: FishId, baud: u32 },
}

const HEADER: &str =
    "# shoal fleet file: holds the fish's secret keys; keep it private (mode 0600).\n";

impl FleetFile {
    pub fn parse(text: &str) -> Result<FleetFile, FleetError> {
        // toml's messages quote the offending line, which for a bad key would
        // print it; report only the position and the reason.
        let fleet: FleetFile = toml::from_str(text).map_err(|e| {
            let span = e.span().map(|s| line_of(text, s.start)).unwrap_or(0);
            FleetError::Parse(format!("line {span}: {}", e.message()))
        })?;
        let mut seen = std::collections::BTreeSet::new();
        for f in &fleet.fish {
            if !seen.insert(f.id) {
                return Err(FleetError::Duplicate(f.id));
            }
            if ![1200, 2400, 4800, 9600, 19200, 38400, 57600].contains(&f.baud) {
                return Err(FleetError::Baud {
                    id: f.id,
                    baud: f.baud,
                });
            }
        }
        Ok(fleet)
    }

    /// Read and check a fleet file, refusing one that others can read.
    pub fn read(path: &std::path::Path) -> Result<FleetFile, String> {
        let text = crate::files::read_secret(path).map_err(|e| e.to_string())?;
        FleetFile::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Write it readable by its owner only (0600), atomically and durably.
    pub fn write(&self, path: &std::path::Path) -> std::io::Result<()> {
        crate::files::write_atomically(
            path,
            self.to_toml().as_bytes(),
            crate::files::Access::Private,
        )
    }

    pub fn to_toml(&self) -> String {
        // Serialising plain strings and integers cannot fail.
        format!("{HEADER}{}", toml::to_string(self).unwrap_or_default())
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_checks() {
        let f = FleetFile {
            fish: vec![FleetEntry {
                id: FishId::new(1).unwrap(),
                port: "/dev/ttyUSB0".into(),
                baud: 9600,
                key: FishKey::from_bytes([7; 32]),
            }],
        };
        let text = f.to_toml();
        assert!(text.starts_with("# shoal fleet file"));
        assert_eq!(FleetFile::parse(&text).unwrap(), f);
        let e = FleetFile::parse(&text.replace("9600", "9601"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("9601"), "{e}");
        let badkey = text.replace("0707", "07zz");
        let e = FleetFile::parse(&badkey).unwrap_err().to_string();
        assert!(
            !e.contains("0707"),
            "a parse error must not echo the key: {e}"
        );
    }
}
