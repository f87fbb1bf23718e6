//! Property: no finite input to the chained loops (position loop, then attitude loop)
//! ever produces a NaN or an out-of-bound motor command: each step either refuses with
//! an error or commands four finite thrusts within [f_min, f_max].

mod common;

use aerobat_control::{InnerLoop, OuterLoop, StateEstimate};
use aerobat_math::{FlatOutput, Quat, Vec3};
use proptest::prelude::*;

/// Any finite number: mostly moderate, sometimes of any magnitude (up to f64::MAX).
fn num() -> impl Strategy<Value = f64> {
    prop_oneof![4 => -50.0f64..50.0, 1 => prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO]
}

fn vec3() -> impl Strategy<Value = Vec3> {
    prop::array::uniform3(num()).prop_map(Vec3::from)
}

fn quat() -> impl Strategy<Value = Quat> {
    prop::array::uniform4(num()).prop_map(Quat::from_array)
}

fn sample() -> impl Strategy<Value = FlatOutput> {
    (vec3(), vec3(), vec3(), vec3(), num(), num(), any::<bool>()).prop_map(
        |(pos, vel, acc, jerk, yaw, yaw_rate, inv)| FlatOutput {
            t: 0.0,
            pos,
            vel,
            acc,
            jerk,
            snap: Vec3::zeros(),
            yaw,
            yaw_rate,
            yaw_acc: 0.0,
            sigma: if inv { -1.0 } else { 1.0 },
        },
    )
}

fn estimate() -> impl Strategy<Value = StateEstimate> {
    (vec3(), vec3(), quat(), vec3()).prop_map(|(pos, vel, q, omega)| StateEstimate { pos, vel, q, omega })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]
    #[test]
    fn chained_loops_never_give_nan_or_out_of_bound_thrust(
        steps in prop::collection::vec((estimate(), sample(), 1e-4f64..0.1), 1..6),
        fixed in any::<bool>(),
    ) {
        // GIVEN either vehicle and a sequence of arbitrary finite estimates, reference
        // samples and step lengths
        let (v, g) = common::shipped(fixed);
        let pg = g.position;
        let mut outer = OuterLoop::new(&v, &pg).unwrap();
        let mut inner = InnerLoop::new(&v, &g.attitude).unwrap();
        for (est, r, dt) in steps {
            // WHEN the loops run
            if let Ok(cmd) = outer.update(&est, &r, dt) {
                // THEN an accepted attitude command is finite and unit
                prop_assert!(cmd.q_d.is_finite() && (cmd.q_d.norm() - 1.0).abs() < 1e-9);
                prop_assert!(cmd.f_total.is_finite() && cmd.omega_d.iter().all(|x| x.is_finite()));
                prop_assert!(outer.state().integral.iter().zip(pg.integral_limit).all(|(e, l)| e.abs() <= l));
                if let Ok(m) = inner.update(&cmd, &est.q, &est.omega) {
                    // and an accepted motor command is finite and within Eq. 5
                    for f in m.thrust {
                        prop_assert!(f.is_finite() && f >= v.actuator.f_min && f <= v.actuator.f_max, "{:?}", m);
                    }
                }
            }
        }
    }
}
