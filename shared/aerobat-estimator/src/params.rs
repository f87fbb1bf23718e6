//! Filter parameters (noise model, initial uncertainty, gating, health thresholds).

use crate::EstimatorError;
use aerobat_sensors::{ImuParams, MocapParams};
use serde::{Deserialize, Serialize};

/// 99.99 % quantile of the chi-square distribution with 6 degrees of freedom (the default
/// gate: a consistent filter rejects one good frame in 10 000, about one per 100 s).
pub const CHI2_6DOF_9999: f64 = 27.856;

/// Parameters of the [`crate::Estimator`]. `Default` is matched to the default sensors of
/// `aerobat-sensors` ([`EstimatorParams::matched`] with `ImuParams::default()` and
/// `MocapParams::default()`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorParams {
    /// Gravity `g`, m/s^2 (inertial z up, `g^i = [0, 0, g]`).
    pub gravity: f64,
    /// Gyro white noise density assumed by the filter, rad/s/sqrt(Hz). Include any
    /// vibration here (`ImuParams::gyro_effective_density`).
    pub gyro_noise_density: f64,
    /// Gyro bias random walk density, rad/s^2/sqrt(Hz).
    pub gyro_bias_random_walk: f64,
    /// Accelerometer white noise density, m/s^2/sqrt(Hz).
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk density, m/s^3/sqrt(Hz).
    pub accel_bias_random_walk: f64,
    /// Motion-capture position noise, standard deviation per axis, m.
    pub mocap_position_sigma: f64,
    /// Motion-capture attitude noise, standard deviation per body axis, rad.
    pub mocap_attitude_sigma: f64,
    /// Velocity uncertainty at initialisation (the filter starts at rest), m/s.
    pub initial_velocity_sigma: f64,
    /// Gyro bias uncertainty at initialisation (the estimate starts at zero), rad/s.
    pub initial_gyro_bias_sigma: f64,
    /// Accelerometer bias uncertainty at initialisation, m/s^2.
    pub initial_accel_bias_sigma: f64,
    /// Outlier gate on the squared Mahalanobis distance of the 6-dof motion-capture
    /// innovation (position and attitude), dimensionless chi-square threshold
    /// (default [`CHI2_6DOF_9999`]).
    pub gate_chi2: f64,
    /// The health says `Coasting` when the newest fused frame was taken longer ago than
    /// this, s (default 0.05 s: about three frames missed at 100 Hz and 10 ms latency).
    pub coasting_after: f64,
    /// The health says `Diverged` when any position standard deviation exceeds this, m.
    pub max_position_std: f64,
    /// The health says `Diverged` after this many motion-capture frames rejected in a
    /// row, count (default 25: a quarter of a second at 100 Hz).
    pub max_consecutive_rejections: u32,
    /// IMU steps kept to re-propagate delayed frames, count. Frames older than the oldest
    /// kept step are refused: at 1 kHz the default 50 accepts latencies up to 49 ms.
    pub history_len: usize,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        Self::matched(&ImuParams::default(), &MocapParams::default())
    }
}

impl EstimatorParams {
    /// Parameters whose noise model matches the given sensors: the gyro density includes
    /// vibration (`gyro_effective_density`), the initial gyro bias sigma is the standard
    /// deviation of the uniform turn-on bias (`max / sqrt(3)`, at least 0.1 deg/s), the
    /// initial accelerometer bias sigma `max / sqrt(3)` or at least 0.05 m/s^2; gravity 9.81.
    pub fn matched(imu: &ImuParams, mocap: &MocapParams) -> Self {
        let s3 = 3f64.sqrt();
        Self {
            gravity: 9.81,
            gyro_noise_density: imu.gyro_effective_density(),
            gyro_bias_random_walk: imu.gyro_bias_random_walk,
            accel_noise_density: imu.accel_noise_density,
            accel_bias_random_walk: imu.accel_bias_random_walk,
            mocap_position_sigma: mocap.position_sigma,
            mocap_attitude_sigma: mocap.attitude_sigma,
            initial_velocity_sigma: 0.5,
            initial_gyro_bias_sigma: (imu.gyro_turn_on_bias / s3).max(0.1f64.to_radians()),
            initial_accel_bias_sigma: (imu.accel_turn_on_bias / s3).max(0.05),
            gate_chi2: CHI2_6DOF_9999,
            coasting_after: 0.05,
            max_position_std: 0.5,
            max_consecutive_rejections: 25,
            history_len: 50,
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let bad = |field: &str, reason: String| {
            Err(EstimatorError::InvalidParam {
                field: field.to_string(),
                reason,
            })
        };
        let positive = [
            ("estimator.gravity", self.gravity),
            ("estimator.gyro_noise_density", self.gyro_noise_density),
            ("estimator.accel_noise_density", self.accel_noise_density),
            ("estimator.mocap_position_sigma", self.mocap_position_sigma),
            ("estimator.mocap_attitude_sigma", self.mocap_attitude_sigma),
            ("estimator.initial_velocity_sigma", self.initial_velocity_sigma),
            ("estimator.gate_chi2", self.gate_chi2),
            ("estimator.coasting_after", self.coasting_after),
            ("estimator.max_position_std", self.max_position_std),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, format!("must be a finite number > 0, got {v}"));
            }
        }
        let non_negative = [
            ("estimator.gyro_bias_random_walk", self.gyro_bias_random_walk),
            ("estimator.accel_bias_random_walk", self.accel_bias_random_walk),
            ("estimator.initial_gyro_bias_sigma", self.initial_gyro_bias_sigma),
            (
                "estimator.initial_accel_bias_sigma",
                self.initial_accel_bias_sigma,
            ),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("must be a finite number >= 0, got {v}"));
            }
        }
        if self.max_consecutive_rejections == 0 {
            return bad(
                "estimator.max_consecutive_rejections",
                "must be at least 1".into(),
            );
        }
        if !(2..=100_000).contains(&self.history_len) {
            return bad(
                "estimator.history_len",
                format!("must be 2 ..= 100000 IMU steps, got {}", self.history_len),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::field_reassign_with_default)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_field_and_matched_follows_the_sensors() {
        assert!(EstimatorParams::default().validate().is_ok());
        let mut p = EstimatorParams::default();
        p.mocap_attitude_sigma = 0.0;
        match p.validate() {
            Err(EstimatorError::InvalidParam { field, .. }) => {
                assert_eq!(field, "estimator.mocap_attitude_sigma")
            }
            other => panic!("{other:?}"),
        }
        let mut p = EstimatorParams::default();
        p.history_len = 1;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("estimator.history_len"));
        let mut p = EstimatorParams::default();
        p.accel_bias_random_walk = f64::NAN;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("estimator.accel_bias_random_walk"));
        // GIVEN the conservative IMU (10 deg/s vibration) WHEN matched THEN the gyro density
        // is sqrt(5e-4^2 + 0.1745^2 / 1000) = 5.54e-3 rad/s/sqrt(Hz).
        let m = EstimatorParams::matched(&ImuParams::conservative(), &MocapParams::conservative());
        assert!(
            (m.gyro_noise_density - 5.541e-3).abs() < 1e-5,
            "{}",
            m.gyro_noise_density
        );
        assert_eq!(m.mocap_position_sigma, 1e-3);
        let text = toml::to_string(&m).unwrap();
        assert_eq!(toml::from_str::<EstimatorParams>(&text).unwrap(), m);
        assert!(toml::from_str::<EstimatorParams>("gate = 3.0")
            .unwrap_err()
            .to_string()
            .contains("gate"));
    }
}
