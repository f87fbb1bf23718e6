//! Analytic references with exact derivatives (oracles for the closed-loop tests) and
//! the shipped vehicle files.
#![allow(dead_code)]

use aerobat_flight::{Reference, VehicleConfig};
use aerobat_math::{FlatOutput, Vec3};

/// A shipped vehicle file, `config/vehicles/<name>.toml`.
pub fn shipped(name: &str) -> VehicleConfig {
    let path = format!("{}/../../config/vehicles/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    VehicleConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

pub fn variable_pitch() -> VehicleConfig {
    shipped("acl-variable-pitch")
}

pub fn fixed_pitch() -> VehicleConfig {
    shipped("acl-fixed-pitch")
}

/// Hover-to-hover along a straight line with the 9th-order polynomial of Eqs. 23-24
/// (position given, first four derivatives zero at both ends):
/// `s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9`, `tau = t / t_f`.
pub struct SmoothStep {
    pub from: Vec3,
    pub to: Vec3,
    pub t_f: f64,
    pub sigma: f64,
}

impl SmoothStep {
    pub fn new(from: Vec3, to: Vec3, t_f: f64) -> Self {
        Self {
            from,
            to,
            t_f,
            sigma: 1.0,
        }
    }
}

/// `s` and its first four derivatives with respect to `tau`, for `tau` in [0, 1].
pub fn smooth_step(tau: f64) -> [f64; 5] {
    const C: [(i32, f64); 5] = [(5, 126.0), (6, -420.0), (7, 540.0), (8, -315.0), (9, 70.0)];
    let tau = tau.clamp(0.0, 1.0);
    let mut out = [0.0; 5];
    for (n, o) in out.iter_mut().enumerate() {
        for (k, c) in C {
            // d^n/dtau^n tau^k = k! / (k - n)! tau^(k - n)
            let falling: f64 = (0..n as i32).map(|j| (k - j) as f64).product();
            *o += c * falling * tau.powi(k - n as i32);
        }
    }
    out
}

impl Reference for SmoothStep {
    fn sample(&self, t: f64) -> FlatOutput {
        let s = smooth_step(t / self.t_f);
        let d = self.to - self.from;
        let scale = |n: i32| d * s[n as usize] / self.t_f.powi(n);
        FlatOutput {
            t,
            pos: self.from + d * s[0],
            vel: scale(1),
            acc: scale(2),
            jerk: scale(3),
            snap: scale(4),
            yaw: 0.0,
            yaw_rate: 0.0,
            yaw_acc: 0.0,
            sigma: self.sigma,
        }
    }
    fn duration(&self) -> f64 {
        self.t_f
    }
}

/// A horizontal circle of radius `radius` (m) about `centre` at `rate` (rad/s), heading
/// `yaw = yaw_rate t`; derivatives exact (trig functions).
pub struct Circle {
    pub centre: Vec3,
    pub radius: f64,
    pub rate: f64,
    pub yaw_rate: f64,
    pub duration: f64,
}

impl Reference for Circle {
    fn sample(&self, t: f64) -> FlatOutput {
        let (r, w) = (self.radius, self.rate);
        let (s, c) = (w * t).sin_cos();
        FlatOutput {
            t,
            pos: self.centre + Vec3::new(r * c, r * s, 0.0),
            vel: Vec3::new(-r * w * s, r * w * c, 0.0),
            acc: Vec3::new(-r * w * w * c, -r * w * w * s, 0.0),
            jerk: Vec3::new(r * w.powi(3) * s, -r * w.powi(3) * c, 0.0),
            snap: Vec3::new(r * w.powi(4) * c, r * w.powi(4) * s, 0.0),
            yaw: self.yaw_rate * t,
            yaw_rate: self.yaw_rate,
            yaw_acc: 0.0,
            sigma: 1.0,
        }
    }
    fn duration(&self) -> f64 {
        self.duration
    }
}
