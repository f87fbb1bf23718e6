//! Small-rotation maps in the Eq. 1 convention (`q` maps inertial to body).
//!
//! The attitude error `dtheta` is a rotation vector about the *body* axes:
//! `R_true = R_est Exp([dtheta]x)` for the body-to-inertial matrices (`Quat::rotation_matrix`),
//! which in Eq. 1 quaternions is `q_true = exp(dtheta) (x) q_est` (the same composition
//! `Quat::integrate` uses for a body rate).

use aerobat_math::{Mat3, Quat, Vec3};

/// Eq. 1 quaternion of the body rotation by the rotation vector `phi` (rad):
/// `[cos(|phi|/2), -sin(|phi|/2) phi/|phi|]`, i.e. `Quat::from_axis_angle(phi/|phi|, |phi|)`.
#[inline]
pub fn exp(phi: &Vec3) -> Quat {
    let angle = phi.norm();
    if angle < 1e-9 {
        // second-order accurate, normalised
        Quat::new(1.0, -0.5 * phi.x, -0.5 * phi.y, -0.5 * phi.z).normalized()
    } else {
        Quat::from_axis_angle(&(phi / angle), angle)
    }
}

/// Inverse of [`exp`]: the rotation vector (rad, |result| <= pi) of a unit Eq. 1
/// quaternion, taking the shorter way round (`e` and `-e` give the same result).
#[inline]
pub fn log(e: &Quat) -> Vec3 {
    let e = e.same_hemisphere_as(&Quat::IDENTITY);
    let v = e.vec();
    let s = v.norm();
    if s < 1e-12 {
        -2.0 * v / e.w
    } else {
        -v / s * (2.0 * s.atan2(e.w))
    }
}

/// Cross-product matrix: `skew(a) b = a x b`.
#[inline]
pub fn skew(a: &Vec3) -> Mat3 {
    Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_the_body_rotation_and_log_inverts_it() {
        // GIVEN rotation vectors of several sizes WHEN mapped with exp THEN the matrix is
        // nalgebra's Exp([phi]x) (body-to-inertial), log recovers phi, and composing with a
        // body rate integration agrees with Quat::integrate.
        for phi in [
            Vec3::new(0.3, -0.2, 0.9),
            Vec3::new(1e-10, 0.0, -2e-10),
            Vec3::new(0.0, 3.0, 0.0),
        ] {
            let q = exp(&phi);
            let na = nalgebra::Rotation3::new(phi);
            assert!((q.rotation_matrix() - na.matrix()).norm() < 1e-12, "{phi}");
            assert!((log(&q) - phi).norm() < 1e-12, "{phi}");
            assert!((log(&-q) - phi).norm() < 1e-12);
            let q0 = Quat::from_euler(0.1, 0.2, 0.3);
            let a = exp(&phi) * q0;
            let b = q0.integrate(&phi, 1.0);
            assert!(a.angle_to(&b) < 1e-12);
        }
        let a = Vec3::new(1.0, 2.0, 3.0);
        let b = Vec3::new(-0.5, 0.1, 2.0);
        assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-15);
    }
}
