//! `FlatOutput::along`: a path sampled inside its span, its end held as a hover past it.

use aerobat_math::{FlatOutput, Vec3};
use proptest::prelude::*;

/// An analytic path: x = t^3 (so velocity 3t^2, acceleration 6t, jerk 6), inverted,
/// yawing at 0.5 rad/s.
fn cubic(t: f64) -> FlatOutput {
    FlatOutput {
        t,
        pos: Vec3::new(t.powi(3), 0.0, 1.0),
        vel: Vec3::new(3.0 * t * t, 0.0, 0.0),
        acc: Vec3::new(6.0 * t, 0.0, 0.0),
        jerk: Vec3::new(6.0, 0.0, 0.0),
        snap: Vec3::zeros(),
        yaw: 0.5 * t,
        yaw_rate: 0.5,
        yaw_acc: 0.0,
        sigma: -1.0,
    }
}

proptest! {
    #[test]
    fn inside_the_span_it_is_the_path_and_past_it_the_end_at_rest(
        duration in 0.1f64..5.0, frac in 0.0f64..1.0, after in 1e-6f64..10.0
    ) {
        // GIVEN a path of `duration` s
        // WHEN sampled inside its span
        let t = frac * duration;
        let inside = FlatOutput::along(cubic, duration, t);
        // THEN it is the path's own sample
        prop_assert_eq!(inside, cubic(t));
        // WHEN sampled past its end
        let past = FlatOutput::along(cubic, duration, duration + after);
        // THEN it hovers where the path ended, with its heading and sigma, at that time
        let end = cubic(duration);
        prop_assert_eq!(past.t, duration + after);
        prop_assert_eq!(past.pos, end.pos);
        prop_assert_eq!((past.yaw, past.sigma), (end.yaw, -1.0));
        for d in [past.vel, past.acc, past.jerk, past.snap] {
            prop_assert_eq!(d, Vec3::zeros());
        }
        prop_assert_eq!((past.yaw_rate, past.yaw_acc), (0.0, 0.0));
    }
}
