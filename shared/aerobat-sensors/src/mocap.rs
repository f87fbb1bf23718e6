//! Motion capture: 100 Hz pose with noise, latency and caller-scheduled dropouts.

use crate::{non_negative, normal3, positive, SensorError};
use aerobat_math::{finite3, Quat, Vec3};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Tolerance on frame and delivery times, s (absorbs the rounding of a caller's clock).
const TIME_EPS: f64 = 1e-9;

/// Motion-capture model. `Default` is the typical vehicle.md system (0.5 mm, 0.2 deg,
/// 5 ms); [`MocapParams::conservative`] is the upper end of its ranges (1 mm, 0.5 deg,
/// 10 ms).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MocapParams {
    /// Frame rate, Hz (vehicle.md: 100 Hz).
    pub rate_hz: f64,
    /// Latency: a frame taken at `t` is delivered at `t + latency`, s (vehicle.md: 5-10 ms).
    pub latency: f64,
    /// Position noise standard deviation per axis, m (vehicle.md: 0.5 mm, 1 mm
    /// conservative).
    pub position_sigma: f64,
    /// Attitude noise standard deviation per body axis of the small error rotation, rad
    /// (vehicle.md: 0.2-0.5 deg).
    pub attitude_sigma: f64,
}

impl Default for MocapParams {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            latency: 0.005,
            position_sigma: 0.5e-3,
            attitude_sigma: 0.2f64.to_radians(),
        }
    }
}

impl MocapParams {
    /// The upper end of the vehicle.md ranges: 1 mm, 0.5 deg, 10 ms latency.
    pub fn conservative() -> Self {
        Self {
            latency: 0.010,
            position_sigma: 1e-3,
            attitude_sigma: 0.5f64.to_radians(),
            ..Self::default()
        }
    }

    /// Frame period `1 / rate_hz`, s.
    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SensorError> {
        positive("mocap.rate_hz", self.rate_hz)?;
        non_negative("mocap.latency", self.latency)?;
        if self.latency * self.rate_hz > 1000.0 {
            return Err(SensorError::new(
                "mocap.latency",
                format!(
                    "{} s is more than 1000 frames at {} Hz",
                    self.latency, self.rate_hz
                ),
            ));
        }
        non_negative("mocap.position_sigma", self.position_sigma)?;
        non_negative("mocap.attitude_sigma", self.attitude_sigma)?;
        Ok(())
    }
}

/// One motion-capture frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MocapSample {
    /// Time the frame was *taken* (not delivered), s.
    pub t: f64,
    /// Measured position, m (inertial, z up).
    pub pos: Vec3,
    /// Measured attitude (Eq. 1 convention, unit norm).
    pub q: Quat,
}

impl MocapSample {
    /// True when the time, position and quaternion are finite.
    pub fn is_finite(&self) -> bool {
        self.t.is_finite() && finite3(&self.pos) && self.q.is_finite()
    }
}

/// A seeded motion-capture system.
///
/// Offer it the true pose every simulation step with [`MotionCapture::observe`]; it takes
/// a frame on its own 100 Hz grid (starting at the first offered time) and queues it.
/// [`MotionCapture::poll`] hands out queued frames once their latency has passed, oldest
/// first. Frames taken inside a scheduled dropout are lost (their noise is still drawn,
/// so a dropout does not change the noise of later frames). The queue is allocated once
/// (`ceil(latency * rate_hz) + 2` frames); when a caller never polls, the oldest frame is
/// overwritten and counted in [`MotionCapture::frames_lost`].
#[derive(Clone, Debug)]
pub struct MotionCapture {
    params: MocapParams,
    rng: Pcg64Mcg,
    first_frame: Option<f64>,
    next_index: u64,
    queue: VecDeque<MocapSample>,
    capacity: usize,
    dropouts: Vec<(f64, f64)>,
    taken: u64,
    lost: u64,
}

impl MotionCapture {
    /// A new system with noise drawn from `seed`; `params` are validated.
    pub fn new(params: MocapParams, seed: u64) -> Result<Self, SensorError> {
        params.validate()?;
        let capacity = (params.latency * params.rate_hz).ceil() as usize + 2;
        Ok(Self {
            params,
            rng: Pcg64Mcg::seed_from_u64(seed),
            first_frame: None,
            next_index: 0,
            queue: VecDeque::with_capacity(capacity),
            capacity,
            dropouts: Vec::new(),
            taken: 0,
            lost: 0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &MocapParams {
        &self.params
    }

    /// Loses every frame taken at a time in `[start, start + duration)` (s).
    pub fn schedule_dropout(&mut self, start: f64, duration: f64) -> Result<(), SensorError> {
        if !start.is_finite() {
            return Err(SensorError::new(
                "dropout.start",
                format!("must be finite, got {start}"),
            ));
        }
        positive("dropout.duration", duration)?;
        self.dropouts.push((start, start + duration));
        Ok(())
    }

    /// True when a frame taken at `t` (s) falls in a scheduled dropout.
    pub fn in_dropout(&self, t: f64) -> bool {
        self.dropouts.iter().any(|&(a, b)| t >= a && t < b)
    }

    /// Frames taken so far (delivered, queued or lost), count.
    pub fn frames_taken(&self) -> u64 {
        self.taken
    }

    /// Frames lost to dropouts or queue overrun, count.
    pub fn frames_lost(&self) -> u64 {
        self.lost
    }

    /// Offers the true position `pos` (m) and attitude `q` at time `t` (s). When a frame is
    /// due (`t` has reached the next point of the frame grid) a noisy frame stamped `t` is
    /// taken and queued for delivery at `t + latency`. Returns whether a frame was taken
    /// (also when a dropout lost it). Non-finite truth takes no frame.
    pub fn observe(&mut self, t: f64, pos: &Vec3, q: &Quat) -> bool {
        if !(t.is_finite() && finite3(pos) && q.is_finite()) {
            return false;
        }
        let period = self.params.period();
        let t0 = *self.first_frame.get_or_insert(t);
        if t + TIME_EPS < t0 + self.next_index as f64 * period {
            return false;
        }
        // Next grid point strictly after t (a caller slower than the frame rate gets one
        // frame per call).
        self.next_index = ((t - t0) / period + TIME_EPS).floor() as u64 + 1;
        self.taken += 1;
        let n_p = normal3(&mut self.rng);
        let n_q = normal3(&mut self.rng) * self.params.attitude_sigma;
        if self.in_dropout(t) {
            self.lost += 1;
            return true;
        }
        let angle = n_q.norm();
        let err = if angle > 0.0 {
            Quat::from_axis_angle(&(n_q / angle), angle)
        } else {
            Quat::IDENTITY
        };
        let sample = MocapSample {
            t,
            pos: pos + n_p * self.params.position_sigma,
            q: (err * *q).normalized(),
        };
        if self.queue.len() == self.capacity {
            self.queue.pop_front();
            self.lost += 1;
        }
        self.queue.push_back(sample);
        true
    }

    /// The oldest queued frame whose delivery time `t + latency` has come by `now` (s).
    pub fn poll(&mut self, now: f64) -> Option<MocapSample> {
        match self.queue.front() {
            Some(s) if s.t + self.params.latency <= now + TIME_EPS => self.queue.pop_front(),
            _ => None,
        }
    }

    /// Frames queued and not yet delivered, count.
    pub fn pending(&self) -> usize {
        self.queue.len()
    }
}

#[cfg(test)]
#[allow(clippy::field_reassign_with_default)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_field() {
        assert!(MocapParams::default().validate().is_ok());
        assert!(MocapParams::conservative().validate().is_ok());
        let mut p = MocapParams::default();
        p.latency = -0.001;
        assert_eq!(p.validate().unwrap_err().field, "mocap.latency");
        let mut p = MocapParams::default();
        p.attitude_sigma = f64::INFINITY;
        assert_eq!(p.validate().unwrap_err().field, "mocap.attitude_sigma");
        let mut p = MocapParams::default();
        p.rate_hz = -100.0;
        assert_eq!(p.validate().unwrap_err().field, "mocap.rate_hz");
        let mut m = MotionCapture::new(MocapParams::default(), 0).unwrap();
        assert_eq!(
            m.schedule_dropout(1.0, 0.0).unwrap_err().field,
            "dropout.duration"
        );
        assert_eq!(
            m.schedule_dropout(f64::NAN, 1.0).unwrap_err().field,
            "dropout.start"
        );
    }

    #[test]
    fn params_roundtrip() {
        let p = MocapParams::conservative();
        let s = toml::to_string(&p).unwrap();
        assert_eq!(toml::from_str::<MocapParams>(&s).unwrap(), p);
        assert!(toml::from_str::<MocapParams>("latncy = 0.1")
            .unwrap_err()
            .to_string()
            .contains("latncy"));
    }
}
