//! The flat outputs of Sec. III: position, yaw and their derivatives at one instant.

use crate::Vec3;
use serde::{Deserialize, Serialize};

/// One sample of the reference: the four flat outputs `x, y, z, psi` (Sec. III) and the
/// derivatives the controller and the dynamics inversion need, plus the upright/inverted
/// command `sigma` (Sec. III, Eq. 11).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlatOutput {
    /// Time of the sample on the trajectory clock, s.
    pub t: f64,
    /// Position `r_d^i`, m (inertial, z up).
    pub pos: Vec3,
    /// Velocity, m/s.
    pub vel: Vec3,
    /// Acceleration, m/s^2.
    pub acc: Vec3,
    /// Jerk, m/s^3.
    pub jerk: Vec3,
    /// Snap, m/s^4.
    pub snap: Vec3,
    /// Yaw angle `psi_d`, rad.
    pub yaw: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Yaw acceleration, rad/s^2.
    pub yaw_acc: f64,
    /// Upright (+1) or inverted (-1) command `sigma_d` (Eq. 11).
    pub sigma: f64,
}

impl FlatOutput {
    /// This sample's time, position, velocity and yaw with the feed-forward terms
    /// (acceleration, jerk, snap, yaw rate and acceleration, sigma) of `ahead`: the
    /// reference a position loop flies when its feed-forward leads the actuator lag.
    pub fn with_feedforward_of(&self, ahead: &FlatOutput) -> Self {
        Self {
            acc: ahead.acc,
            jerk: ahead.jerk,
            snap: ahead.snap,
            yaw_rate: ahead.yaw_rate,
            yaw_acc: ahead.yaw_acc,
            sigma: ahead.sigma,
            ..*self
        }
    }

    /// This sample held as a hover at time `t` (s): its position, heading and sigma with
    /// every derivative zero (what a path flies past its end).
    pub fn held_at(&self, t: f64) -> Self {
        Self {
            t,
            yaw: self.yaw,
            sigma: self.sigma,
            ..Self::hover(self.pos, self.yaw)
        }
    }

    /// The sample at time `t` (s) of a path of `duration` s that `sample` evaluates on
    /// `[0, duration]`: past the end, the end sample held as a hover ([`FlatOutput::held_at`]).
    /// The one rule every flier of a planned path uses (the stack's controller and the
    /// in-process simulator), so their references agree bit for bit.
    pub fn along(sample: impl Fn(f64) -> Self, duration: f64, t: f64) -> Self {
        if t <= duration {
            sample(t)
        } else {
            sample(duration).held_at(t)
        }
    }

    /// A hover sample at `pos` (m) with heading `yaw` (rad), upright.
    pub fn hover(pos: Vec3, yaw: f64) -> Self {
        Self {
            t: 0.0,
            pos,
            vel: Vec3::zeros(),
            acc: Vec3::zeros(),
            jerk: Vec3::zeros(),
            snap: Vec3::zeros(),
            yaw,
            yaw_rate: 0.0,
            yaw_acc: 0.0,
            sigma: 1.0,
        }
    }

    /// True when every field is finite and `sigma` is exactly +1 or -1.
    pub fn is_valid(&self) -> bool {
        use crate::finite3;
        self.t.is_finite()
            && finite3(&self.pos)
            && finite3(&self.vel)
            && finite3(&self.acc)
            && finite3(&self.jerk)
            && finite3(&self.snap)
            && self.yaw.is_finite()
            && self.yaw_rate.is_finite()
            && self.yaw_acc.is_finite()
            && (self.sigma == 1.0 || self.sigma == -1.0)
    }
}
