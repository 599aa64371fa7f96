//! What the camera looks for on each fish: two round dots on the rigid head,
//! both of the fish's own colour, the front one larger (docs/tracking.md has
//! them to print).
//!
//! Why this design: the head is the one rigid part of the fish (the active
//! body and the tail bend with every stroke), so two dots on it give the
//! head's position and heading, which is what `observed` means. One colour per
//! fish makes identity a property of each detection, not of a track: two fish
//! that cross cannot swap, whatever the motion. The sizes tell front from
//! back. Colours are told apart by their chroma angle (the direction of
//! (U, V) in YUV), which a brighter or dimmer light does not change.

use serde::{Deserialize, Serialize};

/// The colours a fish's dots may have: six saturated inks ~60 deg apart in
/// chroma. Name and sRGB.
pub const PALETTE: [(&str, [u8; 3]); 6] = [
    ("red", [220, 30, 30]),
    ("yellow", [235, 215, 20]),
    ("green", [20, 190, 50]),
    ("cyan", [20, 200, 220]),
    ("blue", [30, 60, 220]),
    ("magenta", [215, 30, 200]),
];

/// Where the dots are on the head, from O' (the head's rear end, where the
/// active body starts) forward along its axis, and how big.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MarkerLayout {
    pub front_ahead_m: f64,
    pub front_diameter_m: f64,
    pub rear_ahead_m: f64,
    pub rear_diameter_m: f64,
}

impl Default for MarkerLayout {
    /// For the paper's fish: a 123 mm head, 40 mm wide.
    fn default() -> Self {
        Self {
            front_ahead_m: 0.085,
            front_diameter_m: 0.024,
            rear_ahead_m: 0.022,
            rear_diameter_m: 0.016,
        }
    }
}

impl MarkerLayout {
    pub fn separation_m(&self) -> f64 {
        self.front_ahead_m - self.rear_ahead_m
    }

    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v > 0.0 && v < 0.5;
        if !(ok(self.front_ahead_m) && ok(self.front_diameter_m) && ok(self.rear_diameter_m))
            || !self.rear_ahead_m.is_finite()
        {
            return Err(format!(
                "marker layout {self:?}: every length must be a few centimetres"
            ));
        }
        if self.front_diameter_m <= 1.2 * self.rear_diameter_m {
            return Err(format!(
                "the front dot ({} m) must be clearly larger than the rear one ({} m): that is how front is told from back",
                self.front_diameter_m, self.rear_diameter_m
            ));
        }
        if self.separation_m() < 0.5 * (self.front_diameter_m + self.rear_diameter_m) + 0.005 {
            return Err(format!(
                "the dots ({} m apart) would touch: at least half their diameters and 5 mm apart",
                self.separation_m()
            ));
        }
        Ok(())
    }
}

/// A palette colour by name.
pub fn colour(name: &str) -> Option<[u8; 3]> {
    PALETTE.iter().find(|(n, _)| *n == name).map(|(_, c)| *c)
}

/// The chroma direction (U, V about 128, BT.601) of an sRGB colour.
pub fn chroma(rgb: [u8; 3]) -> [f64; 2] {
    let [_, u, v] =
        crate::frame::rgb_to_yuv([f64::from(rgb[0]), f64::from(rgb[1]), f64::from(rgb[2])]);
    [u - 128.0, v - 128.0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_palette_is_far_apart_in_chroma() {
        let angle = |c: [f64; 2]| c[1].atan2(c[0]).to_degrees();
        for (i, a) in PALETTE.iter().enumerate() {
            for b in &PALETTE[i + 1..] {
                let d = (angle(chroma(a.1)) - angle(chroma(b.1)) + 540.0).rem_euclid(360.0) - 180.0;
                let tol = crate::TrackerConfig::default().hue_tolerance_deg;
                assert!(d.abs() > 2.0 * tol, "{} and {}: {d:.0} deg", a.0, b.0);
            }
            let c = chroma(a.1);
            assert!(c[0].hypot(c[1]) > 45.0, "{} is not saturated enough", a.0);
        }
        assert!(MarkerLayout::default().validate().is_ok());
        let touching = MarkerLayout {
            rear_ahead_m: 0.07,
            ..Default::default()
        };
        assert!(touching.validate().unwrap_err().contains("touch"));
    }
}
