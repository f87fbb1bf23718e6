//! A solved trajectory: segment times, per-axis coefficients, sigma per segment.

use crate::poly::{eval_derivs, NCOEF};
use aerobat_math::{FlatOutput, Vec3};
use serde::{Deserialize, Serialize};

/// Index of the yaw axis in [`Segment::coeffs`].
pub const YAW: usize = 3;

/// One polynomial piece.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Start time on the trajectory clock, s.
    pub start: f64,
    /// Duration `T`, s.
    pub duration: f64,
    /// Monomial coefficients in normalised time `tau = (t - start) / T` for x, y, z (m)
    /// and yaw (rad): `coeffs[axis][i]` multiplies `tau^i`.
    pub coeffs: [[f64; NCOEF]; 4],
    /// Upright (+1) or inverted (-1) command on this segment.
    pub sigma: f64,
}

/// Piecewise 9th-order polynomial reference for `x, y, z, psi` sharing segment times
/// (Sec. IV), sampled by the controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// The pieces in time order, contiguous from t = 0.
    pub segments: Vec<Segment>,
}

impl Trajectory {
    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        self.segments.last().map_or(0.0, |s| s.start + s.duration)
    }

    /// Segment durations, s.
    pub fn segment_times(&self) -> Vec<f64> {
        self.segments.iter().map(|s| s.duration).collect()
    }

    /// Index of the segment that holds `t` (clamped to the first and last).
    pub fn segment_at(&self, t: f64) -> usize {
        let n = self.segments.len();
        // binary search on start times
        let (mut lo, mut hi) = (0usize, n);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.segments[mid].start <= t {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// The flat outputs and their derivatives at `t` (s). Before 0 and after the end the
    /// end states are held (position and yaw; derivatives as at the end points).
    pub fn sample(&self, t: f64) -> FlatOutput {
        let i = self.segment_at(t);
        self.sample_segment(i, t)
    }

    /// As [`Trajectory::sample`], on segment `i` (the caller knows which).
    pub fn sample_segment(&self, i: usize, t: f64) -> FlatOutput {
        let s = &self.segments[i];
        let tau = ((t - s.start) / s.duration).clamp(0.0, 1.0);
        let inv = 1.0 / s.duration;
        let mut d = [[0.0; 5]; 4];
        for (ax, out) in d.iter_mut().enumerate() {
            *out = eval_derivs(&s.coeffs[ax], tau);
            let mut f = 1.0;
            for v in out.iter_mut() {
                *v *= f;
                f *= inv;
            }
        }
        let v3 = |k: usize| Vec3::new(d[0][k], d[1][k], d[2][k]);
        FlatOutput {
            t,
            pos: v3(0),
            vel: v3(1),
            acc: v3(2),
            jerk: v3(3),
            snap: v3(4),
            yaw: d[YAW][0],
            yaw_rate: d[YAW][1],
            yaw_acc: d[YAW][2],
            sigma: s.sigma,
        }
    }
}
