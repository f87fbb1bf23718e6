//! The payload types. Layout rules in the crate docs; every field states its unit.

use crate::fields::impl_fields;
use iceoryx2::prelude::ZeroCopySend;

/// Most segments a [`Trajectory`] message holds (the planner refuses longer plans for the
/// bus; 64 segments are 65 waypoints, twice [`MAX_WAYPOINTS`]).
pub const MAX_SEGMENTS: usize = 64;
/// Most waypoints a [`MissionRequest`] holds.
pub const MAX_WAYPOINTS: usize = 32;
/// Most segments of a [`MissionRequest`] (`MAX_WAYPOINTS - 1`): the length of its
/// per-segment arrays.
pub const MAX_MISSION_SEGMENTS: usize = MAX_WAYPOINTS - 1;
/// Polynomial coefficients per axis and segment (9th order: `aerobat_planner::poly::NCOEF`).
pub const NCOEF: usize = 10;
/// Bytes of [`PlanStatus::reason`] (UTF-8, NUL-padded; at most `REASON_LEN - 1` bytes of
/// text so that it always ends with a NUL).
pub const REASON_LEN: usize = 128;
/// Bytes of [`MissionRequest::name`] (UTF-8, NUL-padded, at most `NAME_LEN - 1` bytes of
/// text).
pub const NAME_LEN: usize = 64;

/// The header every topic payload starts with.
#[repr(C)]
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, ZeroCopySend, serde::Serialize, serde::Deserialize,
)]
#[type_name("aerobat::HeaderV1")]
pub struct Header {
    /// Stamp, ns on the stack's clock (simulated time in lock-step, monotonic wall time in
    /// real time): when the content is valid (for a measurement, the time it was made
    /// available; see the message for its own measurement stamp).
    pub stamp_ns: u64,
    /// Sequence number per publisher: 0 for its first message, +1 for each next one
    /// (a restarted publisher starts again at 0).
    pub seq: u64,
}
impl_fields!(Header, "Header" { stamp_ns, seq });

impl Header {
    /// A header with this stamp (ns) and sequence number.
    pub const fn new(stamp_ns: u64, seq: u64) -> Self {
        Self { stamp_ns, seq }
    }
}

// ---------------------------------------------------------------------------------------
// Sensors and simulator

/// One IMU sample (1 kHz), body frame. Topic `aerobat/imu`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::ImuV1")]
pub struct Imu {
    /// Stamp (ns): the time the sample was taken; sequence number.
    pub header: Header,
    /// Measured body rate `Omega^b`, rad/s (body x, y, z).
    pub gyro: [f64; 3],
    /// Measured specific force (acceleration minus gravity, body frame), m/s^2; at rest
    /// upright it reads `[0, 0, +g]`.
    pub accel: [f64; 3],
}
impl_fields!(Imu, "Imu" { header, gyro, accel });

/// One motion-capture frame (100 Hz). Topic `aerobat/mocap`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::MocapPoseV1")]
pub struct MocapPose {
    /// Stamp (ns): the time the frame was delivered (published); sequence number.
    pub header: Header,
    /// The time the frame was *taken*, ns on the stack's clock (`<= header.stamp_ns`; the
    /// difference is the motion-capture latency).
    pub measured_ns: u64,
    /// Measured position `r^i`, m (inertial, z up).
    pub position: [f64; 3],
    /// Measured attitude `[q0, q1, q2, q3]`, Eq. 1 convention (scalar first, inertial to
    /// body), unit norm.
    pub q: [f64; 4],
}
impl_fields!(MocapPose, "MocapPose" { header, measured_ns, position, q });

/// The simulator's true state (1 kHz). Topic `aerobat/sim/truth`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::SimTruthV1")]
pub struct SimTruth {
    /// Stamp (ns): simulated time of the state; sequence number.
    pub header: Header,
    /// Position of the centre of mass `r^i`, m (inertial, z up).
    pub pos: [f64; 3],
    /// Velocity `r_dot^i`, m/s (inertial).
    pub vel: [f64; 3],
    /// Attitude `[q0, q1, q2, q3]`, Eq. 1 convention, unit norm.
    pub q: [f64; 4],
    /// Body rates `Omega^b`, rad/s.
    pub omega: [f64; 3],
    /// Thrust each motor produces (state of the motor dynamics), N, motors 1..4 in the
    /// order of Eq. 4.
    pub thrust: [f64; 4],
    /// 1 while the vehicle rests on the ground (ground contact), else 0.
    pub landed: u8,
    /// Zero.
    pub pad: [u8; 7],
}
impl_fields!(SimTruth, "SimTruth" { header, pos, vel, q, omega, thrust, landed, pad });

// ---------------------------------------------------------------------------------------
// Estimator

/// [`StateEstimate::status`]: no motion-capture frame has initialised the filter yet.
pub const ESTIMATE_UNINITIALISED: u8 = 0;
/// [`StateEstimate::status`]: fusing motion capture normally.
pub const ESTIMATE_OK: u8 = 1;
/// [`StateEstimate::status`]: no frame fused for a while, IMU dead reckoning (covariance
/// growing).
pub const ESTIMATE_COASTING: u8 = 2;
/// [`StateEstimate::status`]: the filter diverged; the numbers must not be flown on.
pub const ESTIMATE_DIVERGED: u8 = 3;

/// The estimator's output (1 kHz). Topic `aerobat/estimate`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::StateEstimateV1")]
pub struct StateEstimate {
    /// Stamp (ns): the filter time of the estimate (the stamp of the newest IMU sample);
    /// sequence number.
    pub header: Header,
    /// Position `r^i`, m (inertial, z up).
    pub pos: [f64; 3],
    /// Velocity, m/s (inertial).
    pub vel: [f64; 3],
    /// Attitude `[q0, q1, q2, q3]`, Eq. 1 convention, unit norm.
    pub q: [f64; 4],
    /// Body rates (newest gyro sample minus the bias estimate), rad/s.
    pub omega: [f64; 3],
    /// Gyro bias estimate, rad/s (body).
    pub gyro_bias: [f64; 3],
    /// Accelerometer bias estimate, m/s^2 (body).
    pub accel_bias: [f64; 3],
    /// Position variance per inertial axis (covariance diagonal), m^2.
    pub pos_var: [f64; 3],
    /// Velocity variance per axis, (m/s)^2.
    pub vel_var: [f64; 3],
    /// Attitude error variance per body axis, rad^2.
    pub att_var: [f64; 3],
    /// Gyro bias variance per axis, (rad/s)^2.
    pub gyro_bias_var: [f64; 3],
    /// Accelerometer bias variance per axis, (m/s^2)^2.
    pub accel_bias_var: [f64; 3],
    /// Filter time minus the measurement time of the newest fused motion-capture frame,
    /// s (>= 0); -1 when no frame has been fused yet.
    pub time_since_mocap: f64,
    /// Motion-capture frames fused, count.
    pub fused: u64,
    /// Motion-capture frames rejected by the gate, count.
    pub rejected: u64,
    /// Frames rejected in a row, count.
    pub consecutive_rejected: u32,
    /// Health status: `ESTIMATE_UNINITIALISED` (0), `ESTIMATE_OK` (1),
    /// `ESTIMATE_COASTING` (2) or `ESTIMATE_DIVERGED` (3).
    pub status: u8,
    /// Zero.
    pub pad: [u8; 3],
}
impl_fields!(StateEstimate, "StateEstimate" {
    header, pos, vel, q, omega, gyro_bias, accel_bias, pos_var, vel_var, att_var,
    gyro_bias_var, accel_bias_var, time_since_mocap, fused, rejected, consecutive_rejected,
    status, pad
});

// ---------------------------------------------------------------------------------------
// Planner

/// One polynomial piece of a [`Trajectory`] (as `aerobat_planner::Segment`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("aerobat::TrajectorySegmentV1")]
pub struct TrajectorySegment {
    /// Start time on the trajectory clock, s (0 for the first segment; each segment
    /// starts where the previous one ends).
    pub start: f64,
    /// Duration `T`, s (> 0).
    pub duration: f64,
    /// Monomial coefficients in normalised time `tau = (t - start) / T`, for x, y, z (m)
    /// and yaw (rad): `coeffs[axis][i]` multiplies `tau^i` (schema: `float64[40]`,
    /// row-major, index `axis * 10 + i`).
    pub coeffs: [[f64; NCOEF]; 4],
    /// Upright (+1) or inverted (-1) command on this segment.
    pub sigma: f64,
}
impl_fields!(TrajectorySegment, "TrajectorySegment" { start, duration, coeffs, sigma });

impl TrajectorySegment {
    /// All zero (an unused slot of [`Trajectory::segments`]).
    pub const ZERO: Self = Self {
        start: 0.0,
        duration: 0.0,
        coeffs: [[0.0; NCOEF]; 4],
        sigma: 0.0,
    };
}

impl Default for TrajectorySegment {
    fn default() -> Self {
        Self::ZERO
    }
}

/// A whole planned trajectory in one message (about 22 KB: the controller samples it
/// locally; the planner fills it in place in shared memory). Topic `aerobat/trajectory`
/// (history 1: a controller that starts late or restarts gets the current plan).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("aerobat::TrajectoryV1")]
pub struct Trajectory {
    /// Stamp (ns): when the plan was published; sequence number.
    pub header: Header,
    /// Identifier of this plan, unique within a run of the planner (> 0; a re-plan gets a
    /// new one).
    pub trajectory_id: u64,
    /// The [`MissionRequest::request_id`] this plan answers (0: the planner's own mission
    /// from its configuration).
    pub request_id: u64,
    /// Stack time at which trajectory time 0 is to be flown, ns.
    pub start_ns: u64,
    /// Segments used, 1..=`MAX_SEGMENTS`; `segments[segment_count..]` are zero.
    pub segment_count: u32,
    /// Zero.
    pub pad: [u8; 4],
    /// The pieces in time order.
    pub segments: [TrajectorySegment; MAX_SEGMENTS],
}
impl_fields!(Trajectory, "Trajectory" {
    header, trajectory_id, request_id, start_ns, segment_count, pad, segments
});

impl Default for Trajectory {
    fn default() -> Self {
        Self {
            header: Header::default(),
            trajectory_id: 0,
            request_id: 0,
            start_ns: 0,
            segment_count: 0,
            pad: [0; 4],
            segments: [TrajectorySegment::ZERO; MAX_SEGMENTS],
        }
    }
}

/// One waypoint of a [`MissionRequest`]: the fields of `aerobat_planner::Waypoint`
/// flattened, each optional one with a `has_*` flag (0 absent, 1 present; an absent
/// value is zero). Angles in degrees as in mission files.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::MissionWaypointV1")]
pub struct MissionWaypoint {
    /// Position, m (inertial, z up).
    pub position: [f64; 3],
    /// Heading, deg (with `has_yaw`; absent: the previous waypoint's, 0 at the first).
    pub yaw_deg: f64,
    /// Fixed velocity, m/s (with `has_velocity`).
    pub velocity: [f64; 3],
    /// Fixed acceleration, m/s^2 (with `has_acceleration`).
    pub acceleration: [f64; 3],
    /// Fixed jerk, m/s^3 (with `has_jerk`).
    pub jerk: [f64; 3],
    /// Fixed snap, m/s^4 (with `has_snap`).
    pub snap: [f64; 3],
    /// Attitude constraint (Eq. 28) roll, deg (with `has_attitude`).
    pub roll_deg: f64,
    /// Attitude constraint pitch, deg (with `has_attitude`).
    pub pitch_deg: f64,
    /// Attitude constraint: signed thrust per unit mass `f_total / m`, m/s^2 (with
    /// `has_attitude`).
    pub specific_thrust: f64,
    /// 1 when `yaw_deg` is given.
    pub has_yaw: u8,
    /// 1 when `velocity` is given.
    pub has_velocity: u8,
    /// 1 when `acceleration` is given.
    pub has_acceleration: u8,
    /// 1 when `jerk` is given.
    pub has_jerk: u8,
    /// 1 when `snap` is given.
    pub has_snap: u8,
    /// 1 when `roll_deg`, `pitch_deg` and `specific_thrust` are given.
    pub has_attitude: u8,
    /// 1 for a free-fall waypoint (acceleration `-g^i`, zero thrust).
    pub free_fall: u8,
    /// Upright (+1) or inverted (-1) from here on; 0: unchanged.
    pub sigma: i8,
}
impl_fields!(MissionWaypoint, "MissionWaypoint" {
    position, yaw_deg, velocity, acceleration, jerk, snap, roll_deg, pitch_deg,
    specific_thrust, has_yaw, has_velocity, has_acceleration, has_jerk, has_snap,
    has_attitude, free_fall, sigma
});

impl MissionWaypoint {
    /// All zero (an unused slot).
    pub const ZERO: Self = Self {
        position: [0.0; 3],
        yaw_deg: 0.0,
        velocity: [0.0; 3],
        acceleration: [0.0; 3],
        jerk: [0.0; 3],
        snap: [0.0; 3],
        roll_deg: 0.0,
        pitch_deg: 0.0,
        specific_thrust: 0.0,
        has_yaw: 0,
        has_velocity: 0,
        has_acceleration: 0,
        has_jerk: 0,
        has_snap: 0,
        has_attitude: 0,
        free_fall: 0,
        sigma: 0,
    };
}

/// [`MissionRequest::timing_mode`]: minimum time within the motor bounds (Sec. IV.A).
pub const TIMING_MINIMUM_TIME: u8 = 0;
/// [`MissionRequest::timing_mode`]: the given `segment_times` (closed form of Sec. IV).
pub const TIMING_FIXED: u8 = 1;

/// A mission to plan (and fly): the contents of a mission file (`aerobat_planner::Mission`)
/// as fixed arrays. Topic `aerobat/mission`. The vehicle and the description are not
/// carried: the planner plans for the vehicle of its own configuration. Optional
/// `[timing]` values carry a `has_*` flag; the two per-segment lists carry a count (0:
/// absent, otherwise `waypoint_count - 1`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("aerobat::MissionRequestV1")]
pub struct MissionRequest {
    /// Stamp (ns): when the request was sent; sequence number.
    pub header: Header,
    /// Identifier chosen by the sender (> 0), echoed by [`PlanStatus`] and [`Trajectory`].
    pub request_id: u64,
    /// Minimum time: relative tolerance on the total time, 1 (with `has_tolerance`).
    pub tolerance: f64,
    /// Minimum time: shortest segment duration, s (with `has_min_segment_time`).
    pub min_segment_time: f64,
    /// Minimum time: longest total time searched, s (with `has_max_total_time`).
    pub max_total_time: f64,
    /// Minimum time: thrust reserve at each motor bound, N (with `has_thrust_margin`).
    pub thrust_margin: f64,
    /// Fixed mode: segment durations, s (first `segment_times_count` entries).
    pub segment_times: [f64; MAX_MISSION_SEGMENTS],
    /// Minimum time: starting segment durations, s (first `initial_times_count` entries).
    pub initial_times: [f64; MAX_MISSION_SEGMENTS],
    /// The waypoints in flight order (first `waypoint_count` entries).
    pub waypoints: [MissionWaypoint; MAX_WAYPOINTS],
    /// Minimum time: most optimiser iterations, count (with `has_max_iterations`).
    pub max_iterations: u32,
    /// Minimum time: thrust samples per segment, count (with `has_samples_per_segment`).
    pub samples_per_segment: u32,
    /// Waypoints used, 2..=`MAX_WAYPOINTS`.
    pub waypoint_count: u32,
    /// Entries of `segment_times` used: 0 (absent) or `waypoint_count - 1`.
    pub segment_times_count: u32,
    /// Entries of `initial_times` used: 0 (absent) or `waypoint_count - 1`.
    pub initial_times_count: u32,
    /// `TIMING_MINIMUM_TIME` (0) or `TIMING_FIXED` (1).
    pub timing_mode: u8,
    /// 1 when `tolerance` is given.
    pub has_tolerance: u8,
    /// 1 when `max_iterations` is given.
    pub has_max_iterations: u8,
    /// 1 when `samples_per_segment` is given.
    pub has_samples_per_segment: u8,
    /// 1 when `min_segment_time` is given.
    pub has_min_segment_time: u8,
    /// 1 when `max_total_time` is given.
    pub has_max_total_time: u8,
    /// 1 when `thrust_margin` is given.
    pub has_thrust_margin: u8,
    /// Zero.
    pub pad: [u8; 5],
    /// Mission name, UTF-8, NUL-padded (empty: none).
    pub name: [u8; NAME_LEN],
}
impl_fields!(MissionRequest, "MissionRequest" {
    header, request_id, tolerance, min_segment_time, max_total_time, thrust_margin,
    segment_times, initial_times, waypoints, max_iterations, samples_per_segment,
    waypoint_count, segment_times_count, initial_times_count, timing_mode, has_tolerance,
    has_max_iterations, has_samples_per_segment, has_min_segment_time, has_max_total_time,
    has_thrust_margin, pad, name
});

impl Default for MissionRequest {
    fn default() -> Self {
        Self {
            header: Header::default(),
            request_id: 0,
            tolerance: 0.0,
            min_segment_time: 0.0,
            max_total_time: 0.0,
            thrust_margin: 0.0,
            segment_times: [0.0; MAX_MISSION_SEGMENTS],
            initial_times: [0.0; MAX_MISSION_SEGMENTS],
            waypoints: [MissionWaypoint::ZERO; MAX_WAYPOINTS],
            max_iterations: 0,
            samples_per_segment: 0,
            waypoint_count: 0,
            segment_times_count: 0,
            initial_times_count: 0,
            timing_mode: TIMING_MINIMUM_TIME,
            has_tolerance: 0,
            has_max_iterations: 0,
            has_samples_per_segment: 0,
            has_min_segment_time: 0,
            has_max_total_time: 0,
            has_thrust_margin: 0,
            pad: [0; 5],
            name: [0; NAME_LEN],
        }
    }
}

/// [`PlanStatus::status`]: the request was received and is being planned.
pub const PLAN_PLANNING: u8 = 0;
/// [`PlanStatus::status`]: planned; the trajectory `trajectory_id` is published.
pub const PLAN_OK: u8 = 1;
/// [`PlanStatus::status`]: valid but infeasible (for example beyond the motor bounds);
/// the vehicle keeps flying the previous plan or hovers.
pub const PLAN_INFEASIBLE: u8 = 2;
/// [`PlanStatus::status`]: the request itself is invalid (the reason names the field).
pub const PLAN_INVALID: u8 = 3;
/// [`PlanStatus::status`]: the planner failed for another reason.
pub const PLAN_FAILED: u8 = 4;

/// The planner's answer to a [`MissionRequest`]. Topic `aerobat/plan/status` (history 1).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("aerobat::PlanStatusV1")]
pub struct PlanStatus {
    /// Stamp (ns); sequence number.
    pub header: Header,
    /// The request answered (0: the planner's own mission from its configuration).
    pub request_id: u64,
    /// The published trajectory with `PLAN_OK`, else 0.
    pub trajectory_id: u64,
    /// Total time of the trajectory, s (0 unless `PLAN_OK`).
    pub total_time: f64,
    /// Segments of the trajectory, count (0 unless `PLAN_OK`).
    pub segment_count: u32,
    /// `PLAN_PLANNING` (0), `PLAN_OK` (1), `PLAN_INFEASIBLE` (2), `PLAN_INVALID` (3) or
    /// `PLAN_FAILED` (4).
    pub status: u8,
    /// Zero.
    pub pad: [u8; 3],
    /// Why (for anything but `PLAN_OK`), UTF-8, NUL-padded, at most 127 bytes.
    pub reason: [u8; REASON_LEN],
}
impl_fields!(PlanStatus, "PlanStatus" {
    header, request_id, trajectory_id, total_time, segment_count, status, pad, reason
});

impl Default for PlanStatus {
    fn default() -> Self {
        Self {
            header: Header::default(),
            request_id: 0,
            trajectory_id: 0,
            total_time: 0.0,
            segment_count: 0,
            status: PLAN_PLANNING,
            pad: [0; 3],
            reason: [0; REASON_LEN],
        }
    }
}

/// [`VehicleCommand::command`]: stop where the vehicle can, then land straight down
/// (rolling upright first when it hovers inverted).
pub const COMMAND_LAND: u8 = 1;
/// [`VehicleCommand::command`]: stop where the vehicle can and hover there.
pub const COMMAND_HOLD: u8 = 2;
/// [`VehicleCommand::command`]: motors idle and disarmed; refused in the air unless
/// `force` (an emergency stop: the vehicle falls).
pub const COMMAND_DISARM: u8 = 3;

/// An operator's command to the vehicle beside missions (`aerobat land|hold|disarm`).
/// Topic `aerobat/command` (no history: a restarted consumer must not act on an old
/// one). The planner answers it with a [`PlanStatus`] carrying its `request_id`, as it
/// answers a [`MissionRequest`]: land and hold are a new trajectory from the current
/// reference, disarm is decided from where the reference is and done by the controller.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("aerobat::VehicleCommandV1")]
pub struct VehicleCommand {
    /// Stamp (ns): when the command was sent, on the stack's clock; sequence number.
    pub header: Header,
    /// Identifier chosen by the sender (> 0), echoed by [`PlanStatus`] and [`Trajectory`].
    pub request_id: u64,
    /// `COMMAND_LAND` (1), `COMMAND_HOLD` (2) or `COMMAND_DISARM` (3).
    pub command: u8,
    /// 1: disarm even in the air (with `COMMAND_DISARM` only), else 0.
    pub force: u8,
    /// Zero.
    pub pad: [u8; 6],
}
impl_fields!(VehicleCommand, "VehicleCommand" {
    header, request_id, command, force, pad
});

// ---------------------------------------------------------------------------------------
// Control

/// Output of the 100 Hz position loop, input of the 1 kHz attitude loop (as
/// `aerobat_control::AttitudeCommand`). Topic `aerobat/attitude_command`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("aerobat::AttitudeCommandV2")]
pub struct AttitudeCommand {
    /// Stamp (ns): the state-estimate stamp the command was computed from; sequence
    /// number.
    pub header: Header,
    /// Desired attitude `q_d = [q0, q1, q2, q3]` (Eqs. 9-13), Eq. 1 convention, unit norm.
    pub q_d: [f64; 4],
    /// Desired body rates `Omega_d^b` (Eqs. 17-19), rad/s.
    pub omega_d: [f64; 3],
    /// Signed total thrust along the desired body z axis, N (negative when inverted).
    pub f_total: f64,
    /// Upright (+1) or inverted (-1) command of the reference sample (Eq. 11).
    pub sigma: f64,
    /// 1 when `q_d` and `omega_d` are held from the previous step (free fall or a
    /// singular attitude map), else 0.
    pub held: u8,
    /// `ATTITUDE_MODE_IDLE` (0): the controller has nothing to fly (no trajectory yet, or
    /// landed at the end of one): the bridge idles the motors and disarms; the other
    /// fields are the current attitude and zero thrust. `ATTITUDE_MODE_FLY` (1): fly this
    /// command.
    pub mode: u8,
    /// Zero.
    pub pad: [u8; 6],
}
impl_fields!(AttitudeCommand, "AttitudeCommand" {
    header, q_d, omega_d, f_total, sigma, held, mode, pad
});

/// [`AttitudeCommand::mode`]: nothing to fly, motors idle (the default of an all-zero
/// message).
pub const ATTITUDE_MODE_IDLE: u8 = 0;
/// [`AttitudeCommand::mode`]: fly the command.
pub const ATTITUDE_MODE_FLY: u8 = 1;

/// [`MotorCommand::failsafe`]: normal flight.
pub const FAILSAFE_NONE: u8 = 0;
/// [`MotorCommand::failsafe`]: attitude command stale: level attitude, slow descent.
pub const FAILSAFE_STALE_COMMAND: u8 = 1;
/// [`MotorCommand::failsafe`]: estimate stale or unhealthy: level attitude, slow
/// descent, then disarm.
pub const FAILSAFE_BAD_ESTIMATE: u8 = 2;
/// [`MotorCommand::failsafe`]: landed after a failsafe descent, motors idle.
pub const FAILSAFE_LANDED: u8 = 3;

/// Thrust commands of the four motors (1 kHz, as `aerobat_control::MotorCommand`), Eq. 4
/// order (1 on +y, 2 on -x, 3 on -y, 4 on +x). Topic `aerobat/motor_command`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::MotorCommandV1")]
pub struct MotorCommand {
    /// Stamp (ns); sequence number.
    pub header: Header,
    /// Thrust of each motor, N, within the vehicle's `[f_min, f_max]` (Eq. 5).
    pub thrust: [f64; 4],
    /// 1 when the motors are armed; 0: the consumer must not spin them whatever `thrust`
    /// says.
    pub armed: u8,
    /// 1 when the allocation gave up part of the demand to stay within the bounds.
    pub saturated: u8,
    /// Failsafe state: `FAILSAFE_NONE` (0), `FAILSAFE_STALE_COMMAND` (1),
    /// `FAILSAFE_BAD_ESTIMATE` (2) or `FAILSAFE_LANDED` (3).
    pub failsafe: u8,
    /// Zero.
    pub pad: [u8; 5],
}
impl_fields!(MotorCommand, "MotorCommand" { header, thrust, armed, saturated, failsafe, pad });

// ---------------------------------------------------------------------------------------
// Supervision

/// [`ServiceHealth::service_id`]: the simulator.
pub const SERVICE_SIM: u32 = 1;
/// [`ServiceHealth::service_id`]: the estimator.
pub const SERVICE_ESTIMATOR: u32 = 2;
/// [`ServiceHealth::service_id`]: the planner.
pub const SERVICE_PLANNER: u32 = 3;
/// [`ServiceHealth::service_id`]: the controller (position loop).
pub const SERVICE_CONTROLLER: u32 = 4;
/// [`ServiceHealth::service_id`]: the bridge (attitude loop and autopilot link).
pub const SERVICE_BRIDGE: u32 = 5;
/// [`ServiceHealth::service_id`]: the recorder.
pub const SERVICE_RECORDER: u32 = 6;
/// [`ServiceHealth::service_id`]: the supervisor.
pub const SERVICE_SUPERVISOR: u32 = 7;
/// [`ServiceHealth::service_id`]: the Zenoh gateway.
pub const SERVICE_GATEWAY: u32 = 8;
/// The service names by id (`SERVICE_NAMES[id]`; index 0 is unused).
pub const SERVICE_NAMES: [&str; 9] = [
    "",
    "sim",
    "estimator",
    "planner",
    "controller",
    "bridge",
    "recorder",
    "supervisor",
    "gateway",
];

/// [`ServiceHealth::status`]: starting (opening services, waiting for input).
pub const HEALTH_STARTING: u8 = 0;
/// [`ServiceHealth::status`]: running normally.
pub const HEALTH_OK: u8 = 1;
/// [`ServiceHealth::status`]: running with a problem (inputs late, messages refused).
pub const HEALTH_DEGRADED: u8 = 2;
/// [`ServiceHealth::status`]: in a failsafe.
pub const HEALTH_FAILSAFE: u8 = 3;
/// [`ServiceHealth::status`]: shutting down.
pub const HEALTH_STOPPING: u8 = 4;
/// [`ServiceHealth::status`]: failed (about to exit).
pub const HEALTH_ERROR: u8 = 5;

/// A service's heartbeat (a few Hz per service, all services on one topic). Topic
/// `aerobat/health`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::ServiceHealthV1")]
pub struct ServiceHealth {
    /// Stamp (ns); sequence number (per publishing service).
    pub header: Header,
    /// Rate of the service's main loop over the last report period, Hz.
    pub rate_hz: f64,
    /// Age of the newest input message at the time of the report, s (stamp difference);
    /// -1 when none has been received.
    pub last_input_age: f64,
    /// Messages published since start, count.
    pub published: u64,
    /// Messages received since start, count.
    pub received: u64,
    /// Messages refused by `validate()` since start, count.
    pub rejected: u64,
    /// Other errors since start (failed sends, sequence gaps seen), count.
    pub errors: u64,
    /// Process id of the service.
    pub pid: u32,
    /// Which service: `SERVICE_SIM` (1) .. `SERVICE_GATEWAY` (8).
    pub service_id: u32,
    /// `HEALTH_STARTING` (0) .. `HEALTH_ERROR` (5).
    pub status: u8,
    /// Zero.
    pub pad: [u8; 7],
}
impl_fields!(ServiceHealth, "ServiceHealth" {
    header, rate_hz, last_input_age, published, received, rejected, errors, pid, service_id,
    status, pad
});
