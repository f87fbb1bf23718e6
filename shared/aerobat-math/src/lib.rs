//! # aerobat-math
//!
//! The bottom of Aerobat's dependency graph: 3-vectors (nalgebra), the quaternion
//! type with the convention of Cutler & How (2012) Eq. 1, and the sample of the four
//! flat outputs that joins the planner (Sec. IV) to the controller (Sec. III).
//!
//! ## Frames
//! * inertial frame `i`: z axis **up**, gravity `g^i = [0, 0, g]` enters Eq. 2 with a
//!   minus sign;
//! * body frame `b`: z axis along the rotor thrust, motors per Eq. 4 (see `aerobat-model`).
//!
//! ## The quaternion convention (read this once)
//! [`Quat`] stores `q = [q0, q_vec]` with the **Hamilton** product and the rotation of
//! Eq. 1, `[0, v^i] = q* (x) [0, v^b] (x) q`. So `q` maps inertial coordinates to body
//! coordinates (`v^b = q (x) v^i (x) q*`), and it is the *conjugate* of nalgebra's
//! `UnitQuaternion` that rotates body vectors into the inertial frame. Use
//! [`Quat::to_nalgebra`] / [`Quat::from_nalgebra`] at the boundary; the tests pin this.
//!
//! With Eq. 1 fixed, the kinematics consistent with it is `q_dot = -1/2 [0, Omega^b] (x) q`
//! ([`Quat::derivative`]); the paper prints `1/2 q (x) Omega`, which is the same law in the
//! reversed product order. Where the paper prints Eqs. 13, 20 and 21 in that reversed
//! order, the crates that implement them say so and use the form consistent with Eq. 1.

#![warn(missing_docs)]

mod flat;
pub mod frames;
mod quat;

pub use flat::FlatOutput;
pub use quat::Quat;

/// 3-vector of `f64` (SI units given where it is used).
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3x3 matrix of `f64`.
pub type Mat3 = nalgebra::Matrix3<f64>;

/// True when every component is finite (no NaN, no infinity).
#[inline]
pub fn finite3(v: &Vec3) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}
