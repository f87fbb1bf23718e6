//! The simulator node: the flight-core plant (Eqs. 2-3 with motor dynamics) at 1 kHz with
//! ground contact, and the seeded IMU and motion-capture models of `aerobat-sensors`.

use aerobat_sensors::{ImuParams, MocapParams};
use serde::{Deserialize, Serialize};

/// `[sim]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// IMU model (default: vehicle.md's conservative values).
    pub imu: ImuParams,
    /// Motion-capture model (default: vehicle.md's conservative values: 1 mm, 0.5 deg,
    /// 10 ms latency).
    pub mocap: MocapParams,
    /// Motion-capture dropouts, `[start, duration]` pairs in s of simulated time.
    pub mocap_dropouts: Vec<[f64; 2]>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            imu: ImuParams::conservative(),
            mocap: MocapParams::conservative(),
            mocap_dropouts: Vec::new(),
        }
    }
}

impl SimConfig {
    /// Checks the sensor models and dropouts; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.imu
            .validate()
            .map_err(|e| (format!("sim.{}", e.field), e.reason.clone()))?;
        self.mocap
            .validate()
            .map_err(|e| (format!("sim.{}", e.field), e.reason.clone()))?;
        for (i, d) in self.mocap_dropouts.iter().enumerate() {
            if !(d[0].is_finite() && d[0] >= 0.0 && d[1].is_finite() && d[1] > 0.0) {
                return Err((
                    format!("sim.mocap_dropouts[{i}]"),
                    format!("[start >= 0 s, duration > 0 s], got {d:?}"),
                ));
            }
        }
        Ok(())
    }
}
