//! Rate gyro and accelerometer (vehicle.md, "Rates and sensors").

use crate::{non_negative, normal3, positive, SensorError};
use aerobat_math::{finite3, Vec3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// IMU noise model. All densities are one-sided, per axis; see the crate docs for how
/// they become per-sample standard deviations. `Default` is the typical vehicle.md IMU
/// (vibration off); [`ImuParams::conservative`] switches on the worst vibration it lists.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuParams {
    /// Sample rate of gyro and accelerometer, Hz (vehicle.md: 1 kHz).
    pub rate_hz: f64,
    /// Gyro white (angle random walk) noise density, rad/s/sqrt(Hz) (vehicle.md: about
    /// 5e-4). Per-sample standard deviation `gyro_noise_density * sqrt(rate_hz)`.
    pub gyro_noise_density: f64,
    /// Gyro bias random walk density, rad/s^2/sqrt(Hz) (= rad/s/sqrt(s); vehicle.md:
    /// about 4e-5). The bias variance grows by `gyro_bias_random_walk^2` per second.
    pub gyro_bias_random_walk: f64,
    /// Largest turn-on gyro bias, rad/s per axis (vehicle.md: up to 1 deg/s). Each axis
    /// starts with a bias drawn uniformly from `[-gyro_turn_on_bias, +gyro_turn_on_bias]`
    /// (standard deviation `gyro_turn_on_bias / sqrt(3)`).
    pub gyro_turn_on_bias: f64,
    /// Vibration noise on the gyro, rad/s RMS per axis (vehicle.md: up to 10 deg/s RMS
    /// in hover; 0 switches it off). Modelled as broadband (aliased) white noise: an
    /// independent Gaussian of this standard deviation on every sample, whatever the
    /// rate. Its equivalent density is `gyro_vibration_rms / sqrt(rate_hz)`.
    pub gyro_vibration_rms: f64,
    /// Accelerometer white noise density, m/s^2/sqrt(Hz) (vehicle.md: about 4e-3).
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk density, m/s^3/sqrt(Hz) (= m/s^2/sqrt(s);
    /// vehicle.md: about 6e-3).
    pub accel_bias_random_walk: f64,
    /// Largest turn-on accelerometer bias, m/s^2 per axis, drawn uniformly like the gyro
    /// one (not in vehicle.md: default 0).
    pub accel_turn_on_bias: f64,
}

impl Default for ImuParams {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            gyro_noise_density: 5e-4,
            gyro_bias_random_walk: 4e-5,
            gyro_turn_on_bias: 1f64.to_radians(),
            gyro_vibration_rms: 0.0,
            accel_noise_density: 4e-3,
            accel_bias_random_walk: 6e-3,
            accel_turn_on_bias: 0.0,
        }
    }
}

impl ImuParams {
    /// The upper end of every vehicle.md range: `Default` plus 10 deg/s RMS vibration.
    pub fn conservative() -> Self {
        Self {
            gyro_vibration_rms: 10f64.to_radians(),
            ..Self::default()
        }
    }

    /// Sample period `1 / rate_hz`, s.
    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Per-sample standard deviation of the gyro white noise, rad/s
    /// (`gyro_noise_density * sqrt(rate_hz)`, vibration not included).
    pub fn gyro_sample_sigma(&self) -> f64 {
        self.gyro_noise_density * self.rate_hz.sqrt()
    }

    /// Density of the gyro white noise including vibration, rad/s/sqrt(Hz): what a
    /// filter that models the gyro noise as white should assume,
    /// `sqrt(gyro_noise_density^2 + gyro_vibration_rms^2 / rate_hz)`.
    pub fn gyro_effective_density(&self) -> f64 {
        (self.gyro_noise_density.powi(2) + self.gyro_vibration_rms.powi(2) / self.rate_hz).sqrt()
    }

    /// Per-sample standard deviation of the accelerometer white noise, m/s^2.
    pub fn accel_sample_sigma(&self) -> f64 {
        self.accel_noise_density * self.rate_hz.sqrt()
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SensorError> {
        positive("imu.rate_hz", self.rate_hz)?;
        non_negative("imu.gyro_noise_density", self.gyro_noise_density)?;
        non_negative("imu.gyro_bias_random_walk", self.gyro_bias_random_walk)?;
        non_negative("imu.gyro_turn_on_bias", self.gyro_turn_on_bias)?;
        non_negative("imu.gyro_vibration_rms", self.gyro_vibration_rms)?;
        non_negative("imu.accel_noise_density", self.accel_noise_density)?;
        non_negative("imu.accel_bias_random_walk", self.accel_bias_random_walk)?;
        non_negative("imu.accel_turn_on_bias", self.accel_turn_on_bias)?;
        Ok(())
    }
}

/// One IMU sample, body frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Time the sample was taken, s.
    pub t: f64,
    /// Measured body rate, rad/s.
    pub gyro: Vec3,
    /// Measured specific force (acceleration minus gravity, body frame), m/s^2.
    pub accel: Vec3,
}

impl ImuSample {
    /// True when the time and all six readings are finite.
    pub fn is_finite(&self) -> bool {
        self.t.is_finite() && finite3(&self.gyro) && finite3(&self.accel)
    }
}

/// A seeded IMU. Call [`Imu::measure`] once per sample period (`1 / rate_hz`): the bias
/// random walks advance by one period per call.
#[derive(Clone, Debug)]
pub struct Imu {
    params: ImuParams,
    rng: Pcg64Mcg,
    gyro_bias: Vec3,
    accel_bias: Vec3,
    gyro_sigma: f64,
    gyro_rw_step: f64,
    accel_sigma: f64,
    accel_rw_step: f64,
}

impl Imu {
    /// A new IMU with turn-on biases drawn from `seed`; `params` are validated.
    pub fn new(params: ImuParams, seed: u64) -> Result<Self, SensorError> {
        params.validate()?;
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut uniform3 = |max: f64| {
            let mut v = Vec3::zeros();
            for i in 0..3 {
                v[i] = max * rng.random_range(-1.0..=1.0);
            }
            v
        };
        let gyro_bias = uniform3(params.gyro_turn_on_bias);
        let accel_bias = uniform3(params.accel_turn_on_bias);
        let dt = params.period();
        Ok(Self {
            gyro_sigma: params.gyro_sample_sigma(),
            gyro_rw_step: params.gyro_bias_random_walk * dt.sqrt(),
            accel_sigma: params.accel_sample_sigma(),
            accel_rw_step: params.accel_bias_random_walk * dt.sqrt(),
            params,
            rng,
            gyro_bias,
            accel_bias,
        })
    }

    /// Replaces the current (true) biases: gyro rad/s, accelerometer m/s^2.
    pub fn with_biases(mut self, gyro: Vec3, accel: Vec3) -> Self {
        self.gyro_bias = gyro;
        self.accel_bias = accel;
        self
    }

    /// The parameters.
    pub fn params(&self) -> &ImuParams {
        &self.params
    }

    /// The true gyro bias now, rad/s (for tests and logs; a real IMU does not tell).
    pub fn gyro_bias(&self) -> Vec3 {
        self.gyro_bias
    }

    /// The true accelerometer bias now, m/s^2.
    pub fn accel_bias(&self) -> Vec3 {
        self.accel_bias
    }

    /// Samples the IMU at time `t` (s) for the true body rate `omega_b` (rad/s) and the
    /// true specific force `specific_force_b` (m/s^2, body frame), then advances the bias
    /// random walks by one sample period. Never allocates.
    pub fn measure(&mut self, t: f64, omega_b: &Vec3, specific_force_b: &Vec3) -> ImuSample {
        let r = &mut self.rng;
        // Fixed draw order: gyro white, vibration, gyro walk, accel white, accel walk.
        let n_g = normal3(r);
        let n_vib = normal3(r);
        let w_g = normal3(r);
        let n_a = normal3(r);
        let w_a = normal3(r);
        let gyro = omega_b + self.gyro_bias + n_g * self.gyro_sigma + n_vib * self.params.gyro_vibration_rms;
        let accel = specific_force_b + self.accel_bias + n_a * self.accel_sigma;
        self.gyro_bias += w_g * self.gyro_rw_step;
        self.accel_bias += w_a * self.accel_rw_step;
        ImuSample { t, gyro, accel }
    }
}

#[cfg(test)]
#[allow(clippy::field_reassign_with_default)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_field() {
        // GIVEN the defaults WHEN one field is broken THEN the error names that field.
        assert!(ImuParams::default().validate().is_ok());
        assert!(ImuParams::conservative().validate().is_ok());
        let mut p = ImuParams::default();
        p.rate_hz = 0.0;
        assert_eq!(p.validate().unwrap_err().field, "imu.rate_hz");
        let mut p = ImuParams::default();
        p.gyro_noise_density = f64::NAN;
        assert_eq!(p.validate().unwrap_err().field, "imu.gyro_noise_density");
        let mut p = ImuParams::default();
        p.accel_bias_random_walk = -1.0;
        let e = p.validate().unwrap_err();
        assert_eq!(e.field, "imu.accel_bias_random_walk");
        assert!(e.to_string().contains("imu.accel_bias_random_walk"), "{e}");
        assert!(Imu::new(p, 1).is_err());
    }

    #[test]
    fn defaults_are_the_vehicle_md_values() {
        let p = ImuParams::default();
        assert_eq!(p.rate_hz, 1000.0);
        assert_eq!(p.gyro_noise_density, 5e-4);
        assert_eq!(p.gyro_bias_random_walk, 4e-5);
        assert!((p.gyro_turn_on_bias - 0.017453292519943295).abs() < 1e-15);
        assert_eq!(p.accel_noise_density, 4e-3);
        assert_eq!(p.accel_bias_random_walk, 6e-3);
        assert!((ImuParams::conservative().gyro_vibration_rms - 10f64.to_radians()).abs() < 1e-15);
    }

    #[test]
    fn noiseless_imu_reports_truth_plus_bias() {
        // GIVEN all noise off and known biases WHEN measured THEN gyro = Omega + b_g and
        // accel = f + b_a exactly.
        let p = ImuParams {
            gyro_noise_density: 0.0,
            gyro_bias_random_walk: 0.0,
            gyro_turn_on_bias: 0.0,
            accel_noise_density: 0.0,
            accel_bias_random_walk: 0.0,
            ..ImuParams::default()
        };
        let bg = Vec3::new(0.01, -0.02, 0.03);
        let ba = Vec3::new(0.1, 0.2, -0.3);
        let mut imu = Imu::new(p, 7).unwrap().with_biases(bg, ba);
        let w = Vec3::new(1.0, 2.0, 3.0);
        let f = Vec3::new(0.0, 0.0, 9.81);
        let s = imu.measure(0.5, &w, &f);
        assert_eq!(s.t, 0.5);
        assert_eq!(s.gyro, w + bg);
        assert_eq!(s.accel, f + ba);
    }

    #[test]
    fn turn_on_bias_is_bounded_and_seeded() {
        // GIVEN a 1 deg/s turn-on bound WHEN 200 IMUs are made THEN every bias is within
        // it, the same seed repeats the bias and different seeds differ.
        let p = ImuParams::default();
        let max = p.gyro_turn_on_bias;
        for seed in 0..200 {
            let b = Imu::new(p.clone(), seed).unwrap().gyro_bias();
            assert!(b.amax() <= max, "seed {seed}: {b}");
            assert_eq!(b, Imu::new(p.clone(), seed).unwrap().gyro_bias());
            assert_eq!(Imu::new(p.clone(), seed).unwrap().accel_bias(), Vec3::zeros());
        }
        assert_ne!(
            Imu::new(p.clone(), 1).unwrap().gyro_bias(),
            Imu::new(p, 2).unwrap().gyro_bias()
        );
    }

    #[test]
    fn params_roundtrip_and_refuse_unknown_fields() {
        let p = ImuParams::conservative();
        let s = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<ImuParams>(&s).unwrap(), p);
        // missing fields take the defaults; unknown ones are refused with their name
        let p: ImuParams = toml::from_str("gyro_vibration_rms = 0.1").unwrap();
        assert_eq!(p.gyro_vibration_rms, 0.1);
        assert_eq!(p.rate_hz, 1000.0);
        let e = toml::from_str::<ImuParams>("gyro_noise = 1.0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gyro_noise"), "{e}");
    }
}
