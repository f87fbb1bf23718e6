//! # aerobat-vehicle
//!
//! A vehicle file (`config/vehicles/*.toml`): `[vehicle]`, the physical parameters of
//! Sec. II (`aerobat_model::VehicleParams`), and `[control]`, the gains of Sec. III
//! (`aerobat_control::ControlGains`), read by [`VehicleConfig::load`], whose errors name
//! the file and the field (and the line for TOML errors).
//!
//! It sits below everything that flies a vehicle (the service cores of `aerobat-nodes`,
//! the in-process simulator of `aerobat-flight`), so that neither depends on the other
//! for it.

#![warn(missing_docs)]

mod config;

pub use config::{ConfigError, VehicleConfig};

/// Default feed-forward lead of the position loop, s: the variable-pitch servo lag of the
/// reference vehicle (15 ms; measured best among 0, 10, 15 and 20 ms on the reference
/// missions). Both the controller node (`controller.feedforward_lead_s`) and the
/// in-process simulator (`SimOptions::feedforward_lead`) default to it.
pub const DEFAULT_FEEDFORWARD_LEAD: f64 = 0.015;
