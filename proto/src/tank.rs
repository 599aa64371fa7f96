//! The tank the fish swim in (contract: one source, the missions service's
//! configuration, published latched on `{root}/config/tank` and served at
//! `GET /api/config`). x runs along its length from the wall at x = 0, y along
//! its width from the wall at y = 0; the geofence is `margin_m` inside the walls.

use serde::{Deserialize, Serialize};

/// The tank, and how far inside its walls missions keep the fish.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Tank {
    /// Along x (the paper's tank: 2 m x 1 m x 1.2 m).
    pub length_m: f64,
    /// Along y.
    pub width_m: f64,
    /// The geofence: this far inside the walls.
    pub margin_m: f64,
}

impl Default for Tank {
    fn default() -> Self {
        Self {
            length_m: 2.0,
            width_m: 1.0,
            margin_m: 0.03,
        }
    }
}

impl Tank {
    /// Inside the geofence.
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        let m = self.margin_m;
        (m..=self.length_m - m).contains(&x_m) && (m..=self.width_m - m).contains(&y_m)
    }

    /// How far (x, y) is outside the margin's rectangle (0 or less: inside,
    /// by that much).
    pub fn beyond_margin(&self, x_m: f64, y_m: f64) -> f64 {
        let m = self.margin_m;
        (m - x_m)
            .max(x_m - (self.length_m - m))
            .max(m - y_m)
            .max(y_m - (self.width_m - m))
    }

    /// A tank a fish fits in: sides of 0.1..=100 m, a margin that leaves room.
    /// The error names the field and its value.
    pub fn validate(&self) -> Result<(), String> {
        for (field, v) in [("length_m", self.length_m), ("width_m", self.width_m)] {
            if !(v.is_finite() && (0.1..=100.0).contains(&v)) {
                return Err(format!("tank {field} = {v} is out of range: 0.1..=100 m"));
            }
        }
        let m = self.margin_m;
        if !(m.is_finite() && m >= 0.0 && 2.0 * m < self.length_m.min(self.width_m)) {
            return Err(format!(
                "tank margin_m = {m} leaves no room in a {} x {} m tank",
                self.length_m, self.width_m
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_tanks_are_named() {
        assert!(Tank::default().validate().is_ok());
        let e = Tank {
            width_m: -1.0,
            ..Tank::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("width_m = -1"), "{e}");
        let e = Tank {
            margin_m: 0.6,
            ..Tank::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("margin_m = 0.6"), "{e}");
        assert!(Tank::default().contains(1.0, 0.5));
        assert!(!Tank::default().contains(1.99, 0.5));
    }
}
