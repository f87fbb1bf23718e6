//! `validate()` of every message and the conversions to and from the library types.

use crate::error::Check;
use crate::msgs::*;
use crate::{ns_to_s, MessageError};
use aerobat_math::{Quat, Vec3};

/// `Vec3` to `[f64; 3]`.
#[inline]
pub fn arr3(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// `[f64; 3]` to `Vec3`.
#[inline]
pub fn vec3(a: &[f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

/// `[q0, q1, q2, q3]` to `Quat` (Eq. 1 convention on both sides, no normalisation).
#[inline]
pub fn quat(a: &[f64; 4]) -> Quat {
    Quat::from_array(*a)
}

fn flag(b: bool) -> u8 {
    u8::from(b)
}

/// Write `s` into a NUL-padded UTF-8 buffer, cut at a character boundary so that at
/// least one NUL remains; returns false when it had to cut.
pub fn write_text(buf: &mut [u8], s: &str) -> bool {
    buf.fill(0);
    let max = buf.len().saturating_sub(1);
    let mut end = s.len().min(max);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    buf[..end].copy_from_slice(&s.as_bytes()[..end]);
    end == s.len()
}

/// The text of a NUL-padded UTF-8 buffer (up to the first NUL; invalid UTF-8 gives the
/// longest valid prefix).
pub fn read_text(buf: &[u8]) -> &str {
    let end = buf.iter().position(|b| *b == 0).unwrap_or(buf.len());
    match core::str::from_utf8(&buf[..end]) {
        Ok(s) => s,
        Err(e) => core::str::from_utf8(&buf[..e.valid_up_to()]).unwrap_or(""),
    }
}

// ---------------------------------------------------------------------------------------

impl Imu {
    /// From gyro (rad/s) and accelerometer (m/s^2) readings, body frame.
    pub fn new(header: Header, gyro: &Vec3, accel: &Vec3) -> Self {
        Self {
            header,
            gyro: arr3(gyro),
            accel: arr3(accel),
        }
    }

    /// From a sensor-model sample (its time `t` is not copied: the header's stamp is the
    /// caller's).
    pub fn from_sample(header: Header, s: &aerobat_sensors::ImuSample) -> Self {
        Self::new(header, &s.gyro, &s.accel)
    }

    /// As a sensor sample with `t` = the stamp in seconds.
    pub fn to_sample(&self) -> aerobat_sensors::ImuSample {
        aerobat_sensors::ImuSample {
            t: ns_to_s(self.header.stamp_ns),
            gyro: vec3(&self.gyro),
            accel: vec3(&self.accel),
        }
    }

    /// See [`crate::BusMessage::validate`].
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("Imu");
        c.finite_n("gyro", &self.gyro)?;
        c.finite_n("accel", &self.accel)
    }
}

impl MocapPose {
    /// From a measured position (m) and attitude; `measured_ns` is when the frame was
    /// taken.
    pub fn new(header: Header, measured_ns: u64, position: &Vec3, q: &Quat) -> Self {
        Self {
            header,
            measured_ns,
            position: arr3(position),
            q: q.to_array(),
        }
    }

    /// From a sensor-model frame: `measured_ns` from its `t` (s).
    pub fn from_sample(header: Header, s: &aerobat_sensors::MocapSample) -> Self {
        Self::new(header, crate::s_to_ns(s.t), &s.pos, &s.q)
    }

    /// As a sensor frame with `t` = `measured_ns` in seconds.
    pub fn to_sample(&self) -> aerobat_sensors::MocapSample {
        aerobat_sensors::MocapSample {
            t: ns_to_s(self.measured_ns),
            pos: vec3(&self.position),
            q: quat(&self.q),
        }
    }

    /// See [`crate::BusMessage::validate`].
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("MocapPose");
        c.finite_n("position", &self.position)?;
        c.quat("q", &self.q)?;
        if self.measured_ns > self.header.stamp_ns {
            return Err(MessageError::out_of_range(
                "MocapPose",
                "measured_ns",
                self.measured_ns,
                "<= header.stamp_ns (a frame is delivered after it is taken)",
            ));
        }
        Ok(())
    }
}

impl SimTruth {
    /// From the plant state (its `t` is not copied) and the ground-contact flag.
    pub fn from_plant(header: Header, s: &aerobat_model::PlantState, landed: bool) -> Self {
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

    /// As a plant state with `t` = the stamp in seconds.
    pub fn to_plant(&self) -> aerobat_model::PlantState {
        aerobat_model::PlantState {
            t: ns_to_s(self.header.stamp_ns),
            pos: vec3(&self.pos),
            vel: vec3(&self.vel),
            q: quat(&self.q),
            omega: vec3(&self.omega),
            thrust: self.thrust,
        }
    }

    /// See [`crate::BusMessage::validate`].
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("SimTruth");
        c.finite_n("pos", &self.pos)?;
        c.finite_n("vel", &self.vel)?;
        c.quat("q", &self.q)?;
        c.finite_n("omega", &self.omega)?;
        c.finite_n("thrust", &self.thrust)?;
        c.flag("landed", self.landed)?;
        c.pad("pad", &self.pad)
    }
}

// ---------------------------------------------------------------------------------------

impl StateEstimate {
    /// From the filter's estimate and health.
    pub fn from_estimate(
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

    /// As the filter's estimate type (`t` = the stamp in seconds).
    pub fn to_estimate(&self) -> aerobat_estimator::Estimate {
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

    /// The state the position loop feeds back.
    pub fn to_control_state(&self) -> aerobat_control::StateEstimate {
        aerobat_control::StateEstimate {
            pos: vec3(&self.pos),
            vel: vec3(&self.vel),
            q: quat(&self.q),
            omega: vec3(&self.omega),
        }
    }

    /// The filter status, `None` for a code out of range.
    pub fn status(&self) -> Option<aerobat_estimator::Status> {
        use aerobat_estimator::Status;
        Some(match self.status {
            ESTIMATE_UNINITIALISED => Status::Uninitialised,
            ESTIMATE_OK => Status::Ok,
            ESTIMATE_COASTING => Status::Coasting,
            ESTIMATE_DIVERGED => Status::Diverged,
            _ => return None,
        })
    }

    /// True when the status is `ESTIMATE_OK` or `ESTIMATE_COASTING` (usable for flight).
    pub fn is_usable(&self) -> bool {
        self.status == ESTIMATE_OK || self.status == ESTIMATE_COASTING
    }

    /// See [`crate::BusMessage::validate`]. A diverged filter must still publish finite
    /// numbers (its last finite state, or zeros with an identity attitude).
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("StateEstimate");
        c.finite_n("pos", &self.pos)?;
        c.finite_n("vel", &self.vel)?;
        c.quat("q", &self.q)?;
        c.finite_n("omega", &self.omega)?;
        c.finite_n("gyro_bias", &self.gyro_bias)?;
        c.finite_n("accel_bias", &self.accel_bias)?;
        c.nonneg_n("pos_var", &self.pos_var)?;
        c.nonneg_n("vel_var", &self.vel_var)?;
        c.nonneg_n("att_var", &self.att_var)?;
        c.nonneg_n("gyro_bias_var", &self.gyro_bias_var)?;
        c.nonneg_n("accel_bias_var", &self.accel_bias_var)?;
        c.finite("time_since_mocap", self.time_since_mocap)?;
        if !(self.time_since_mocap >= 0.0 || self.time_since_mocap == -1.0) {
            return Err(MessageError::out_of_range(
                "StateEstimate",
                "time_since_mocap",
                self.time_since_mocap,
                ">= 0, or -1 for none",
            ));
        }
        c.code(
            "status",
            self.status.into(),
            ESTIMATE_DIVERGED.into(),
            "0..=3 (ESTIMATE_*)",
        )?;
        c.pad("pad", &self.pad)
    }
}

// ---------------------------------------------------------------------------------------

impl Trajectory {
    /// Fill in place from a planned trajectory (headers and ids untouched; unused
    /// segment slots zeroed). Fails, leaving `self` unchanged, when the plan has no
    /// segment or more than [`MAX_SEGMENTS`], or does not pass [`Trajectory::validate`].
    pub fn fill_from_planner(&mut self, t: &aerobat_planner::Trajectory) -> Result<(), MessageError> {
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

    /// A message from a planned trajectory (see [`Trajectory::fill_from_planner`]).
    pub fn from_planner(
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

    /// The segments in use.
    pub fn used_segments(&self) -> &[TrajectorySegment] {
        &self.segments[..(self.segment_count as usize).min(MAX_SEGMENTS)]
    }

    /// Total duration, s (end of the last segment in use).
    pub fn duration(&self) -> f64 {
        self.used_segments().last().map_or(0.0, |s| s.start + s.duration)
    }

    /// As the planner's trajectory (validated first).
    pub fn to_planner(&self) -> Result<aerobat_planner::Trajectory, MessageError> {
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

    /// See [`crate::BusMessage::validate`]: 1..=64 segments, every number finite,
    /// durations > 0, sigma +-1, the first segment starting at 0 and each next one where
    /// the previous ends (within 1e-9 relative), unused slots zero.
    pub fn validate(&self) -> Result<(), MessageError> {
        const M: &str = "Trajectory";
        let n = self.segment_count as usize;
        if n == 0 || n > MAX_SEGMENTS {
            return Err(MessageError::out_of_range(
                M,
                "segment_count",
                n,
                "1..=64 (MAX_SEGMENTS)",
            ));
        }
        Check(M).pad("pad", &self.pad)?;
        let mut end = 0.0f64;
        for (i, s) in self.segments[..n].iter().enumerate() {
            let field = |name: &str| format!("segments[{i}].{name}");
            if !s.start.is_finite() {
                return Err(MessageError::not_finite(M, field("start"), s.start));
            }
            if !s.duration.is_finite() {
                return Err(MessageError::not_finite(M, field("duration"), s.duration));
            }
            if s.duration <= 0.0 {
                return Err(MessageError::out_of_range(
                    M,
                    field("duration"),
                    s.duration,
                    "> 0 s",
                ));
            }
            for (a, row) in s.coeffs.iter().enumerate() {
                for (k, c) in row.iter().enumerate() {
                    if !c.is_finite() {
                        return Err(MessageError::not_finite(
                            M,
                            field(&format!("coeffs[{a}][{k}]")),
                            *c,
                        ));
                    }
                }
            }
            if s.sigma != 1.0 && s.sigma != -1.0 {
                return Err(MessageError::out_of_range(M, field("sigma"), s.sigma, "+1 or -1"));
            }
            if (s.start - end).abs() > 1e-9 * (1.0 + end.abs()) {
                return Err(MessageError::invalid(
                    M,
                    field("start"),
                    format!("{} s, but the previous segment ends at {end} s", s.start),
                ));
            }
            end = s.start + s.duration;
        }
        for (i, s) in self.segments[n..].iter().enumerate() {
            if *s != TrajectorySegment::ZERO {
                return Err(MessageError::invalid(
                    M,
                    format!("segments[{}]", n + i),
                    "unused segment slots must be zero",
                ));
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------

impl MissionWaypoint {
    /// From a mission-file waypoint.
    pub fn from_planner(w: &aerobat_planner::Waypoint) -> Self {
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

    /// As a mission-file waypoint.
    pub fn to_planner(&self) -> aerobat_planner::Waypoint {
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

    fn validate(&self, i: usize) -> Result<(), MessageError> {
        const M: &str = "MissionRequest";
        let f = |name: &str| format!("waypoints[{i}].{name}");
        let arrays: [(&str, &[f64]); 5] = [
            ("position", &self.position),
            ("velocity", &self.velocity),
            ("acceleration", &self.acceleration),
            ("jerk", &self.jerk),
            ("snap", &self.snap),
        ];
        for (name, a) in arrays {
            for (k, v) in a.iter().enumerate() {
                if !v.is_finite() {
                    return Err(MessageError::not_finite(M, f(&format!("{name}[{k}]")), *v));
                }
            }
        }
        for (name, v) in [
            ("yaw_deg", self.yaw_deg),
            ("roll_deg", self.roll_deg),
            ("pitch_deg", self.pitch_deg),
            ("specific_thrust", self.specific_thrust),
        ] {
            if !v.is_finite() {
                return Err(MessageError::not_finite(M, f(name), v));
            }
        }
        for (name, v) in [
            ("has_yaw", self.has_yaw),
            ("has_velocity", self.has_velocity),
            ("has_acceleration", self.has_acceleration),
            ("has_jerk", self.has_jerk),
            ("has_snap", self.has_snap),
            ("has_attitude", self.has_attitude),
            ("free_fall", self.free_fall),
        ] {
            if v > 1 {
                return Err(MessageError::out_of_range(M, f(name), v, "0 or 1"));
            }
        }
        if !(-1..=1).contains(&self.sigma) {
            return Err(MessageError::out_of_range(
                M,
                f("sigma"),
                self.sigma,
                "-1, 0 or +1",
            ));
        }
        Ok(())
    }
}

impl MissionRequest {
    /// From a mission (its waypoints, `[timing]` table and name; the vehicle and the
    /// description are not carried). Fails with more than [`MAX_WAYPOINTS`] waypoints,
    /// fewer than 2, per-segment lists whose length is not one per segment, a name longer
    /// than 63 bytes, or values the message cannot hold.
    pub fn from_mission(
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

    /// The waypoints in use.
    pub fn used_waypoints(&self) -> &[MissionWaypoint] {
        &self.waypoints[..(self.waypoint_count as usize).min(MAX_WAYPOINTS)]
    }

    /// The mission name (empty: none).
    pub fn name(&self) -> &str {
        read_text(&self.name)
    }

    /// As a mission (validated first; the planner still checks the mission itself).
    pub fn to_mission(&self) -> Result<aerobat_planner::Mission, MessageError> {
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

    /// See [`crate::BusMessage::validate`]: counts within the arrays, flags 0/1, codes in
    /// range, numbers finite, unused slots zero, the name UTF-8. Whether the mission can
    /// be planned is the planner's question.
    pub fn validate(&self) -> Result<(), MessageError> {
        const M: &str = "MissionRequest";
        let c = Check(M);
        let n = self.waypoint_count as usize;
        if !(2..=MAX_WAYPOINTS).contains(&n) {
            return Err(MessageError::out_of_range(
                M,
                "waypoint_count",
                n,
                "2..=32 (MAX_WAYPOINTS)",
            ));
        }
        for (field, count) in [
            ("segment_times_count", self.segment_times_count),
            ("initial_times_count", self.initial_times_count),
        ] {
            if count != 0 && count as usize != n - 1 {
                return Err(MessageError::out_of_range(
                    M,
                    field,
                    count,
                    "0 (absent) or waypoint_count - 1",
                ));
            }
        }
        c.code(
            "timing_mode",
            self.timing_mode.into(),
            TIMING_FIXED.into(),
            "0 or 1 (TIMING_*)",
        )?;
        c.flag("has_tolerance", self.has_tolerance)?;
        c.flag("has_max_iterations", self.has_max_iterations)?;
        c.flag("has_samples_per_segment", self.has_samples_per_segment)?;
        c.flag("has_min_segment_time", self.has_min_segment_time)?;
        c.flag("has_max_total_time", self.has_max_total_time)?;
        c.flag("has_thrust_margin", self.has_thrust_margin)?;
        c.finite("tolerance", self.tolerance)?;
        c.finite("min_segment_time", self.min_segment_time)?;
        c.finite("max_total_time", self.max_total_time)?;
        c.finite("thrust_margin", self.thrust_margin)?;
        c.finite_n("segment_times", &self.segment_times)?;
        c.finite_n("initial_times", &self.initial_times)?;
        for (i, w) in self.waypoints[..n].iter().enumerate() {
            w.validate(i)?;
        }
        for (i, w) in self.waypoints[n..].iter().enumerate() {
            if *w != MissionWaypoint::ZERO {
                return Err(MessageError::invalid(
                    M,
                    format!("waypoints[{}]", n + i),
                    "unused waypoint slots must be zero",
                ));
            }
        }
        for (field, count, v) in [
            ("segment_times", self.segment_times_count, &self.segment_times),
            ("initial_times", self.initial_times_count, &self.initial_times),
        ] {
            if v[count as usize..].iter().any(|x| *x != 0.0) {
                return Err(MessageError::invalid(M, field, "unused entries must be zero"));
            }
        }
        c.pad("pad", &self.pad)?;
        c.text("name", &self.name)
    }
}

impl PlanStatus {
    /// A status; `reason` is cut at 127 bytes (at a character boundary).
    pub fn new(
        header: Header,
        request_id: u64,
        status: u8,
        trajectory_id: u64,
        total_time: f64,
        segment_count: u32,
        reason: &str,
    ) -> Self {
        let mut s = PlanStatus {
            header,
            request_id,
            trajectory_id,
            total_time,
            segment_count,
            status,
            ..Default::default()
        };
        write_text(&mut s.reason, reason);
        s
    }

    /// The reason text.
    pub fn reason(&self) -> &str {
        read_text(&self.reason)
    }

    /// See [`crate::BusMessage::validate`].
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("PlanStatus");
        c.code("status", self.status.into(), PLAN_FAILED.into(), "0..=4 (PLAN_*)")?;
        c.finite("total_time", self.total_time)?;
        if self.total_time < 0.0 {
            return Err(MessageError::out_of_range(
                "PlanStatus",
                "total_time",
                self.total_time,
                ">= 0 s",
            ));
        }
        if self.segment_count as usize > MAX_SEGMENTS {
            return Err(MessageError::out_of_range(
                "PlanStatus",
                "segment_count",
                self.segment_count,
                "0..=64 (MAX_SEGMENTS)",
            ));
        }
        c.pad("pad", &self.pad)?;
        c.text("reason", &self.reason)
    }
}

// ---------------------------------------------------------------------------------------

impl AttitudeCommand {
    /// From the position loop's output.
    pub fn from_control(header: Header, a: &aerobat_control::AttitudeCommand) -> Self {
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

    /// As the attitude loop's input.
    pub fn to_control(&self) -> aerobat_control::AttitudeCommand {
        aerobat_control::AttitudeCommand {
            q_d: quat(&self.q_d),
            omega_d: vec3(&self.omega_d),
            f_total: self.f_total,
            sigma: self.sigma,
            held: self.held == 1,
        }
    }

    /// See [`crate::BusMessage::validate`].
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("AttitudeCommand");
        c.quat("q_d", &self.q_d)?;
        c.finite_n("omega_d", &self.omega_d)?;
        c.finite("f_total", self.f_total)?;
        c.sigma("sigma", self.sigma)?;
        c.flag("held", self.held)?;
        c.code(
            "mode",
            self.mode as u64,
            ATTITUDE_MODE_FLY as u64,
            "0 (idle) or 1 (fly)",
        )?;
        c.pad("pad", &self.pad)
    }
}

impl MotorCommand {
    /// From the attitude loop's output.
    pub fn from_control(
        header: Header,
        m: &aerobat_control::MotorCommand,
        armed: bool,
        failsafe: u8,
    ) -> Self {
        Self {
            header,
            thrust: m.thrust,
            armed: flag(armed),
            saturated: flag(m.saturated),
            failsafe,
            pad: [0; 5],
        }
    }

    /// As the attitude loop's output type (thrusts and the saturation flag).
    pub fn to_control(&self) -> aerobat_control::MotorCommand {
        aerobat_control::MotorCommand {
            thrust: self.thrust,
            saturated: self.saturated == 1,
        }
    }

    /// See [`crate::BusMessage::validate`] (the thrust bounds are the vehicle's: the
    /// consumer checks them).
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("MotorCommand");
        c.finite_n("thrust", &self.thrust)?;
        c.flag("armed", self.armed)?;
        c.flag("saturated", self.saturated)?;
        c.code(
            "failsafe",
            self.failsafe.into(),
            FAILSAFE_LANDED.into(),
            "0..=3 (FAILSAFE_*)",
        )?;
        c.pad("pad", &self.pad)
    }
}

impl ServiceHealth {
    /// The service's name (`"sim"`, ...), `None` for an unknown id.
    pub fn service_name(&self) -> Option<&'static str> {
        match self.service_id as usize {
            0 => None,
            i => SERVICE_NAMES.get(i).copied(),
        }
    }

    /// See [`crate::BusMessage::validate`].
    pub fn validate(&self) -> Result<(), MessageError> {
        const M: &str = "ServiceHealth";
        let c = Check(M);
        c.finite("rate_hz", self.rate_hz)?;
        if self.rate_hz < 0.0 {
            return Err(MessageError::out_of_range(M, "rate_hz", self.rate_hz, ">= 0 Hz"));
        }
        c.finite("last_input_age", self.last_input_age)?;
        if !(self.last_input_age >= 0.0 || self.last_input_age == -1.0) {
            return Err(MessageError::out_of_range(
                M,
                "last_input_age",
                self.last_input_age,
                ">= 0 s, or -1 for none",
            ));
        }
        if !(SERVICE_SIM..=SERVICE_SUPERVISOR).contains(&self.service_id) {
            return Err(MessageError::out_of_range(
                M,
                "service_id",
                self.service_id,
                "1..=7 (SERVICE_*)",
            ));
        }
        c.code(
            "status",
            self.status.into(),
            HEALTH_ERROR.into(),
            "0..=5 (HEALTH_*)",
        )?;
        c.pad("pad", &self.pad)
    }
}
