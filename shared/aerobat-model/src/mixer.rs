//! Eq. 4: motor thrusts to total thrust and body moments, and back.

use aerobat_math::Vec3;

/// The plus-configuration mixer of Eq. 4.
///
/// ```text
/// [f_total]   [ 1  1  1  1] [f1]
/// [  M_x  ] = [ d  0 -d  0] [f2]
/// [  M_y  ]   [ 0  d  0 -d] [f3]
/// [  M_z  ]   [-c  c -c  c] [f4]
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mixer {
    /// Arm length `d`, centre of mass to motor, m.
    pub arm: f64,
    /// Yaw coefficient `c`, yaw moment per newton of thrust, m.
    pub yaw_coeff: f64,
}

impl Mixer {
    /// New mixer for arm `arm` (m) and yaw coefficient `yaw_coeff` (m); both must be > 0.
    pub const fn new(arm: f64, yaw_coeff: f64) -> Self {
        Self { arm, yaw_coeff }
    }

    /// Eq. 4: motor thrusts `f` (N) to `(f_total` in N, `M^b` in N m`)`.
    #[inline]
    pub fn forward(&self, f: &[f64; 4]) -> (f64, Vec3) {
        let (d, c) = (self.arm, self.yaw_coeff);
        (
            f[0] + f[1] + f[2] + f[3],
            Vec3::new(
                d * (f[0] - f[2]),
                d * (f[1] - f[3]),
                c * (-f[0] + f[1] - f[2] + f[3]),
            ),
        )
    }

    /// Inverse of Eq. 4: total thrust `f_total` (N) and body moments `m` (N m) to the
    /// four motor thrusts (N), in closed form.
    #[inline]
    pub fn inverse(&self, f_total: f64, m: &Vec3) -> [f64; 4] {
        let yaw = m.z / self.yaw_coeff;
        let odd = 0.5 * (f_total - yaw); // f1 + f3
        let even = 0.5 * (f_total + yaw); // f2 + f4
        let rx = m.x / self.arm; // f1 - f3
        let ry = m.y / self.arm; // f2 - f4
        [
            0.5 * (odd + rx),
            0.5 * (even + ry),
            0.5 * (odd - rx),
            0.5 * (even - ry),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Vector4};
    use proptest::prelude::*;

    #[test]
    fn moments_follow_from_motor_positions() {
        // GIVEN motor positions 1:+y 2:-x 3:-y 4:+x at arm d, and per-motor yaw torques
        // -c f (1, 3) and +c f (2, 4) from the spin directions
        // WHEN M = sum r_i x (0, 0, f_i) + yaw torques is computed directly
        // THEN it equals Eq. 4 (the derivation of vehicle.md).
        let (d, c) = (0.175, 0.01);
        let mix = Mixer::new(d, c);
        let pos = [
            Vec3::new(0.0, d, 0.0),
            Vec3::new(-d, 0.0, 0.0),
            Vec3::new(0.0, -d, 0.0),
            Vec3::new(d, 0.0, 0.0),
        ];
        let spin = [-1.0, 1.0, -1.0, 1.0];
        let f = [0.3, 1.7, -0.4, 2.2];
        let mut m = Vec3::zeros();
        for i in 0..4 {
            m += pos[i].cross(&Vec3::new(0.0, 0.0, f[i])) + Vec3::new(0.0, 0.0, spin[i] * c * f[i]);
        }
        let (ft, m4) = mix.forward(&f);
        assert!((ft - f.iter().sum::<f64>()).abs() < 1e-15);
        assert!((m4 - m).norm() < 1e-15);
    }

    proptest! {
        // GIVEN any thrust and moments WHEN inverted and mixed again THEN they round-trip,
        // and the closed-form inverse equals nalgebra's LU inverse of Eq. 4 (second method).
        #[test]
        fn inverse_is_exact(ft in -12.0f64..12.0, mx in -1.0f64..1.0, my in -1.0f64..1.0, mz in -0.1f64..0.1) {
            let mix = Mixer::new(0.175, 0.01);
            let m = Vec3::new(mx, my, mz);
            let f = mix.inverse(ft, &m);
            let (ft2, m2) = mix.forward(&f);
            prop_assert!((ft2 - ft).abs() < 1e-12 && (m2 - m).norm() < 1e-12);
            let (d, c) = (0.175, 0.01);
            let a = Matrix4::new(1.0, 1.0, 1.0, 1.0, d, 0.0, -d, 0.0, 0.0, d, 0.0, -d, -c, c, -c, c);
            let lu = a.lu().solve(&Vector4::new(ft, mx, my, mz)).unwrap();
            for i in 0..4 { prop_assert!((lu[i] - f[i]).abs() < 1e-9); }
        }
    }
}
