//! Angles: the one wrapping rule of the fleet.

/// An angle in degrees wrapped to (-180, 180]: half open, so a heading of
/// exactly -180 deg reads as 180 deg, the way `TwinSnapshot::heading_deg` is
/// documented.
pub fn wrap_deg(a: f64) -> f64 {
    let r = (a + 180.0).rem_euclid(360.0) - 180.0;
    if r == -180.0 {
        180.0
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::wrap_deg;

    #[test]
    fn wrapping_is_half_open_at_the_boundary() {
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(-179.5), -179.5);
        assert_eq!(wrap_deg(0.0), 0.0);
        assert_eq!(wrap_deg(720.25), 0.25);
    }
}
