//! Differential flatness: the attitude map of Eqs. 9-13 and the inversion of Eqs. 2-4
//! along a reference.
//!
//! ## The attitude map (Eqs. 9-13, with sigma)
//! Given the commanded inertial force `F^i` (Eq. 7), the upright/inverted command
//! `sigma = +-1` and the yaw `psi`:
//! 1. `F_bar^i = F^i / ||F^i||` (Eq. 10);
//! 2. `q_tilde` by Eq. 12 with `F_bar^b = [0, 0, 1]`: the minimum-angle rotation that
//!    puts the body z axis along `F_bar^i`;
//! 3. yaw (Eq. 13) about that body z axis, and for `sigma = -1` a half turn about the
//!    resulting body x axis (roll by pi). In the body-to-inertial rotations of the Eq. 1
//!    convention this is `R_d = R_tilde Rz(psi) Rx(pi)^[sigma = -1]`, i.e.
//!    `q_d = q_x(pi)^[sigma=-1] (x) q_psi (x) q_tilde` with `q_psi = Quat::from_yaw(psi)`;
//!    the paper prints Eq. 13 as `q_tilde (x) [cos psi/2, 0, 0, sin psi/2]`, the same
//!    composition in the reversed product order (see `aerobat-math`).
//!
//! The result satisfies Eq. 9 with Eq. 11's sign set by sigma:
//! `F_bar^i = q_d* (x) [0, 0, 0, sigma] (x) q_d`, and the total thrust is
//! `f_total = sigma ||F||`. The literal Eq. 12 with `F_bar^b = [0, 0, sigma]` is singular
//! exactly at inverted hover (`F_bar^i . F_bar^b = -1`); composing the half turn instead
//! moves the only singular direction to `F_bar^i = -z` (a command to accelerate straight
//! down faster than gravity), which [`attitude_from_force`] reports as `None`.
//!
//! Switching sigma where `F` passes through zero (a free-fall node, Sec. IV.B) keeps the
//! body z axis continuous: `F` reverses direction there and `b3 = sigma F_bar` does not.
//! The attitude is continuous too when `F` is perpendicular to the body x axis at that
//! instant (a roll flip), which is how the reference missions are laid out.
//!
//! ## Body rates (Eqs. 16-19) and the inversion of Eqs. 2-3
//! With `n = F_bar^i` and `n_dot` from Eq. 19, the rotation of the thrust axis is
//! `omega_perp^i = n x n_dot` (Eq. 17). The body rates are the exact rates of the frame
//! above: `Omega^b = R_d^T (n x n_dot + n (psi_dot + tau))`, where `tau` is the twist of the
//! minimum-angle rotation, `tau = -((e_z x n) . n_dot) / (1 + n_z)`. For motion of `n` in a
//! vertical plane `tau = 0` and upright `Omega_z = psi_dot`, Eq. 18. The angular
//! acceleration follows by one more derivative (snap), the moments from Eq. 3 solved for
//! `M^b`, and the motor thrusts from the inverse of Eq. 4.

use crate::VehicleParams;
use aerobat_math::{FlatOutput, Quat, Vec3};

/// Smallest `1 + n_z` for which Eq. 12 is evaluated (see the module docs).
pub const SINGULAR_EPS: f64 = 1e-9;

/// Half turn about the body x axis (roll by pi), Eq. 1 convention.
const ROLL_PI: Quat = Quat {
    w: 0.0,
    x: -1.0,
    y: 0.0,
    z: 0.0,
};

/// Eqs. 9-13 with sigma: desired attitude for the inertial force direction `f_i`
/// (any non-zero length, N or m/s^2), `sigma` (+1 upright, -1 inverted) and yaw `yaw`
/// (rad). `None` when `f_i` is zero, not finite, or points straight down.
#[inline]
pub fn attitude_from_force(f_i: &Vec3, sigma: f64, yaw: f64) -> Option<Quat> {
    let norm = f_i.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return None;
    }
    let n = f_i / norm;
    let q_tilde = Quat::min_rotation(&n, &Vec3::z(), SINGULAR_EPS)?;
    // renormalised: near the singular direction Eq. 12 loses digits in 1 + n_z
    let q = (Quat::from_yaw(yaw) * q_tilde).normalized();
    Some(if sigma < 0.0 { ROLL_PI * q } else { q })
}

/// Eqs. 17-19: body rates `Omega_d^b` (rad/s) of the attitude `q_d` that
/// [`attitude_from_force`] gives for force `f_i` (N, non-zero) with rate of change
/// `f_dot` (N/s) and yaw rate `yaw_rate` (rad/s); exact, including the twist term of the
/// module docs. The controller (with a numerically differentiated `f_dot`) and
/// [`invert`] both use it.
#[inline]
pub fn body_rates(q_d: &Quat, f_i: &Vec3, f_dot: &Vec3, yaw_rate: f64) -> Vec3 {
    let norm = f_i.norm();
    let n = f_i / norm;
    // Eq. 19
    let nd = (f_dot - n * n.dot(f_dot)) / norm;
    let tau = -Vec3::z().cross(&n).dot(&nd) / (1.0 + n.z);
    // Eq. 17 (thrust-axis rotation) plus the spin about n (Eq. 18), into the body frame
    q_d.inertial_to_body(&(n.cross(&nd) + n * (yaw_rate + tau)))
}

/// Everything needed to fly one reference sample exactly (no feedback): the result of
/// inverting the dynamics along the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatState {
    /// Desired attitude `q_d` (Eqs. 9-13).
    pub q: Quat,
    /// Desired body rates `Omega_d^b`, rad/s.
    pub omega: Vec3,
    /// Desired body angular acceleration, rad/s^2.
    pub omega_dot: Vec3,
    /// Signed total thrust `f_total = sigma ||F||`, N.
    pub f_total: f64,
    /// Body moments `M^b` (Eq. 3 solved for `M`), N m.
    pub moments: Vec3,
    /// Motor thrusts `f_1..f_4` (inverse of Eq. 4), N.
    pub motors: [f64; 4],
}

/// Why a sample cannot be inverted.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum FlatnessError {
    /// `||F||` below the threshold: free fall, the attitude is not defined there.
    #[error("free fall (||F|| = {0:.3e} N): the attitude is not defined")]
    FreeFall(f64),
    /// The force points straight down with the chosen sigma (module docs).
    #[error("the force points straight down: attitude singular")]
    Singular,
    /// A field of the sample is NaN or infinite, or sigma is not +-1.
    #[error("the reference sample is not finite or sigma is not +-1")]
    InvalidSample,
}

/// A vector along the inertial force `F^i = m (a + g^i)` and its first two time
/// derivatives: any positive multiple `D = F / h` with `h > 0` smooth. The attitude and its
/// rates depend only on the direction `F / ||F||`, which `D` gives without the cancellation
/// of `F` near zero thrust (see [`invert_along`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceDirection {
    /// `D`, any unit (N, m/s^2).
    pub d: Vec3,
    /// `dD/dt`, same unit per s.
    pub d_dot: Vec3,
    /// `d^2D/dt^2`, same unit per s^2.
    pub d_ddot: Vec3,
}

/// Inverts Eqs. 2-4 along one reference sample. `min_force` (N) is the free-fall
/// threshold below which the attitude is undefined.
pub fn invert(s: &FlatOutput, p: &VehicleParams, min_force: f64) -> Result<FlatState, FlatnessError> {
    if !s.is_valid() {
        return Err(FlatnessError::InvalidSample);
    }
    let m = p.mass;
    let f = m * (s.acc + p.gravity_vector());
    let norm = f.norm();
    if norm < min_force {
        return Err(FlatnessError::FreeFall(norm));
    }
    let dir = ForceDirection {
        d: f,
        d_dot: m * s.jerk,
        d_ddot: m * s.snap,
    };
    invert_along(s, &dir, p)
}

/// Eqs. 2-4 with the force direction taken from `dir` instead of `m (a + g)`; the total
/// thrust is still `sigma m ||a + g||`.
///
/// Near a zero of the thrust the direction `F / ||F||` is a removable singularity: where
/// `F(t0) = 0` with first non-vanishing derivative `F^(k)(t0)`, `F(t) = (t - t0)^k G(t)` with
/// `G(t0) = F^(k)(t0) / k!` and `G` smooth, so `n = sign((t - t0)^k) G / ||G||` and its
/// derivatives (hence body rates and angular accelerations) have finite limits, which
/// this function returns when given `D = +-G` and its derivatives (the planner builds `G`
/// by dividing the polynomial `a + g` by its root factors). At `t0` itself the thrust is
/// zero and the moments come from those limits. [`FlatnessError::FreeFall`] only when
/// `D` itself is zero; [`FlatnessError::Singular`] when it points straight down.
pub fn invert_along(
    s: &FlatOutput,
    dir: &ForceDirection,
    p: &VehicleParams,
) -> Result<FlatState, FlatnessError> {
    if !(s.is_valid() && finite(&dir.d) && finite(&dir.d_dot) && finite(&dir.d_ddot)) {
        return Err(FlatnessError::InvalidSample);
    }
    let (fd, fdd) = (dir.d_dot, dir.d_ddot);
    let norm = dir.d.norm();
    if !(norm > 0.0) {
        return Err(FlatnessError::FreeFall(0.0));
    }
    let n = dir.d / norm;
    // Eq. 19 and its derivative.
    let sd = n.dot(&fd);
    let nd = (fd - n * sd) / norm;
    let sdd = nd.dot(&fd) + n.dot(&fdd);
    let ndd = (fdd - n * sdd - 2.0 * sd * nd) / norm;
    let q = attitude_from_force(&dir.d, s.sigma, s.yaw).ok_or(FlatnessError::Singular)?;
    let rt = q.rotation_matrix().transpose();
    // Twist of the minimum-angle rotation about n, and its rate.
    let ez_x_n = Vec3::z().cross(&n);
    let den = 1.0 + n.z;
    let num = ez_x_n.dot(&nd);
    let tau = -num / den;
    let num_dot = ez_x_n.dot(&ndd);
    let tau_dot = -(num_dot * den - num * nd.z) / (den * den);
    let spin = s.yaw_rate + tau;
    let w_i = n.cross(&nd) + n * spin;
    let wd_i = n.cross(&ndd) + nd * spin + n * (s.yaw_acc + tau_dot);
    let omega = rt * w_i;
    let omega_dot = rt * wd_i;
    let j = p.inertia_matrix();
    let moments = j * omega_dot + omega.cross(&(j * omega));
    // the same expression as in `invert` (bit for bit: the controller flies it)
    let f_total = s.sigma * (p.mass * (s.acc + p.gravity_vector())).norm();
    let motors = p.mixer().inverse(f_total, &moments);
    Ok(FlatState {
        q,
        omega,
        omega_dot,
        f_total,
        moments,
        motors,
    })
}

fn finite(v: &Vec3) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ActuatorKind, ActuatorParams};
    use std::f64::consts::PI;

    fn vp() -> VehicleParams {
        VehicleParams {
            name: "t".into(),
            mass: 0.58,
            inertia: [0.006, 0.007, 0.011],
            arm: 0.175,
            yaw_coefficient: 0.01,
            gravity: 9.81,
            actuator: ActuatorParams {
                f_min: -3.0,
                f_max: 3.0,
                kind: ActuatorKind::VariablePitch {
                    rate_limit: 85.0,
                    lag: 0.015,
                },
            },
        }
    }

    #[test]
    fn hover_upright_and_inverted() {
        // GIVEN a hover force WHEN sigma is +1 or -1 THEN the body z axis is +z or -z,
        // the heading is kept and Eq. 9 holds with F_bar^b = [0, 0, sigma].
        let f = Vec3::new(0.0, 0.0, 5.0);
        for (sigma, yaw) in [(1.0, 0.0), (-1.0, 0.0), (1.0, 0.8), (-1.0, -2.0)] {
            let q = attitude_from_force(&f, sigma, yaw).unwrap();
            assert!((q.body_z() - Vec3::new(0.0, 0.0, sigma)).norm() < 1e-12);
            let x = q.body_to_inertial(&Vec3::x());
            assert!((x - Vec3::new(yaw.cos(), yaw.sin(), 0.0)).norm() < 1e-12);
            assert!((q.body_to_inertial(&Vec3::new(0.0, 0.0, sigma)) - f.normalize()).norm() < 1e-12);
        }
        assert!(attitude_from_force(&Vec3::new(0.0, 0.0, -1.0), 1.0, 0.0).is_none());
        assert!(attitude_from_force(&Vec3::zeros(), 1.0, 0.0).is_none());
    }

    /// A smooth reference (trig functions, so exact derivatives are known).
    fn sample(t: f64, sigma: f64) -> FlatOutput {
        let (a, w) = (1.5, 2.3);
        FlatOutput {
            t,
            pos: Vec3::new(a * (w * t).sin(), 0.7 * (1.1 * t).cos(), 0.3 * (0.9 * t).sin()),
            vel: Vec3::new(
                a * w * (w * t).cos(),
                -0.77 * (1.1 * t).sin(),
                0.27 * (0.9 * t).cos(),
            ),
            acc: Vec3::new(
                -a * w * w * (w * t).sin(),
                -0.847 * (1.1 * t).cos(),
                -0.243 * (0.9 * t).sin(),
            ),
            jerk: Vec3::new(
                -a * w.powi(3) * (w * t).cos(),
                0.9317 * (1.1 * t).sin(),
                -0.2187 * (0.9 * t).cos(),
            ),
            snap: Vec3::new(
                a * w.powi(4) * (w * t).sin(),
                1.02487 * (1.1 * t).cos(),
                0.19683 * (0.9 * t).sin(),
            ),
            yaw: 0.4 * (1.3 * t).sin(),
            yaw_rate: 0.52 * (1.3 * t).cos(),
            yaw_acc: -0.676 * (1.3 * t).sin(),
            sigma,
        }
    }

    #[test]
    fn body_rates_and_acceleration_are_the_derivatives_of_the_attitude() {
        // GIVEN a 3-D reference with yaw WHEN inverted at t and t +- h THEN
        // Omega is the body rate that carries q(t) to q(t + h) (kinematics as oracle),
        // Omega_dot is the central difference of Omega, and Eq. 2 holds with f_total.
        let p = vp();
        for sigma in [1.0, -1.0] {
            for k in 0..20 {
                let t = 0.13 * k as f64;
                let h = 1e-5;
                let s0 = invert(&sample(t, sigma), &p, 1e-6).unwrap();
                let sp = invert(&sample(t + h, sigma), &p, 1e-6).unwrap();
                let sm = invert(&sample(t - h, sigma), &p, 1e-6).unwrap();
                // rate from finite differences of the attitude
                let qp = sp.q.same_hemisphere_as(&s0.q);
                let qm = sm.q.same_hemisphere_as(&s0.q);
                let qdot = Quat::new(
                    (qp.w - qm.w) / (2.0 * h),
                    (qp.x - qm.x) / (2.0 * h),
                    (qp.y - qm.y) / (2.0 * h),
                    (qp.z - qm.z) / (2.0 * h),
                );
                let model = s0.q.derivative(&s0.omega);
                let err = (qdot.w - model.w).abs()
                    + (qdot.x - model.x).abs()
                    + (qdot.y - model.y).abs()
                    + (qdot.z - model.z).abs();
                assert!(err < 1e-5, "t={t} sigma={sigma} err={err}");
                let wd = (sp.omega - sm.omega) / (2.0 * h);
                assert!(
                    (wd - s0.omega_dot).norm() < 1e-4 * (1.0 + wd.norm()),
                    "t={t}: {wd} vs {}",
                    s0.omega_dot
                );
                // Eq. 2 reproduced by the commanded thrust
                let acc =
                    s0.q.body_to_inertial(&Vec3::new(0.0, 0.0, s0.f_total)) / p.mass - p.gravity_vector();
                assert!((acc - sample(t, sigma).acc).norm() < 1e-9);
                // the motors reproduce thrust and moments (Eq. 4)
                let (ft, m) = p.mixer().forward(&s0.motors);
                assert!((ft - s0.f_total).abs() < 1e-9 && (m - s0.moments).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn upright_planar_motion_gives_eq18() {
        // GIVEN motion in the x-z plane with a yaw ramp WHEN inverted THEN Omega_z = psi_dot.
        let p = vp();
        let mut s = sample(0.3, 1.0);
        s.pos.y = 0.0;
        s.vel.y = 0.0;
        s.acc.y = 0.0;
        s.jerk.y = 0.0;
        s.snap.y = 0.0;
        s.yaw = 0.0;
        s.yaw_rate = 0.7;
        let r = invert(&s, &p, 1e-6).unwrap();
        assert!((r.omega.z - 0.7).abs() < 1e-12);
        // and the inverted attitude is a half roll of the upright one
        let mut si = s;
        si.sigma = -1.0;
        let ri = invert(&si, &p, 1e-6).unwrap();
        assert!((ri.q.body_z() + r.q.body_z()).norm() < 1e-12);
        assert!((ri.f_total + r.f_total).abs() < 1e-12);
        let _ = PI;
    }

    #[test]
    fn free_fall_and_bad_input_are_reported() {
        let p = vp();
        let mut s = sample(0.0, 1.0);
        s.acc = Vec3::new(0.0, 0.0, -9.81);
        assert!(matches!(invert(&s, &p, 1e-3), Err(FlatnessError::FreeFall(_))));
        s.acc.x = f64::NAN;
        assert_eq!(invert(&s, &p, 1e-3), Err(FlatnessError::InvalidSample));
        let mut s = sample(0.0, 0.5);
        s.sigma = 0.5;
        assert_eq!(invert(&s, &p, 1e-3), Err(FlatnessError::InvalidSample));
    }
}
