//! # aerobat-planner
//!
//! Sec. IV of Cutler & How (2012) as a pure library (no IPC, no clock, deterministic):
//!
//! * **Closed form for given times** ([`PathSpec::solve`]): piecewise 9th-order
//!   polynomials for `x, y, z` and yaw sharing segment times; position and derivatives
//!   1-4 fixed at both ends (Eqs. 23-24), C^8 continuity at interior waypoints, any of
//!   derivatives 1-4 fixable at an interior waypoint (dropping the highest continuity
//!   conditions there, see [`solve`]). The cost is linear in the number of segments:
//!   Hermite form on locally normalised segment time and a banded elimination.
//! * **Attitude constraints** (Sec. IV.B, Eq. 28): a roll/pitch with a signed thrust scale
//!   becomes an acceleration constraint; `free_fall` fixes the acceleration to `-g^i`; a
//!   sigma switch at a free-fall node flies the vehicle inverted ([`Waypoint`]).
//! * **Minimum time** (Sec. IV.A): see the `mintime` module. The optimiser
//!   (`minimum_time` and its QP solver, clarabel) is feature `optimiser` (on by
//!   default; the workspace's users that only evaluate trajectories, such as the figures,
//!   build without it).
//!
//! Impossible or ill-posed problems come back as a [`PlanError`] that names the waypoint
//! or segment and the reason; no function here panics on user input or returns NaN.

#![warn(missing_docs)]

pub mod band;
mod block;
pub mod mintime;
pub mod mission;
pub mod poly;
pub mod solve;
mod spec;
mod trajectory;

#[cfg(feature = "optimiser")]
pub use mintime::minimum_time;
pub use mintime::{
    predicted_flat_state, predicted_motor_thrusts, predicted_states, thrust_extremes, thrust_extremes_with,
    MinTimeOptions, MinTimeSolution, MotorExtreme, ThrustCheck, ThrustExtremes,
};
pub use mission::{Mission, MissionError, Timing, TimingMode};
pub use spec::{AttitudeConstraint, Node, PathSpec, Waypoint};
pub use trajectory::{Segment, Trajectory, YAW};

/// Why a path could not be planned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// Fewer than two waypoints.
    #[error("a path needs at least 2 waypoints, got {0}")]
    TooFewWaypoints(usize),
    /// A waypoint field is invalid or contradicts another.
    #[error("waypoint {index}: `{field}` {reason}")]
    BadWaypoint {
        /// Waypoint index (0-based, in file order).
        index: usize,
        /// The offending field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// Segment times are missing, non-finite or not positive.
    #[error("segment times: {0}")]
    BadTimes(String),
    /// The constraints at a waypoint make the linear system singular.
    #[error("the constraints at waypoint {waypoint} make the polynomial system singular (contradictory or too many fixed derivatives)")]
    Singular {
        /// Waypoint index.
        waypoint: usize,
    },
    /// The solution overflowed (extreme inputs).
    #[error("the polynomial coefficients overflowed (extreme waypoints or segment times)")]
    NotFinite,
    /// The vehicle cannot fly this at all (for example it cannot hover within its bounds).
    #[error("vehicle: {0}")]
    Vehicle(String),
    /// No segment times satisfy the motor bounds.
    #[error("infeasible: {0}")]
    Infeasible(String),
    /// The minimum-time optimiser did not converge.
    #[error("the minimum-time optimiser did not converge: {0}")]
    NoConvergence(String),
    /// An option of the minimum-time optimiser is out of range (`mintime::MinTimeOptions`).
    #[error("invalid option: {0}")]
    InvalidOption(String),
}

#[cfg(test)]
mod solve_reference;
#[cfg(test)]
mod tests;
