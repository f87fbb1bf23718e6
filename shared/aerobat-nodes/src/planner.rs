//! The planner node: turns a mission request into a whole flight (take-off or a smooth
//! transition from the current reference, the mission planned with Sec. IV, a roll back
//! upright when it ends inverted, and the landing) and publishes it as one trajectory.

use serde::{Deserialize, Serialize};

/// `[planner]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// The trajectory planned for a request stamped `t` starts at `t + plan_delay_s`
    /// (stack clock), s: the planner's time budget. Lock-step waits for it.
    pub plan_delay_s: f64,
    /// Average vertical speed of take-off and landing, m/s.
    pub climb_speed_mps: f64,
    /// Land after the mission (default true).
    pub land: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            plan_delay_s: 0.5,
            climb_speed_mps: 0.5,
            land: true,
        }
    }
}

impl PlannerConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(self.plan_delay_s > 0.0 && self.plan_delay_s <= 10.0) {
            return Err((
                "planner.plan_delay_s".into(),
                format!("must be in (0, 10] s, got {}", self.plan_delay_s),
            ));
        }
        if !(self.climb_speed_mps > 0.0 && self.climb_speed_mps <= 5.0) {
            return Err((
                "planner.climb_speed_mps".into(),
                format!("must be in (0, 5] m/s, got {}", self.climb_speed_mps),
            ));
        }
        Ok(())
    }
}
