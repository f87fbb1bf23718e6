//! # aerobat-control
//!
//! The closed-loop controller of Cutler & How (2012), Sec. III, as a pure library: no
//! IPC, no clock (every step takes its `dt`), no heap allocation in the update steps
//! (`tests/alloc.rs` counts them), deterministic (same inputs, same outputs).
//!
//! ## Structure
//! * [`OuterLoop`], the position loop (100 Hz, off board in the paper). From the state
//!   estimate and one [`FlatOutput`] sample of the reference it computes
//!   1. the feedback acceleration of **Eq. 6**, `r_ddot_fb = -k_p e_p - k_i e_i - k_d e_d + g^i`
//!      (`g^i = [0, 0, g]`, z up), with anti-windup on `e_i` (see [`OuterLoop`]);
//!   2. the commanded inertial force of **Eq. 7**, `F = m (r_ddot_d + r_ddot_fb)`;
//!   3. the desired attitude of **Eqs. 9-13** with the upright/inverted command `sigma`,
//!      by the shared map [`aerobat_model::flatness::attitude_from_force`], made sign
//!      continuous with the previous command (`q_d(t_k) . q_d(t_k-1) >= 0`, Sec. III);
//!   4. the desired body rates of **Eqs. 16-19** by
//!      [`aerobat_model::flatness::body_rates`] with `F_dot = m (jerk_d + d/dt r_ddot_fb)`,
//!      the feedback term differentiated numerically as the paper does;
//!   5. the signed total thrust `f_total = F . b3(q_d)`, which is `sigma ||F||` (Eq. 11)
//!      whenever `q_d` was computed from `F`;
//!   6. the free-fall rule of Sec. III: while `||F||` is below a threshold (or the attitude
//!      map is singular) the previous `q_d` and `Omega_d` are held and the command says so.
//!
//!   Its output is an [`AttitudeCommand`].
//! * [`InnerLoop`], the attitude loop (1 kHz, on board). From the [`AttitudeCommand`] and
//!   the measured attitude and body rates it computes
//!   1. the thrust of **Eq. 14**, projected on the actual body z axis:
//!      `f = f_total (b3(q_d) . b3(q))`;
//!   2. the body-frame error quaternion of **Eqs. 20-21**;
//!   3. the moments of **Eq. 22**, `M = -q_e0 K_p q_e_vec - K_d (Omega - Omega_d)`;
//!   4. the motor thrusts by the inverse of **Eq. 4**, within the bounds of **Eq. 5** by a
//!      documented priority scheme (roll/pitch over collective thrust over yaw).
//!
//!   Its output is a [`MotorCommand`].
//! * [`RateFilter`], the body-rate observer the attitude loop feeds back instead of the
//!   raw gyro where a gyro is noisy (the stack's bridge): the rates predicted from the
//!   motor commands through the model (Eqs. 3-5, motor delay and lag), corrected by the
//!   gyro at a low bandwidth, so vibration is filtered without the lag of a low-pass
//!   (`[control.rate_filter]`).
//!
//! ## The error quaternion and the paper's product order (Eq. 21)
//! `aerobat-math` implements Eq. 1, `v^i = q* (x) v^b (x) q`, with the Hamilton product, so
//! a [`Quat`] maps inertial to body coordinates and sequential rotations compose to the
//! **left**: first `q`, then the body-frame rotation `q_e`, is `q_d = q_e (x) q`. The
//! body-frame error is therefore
//!
//! ```text
//! q_e = q_d (x) q*        (this crate; the paper prints q* (x) q_d, Eq. 21)
//! ```
//!
//! The paper's printed order `q* (x) q_d` is the same composition written in the reversed
//! product order (as with Eqs. 2 and 13, see `aerobat-math`). With `q_e = q_d (x) q*` and
//! a desired attitude rotated by `+theta` about the actual body axis `a`,
//! `q_e = [cos(theta/2), -sin(theta/2) a]` in this convention, so Eq. 22 as printed gives
//! `M = +K_p sin(theta)/2 a`: a moment that turns the vehicle towards `q_d`, for any actual
//! attitude (upright, inverted or yawed); the tests pin this. The product `q_e0 q_e_vec`
//! is invariant under `q_e -> -q_e`, so Eq. 22 needs no hemisphere choice, and it fades to
//! zero at 180 degrees of error instead of unwinding the long way.
//!
//! ## Errors and failsafe
//! Invalid inputs (NaN or infinity anywhere, `dt <= 0`, a zero quaternion, `sigma` not
//! +-1, or a demand so large that it overflows) give a [`ControlError`] that names what
//! is invalid, and leave the controller state untouched. The service that runs the loop
//! decides the failsafe (the simulator in `aerobat-flight` keeps the last good command).
//! An `Ok` motor command is always finite and within `[f_min, f_max]`.
//!
//! ## Replay
//! [`OuterLoop::state`] / [`OuterLoop::restore`] save and restore everything the position
//! loop remembers ([`OuterState`], serde) so a replay can start mid-flight. The
//! [`InnerLoop`] has no state: Eq. 22 uses only the present error. [`RateFilter::state`]
//! / [`RateFilter::restore`] do the same for the rate observer.

#![warn(missing_docs)]

// Lets the shared test fixtures (tests/common) name this crate as the tests do.
#[cfg(test)]
extern crate self as aerobat_control;
#[cfg(test)]
#[path = "../tests/common/mod.rs"]
mod common;

mod gains;
mod inner;
mod outer;
mod rate;

pub use gains::{AttitudeGains, ControlGains, GainsError, PositionGains, DEFAULT_FEEDBACK_RATE_FILTER};
pub use inner::{InnerLoop, MotorCommand};
pub use outer::{OuterLoop, OuterState};
pub use rate::{
    RateFilter, RateFilterParams, RateFilterState, COMMAND_HISTORY, DEFAULT_ATTITUDE_BANDWIDTH,
    DEFAULT_MOTOR_DELAY, DEFAULT_RATE_FILTER_BANDWIDTH,
};

use aerobat_math::{FlatOutput, Quat, Vec3};
use aerobat_model::ParamError;
use serde::{Deserialize, Serialize};

/// The vehicle state the position loop feeds back (from the estimator; plant truth in
/// simulation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateEstimate {
    /// Position `r^i`, m (inertial, z up).
    pub pos: Vec3,
    /// Velocity `r_dot^i`, m/s.
    pub vel: Vec3,
    /// Attitude `q` (Eq. 1 convention: inertial to body).
    pub q: Quat,
    /// Body rates `Omega^b`, rad/s.
    pub omega: Vec3,
}

/// Output of the position loop, input of the attitude loop (a bus message later).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AttitudeCommand {
    /// Desired attitude `q_d` (Eqs. 9-13), unit quaternion, Eq. 1 convention.
    pub q_d: Quat,
    /// Desired body rates `Omega_d^b` (Eqs. 17-19), rad/s.
    pub omega_d: Vec3,
    /// Signed total thrust along the desired body z axis, N (`sigma ||F||` unless held).
    pub f_total: f64,
    /// Upright (+1) or inverted (-1) command of the reference sample (Eq. 11).
    pub sigma: f64,
    /// True when `q_d` and `omega_d` are held from the previous step (free fall or a
    /// singular attitude map, Sec. III).
    pub held: bool,
}

/// Why a controller step or construction was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// An input (named, e.g. `estimate.vel` or `reference.jerk`) or a computed demand
    /// (e.g. `moment demand`, after an overflow) is NaN or infinite.
    #[error("`{0}` is NaN or infinite")]
    NotFinite(&'static str),
    /// A quaternion input (named) has a zero (or overflowing) norm: it is no attitude.
    #[error("`{0}` is not an attitude: its norm is zero or not finite")]
    NotAQuaternion(&'static str),
    /// The step length `dt`, s, is not finite or not positive.
    #[error("`dt` = {0} s: it must be finite and > 0")]
    InvalidDt(f64),
    /// `sigma` (named) is neither +1 nor -1.
    #[error("`{what}` = {value}: it must be +1 (upright) or -1 (inverted)")]
    InvalidSigma {
        /// Which input carried it.
        what: &'static str,
        /// The value received.
        value: f64,
    },
    /// A saved controller state (named field) cannot be restored.
    #[error("controller state: {0}")]
    InvalidState(&'static str),
    /// A gain is invalid (construction).
    #[error(transparent)]
    Gains(#[from] GainsError),
    /// A vehicle parameter is invalid (construction).
    #[error(transparent)]
    Vehicle(#[from] ParamError),
}

fn finite(v: &Vec3, what: &'static str) -> Result<(), ControlError> {
    if aerobat_math::finite3(v) {
        Ok(())
    } else {
        Err(ControlError::NotFinite(what))
    }
}

fn finite1(x: f64, what: &'static str) -> Result<(), ControlError> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(ControlError::NotFinite(what))
    }
}

/// The unit quaternion of `q`, or an error naming it when it is not finite or has no
/// usable norm.
fn unit(q: &Quat, what: &'static str) -> Result<Quat, ControlError> {
    if !q.is_finite() {
        return Err(ControlError::NotFinite(what));
    }
    let n = q.norm();
    if !(n > 1e-6 && n.is_finite()) {
        return Err(ControlError::NotAQuaternion(what));
    }
    Ok(Quat::new(q.w / n, q.x / n, q.y / n, q.z / n))
}

fn check_sigma(sigma: f64, what: &'static str) -> Result<(), ControlError> {
    if sigma == 1.0 || sigma == -1.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidSigma { what, value: sigma })
    }
}

fn check_reference(r: &FlatOutput) -> Result<(), ControlError> {
    finite1(r.t, "reference.t")?;
    finite(&r.pos, "reference.pos")?;
    finite(&r.vel, "reference.vel")?;
    finite(&r.acc, "reference.acc")?;
    finite(&r.jerk, "reference.jerk")?;
    finite(&r.snap, "reference.snap")?;
    finite1(r.yaw, "reference.yaw")?;
    finite1(r.yaw_rate, "reference.yaw_rate")?;
    finite1(r.yaw_acc, "reference.yaw_acc")?;
    check_sigma(r.sigma, "reference.sigma")
}

/// Multiplies two per-axis gain vectors component-wise (diagonal gain matrices).
#[inline]
fn diag(k: &[f64; 3], v: &Vec3) -> Vec3 {
    Vec3::new(k[0] * v.x, k[1] * v.y, k[2] * v.z)
}
