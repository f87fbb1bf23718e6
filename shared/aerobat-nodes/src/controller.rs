//! The controller node: the 100 Hz outer loop (Sec. III, `aerobat_control::OuterLoop`)
//! flying the planner's trajectory on the estimator's state.

use serde::{Deserialize, Serialize};

/// `[controller]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Outer-loop period, ms (10: 100 Hz, Sec. V). Outer steps fall on estimate stamps
    /// that are multiples of it.
    pub period_ms: u64,
    /// Feed-forward lead, s (see `aerobat_flight::SimOptions::feedforward_lead`).
    pub feedforward_lead_s: f64,
    /// At the end of a trajectory that ends on the ground, the controller goes idle once
    /// the estimate is this close to the ground, m.
    pub landed_height_m: f64,
    /// ... and slower than this, m/s.
    pub landed_speed_mps: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            period_ms: 10,
            feedforward_lead_s: aerobat_flight::DEFAULT_FEEDFORWARD_LEAD,
            landed_height_m: 0.03,
            landed_speed_mps: 0.1,
        }
    }
}

impl ControllerConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(1..=100).contains(&self.period_ms) {
            return Err((
                "controller.period_ms".into(),
                format!("must be in 1..=100 ms, got {}", self.period_ms),
            ));
        }
        if !(self.feedforward_lead_s >= 0.0 && self.feedforward_lead_s <= 0.1) {
            return Err((
                "controller.feedforward_lead_s".into(),
                format!("must be in [0, 0.1] s, got {}", self.feedforward_lead_s),
            ));
        }
        if !(self.landed_height_m > 0.0 && self.landed_height_m.is_finite()) {
            return Err(("controller.landed_height_m".into(), "must be > 0 m".into()));
        }
        if !(self.landed_speed_mps > 0.0 && self.landed_speed_mps.is_finite()) {
            return Err(("controller.landed_speed_mps".into(), "must be > 0 m/s".into()));
        }
        Ok(())
    }
}
