//! Per-fish secret keys. A [`FishKey`] has no `Serialize` and its `Debug` prints
//! nothing of the key, so it cannot leak onto Zenoh, into MCAP or into a log line
//! by accident. Only the fleet file holds keys, as hex.

use std::fmt;

/// 32 bytes shared by one fish and the ground, keying the frame MAC.
#[derive(Clone, PartialEq, Eq)]
pub struct FishKey([u8; 32]);

/// Why a key could not be read. Never contains any part of the key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("a key must be 64 hex digits (32 bytes), this one has {0} characters")]
    Length(usize),
    #[error("a key must be hex digits only (0-9, a-f); character {0} is not")]
    NotHex(usize),
}

impl FishKey {
    /// A fresh key from the operating system's random source (what
    /// `shoal fleet add`, `shoal sim` and `shoal up` give each fish).
    pub fn generate() -> std::io::Result<Self> {
        let mut k = [0u8; 32];
        getrandom::getrandom(&mut k)
            .map_err(|e| std::io::Error::other(format!("no random source for a key: {e}")))?;
        Ok(Self(k))
    }

    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// Parse 64 hex digits (surrounding whitespace is ignored).
    pub fn from_hex(s: &str) -> Result<Self, KeyError> {
        let s = s.trim();
        if s.len() != 64 {
            return Err(KeyError::Length(s.chars().count()));
        }
        if let Some(pos) = s.chars().position(|c| !c.is_ascii_hexdigit()) {
            return Err(KeyError::NotHex(pos + 1));
        }
        let mut out = [0u8; 32];
        hex::decode_to_slice(s, &mut out).map_err(|_| KeyError::NotHex(0))?;
        Ok(Self(out))
    }

    /// The key as 64 hex digits, for writing a fleet file. The only way out.
    pub fn to_hex(&self) -> String {
        hex::encode(self.0)
    }

    pub(crate) fn as_bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

impl fmt::Debug for FishKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("FishKey(<redacted>)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn debug_and_errors_never_show_the_key() {
        let hexkey = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff";
        let k = FishKey::from_hex(hexkey).unwrap();
        assert_eq!(format!("{k:?}"), "FishKey(<redacted>)");
        assert_eq!(k.to_hex(), hexkey);
        let bad = FishKey::from_hex(&hexkey.replace('f', "g"))
            .unwrap_err()
            .to_string();
        assert!(!bad.contains("0011"), "{bad}");
        let short = FishKey::from_hex(&hexkey[..10]).unwrap_err().to_string();
        assert!(!short.contains("0011"), "{short}");
    }
}
