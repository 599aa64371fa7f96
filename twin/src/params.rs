//! Physical parameters of one fish. Table 1 of the paper plus every assumption the
//! paper leaves open, each named and defaulted (see twin/README.md for the why).

use serde::{Deserialize, Serialize};

/// The wire-driven active body (Fig. 1-2, Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActiveBodyParams {
    /// N: number of vertebrae, and so of joints (paper: 5).
    pub vertebrae: u32,
    /// H: length of one vertebra (Table 1: 8.4 mm).
    pub vertebra_length_m: f64,
    /// h0: gap between two vertebrae (Table 1: 7 mm).
    pub gap_m: f64,
    /// d: distance between the two driving wires (Table 1: 24 mm).
    pub wire_spacing_m: f64,
    /// r: radius of the reel on the servo horn. Not in the paper; Fig. 7 shows
    /// alpha ~ Phi/2, which eq. (4) gives with r = 24 mm (= d).
    pub reel_radius_m: f64,
}

impl Default for ActiveBodyParams {
    fn default() -> Self {
        Self {
            vertebrae: 5,
            vertebra_length_m: 0.0084,
            gap_m: 0.007,
            wire_spacing_m: 0.024,
            reel_radius_m: 0.024,
        }
    }
}

impl ActiveBodyParams {
    /// L_a = N (H + h0): 77 mm for the prototype.
    pub fn length_m(&self) -> f64 {
        f64::from(self.vertebrae) * (self.vertebra_length_m + self.gap_m)
    }
}

/// Everything the twin needs to know about one fish.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FishParams {
    pub active_body: ActiveBodyParams,
}
