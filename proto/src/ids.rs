//! Fish identifiers.

use serde::{Deserialize, Serialize};
use std::fmt;

/// The address of one fish: 1..=250 on the radio (one byte; 0 and 251-255 are
/// reserved) and in every Zenoh key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "u32", into = "u32")]
pub struct FishId(u8);

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("fish id {0} is out of range: it must be within 1..=250")]
pub struct FishIdError(pub i64);

impl FishId {
    pub const MIN: u8 = 1;
    pub const MAX: u8 = 250;

    pub fn new(id: u8) -> Result<Self, FishIdError> {
        if (Self::MIN..=Self::MAX).contains(&id) {
            Ok(Self(id))
        } else {
            Err(FishIdError(i64::from(id)))
        }
    }

    pub fn get(self) -> u8 {
        self.0
    }
}

impl TryFrom<u32> for FishId {
    type Error = FishIdError;
    fn try_from(v: u32) -> Result<Self, Self::Error> {
        u8::try_from(v)
            .map_err(|_| FishIdError(i64::from(v)))
            .and_then(FishId::new)
    }
}

impl From<FishId> for u32 {
    fn from(id: FishId) -> u32 {
        u32::from(id.0)
    }
}

impl std::str::FromStr for FishId {
    type Err = FishIdError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let v: i64 = s.trim().parse().map_err(|_| FishIdError(-1))?;
        u32::try_from(v)
            .map_err(|_| FishIdError(v))
            .and_then(FishId::try_from)
    }
}

impl fmt::Display for FishId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_is_enforced_and_named() {
        assert!(FishId::new(0).is_err());
        assert!(FishId::new(251).is_err());
        assert_eq!(FishId::new(7).unwrap().get(), 7);
        let e = "300".parse::<FishId>().unwrap_err();
        assert!(e.to_string().contains("300"), "{e}");
        assert!(serde_json::from_str::<FishId>("0").is_err());
        assert_eq!(serde_json::from_str::<FishId>("12").unwrap().get(), 12);
    }
}
