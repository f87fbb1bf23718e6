//! ENU/FLU <-> NED/FRD: a table of hand-derived attitudes and round trips (proptest).

use aerobat_math::frames::*;
use aerobat_math::Quat;
use proptest::prelude::*;
use std::f64::consts::{FRAC_1_SQRT_2 as H, FRAC_PI_2, FRAC_PI_4, PI};

/// Hamilton `[w, x, y, z]` of the Z-Y-X Euler angles (body-to-world), the textbook
/// formula (independent of the module's quaternion products).
fn zyx(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (cr, sr) = ((roll / 2.0).cos(), (roll / 2.0).sin());
    let (cp, sp) = ((pitch / 2.0).cos(), (pitch / 2.0).sin());
    let (cy, sy) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

fn same_attitude(a: [f64; 4], b: [f64; 4], tol: f64) -> bool {
    let d: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    let s = if d < 0.0 { -1.0 } else { 1.0 };
    a.iter().zip(&b).all(|(x, y)| (x - s * y).abs() <= tol)
}

#[test]
fn a_table_of_hand_derived_attitudes_matches_to_1e_6() {
    // GIVEN Aerobat attitudes (ENU/FLU, Z-Y-X roll, pitch, yaw) and the NED/FRD attitude
    // derived by hand: roll stays, pitch flips sign (FLU's y points left, FRD's right),
    // NED yaw = 90 deg - ENU yaw (ENU yaw 0 faces east, which is NED yaw 90 deg).
    // Some are written out in numbers: identity faces east, (cos 45, 0, 0, sin 45);
    // ENU yaw 90 faces north, the NED identity; roll 180 at east: (0, 1/sqrt2, 1/sqrt2, 0).
    let d = |deg: f64| deg.to_radians();
    let literal: [([f64; 3], [f64; 4]); 4] = [
        ([0.0, 0.0, 0.0], [H, 0.0, 0.0, H]),
        ([0.0, 0.0, FRAC_PI_2], [1.0, 0.0, 0.0, 0.0]),
        ([PI, 0.0, 0.0], [0.0, H, H, 0.0]),
        ([0.0, 0.0, PI], [H, 0.0, 0.0, -H]),
    ];
    let by_rule: [[f64; 3]; 10] = [
        [0.0, d(30.0), 0.0],
        [0.0, -d(30.0), d(90.0)],
        [d(20.0), 0.0, 0.0],
        [PI, 0.0, FRAC_PI_4],
        [d(10.0), d(-20.0), d(135.0)],
        [d(-45.0), d(60.0), d(-90.0)],
        [d(170.0), d(5.0), d(10.0)],
        [0.0, d(89.0), 0.0],
        [d(-120.0), d(-30.0), d(200.0)],
        [d(180.0), d(0.0), d(-45.0)],
    ];
    let mut rows: Vec<([f64; 3], [f64; 4])> = literal.to_vec();
    for e in by_rule {
        rows.push((e, zyx(e[0], -e[1], FRAC_PI_2 - e[2])));
    }
    assert!(rows.len() >= 12);
    for (e, want) in rows {
        // WHEN converted to the wire
        let q = Quat::from_euler(e[0], e[1], e[2]).to_array();
        let got = quat_to_ned_frd(q);
        // THEN it is the hand-derived NED/FRD attitude, and back again Aerobat's
        assert!(
            same_attitude(got, want, 1e-6),
            "euler {e:?}: got {got:?}, want {want:?}"
        );
        assert!(
            same_attitude(quat_from_ned_frd(got), q, 1e-9),
            "round trip of {e:?}"
        );
    }
}

#[test]
fn vectors_map_axis_by_axis() {
    // east, north, up -> NED (0, 1, 0), (1, 0, 0), (0, 0, -1); FLU left -> FRD -right
    assert_eq!(enu_to_ned([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]);
    assert_eq!(enu_to_ned([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0]);
    assert_eq!(enu_to_ned([0.0, 0.0, 1.0]), [0.0, 0.0, -1.0]);
    assert_eq!(flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0]);
}

#[test]
fn a_body_vector_rotates_consistently_in_both_frames() {
    // GIVEN an attitude and a body vector: rotating it to the inertial frame in Aerobat's
    // frames, then mapping to NED, equals mapping to FRD and rotating with the wire q
    let q = Quat::from_euler(0.4, -0.7, 2.1);
    let vb = aerobat_math::Vec3::new(0.3, -1.2, 0.8);
    let vi = q.body_to_inertial(&vb);
    let ned = enu_to_ned([vi.x, vi.y, vi.z]);
    let w = quat_to_ned_frd(q.to_array());
    let f = flu_to_frd([vb.x, vb.y, vb.z]);
    let p = hamilton(hamilton(w, [0.0, f[0], f[1], f[2]]), [w[0], -w[1], -w[2], -w[3]]);
    for k in 0..3 {
        assert!((p[k + 1] - ned[k]).abs() < 1e-12, "axis {k}: {p:?} vs {ned:?}");
    }
}

proptest! {
    #[test]
    fn round_trips_are_the_identity(
        r in -PI..PI, p in -1.5f64..1.5, y in -PI..PI,
        v in prop::array::uniform3(-100.0f64..100.0),
    ) {
        let q = Quat::from_euler(r, p, y).to_array();
        prop_assert!(same_attitude(quat_from_ned_frd(quat_to_ned_frd(q)), q, 1e-12));
        let w = quat_to_ned_frd(q);
        prop_assert!(same_attitude(quat_to_ned_frd(quat_from_ned_frd(w)), w, 1e-12));
        prop_assert_eq!(ned_to_enu(enu_to_ned(v)), v);
        prop_assert_eq!(frd_to_flu(flu_to_frd(v)), v);
        let n: f64 = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        prop_assert!((n - 1.0).abs() < 1e-12 && w[0] >= 0.0);
    }
}
