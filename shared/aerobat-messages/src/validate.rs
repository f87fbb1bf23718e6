//! `validate()` of every message, its constructors from the math types and its accessors.
//! The conversions to and from the algorithms' types live with their users
//! (`aerobat-convert`), so this crate depends on none of the algorithm crates.

use crate::error::Check;
use crate::msgs::*;
use crate::MessageError;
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
    /// The segments in use.
    pub fn used_segments(&self) -> &[TrajectorySegment] {
        &self.segments[..(self.segment_count as usize).min(MAX_SEGMENTS)]
    }

    /// Total duration, s (end of the last segment in use).
    pub fn duration(&self) -> f64 {
        self.used_segments().last().map_or(0.0, |s| s.start + s.duration)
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
    /// The waypoints in use.
    pub fn used_waypoints(&self) -> &[MissionWaypoint] {
        &self.waypoints[..(self.waypoint_count as usize).min(MAX_WAYPOINTS)]
    }

    /// The mission name (empty: none).
    pub fn name(&self) -> &str {
        read_text(&self.name)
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

impl VehicleCommand {
    /// A command `command` (`COMMAND_*`) with request id `request_id`.
    pub fn new(header: Header, request_id: u64, command: u8, force: bool) -> Self {
        Self {
            header,
            request_id,
            command,
            force: u8::from(force),
            pad: [0; 6],
        }
    }

    /// The command's name as the command line spells it (`land`, `hold`, `disarm`;
    /// `unknown` for any other code).
    pub fn name(&self) -> &'static str {
        match self.command {
            COMMAND_LAND => "land",
            COMMAND_HOLD => "hold",
            COMMAND_DISARM => "disarm",
            _ => "unknown",
        }
    }

    /// See [`crate::BusMessage::validate`]: the request id set, the code known, `force`
    /// 0/1 and only with disarm, the padding zero.
    pub fn validate(&self) -> Result<(), MessageError> {
        const M: &str = "VehicleCommand";
        let c = Check(M);
        if self.request_id == 0 {
            return Err(MessageError::invalid(
                M,
                "request_id",
                "must be > 0 (0 is the start mission's)",
            ));
        }
        if !(COMMAND_LAND..=COMMAND_DISARM).contains(&self.command) {
            return Err(MessageError::out_of_range(
                M,
                "command",
                self.command,
                "1..=3 (COMMAND_LAND, COMMAND_HOLD, COMMAND_DISARM)",
            ));
        }
        c.flag("force", self.force)?;
        if self.force == 1 && self.command != COMMAND_DISARM {
            return Err(MessageError::invalid(M, "force", "only a disarm can be forced"));
        }
        c.pad("pad", &self.pad)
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
