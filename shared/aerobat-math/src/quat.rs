//! Quaternion with the convention of Eq. 1 (see the crate docs).

use crate::{Mat3, Vec3};
use nalgebra::{Quaternion, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::ops::{Mul, Neg};

/// Attitude quaternion `q = [q0, q1, q2, q3]` (scalar first) with Hamilton products and
/// the rotation of Eq. 1: `[0, v^i] = q* (x) [0, v^b] (x) q`.
///
/// `q` maps inertial coordinates to body coordinates. It equals the conjugate of the
/// nalgebra `UnitQuaternion` that rotates body vectors into the inertial frame; convert
/// only with [`Quat::to_nalgebra`] and [`Quat::from_nalgebra`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quat {
    /// Scalar part `q0`.
    pub w: f64,
    /// Vector part, x component.
    pub x: f64,
    /// Vector part, y component.
    pub y: f64,
    /// Vector part, z component.
    pub z: f64,
}

impl Default for Quat {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Mul for Quat {
    type Output = Quat;
    /// Hamilton product `self (x) rhs`.
    #[inline]
    fn mul(self, r: Quat) -> Quat {
        let a = self;
        Quat {
            w: a.w * r.w - a.x * r.x - a.y * r.y - a.z * r.z,
            x: a.w * r.x + a.x * r.w + a.y * r.z - a.z * r.y,
            y: a.w * r.y - a.x * r.z + a.y * r.w + a.z * r.x,
            z: a.w * r.z + a.x * r.y - a.y * r.x + a.z * r.w,
        }
    }
}

impl Neg for Quat {
    type Output = Quat;
    #[inline]
    fn neg(self) -> Quat {
        Quat::new(-self.w, -self.x, -self.y, -self.z)
    }
}

impl Quat {
    /// The identity attitude (body axes along the inertial axes).
    pub const IDENTITY: Quat = Quat {
        w: 1.0,
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };

    /// From components, scalar first (no normalisation).
    #[inline]
    pub const fn new(w: f64, x: f64, y: f64, z: f64) -> Self {
        Self { w, x, y, z }
    }

    /// From `[q0, q1, q2, q3]` (scalar first).
    #[inline]
    pub const fn from_array(a: [f64; 4]) -> Self {
        Self::new(a[0], a[1], a[2], a[3])
    }

    /// As `[q0, q1, q2, q3]` (scalar first).
    #[inline]
    pub const fn to_array(self) -> [f64; 4] {
        [self.w, self.x, self.y, self.z]
    }

    /// The pure quaternion `[0, v]`.
    #[inline]
    pub fn pure(v: &Vec3) -> Self {
        Self::new(0.0, v.x, v.y, v.z)
    }

    /// The vector part `q_vec`.
    #[inline]
    pub fn vec(&self) -> Vec3 {
        Vec3::new(self.x, self.y, self.z)
    }

    /// Conjugate `q*`.
    #[inline]
    pub fn conj(self) -> Self {
        Self::new(self.w, -self.x, -self.y, -self.z)
    }

    /// Four-vector dot product `q . p` (used for sign continuity, Sec. III).
    #[inline]
    pub fn dot(&self, p: &Quat) -> f64 {
        self.w * p.w + self.x * p.x + self.y * p.y + self.z * p.z
    }

    /// Euclidean norm.
    #[inline]
    pub fn norm(&self) -> f64 {
        self.dot(self).sqrt()
    }

    /// Unit quaternion in the same direction; identity if the norm is zero or not finite.
    #[inline]
    pub fn normalized(self) -> Self {
        let n = self.norm();
        if n > 0.0 && n.is_finite() {
            Self::new(self.w / n, self.x / n, self.y / n, self.z / n)
        } else {
            Self::IDENTITY
        }
    }

    /// True when all four components are finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.w.is_finite() && self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// `self` or `-self`, whichever has a non-negative dot product with `prev`
    /// (the double-cover rule of Sec. III: `q_d(t_k)^T q_d(t_{k-1}) >= 0`).
    #[inline]
    pub fn same_hemisphere_as(self, prev: &Quat) -> Self {
        if self.dot(prev) < 0.0 {
            -self
        } else {
            self
        }
    }

    /// Eq. 1: body-frame vector to inertial frame, `q* (x) v^b (x) q`.
    #[inline]
    pub fn body_to_inertial(&self, vb: &Vec3) -> Vec3 {
        (self.conj() * Self::pure(vb) * *self).vec()
    }

    /// Inverse of Eq. 1: inertial-frame vector to body frame, `q (x) v^i (x) q*`.
    #[inline]
    pub fn inertial_to_body(&self, vi: &Vec3) -> Vec3 {
        (*self * Self::pure(vi) * self.conj()).vec()
    }

    /// Rotation matrix `R` with `v^i = R v^b` (its columns are the body axes in inertial
    /// coordinates). Assumes a unit quaternion.
    pub fn rotation_matrix(&self) -> Mat3 {
        // R is the Hamilton rotation matrix of q* (see the crate docs).
        let (w, x, y, z) = (self.w, -self.x, -self.y, -self.z);
        Mat3::new(
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        )
    }

    /// The body z axis (thrust direction) in inertial coordinates, `q* (x) e_z (x) q`.
    #[inline]
    pub fn body_z(&self) -> Vec3 {
        let (w, x, y, z) = (self.w, -self.x, -self.y, -self.z);
        Vec3::new(
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        )
    }

    /// nalgebra's body-to-inertial rotation of the same attitude (`q*`).
    pub fn to_nalgebra(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(Quaternion::new(self.w, -self.x, -self.y, -self.z))
    }

    /// From nalgebra's body-to-inertial rotation.
    pub fn from_nalgebra(r: &UnitQuaternion<f64>) -> Self {
        let q = r.quaternion();
        Self::new(q.w, -q.i, -q.j, -q.k)
    }

    /// Attitude from Z-Y-X Euler angles (rad): body-to-inertial `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn from_euler(roll: f64, pitch: f64, yaw: f64) -> Self {
        let (sr, cr) = (0.5 * roll).sin_cos();
        let (sp, cp) = (0.5 * pitch).sin_cos();
        let (sy, cy) = (0.5 * yaw).sin_cos();
        // Hamilton quaternion of R, then conjugated for Eq. 1.
        Quat::new(
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
        .conj()
    }

    /// Z-Y-X Euler angles `(roll, pitch, yaw)` in rad of this attitude (inverse of
    /// [`Quat::from_euler`]; pitch in [-pi/2, pi/2]).
    pub fn to_euler(&self) -> (f64, f64, f64) {
        let (w, x, y, z) = (self.w, -self.x, -self.y, -self.z);
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        (roll, pitch, yaw)
    }

    /// Heading-only attitude: body frame yawed by `yaw` (rad) about the inertial z axis.
    #[inline]
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (0.5 * yaw).sin_cos();
        Self::new(c, 0.0, 0.0, -s)
    }

    /// Attitude for a body-to-inertial rotation of `angle` (rad) about the unit `axis`.
    pub fn from_axis_angle(axis: &Vec3, angle: f64) -> Self {
        let (s, c) = (0.5 * angle).sin_cos();
        Self::new(c, -s * axis.x, -s * axis.y, -s * axis.z)
    }

    /// Eq. 12: the minimum-angle quaternion between the unit vectors `fi` and `fb`,
    /// `[1 + fi.fb, fi x fb] / sqrt(2 (1 + fi.fb))`, so that `fi = q* (x) fb (x) q`
    /// (Eq. 9). `None` when the vectors are (nearly) opposite: `1 + fi.fb < eps`.
    #[inline]
    pub fn min_rotation(fi: &Vec3, fb: &Vec3, eps: f64) -> Option<Self> {
        let d = 1.0 + fi.dot(fb);
        if !(d >= eps) {
            return None;
        }
        let c = fi.cross(fb);
        let s = 1.0 / (2.0 * d).sqrt();
        Some(Self::new(d * s, c.x * s, c.y * s, c.z * s))
    }

    /// Time derivative for body rates `omega_b` (rad/s): `q_dot = -1/2 [0, Omega^b] (x) q`,
    /// the kinematics consistent with Eq. 1 (crate docs).
    #[inline]
    pub fn derivative(&self, omega_b: &Vec3) -> Self {
        let p = Self::pure(omega_b) * *self;
        Self::new(-0.5 * p.w, -0.5 * p.x, -0.5 * p.y, -0.5 * p.z)
    }

    /// Exact propagation over `dt` (s) at constant body rate `omega_b` (rad/s),
    /// `q(t + dt) = exp(-1/2 [0, Omega] dt) (x) q(t)`; the result is normalised.
    pub fn integrate(&self, omega_b: &Vec3, dt: f64) -> Self {
        let n = omega_b.norm();
        let half = 0.5 * n * dt;
        let dq = if n > 1e-12 {
            let s = -half.sin() / n;
            Self::new(half.cos(), s * omega_b.x, s * omega_b.y, s * omega_b.z)
        } else {
            Self::new(
                1.0,
                -0.5 * dt * omega_b.x,
                -0.5 * dt * omega_b.y,
                -0.5 * dt * omega_b.z,
            )
        };
        (dq * *self).normalized()
    }

    /// Rotation angle (rad, in [0, pi]) between this attitude and `other`.
    pub fn angle_to(&self, other: &Quat) -> f64 {
        let d = self.dot(other).abs().min(1.0);
        2.0 * d.acos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn unit(a: [f64; 4]) -> Quat {
        Quat::from_array(a).normalized()
    }

    proptest! {
        // GIVEN any attitude WHEN a body vector is rotated by Eq. 1
        // THEN it equals nalgebra's rotation of the conjugate quaternion (the oracle).
        #[test]
        fn eq1_matches_nalgebra(a in prop::array::uniform4(-1.0f64..1.0), v in prop::array::uniform3(-5.0f64..5.0)) {
            prop_assume!(Quat::from_array(a).norm() > 0.1);
            let q = unit(a);
            let vb = Vector3::from(v);
            let na = q.to_nalgebra();
            let vi = q.body_to_inertial(&vb);
            prop_assert!((vi - na * vb).norm() < 1e-12);
            prop_assert!((q.rotation_matrix() * vb - vi).norm() < 1e-12);
            prop_assert!((q.inertial_to_body(&vi) - vb).norm() < 1e-12);
            prop_assert!((q.body_z() - vi_z(&q)).norm() < 1e-12);
            let back = Quat::from_nalgebra(&na);
            prop_assert!((back.dot(&q) - 1.0).abs() < 1e-12);
        }

        // GIVEN Euler angles WHEN converted both ways THEN they agree with nalgebra's
        // from_euler_angles (which builds R = Rz Ry Rx).
        #[test]
        fn euler_matches_nalgebra(r in -3.1f64..3.1, p in -1.5f64..1.5, y in -3.1f64..3.1) {
            let q = Quat::from_euler(r, p, y);
            let na = UnitQuaternion::from_euler_angles(r, p, y);
            prop_assert!((q.to_nalgebra().angle_to(&na)) < 1e-10);
            let (r2, p2, y2) = q.to_euler();
            prop_assert!((r2 - r).abs() < 1e-9 && (p2 - p).abs() < 1e-9 && (y2 - y).abs() < 1e-9);
        }

        // GIVEN two unit vectors WHEN Eq. 12 is applied THEN Eq. 9 holds: fi = q* fb q.
        #[test]
        fn eq12_satisfies_eq9(a in prop::array::uniform3(-1.0f64..1.0), b in prop::array::uniform3(-1.0f64..1.0)) {
            let fi = Vector3::from(a);
            let fb = Vector3::from(b);
            prop_assume!(fi.norm() > 0.1 && fb.norm() > 0.1);
            let (fi, fb) = (fi.normalize(), fb.normalize());
            prop_assume!(1.0 + fi.dot(&fb) > 1e-3);
            let q = Quat::min_rotation(&fi, &fb, 1e-9).unwrap();
            prop_assert!((q.norm() - 1.0).abs() < 1e-12);
            prop_assert!((q.body_to_inertial(&fb) - fi).norm() < 1e-9);
            // minimum angle: the rotation angle equals the angle between the vectors
            prop_assert!((q.angle_to(&Quat::IDENTITY) - fi.dot(&fb).clamp(-1.0, 1.0).acos()).abs() < 1e-6);
        }

        // GIVEN a body rate WHEN the attitude is integrated exactly THEN it matches
        // nalgebra's body-frame composition R(t+dt) = R(t) exp([Omega] dt).
        #[test]
        fn kinematics_match_body_rates(a in prop::array::uniform4(-1.0f64..1.0), w in prop::array::uniform3(-20.0f64..20.0), dt in 1e-4f64..0.05) {
            prop_assume!(Quat::from_array(a).norm() > 0.1);
            let q = unit(a);
            let om = Vector3::from(w);
            let q1 = q.integrate(&om, dt);
            let r1 = q.to_nalgebra() * UnitQuaternion::from_scaled_axis(om * dt);
            prop_assert!(q1.to_nalgebra().angle_to(&r1) < 1e-9);
            // and the derivative is the first-order term of the same motion
            let h = 1e-6;
            let qh = q.integrate(&om, h);
            let d = q.derivative(&om);
            let fd = Quat::new((qh.w - q.w) / h, (qh.x - q.x) / h, (qh.y - q.y) / h, (qh.z - q.z) / h);
            prop_assert!((fd.w - d.w).abs() + (fd.x - d.x).abs() + (fd.y - d.y).abs() + (fd.z - d.z).abs() < 1e-3 * (1.0 + om.norm()));
        }
    }

    fn vi_z(q: &Quat) -> Vec3 {
        q.body_to_inertial(&Vec3::z())
    }

    #[test]
    fn yaw_and_axis_angle_agree_with_nalgebra() {
        // GIVEN a heading of 90 deg WHEN the body x axis is rotated THEN it points to +y.
        let q = Quat::from_yaw(std::f64::consts::FRAC_PI_2);
        assert!((q.body_to_inertial(&Vec3::x()) - Vec3::y()).norm() < 1e-12);
        let ax = Vec3::new(1.0, 2.0, -0.5).normalize();
        let qa = Quat::from_axis_angle(&ax, 0.7);
        let na = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(ax), 0.7);
        assert!(qa.to_nalgebra().angle_to(&na) < 1e-12);
    }

    #[test]
    fn opposite_vectors_have_no_min_rotation() {
        // GIVEN opposite unit vectors WHEN Eq. 12 is evaluated THEN it reports None, no NaN.
        assert!(Quat::min_rotation(&Vec3::z(), &-Vec3::z(), 1e-9).is_none());
        assert!(Quat::min_rotation(&Vec3::z(), &Vec3::new(f64::NAN, 0.0, 0.0), 1e-9).is_none());
    }
}
