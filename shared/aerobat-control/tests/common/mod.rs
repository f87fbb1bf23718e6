//! Test and bench fixtures: the shipped reference vehicles
//! (`config/vehicles/acl-*.toml`), parsed with this crate's gain types. Shared by the
//! unit tests (`src/lib.rs` includes this file), the integration tests and the benches.
#![allow(dead_code)]

use aerobat_control::{AttitudeGains, ControlGains, PositionGains};
use aerobat_model::VehicleParams;
use serde::Deserialize;

#[derive(Deserialize)]
struct File {
    vehicle: VehicleParams,
    control: ControlGains,
}

fn parse(text: &str) -> (VehicleParams, ControlGains) {
    let f: File = toml::from_str(text).expect("shipped vehicle file parses");
    f.vehicle.validate().expect("shipped vehicle is valid");
    f.control.validate().expect("shipped gains are valid");
    (f.vehicle, f.control)
}

/// The variable-pitch (`fixed = false`) or fixed-pitch (`fixed = true`) ACL vehicle and
/// its gains, as shipped.
pub fn shipped(fixed: bool) -> (VehicleParams, ControlGains) {
    if fixed {
        parse(include_str!("../../../../config/vehicles/acl-fixed-pitch.toml"))
    } else {
        parse(include_str!(
            "../../../../config/vehicles/acl-variable-pitch.toml"
        ))
    }
}

/// The shipped variable-pitch vehicle (f_min = -3 N, f_max = 3 N).
pub fn vehicle() -> VehicleParams {
    shipped(false).0
}

/// The shipped variable-pitch position gains.
pub fn position_gains() -> PositionGains {
    shipped(false).1.position
}

/// The shipped variable-pitch attitude gains.
pub fn attitude_gains() -> AttitudeGains {
    shipped(false).1.attitude
}
