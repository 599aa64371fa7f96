//! The rigid-body API a caller uses to act on the twin from outside (the
//! simulator's walls): reading and setting the body velocity, moving the fish,
//! and the midline's body points. None of it may change what the model does
//! when it is not used.

use shoal_twin::gait::{Gait, GaitGenerator};
use shoal_twin::{ActiveBodyParams, FishParams, RigidBody, Twin};

/// A twin 1.5 s into a 2 Hz, 40 deg swim (moving, bent, tail swinging), and the
/// gait generator that drove it.
fn swimming_twin() -> (Twin, GaitGenerator) {
    let mut twin = Twin::new(FishParams::default()).unwrap();
    twin.set_pose(0.5, 0.5, 30.0);
    let mut g = GaitGenerator::new(ActiveBodyParams::default());
    g.set(Gait::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 40.0,
        bias_deg: 0.0,
    });
    for _ in 0..75 {
        twin.step(g.next_servo_deg(), 0.02);
    }
    (twin, g)
}

#[test]
fn setting_the_velocity_the_twin_already_has_changes_nothing_but_rounding() {
    let (mut a, mut g) = swimming_twin();
    let mut b = a.clone();
    let rb = b.rigid_body();
    // The recovered velocity is the one the next substep starts with: close to
    // the reported one of the last substep (one substep older), not equal.
    let s = a.state();
    assert!(
        (rb.velocity[0] - s.surge_m_s).abs() < 0.02,
        "{rb:?} vs {s:?}"
    );
    b.set_body_velocity(rb.velocity);
    for _ in 0..100 {
        let servo = g.next_servo_deg();
        a.step(servo, 0.02);
        b.step(servo, 0.02);
    }
    let (sa, sb) = (a.state(), b.state());
    let d = (sa.x_m - sb.x_m).hypot(sa.y_m - sb.y_m);
    assert!(d < 1e-9, "2 s later the twins are {d} m apart");
    assert!((sa.heading_unwrapped_deg - sb.heading_unwrapped_deg).abs() < 1e-7);
}

#[test]
fn the_mass_matrix_is_symmetric_and_heavier_than_the_fish() {
    let (twin, _) = swimming_twin();
    let rb = twin.rigid_body();
    let m = rb.mass_matrix;
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            assert_eq!(*v, m[j][i]);
        }
    }
    let mass = twin.params().body.mass_kg;
    // Surge: the fish plus its surge added mass; sway: plus the lateral added
    // mass of every section, which for this body is more than the fish itself.
    assert!(m[0][0] > mass && m[1][1] > 1.5 * mass, "{m:?}");
    assert!(m[2][2] > 0.0);
}

#[test]
fn a_sideways_push_at_the_nose_turns_the_fish_away_from_it() {
    let mut twin = Twin::new(FishParams::default()).unwrap();
    let nose = twin.body_points()[0].body_m;
    assert!(
        nose[0] > 0.1 && nose[1] == 0.0,
        "the nose is ahead of O': {nose:?}"
    );
    let rb = twin.rigid_body();
    assert_eq!(rb.velocity, [0.0; 3], "at rest");
    // 0.01 N s to the fish's left at the nose: it moves left and yaws left
    // (counter-clockwise), and the yaw is what the lever arm gives.
    let j = RigidBody::impulse_at(nose, [0.0, 0.01]);
    let dv = rb.velocity_change(j);
    assert!(dv[1] > 0.0 && dv[2] > 0.0, "{dv:?}");
    twin.set_body_velocity(dv);
    assert!((twin.rigid_body().velocity[2] - dv[2]).abs() < 1e-12);
    twin.step(0.0, 0.1);
    let s = twin.state();
    assert!(s.heading_deg > 0.0 && s.y_m > 0.0, "{s:?}");
}

#[test]
fn displacing_moves_the_fish_and_nothing_else() {
    let (mut a, mut g) = swimming_twin();
    let mut b = a.clone();
    b.displace(0.01, -0.02);
    let (sa, sb) = (a.state().clone(), b.state().clone());
    assert_eq!(sb.x_m, sa.x_m + 0.01);
    assert_eq!(sb.y_m, sa.y_m - 0.02);
    for (p, q) in sa.midline_m.iter().zip(&sb.midline_m) {
        assert_eq!(q[0], p[0] + 0.01);
        assert_eq!(q[1], p[1] - 0.02);
    }
    assert_eq!(sa.flapping_frequency_hz, sb.flapping_frequency_hz);
    for _ in 0..100 {
        let servo = g.next_servo_deg();
        a.step(servo, 0.02);
        b.step(servo, 0.02);
    }
    let (sa, sb) = (a.state(), b.state());
    // The dynamics do not depend on where the fish is.
    assert!((sb.x_m - sa.x_m - 0.01).abs() < 1e-12);
    assert!((sb.y_m - sa.y_m + 0.02).abs() < 1e-12);
    assert_eq!(sa.heading_unwrapped_deg, sb.heading_unwrapped_deg);
    // The cycle figures are taken from positions in the tank: equal but for
    // the rounding of the shifted coordinates.
    assert!((sa.flapping_frequency_hz - sb.flapping_frequency_hz).abs() < 1e-9);
    assert!((sa.tail_amplitude_pp_m - sb.tail_amplitude_pp_m).abs() < 1e-12);
}

#[test]
fn body_points_are_the_midline_with_the_shape_s_velocities() {
    let (twin, _) = swimming_twin();
    let points = twin.body_points();
    let mid = &twin.state().midline_m;
    assert_eq!(points.len(), mid.len());
    for (p, m) in points.iter().zip(mid) {
        assert!((p.tank_m[0] - m[0]).abs() < 1e-12 && (p.tank_m[1] - m[1]).abs() < 1e-12);
    }
    // The head is rigid; the trailing edge swings at this point of the beat.
    assert_eq!(points[0].shape_velocity_m_s, [0.0, 0.0]);
    assert_eq!(points[1].shape_velocity_m_s, [0.0, 0.0]);
    let te = points.last().unwrap().shape_velocity_m_s;
    assert!(te[0].hypot(te[1]) > 0.05, "trailing edge {te:?}");
}

#[test]
fn the_api_does_not_change_a_checkpoint() {
    let (twin, _) = swimming_twin();
    let before = serde_json::to_string(&twin).unwrap();
    let _ = twin.rigid_body();
    let _ = twin.body_points();
    assert_eq!(serde_json::to_string(&twin).unwrap(), before);
}
