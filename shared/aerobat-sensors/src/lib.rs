//! # aerobat-sensors
//!
//! Seeded, deterministic models of the two sensors the Aerobat estimator fuses, with the
//! default values of `shared/reference/vehicle.md` ("Rates and sensors"). Pure library:
//! no IPC, no wall clock; the same seed and the same truth give the same bits.
//!
//! * [`Imu`]: rate gyro and accelerometer sampled at 1 kHz, measurements in the body
//!   frame:
//!   `gyro = Omega^b + b_g + n_g (+ n_vib)`, `accel = f^b + b_a + n_a`, where `f^b` is the
//!   specific force (what `aerobat_model::Plant::specific_force_body` returns: thrust / m
//!   along body z; an accelerometer does not feel gravity).
//! * [`MotionCapture`]: 100 Hz pose (position and attitude) with Gaussian position noise,
//!   a small random rotation as attitude noise, a fixed latency and dropouts scheduled by
//!   the caller. Each [`MocapSample`] carries the time it was *taken*; it is handed out by
//!   [`MotionCapture::poll`] only `latency` seconds later.
//!
//! ## Noise from densities (discrete time)
//! A white noise of (one-sided, per-axis) density `N` (unit/sqrt(Hz)) sampled at `f_s`
//! (Hz) has a per-sample standard deviation `N sqrt(f_s)` = `N / sqrt(dt)`. A bias random
//! walk of density `K` (unit/s/sqrt(Hz) = unit/sqrt(s)) steps by a Gaussian of standard
//! deviation `K sqrt(dt)` each sample, so its variance grows as `K^2 t`. The tests check
//! both scalings statistically (`tests/statistics.rs`).
//!
//! ## Frames and conventions
//! Inertial z up, quaternions with the Eq. 1 convention of `aerobat-math` (`q` maps
//! inertial to body). The attitude noise of the motion capture is a rotation by the
//! rotation vector `n ~ N(0, sigma^2 I_3)` about the *body* axes:
//! `q_meas = E(n) (x) q_true`, with `E(n) = Quat::from_axis_angle(n / |n|, |n|)`, i.e.
//! `R_meas = R_true Exp([n]x)` for the body-to-inertial rotation matrices.
//!
//! ## Randomness
//! Each sensor owns a `rand_pcg::Pcg64Mcg` seeded from the caller's `u64`
//! (`SeedableRng::seed_from_u64`); Gaussian draws use `rand_distr::StandardNormal`. The
//! order of draws per sample is fixed and does not depend on which noise terms are
//! switched on, so enabling, say, vibration leaves the other noise realisations as they
//! were.

#![warn(missing_docs)]

mod imu;
mod mocap;

pub use imu::{Imu, ImuParams, ImuSample};
pub use mocap::{MocapParams, MocapSample, MotionCapture};

/// An invalid sensor parameter or argument; the message names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("sensor parameter `{field}`: {reason}")]
pub struct SensorError {
    /// Dotted name of the offending field, e.g. `imu.gyro_noise_density`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl SensorError {
    pub(crate) fn new(field: &str, reason: impl Into<String>) -> Self {
        Self {
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}

/// `Ok` when `v` is finite and `> 0`.
pub(crate) fn positive(field: &str, v: f64) -> Result<(), SensorError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SensorError::new(
            field,
            format!("must be a finite number > 0, got {v}"),
        ))
    }
}

/// `Ok` when `v` is finite and `>= 0`.
pub(crate) fn non_negative(field: &str, v: f64) -> Result<(), SensorError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SensorError::new(
            field,
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}

/// One standard normal draw.
#[inline]
pub(crate) fn normal(rng: &mut rand_pcg::Pcg64Mcg) -> f64 {
    use rand::RngExt;
    rng.sample(rand_distr::StandardNormal)
}

/// Three independent standard normal draws (x, y, z in that order).
#[inline]
pub(crate) fn normal3(rng: &mut rand_pcg::Pcg64Mcg) -> aerobat_math::Vec3 {
    let x = normal(rng);
    let y = normal(rng);
    let z = normal(rng);
    aerobat_math::Vec3::new(x, y, z)
}
