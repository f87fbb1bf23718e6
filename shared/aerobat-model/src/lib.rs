//! # aerobat-model
//!
//! Sec. II of Cutler & How (2012) as a pure library: no IPC, no clock, deterministic.
//!
//! * [`VehicleParams`]: mass, inertia, arm, yaw coefficient, gravity and the actuator
//!   (thrust bounds of Eq. 5 and the motor dynamics), validated with errors that name the
//!   field.
//! * [`Mixer`]: Eq. 4 and its inverse for the plus configuration (motor 1 on +y, 2 on -x,
//!   3 on -y, 4 on +x; `M = sum r_i x (0, 0, f_i)` gives `M_x = d (f1 - f3)`,
//!   `M_y = d (f2 - f4)`; motors 1 and 3 spin opposite to 2 and 4).
//! * [`Plant`]: Newton-Euler dynamics, Eqs. 2-3, with the quaternion kinematics of
//!   `aerobat-math`, per-motor thrust dynamics ([`ActuatorKind`]: variable pitch is a
//!   rate-limited small lag and reaches negative thrust, fixed pitch a first-order lag
//!   with `f_min > 0`), integrated by fixed-step RK4 (1 kHz or finer).
//! * [`flatness`]: the shared attitude map of Eqs. 9-13 (with the upright/inverted
//!   command `sigma`) and the inversion of Eqs. 2-3 along a reference (differential
//!   flatness: thrust from acceleration, body rates from jerk, angular acceleration from
//!   snap, moments, motor thrusts through the inverse of Eq. 4). The controller and the
//!   planner both call it, so the planner's predicted thrusts are what the controller
//!   would command on a perfectly tracked path.

#![warn(missing_docs)]

pub mod flatness;
mod mixer;
mod params;
mod plant;

pub use mixer::Mixer;
pub use params::{ActuatorKind, ActuatorParams, ParamError, VehicleParams};
pub use plant::{Plant, PlantState};
