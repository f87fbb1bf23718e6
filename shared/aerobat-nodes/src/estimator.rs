//! The estimator node: the error-state Kalman filter of `aerobat-estimator` fed with IMU
//! and motion-capture messages, one state estimate per IMU sample.

use aerobat_estimator::EstimatorParams;
use serde::{Deserialize, Serialize};

/// `[estimator]` of `config/stack.toml`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Filter parameters. None (the default): the noise model is matched to the sensor
    /// models of `[sim]` (`EstimatorParams::matched`), which on a real vehicle should be
    /// the datasheet values of its IMU and motion-capture system.
    pub filter: Option<EstimatorParams>,
}

impl EstimatorConfig {
    /// Checks the filter parameters; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        match &self.filter {
            None => Ok(()),
            Some(p) => p
                .validate()
                .map_err(|e| ("estimator.filter".to_string(), e.to_string())),
        }
    }
}
