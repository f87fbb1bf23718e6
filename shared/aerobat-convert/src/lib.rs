//! # aerobat-convert
//!
//! The conversions between the bus payloads of `aerobat-messages` and the library types
//! of the algorithms: the sensor models (`aerobat-sensors`), the plant (`aerobat-model`),
//! the filter (`aerobat-estimator`), the planner (`aerobat-planner`) and the controller
//! (`aerobat-control`).
//!
//! The message crate holds the wire types and their validation only, so it depends on
//! none of the algorithms; the algorithms know nothing of the bus. Their users (the
//! service cores of `aerobat-nodes`, the figures of `aerobat-plot`, the recorder's view
//! and the command line) convert through the extension traits here, one per payload:
//! bring them into scope with `use aerobat_convert::prelude::*;` and call them as the
//! payload's own functions (`Trajectory::from_planner(..)`, `estimate.to_control_state()`).
//!
//! Every conversion copies numbers as they are (no unit change, no normalisation), so a
//! round trip gives back the value it started from.

#![warn(missing_docs)]

use aerobat_messages::{
    arr3, ns_to_s, quat, s_to_ns, vec3, write_text, AttitudeCommand, Header, Imu, MessageError,
    MissionRequest, MissionWaypoint, MocapPose, MotorCommand, SimTruth, StateEstimate, Trajectory,
    TrajectorySegment, ATTITUDE_MODE_FLY, ESTIMATE_COASTING, ESTIMATE_DIVERGED, ESTIMATE_OK,
    ESTIMATE_UNINITIALISED, MAX_MISSION_SEGMENTS, MAX_SEGMENTS, MAX_WAYPOINTS, NAME_LEN, TIMING_FIXED,
    TIMING_MINIMUM_TIME,
};

/// Every conversion trait, for `use aerobat_convert::prelude::*;`.
pub mod prelude {
    pub use crate::{
        AttitudeCommandConv, ImuConv, MissionRequestConv, MissionWaypointConv, MocapPoseConv,
        MotorCommandConv, SimTruthConv, StateEstimateConv, TrajectoryConv,
    };
}

fn flag(b: bool) -> u8 {
    u8::from(b)
}

// ---------------------------------------------------------------------------------------
// Sensors and plant (the simulator and the estimator)

/// [`Imu`] to and from the IMU model's sample.
pub trait ImuConv: Sized {
    /// From a sensor-model sample (its time `t` is not copied: the header's stamp is the
    /// caller's).
    fn from_sample(header: Header, s: &aerobat_sensors::ImuSample) -> Self;
    /// As a sensor sample with `t` = the stamp in seconds.
    fn to_sample(&self) -> aerobat_sensors::ImuSample;
}

impl ImuConv for Imu {
    fn from_sample(header: Header, s: &aerobat_sensors::ImuSample) -> Self {
        Self::new(header, &s.gyro, &s.accel)
    }

    fn to_sample(&self) -> aerobat_sensors::ImuSample {
        aerobat_sensors::ImuSample {
            t: ns_to_s(self.header.stamp_ns),
            gyro: vec3(&self.gyro),
            accel: vec3(&self.accel),
        }
    }
}

/// [`MocapPose`] to and from the motion-capture model's frame.
pub trait MocapPoseConv: Sized {
    /// From a sensor-model frame: `measured_ns` from its `t` (s).
    fn from_sample(header: Header, s: &aerobat_sensors::MocapSample) -> Self;
    /// As a sensor frame with `t` = `measured_ns` in seconds.
    fn to_sample(&self) -> aerobat_sensors::MocapSample;
}

impl MocapPoseConv for MocapPose {
    fn from_sample(header: Header, s: &aerobat_sensors::MocapSample) -> Self {
        Self::new(header, s_to_ns(s.t), &s.pos, &s.q)
    }

    fn to_sample(&self) -> aerobat_sensors::MocapSample {
        aerobat_sensors::MocapSample {
            t: ns_to_s(self.measured_ns),
            pos: vec3(&self.position),
            q: quat(&self.q),
        }
    }
}

/// [`SimTruth`] to and from the plant's state.
pub trait SimTruthConv: Sized {
    /// From the plant state (its `t` is not copied) and the ground-contact flag.
    fn from_plant(header: Header, s: &aerobat_model::PlantState, landed: bool) -> Self;
    /// As a plant state with `t` = the stamp in seconds.
    fn to_plant(&self) -> aerobat_model::PlantState;
}

impl SimTruthConv for SimTruth {
    fn from_plant(header: Header, s: &aerobat_model::PlantState, landed: bool) -> Self {
        Self {
            header,
            pos: arr3(&s.pos),
            vel: arr3(&s.vel),
            q: s.q.to_array(),
            omega: arr3(&s.omega),
            thrust: s.thrust,
            landed: flag(landed),
            pad: [0; 7],
        }
    }

    fn to_plant(&self) -> aerobat_model::PlantState {
        aerobat_model::PlantState {
            t: ns_to_s(self.header.stamp_ns),
            pos: vec3(&self.pos),
            vel: vec3(&self.vel),
            q: quat(&self.q),
            omega: vec3(&self.omega),
            thrust: self.thrust,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Estimator

/// [`StateEstimate`] to and from the filter's estimate, and to the controller's state.
pub trait StateEstimateConv: Sized {
    /// From the filter's estimate and health.
    fn from_estimate(
        header: Header,
        e: &aerobat_estimator::Estimate,
        h: &aerobat_estimator::EstimatorHealth,
    ) -> Self;
    /// As the filter's estimate type (`t` = the stamp in seconds).
    fn to_estimate(&self) -> aerobat_estimator::Estimate;
    /// The state the position loop feeds back.
    fn to_control_state(&self) -> aerobat_control::StateEstimate;
    /// The filter status, `None` for a code out of range.
    fn status(&self) -> Option<aerobat_estimator::Status>;
}

impl StateEstimateConv for StateEstimate {
    fn from_estimate(
        header: Header,
        e: &aerobat_estimator::Estimate,
        h: &aerobat_estimator::EstimatorHealth,
    ) -> Self {
        use aerobat_estimator::Status;
        Self {
            header,
            pos: arr3(&e.pos),
            vel: arr3(&e.vel),
            q: e.q.to_array(),
            omega: arr3(&e.omega),
            gyro_bias: arr3(&e.gyro_bias),
            accel_bias: arr3(&e.accel_bias),
            pos_var: arr3(&e.pos_var),
            vel_var: arr3(&e.vel_var),
            att_var: arr3(&e.att_var),
            gyro_bias_var: arr3(&e.gyro_bias_var),
            accel_bias_var: arr3(&e.accel_bias_var),
            time_since_mocap: h.time_since_mocap.unwrap_or(-1.0),
            fused: h.fused,
            rejected: h.rejected,
            consecutive_rejected: h.consecutive_rejected,
            status: match h.status {
                Status::Uninitialised => ESTIMATE_UNINITIALISED,
                Status::Ok => ESTIMATE_OK,
                Status::Coasting => ESTIMATE_COASTING,
                Status::Diverged => ESTIMATE_DIVERGED,
            },
            pad: [0; 3],
        }
    }

    fn to_estimate(&self) -> aerobat_estimator::Estimate {
        aerobat_estimator::Estimate {
            t: ns_to_s(self.header.stamp_ns),
            pos: vec3(&self.pos),
            vel: vec3(&self.vel),
            q: quat(&self.q),
            omega: vec3(&self.omega),
            gyro_bias: vec3(&self.gyro_bias),
            accel_bias: vec3(&self.accel_bias),
            pos_var: vec3(&self.pos_var),
            vel_var: vec3(&self.vel_var),
            att_var: vec3(&self.att_var),
            gyro_bias_var: vec3(&self.gyro_bias_var),
            accel_bias_var: vec3(&self.accel_bias_var),
        }
    }

    fn to_control_state(&self) -> aerobat_control::StateEstimate {
        aerobat_control::StateEstimate {
            pos: vec3(&self.pos),
            vel: vec3(&self.vel),
            q: quat(&self.q),
            omega: vec3(&self.omega),
        }
    }

    fn status(&self) -> Option<aerobat_estimator::Status> {
        use aerobat_estimator::Status;
        Some(match self.status {
            ESTIMATE_UNINITIALISED => Status::Uninitialised,
            ESTIMATE_OK => Status::Ok,
            ESTIMATE_COASTING => Status::Coasting,
            ESTIMATE_DIVERGED => Status::Diverged,
            _ => return None,
        })
    }
}

// ---------------------------------------------------------------------------------------
// Planner

/// [`Trajectory`] to and from the planner's trajectory.
pub trait TrajectoryConv: Sized {
    /// Fill in place from a planned trajectory (headers and ids untouched; unused
    /// segment slots zeroed). Fails, leaving `self` unchanged, when the plan has no
    /// segment or more than [`MAX_SEGMENTS`], or does not pass [`Trajectory::validate`].
    fn fill_from_planner(&mut self, t: &aerobat_planner::Trajectory) -> Result<(), MessageError>;
    /// A message from a planned trajectory (see [`TrajectoryConv::fill_from_planner`]);
    /// `start_ns` is the stack time at which trajectory time 0 is flown, ns.
    fn from_planner(
        header: Header,
        trajectory_id: u64,
        request_id: u64,
        start_ns: u64,
        t: &aerobat_planner::Trajectory,
    ) -> Result<Self, MessageError>;
    /// As the planner's trajectory (validated first).
    fn to_planner(&self) -> Result<aerobat_planner::Trajectory, MessageError>;
}

impl TrajectoryConv for Trajectory {
    fn fill_from_planner(&mut self, t: &aerobat_planner::Trajectory) -> Result<(), MessageError> {
        let n = t.segments.len();
        if n > MAX_SEGMENTS {
            return Err(MessageError::too_many("Trajectory", "segments", n, MAX_SEGMENTS));
        }
        if n == 0 {
            return Err(MessageError::out_of_range(
                "Trajectory",
                "segment_count",
                0,
                "1..=64 (MAX_SEGMENTS)",
            ));
        }
        let mut segs = [TrajectorySegment::ZERO; MAX_SEGMENTS];
        for (dst, src) in segs.iter_mut().zip(&t.segments) {
            *dst = TrajectorySegment {
                start: src.start,
                duration: src.duration,
                coeffs: src.coeffs,
                sigma: src.sigma,
            };
        }
        // Validate the candidate before touching `self`.
        let probe = Trajectory {
            segments: segs,
            segment_count: n as u32,
            pad: [0; 4],
            ..*self
        };
        probe.validate()?;
        self.segments = segs;
        self.segment_count = n as u32;
        self.pad = [0; 4];
        Ok(())
    }

    fn from_planner(
        header: Header,
        trajectory_id: u64,
        request_id: u64,
        start_ns: u64,
        t: &aerobat_planner::Trajectory,
    ) -> Result<Self, MessageError> {
        let mut m = Trajectory {
            header,
            trajectory_id,
            request_id,
            start_ns,
            ..Default::default()
        };
        m.fill_from_planner(t)?;
        Ok(m)
    }

    fn to_planner(&self) -> Result<aerobat_planner::Trajectory, MessageError> {
        self.validate()?;
        Ok(aerobat_planner::Trajectory {
            segments: self
                .used_segments()
                .iter()
                .map(|s| aerobat_planner::Segment {
                    start: s.start,
                    duration: s.duration,
                    coeffs: s.coeffs,
                    sigma: s.sigma,
                })
                .collect(),
        })
    }
}

/// [`MissionWaypoint`] to and from a mission file's waypoint.
pub trait MissionWaypointConv: Sized {
    /// From a mission-file waypoint.
    fn from_planner(w: &aerobat_planner::Waypoint) -> Self;
    /// As a mission-file waypoint.
    fn to_planner(&self) -> aerobat_planner::Waypoint;
}

impl MissionWaypointConv for MissionWaypoint {
    fn from_planner(w: &aerobat_planner::Waypoint) -> Self {
        let att = w.attitude.unwrap_or(aerobat_planner::AttitudeConstraint {
            roll_deg: 0.0,
            pitch_deg: 0.0,
            specific_thrust: 0.0,
        });
        Self {
            position: w.position,
            yaw_deg: w.yaw_deg.unwrap_or(0.0),
            velocity: w.velocity.unwrap_or_default(),
            acceleration: w.acceleration.unwrap_or_default(),
            jerk: w.jerk.unwrap_or_default(),
            snap: w.snap.unwrap_or_default(),
            roll_deg: att.roll_deg,
            pitch_deg: att.pitch_deg,
            specific_thrust: att.specific_thrust,
            has_yaw: flag(w.yaw_deg.is_some()),
            has_velocity: flag(w.velocity.is_some()),
            has_acceleration: flag(w.acceleration.is_some()),
            has_jerk: flag(w.jerk.is_some()),
            has_snap: flag(w.snap.is_some()),
            has_attitude: flag(w.attitude.is_some()),
            free_fall: flag(w.free_fall),
            sigma: w.sigma.unwrap_or(0),
        }
    }

    fn to_planner(&self) -> aerobat_planner::Waypoint {
        let opt = |has: u8, v: [f64; 3]| (has == 1).then_some(v);
        aerobat_planner::Waypoint {
            position: self.position,
            yaw_deg: (self.has_yaw == 1).then_some(self.yaw_deg),
            velocity: opt(self.has_velocity, self.velocity),
            acceleration: opt(self.has_acceleration, self.acceleration),
            jerk: opt(self.has_jerk, self.jerk),
            snap: opt(self.has_snap, self.snap),
            attitude: (self.has_attitude == 1).then_some(aerobat_planner::AttitudeConstraint {
                roll_deg: self.roll_deg,
                pitch_deg: self.pitch_deg,
                specific_thrust: self.specific_thrust,
            }),
            free_fall: self.free_fall == 1,
            sigma: (self.sigma != 0).then_some(self.sigma),
        }
    }
}

/// [`MissionRequest`] to and from a mission.
pub trait MissionRequestConv: Sized {
    /// From a mission (its waypoints, `[timing]` table and name; the vehicle and the
    /// description are not carried). Fails with more than [`MAX_WAYPOINTS`] waypoints,
    /// fewer than 2, per-segment lists whose length is not one per segment, a name longer
    /// than 63 bytes, or values the message cannot hold.
    fn from_mission(
        header: Header,
        request_id: u64,
        m: &aerobat_planner::Mission,
    ) -> Result<Self, MessageError>;
    /// As a mission (validated first; the planner still checks the mission itself).
    fn to_mission(&self) -> Result<aerobat_planner::Mission, MessageError>;
}

impl MissionRequestConv for MissionRequest {
    fn from_mission(
        header: Header,
        request_id: u64,
        m: &aerobat_planner::Mission,
    ) -> Result<Self, MessageError> {
        const M: &str = "MissionRequest";
        let n = m.waypoints.len();
        if n > MAX_WAYPOINTS {
            return Err(MessageError::too_many(M, "waypoints", n, MAX_WAYPOINTS));
        }
        if n < 2 {
            return Err(MessageError::out_of_range(
                M,
                "waypoint_count",
                n,
                "2..=32 (MAX_WAYPOINTS)",
            ));
        }
        let mut r = MissionRequest {
            header,
            request_id,
            ..Default::default()
        };
        r.waypoint_count = n as u32;
        for (dst, w) in r.waypoints.iter_mut().zip(&m.waypoints) {
            *dst = MissionWaypoint::from_planner(w);
        }
        let t = &m.timing;
        r.timing_mode = match t.mode {
            aerobat_planner::TimingMode::MinimumTime => TIMING_MINIMUM_TIME,
            aerobat_planner::TimingMode::Fixed => TIMING_FIXED,
        };
        let list = |field: &'static str, v: &Option<Vec<f64>>, dst: &mut [f64; MAX_MISSION_SEGMENTS]| match v
        {
            None => Ok(0u32),
            Some(v) if v.len() == n - 1 => {
                dst[..v.len()].copy_from_slice(v);
                Ok(v.len() as u32)
            }
            Some(v) => Err(MessageError::invalid(
                M,
                field,
                format!("{} entries for {} segments (one per segment)", v.len(), n - 1),
            )),
        };
        r.segment_times_count = list("segment_times", &t.segment_times, &mut r.segment_times)?;
        r.initial_times_count = list("initial_times", &t.initial_times, &mut r.initial_times)?;
        let f = |v: Option<f64>| (flag(v.is_some()), v.unwrap_or(0.0));
        (r.has_tolerance, r.tolerance) = f(t.tolerance);
        (r.has_min_segment_time, r.min_segment_time) = f(t.min_segment_time);
        (r.has_max_total_time, r.max_total_time) = f(t.max_total_time);
        (r.has_thrust_margin, r.thrust_margin) = f(t.thrust_margin);
        let count = |field: &'static str, v: Option<usize>| match v {
            None => Ok((0, 0)),
            Some(x) => u32::try_from(x)
                .map(|x| (1, x))
                .map_err(|_| MessageError::out_of_range(M, field, x, "<= 4294967295")),
        };
        (r.has_max_iterations, r.max_iterations) = count("max_iterations", t.max_iterations)?;
        (r.has_samples_per_segment, r.samples_per_segment) =
            count("samples_per_segment", t.samples_per_segment)?;
        if let Some(name) = &m.name {
            if !write_text(&mut r.name, name) {
                return Err(MessageError::too_many(M, "name", name.len(), NAME_LEN - 1));
            }
        }
        r.validate()?;
        Ok(r)
    }

    fn to_mission(&self) -> Result<aerobat_planner::Mission, MessageError> {
        self.validate()?;
        let list =
            |count: u32, v: &[f64; MAX_MISSION_SEGMENTS]| (count > 0).then(|| v[..count as usize].to_vec());
        let f = |has: u8, v: f64| (has == 1).then_some(v);
        let timing = aerobat_planner::Timing {
            mode: if self.timing_mode == TIMING_FIXED {
                aerobat_planner::TimingMode::Fixed
            } else {
                aerobat_planner::TimingMode::MinimumTime
            },
            segment_times: list(self.segment_times_count, &self.segment_times),
            tolerance: f(self.has_tolerance, self.tolerance),
            max_iterations: (self.has_max_iterations == 1).then_some(self.max_iterations as usize),
            samples_per_segment: (self.has_samples_per_segment == 1)
                .then_some(self.samples_per_segment as usize),
            min_segment_time: f(self.has_min_segment_time, self.min_segment_time),
            max_total_time: f(self.has_max_total_time, self.max_total_time),
            initial_times: list(self.initial_times_count, &self.initial_times),
            thrust_margin: f(self.has_thrust_margin, self.thrust_margin),
            // not carried by the fixed-size message: the planner's `thrust_check` decides
            thrust_check: None,
        };
        let name = self.name();
        Ok(aerobat_planner::Mission {
            name: (!name.is_empty()).then(|| name.to_string()),
            description: None,
            vehicle: None,
            timing,
            waypoints: self
                .used_waypoints()
                .iter()
                .map(MissionWaypoint::to_planner)
                .collect(),
            waypoint_lines: vec![],
        })
    }
}

// ---------------------------------------------------------------------------------------
// Controller

/// [`AttitudeCommand`] to and from the position loop's output.
pub trait AttitudeCommandConv: Sized {
    /// From the position loop's output (mode `ATTITUDE_MODE_FLY`).
    fn from_control(header: Header, a: &aerobat_control::AttitudeCommand) -> Self;
    /// As the attitude loop's input.
    fn to_control(&self) -> aerobat_control::AttitudeCommand;
}

impl AttitudeCommandConv for AttitudeCommand {
    fn from_control(header: Header, a: &aerobat_control::AttitudeCommand) -> Self {
        Self {
            header,
            q_d: a.q_d.to_array(),
            omega_d: arr3(&a.omega_d),
            f_total: a.f_total,
            sigma: a.sigma,
            held: flag(a.held),
            mode: ATTITUDE_MODE_FLY,
            pad: [0; 6],
        }
    }

    fn to_control(&self) -> aerobat_control::AttitudeCommand {
        aerobat_control::AttitudeCommand {
            q_d: quat(&self.q_d),
            omega_d: vec3(&self.omega_d),
            f_total: self.f_total,
            sigma: self.sigma,
            held: self.held == 1,
        }
    }
}

/// [`MotorCommand`] to and from the attitude loop's output.
pub trait MotorCommandConv: Sized {
    /// From the attitude loop's output (thrusts in N), the arming state and the
    /// failsafe code (`FAILSAFE_*`).
    fn from_control(header: Header, m: &aerobat_control::MotorCommand, armed: bool, failsafe: u8) -> Self;
    /// As the attitude loop's output type (thrusts and the saturation flag).
    fn to_control(&self) -> aerobat_control::MotorCommand;
}

impl MotorCommandConv for MotorCommand {
    fn from_control(header: Header, m: &aerobat_control::MotorCommand, armed: bool, failsafe: u8) -> Self {
        Self {
            header,
            thrust: m.thrust,
            armed: flag(armed),
            saturated: flag(m.saturated),
            failsafe,
            pad: [0; 5],
        }
    }

    fn to_control(&self) -> aerobat_control::MotorCommand {
        aerobat_control::MotorCommand {
            thrust: self.thrust,
            saturated: self.saturated == 1,
        }
    }
}

#[cfg(test)]
mod tests;
