//! # aerobat-estimator
//!
//! State estimation for the Aerobat flight stack: a **multiplicative, error-state
//! extended Kalman filter** (MEKF / ESKF) that runs a strapdown integration of the 1 kHz
//! IMU and fuses 100 Hz motion capture (position and attitude) that arrives late. Pure
//! library: no IPC, no clock, deterministic (same inputs, same bits), no heap allocation
//! in [`Estimator::predict`] or [`Estimator::update_mocap`] after [`Estimator::new`].
//!
//! ## Formulation
//! The design follows the error-state filter of J. Solà, *Quaternion kinematics for the
//! error-state Kalman filter* (arXiv:1711.02508, 2017), Secs. 5-7, with the multiplicative
//! attitude error of F. L. Markley, *Attitude error representations for Kalman
//! filtering*, JGCD 26(2), 2003; its structure (1 kHz IMU prediction, delayed
//! motion-capture fusion, gating, health) is that of PX4's EKF2 and of `eskf-rs`.
//!
//! * **Nominal state** ([`Nominal`]): position `p`, velocity `v` (inertial, z up),
//!   attitude `q` (a unit quaternion in the Eq. 1 convention of `aerobat-math`: `q` maps
//!   inertial to body), gyro bias `b_g`, accelerometer bias `b_a`.
//! * **Error state** (15, [`Covariance`] layout `IDX_*`): `dp, dv, dtheta, db_g, db_a`.
//!   The attitude error is a rotation vector about the body axes,
//!   `R_true = R_est Exp([dtheta]x)`, i.e. `q_true = exp(dtheta) (x) q_est` (module
//!   `so3`): three parameters, no unit-norm constraint in the covariance.
//! * **Prediction** (each IMU sample): `w = gyro - b_g`, `a = accel - b_a` averaged over
//!   the step (first-order hold between consecutive samples), `q <- exp(w dt) (x) q`,
//!   `v <- v + (R a - g^i) dt` (trapezoid on `R a`), `p <- p + v dt + (R a - g^i) dt^2/2`;
//!   `P <- F P F^T + Q` with the error dynamics `dv' = -R [a]x dtheta - R db_a - R n_a`,
//!   `dtheta' = -[w]x dtheta - db_g - n_g` and random-walk biases; `Q` from the noise
//!   densities of [`EstimatorParams`] (`density^2 dt`).
//! * **Update** (each motion-capture frame): the innovation is
//!   `[p_meas - p, log(q_meas (x) q^*)]` with `H = [I 0 0 0 0; 0 0 I 0 0]`; the frame is
//!   **gated** by its squared Mahalanobis distance `r^T S^-1 r` against a chi-square
//!   threshold with 6 degrees of freedom ([`EstimatorParams::gate_chi2`]); accepted frames
//!   are fused with the Joseph form, injected into the nominal state (`q <- exp(dtheta)
//!   (x) q`) and the covariance is reset with `G = I - [dtheta/2]x` (Solà Sec. 7.2).
//! * **Latency**: every prediction is stored in a fixed ring buffer (state, covariance,
//!   IMU sample; [`EstimatorParams::history_len`] steps, allocated in `new`). A frame
//!   stamped with the time it was *taken* rewinds the filter to that step (splitting the
//!   IMU step by linear interpolation when the stamp falls inside one), is fused there,
//!   and the stored IMU samples are re-propagated to the present, rewriting the buffer.
//!   The result equals fusing the frame on time (tested to 1e-9), at the cost of
//!   `latency / dt` extra predictions per frame.
//! * **Initialisation**: the first frame sets position and attitude (at rest), with the
//!   measurement noise as initial uncertainty and the configured velocity and bias sigmas;
//!   since it also goes through the buffer, the filter starts at the present time.
//! * **Coasting**: without frames the IMU keeps propagating and the covariance grows; the
//!   health reports [`Status::Coasting`] after `coasting_after`, and `Ok` again once a
//!   frame is fused.
//! * **Health**: [`Estimator::health`] gives the status (`Uninitialised`, `Ok`,
//!   `Coasting`, `Diverged`), the time since the newest fused frame, the fused and
//!   rejected counts and the position and attitude standard deviations.
//! * **Refused input**: NaN or infinite readings, `dt <= 0`, stamps that do not advance,
//!   frames outside the history or out of order return an [`EstimatorError`] and leave
//!   the filter bit-for-bit as it was.
//! * **Replay**: [`Estimator::state`] / [`Estimator::restore`] save and load everything
//!   (including the history), so a replay started mid-flight continues bit for bit.
//!
//! ## Measured (tests in `tests/`, benches in `benches/filter.rs`)
//! Truth is the planned 360-degree backflip of `shared/reference/vehicle.md` generated
//! kinematically (polynomial position, `flatness::invert` attitude and body rates, up to
//! 564 deg/s), sensors at the conservative vehicle.md values (gyro 5e-4 rad/s/sqrt(Hz)
//! plus 10 deg/s RMS vibration and up to 1 deg/s turn-on bias, accelerometer
//! 4e-3 m/s^2/sqrt(Hz) with a 0.05 m/s^2 bias, motion capture 1 mm, 0.5 deg, 10 ms):
//!
//! | quantity | result | target |
//! |---|---|---|
//! | position RMS (seed 1) | 0.67 mm | <= 5 mm |
//! | velocity RMS | 0.58 cm/s | <= 5 cm/s |
//! | attitude RMS | 0.23 deg | <= 1 deg |
//! | worst position error in a 0.5 s dropout, hover / mid-flip | 8.2 mm / 10.4 mm | <= 5 cm |
//! | Monte Carlo ANEES (9 dof, 20 runs) | 8.87; 97.6 % of instants in the 95 % band [7.24, 10.95] | chi-square band |
//! | `predict` | 2.1 us | |
//! | `update_mocap`, 10 ms latency (fuse + 10 re-propagated steps) | 32 us | |
//! | `update_mocap`, no latency | 7.9 us | |
//!
//! (Bench times: `cargo bench -p aerobat-estimator --bench filter`, one core of the
//! shared 2-core development machine, criterion medians.)
//!
//! ## Use
//! ```
//! use aerobat_estimator::{Estimator, EstimatorParams, Status};
//! use aerobat_sensors::{ImuSample, MocapSample};
//! use aerobat_math::{Quat, Vec3};
//!
//! let mut est = Estimator::new(EstimatorParams::default()).unwrap();
//! let hover = Vec3::new(0.0, 0.0, 9.81);
//! for k in 1..=20 {
//!     let t = k as f64 * 1e-3;
//!     est.predict(&ImuSample { t, gyro: Vec3::zeros(), accel: hover }, 1e-3).unwrap();
//!     if k == 15 {
//!         // a frame taken at 10 ms, delivered 5 ms late
//!         let m = MocapSample { t: 0.010, pos: Vec3::new(0.0, 0.0, 1.0), q: Quat::IDENTITY };
//!         est.update_mocap(&m).unwrap();
//!     }
//! }
//! assert_eq!(est.health().status, Status::Ok);
//! assert!((est.estimate().unwrap().pos.z - 1.0).abs() < 1e-3);
//! ```

#![warn(missing_docs)]
// `!(x > 0.0)` style comparisons are deliberate: they are true for NaN, so a NaN input
// takes the refusing branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod filter;
mod params;
pub mod so3;

pub use filter::{
    Covariance, Estimate, Estimator, EstimatorHealth, EstimatorState, HistoryEntry, MocapOutcome, Nominal,
    Status, IDX_ACCEL_BIAS, IDX_ATT, IDX_GYRO_BIAS, IDX_POS, IDX_VEL,
};
pub use params::{EstimatorParams, CHI2_6DOF_9999};

/// Why the estimator refused a call. A refused call leaves the filter untouched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// A parameter is invalid.
    #[error("estimator parameter `{field}`: {reason}")]
    InvalidParam {
        /// Dotted field name, e.g. `estimator.gate_chi2`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The IMU sample has a NaN or infinite time or reading.
    #[error("IMU sample is not finite")]
    InvalidImu,
    /// The integration interval is not a finite number > 0.
    #[error("IMU interval dt = {0} s: must be a finite number > 0")]
    InvalidDt(f64),
    /// The IMU stamp is not after the filter time.
    #[error("IMU sample at t = {t} s is not after the filter time {last} s")]
    NonMonotonic {
        /// Stamp of the refused sample, s.
        t: f64,
        /// Filter time, s.
        last: f64,
    },
    /// The motion-capture frame has a NaN or infinite field or a quaternion far from
    /// unit norm (outside 0.5 .. 2).
    #[error("motion-capture frame is not finite or its quaternion is not (near) unit")]
    InvalidMocap,
    /// The frame's stamp lies before the stored IMU history or after the filter time.
    #[error("motion-capture frame taken at t = {t} s is outside the IMU history [{oldest}, {newest}] s")]
    MocapOutsideHistory {
        /// Stamp of the frame, s.
        t: f64,
        /// Oldest stored IMU step, s (NaN: none).
        oldest: f64,
        /// Filter time, s (NaN: none).
        newest: f64,
    },
    /// The frame is not after the newest fused frame (or in the same IMU step).
    #[error("motion-capture frame taken at t = {t} s is not after the last fused frame ({last} s)")]
    MocapOutOfOrder {
        /// Stamp of the frame, s.
        t: f64,
        /// Stamp of the newest fused frame, s.
        last: f64,
    },
    /// A snapshot given to `restore` is invalid.
    #[error("estimator state: {0}")]
    InvalidState(String),
}
