//! # aerobat-flight
//!
//! In-process closed-loop flight simulation of Cutler & How (2012): the plant of Sec. II
//! (`aerobat-model`: Eqs. 2-3 with the motor dynamics, RK4) flown by the controller of
//! Sec. III (`aerobat-control`) at the paper's rates (Sec. V): the attitude loop at
//! 1 kHz and the position loop at 100 Hz (every 10th tick), on the simulated clock only.
//!
//! * [`VehicleConfig`]: a vehicle file (`[vehicle]` + `[control]`) with
//!   [`VehicleConfig::load`], whose errors name the file and the field (and the line for
//!   TOML errors).
//! * [`Reference`]: what to fly, any source of [`aerobat_math::FlatOutput`] samples (the
//!   planner's trajectory, or an analytic path). [`Hover`] is the simplest.
//! * [`simulate`] with [`SimOptions`]: the closed loop, giving a [`FlightLog`] (per tick:
//!   truth, reference, commands, commanded / actual / predicted motor thrusts, as in
//!   Fig. 4) and its [`FlightSummary`] (tracking error, overshoot, saturation, failsafes,
//!   thrust ranges). The log writes CSV (units in the header) and JSON.
//!
//! The state estimate is the plant truth for now (an estimator comes later).

#![warn(missing_docs)]

mod log;
mod sim;

/// The vehicle file, from `aerobat-vehicle` (re-exported: the simulator flies it).
pub use aerobat_vehicle::{ConfigError, VehicleConfig, DEFAULT_FEEDFORWARD_LEAD};
pub use log::{FlightLog, FlightSummary, LogRow, CSV_HEADER};
pub use sim::{simulate, Hover, Reference, SimError, SimOptions, INNER_PERIOD, OUTER_DIVIDER};
