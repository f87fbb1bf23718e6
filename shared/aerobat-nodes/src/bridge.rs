//! The bridge node: the 1 kHz inner loop (Eqs. 14, 21, 22 and the mixer, Eq. 4) with the
//! failsafes, producing the motor commands an autopilot backend sends on.

use serde::{Deserialize, Serialize};

/// Which autopilot link the bridge service drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// Motor commands to the simulator over the bus (`aerobat/motor_command`).
    #[default]
    Sim,
}

/// `[bridge]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeConfig {
    /// Autopilot backend (`"sim"`).
    pub backend: BackendKind,
    /// An attitude command older than this (estimate stamp minus command stamp) is stale:
    /// failsafe descent, s.
    pub command_timeout_s: f64,
    /// No usable estimate for this long: failsafe descent then disarm, s.
    pub estimate_timeout_s: f64,
    /// Vertical speed of a failsafe descent, m/s.
    pub descent_speed_mps: f64,
    /// A failsafe descent counts as landed below this height, m.
    pub landed_height_m: f64,
    /// Without a usable estimate the motors are disarmed after this long, s (enough to
    /// come down from the flight's height at `descent_speed_mps`).
    pub disarm_after_s: f64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            backend: BackendKind::Sim,
            command_timeout_s: 0.05,
            estimate_timeout_s: 0.02,
            descent_speed_mps: 0.3,
            landed_height_m: 0.05,
            disarm_after_s: 10.0,
        }
    }
}

impl BridgeConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let pos = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err((format!("bridge.{name}"), format!("must be finite and > 0, got {v}")))
            }
        };
        pos("command_timeout_s", self.command_timeout_s)?;
        pos("estimate_timeout_s", self.estimate_timeout_s)?;
        pos("descent_speed_mps", self.descent_speed_mps)?;
        pos("landed_height_m", self.landed_height_m)?;
        pos("disarm_after_s", self.disarm_after_s)
    }
}
