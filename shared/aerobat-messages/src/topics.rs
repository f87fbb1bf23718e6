//! The topic table: service names, type names, QoS and ROS 2 schemas.

use crate::autopilot::{AutopilotState, AutopilotStatus};
use crate::msgs::*;
use crate::BusMessage;

/// The 4-byte CDR encapsulation header (little-endian plain CDR) the recorder writes
/// before each payload: payload bytes after it decode as the topic's `ros2msg` schema.
pub const CDR_HEADER: [u8; 4] = [0, 1, 0, 0];

/// Quality of service of one topic: the publish-subscribe service and its companion event
/// service (same name) are opened with these numbers, by `aerobat-bus` only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Samples a subscriber's queue holds before the oldest is overwritten (safe
    /// overflow): sized so a subscriber (the recorder) that drains every 10 ms, or stalls
    /// for a while, loses nothing at the topic's rate.
    pub subscriber_buffer: usize,
    /// Samples a publisher keeps and hands to a subscriber that connects later (0: none).
    pub history: usize,
    /// Publishers at once (live publisher, a replay publisher, and ports of killed
    /// processes that are not cleaned yet).
    pub max_publishers: usize,
    /// Subscribers at once (consumers, the recorder, `aerobat status`, stale ports).
    pub max_subscribers: usize,
    /// Nodes that may open the service at once.
    pub max_nodes: usize,
    /// Samples a publisher may loan at once.
    pub max_loaned: usize,
    /// Samples a subscriber may hold at once.
    pub max_borrowed: usize,
}

impl Qos {
    /// A 1 kHz topic: 8192 samples of buffer (8 s in real time, 0.4 s of wall time in a
    /// lock-step flight at 20 times real time: the recorder, which the lock-step chain
    /// does not wait for, drains every 5 ms, and on a loaded 2-core machine it was seen
    /// descheduled for more than the 0.1 s that 2048 samples gave).
    pub const FAST: Qos = Qos {
        subscriber_buffer: 8192,
        history: 0,
        max_publishers: 4,
        max_subscribers: 8,
        max_nodes: 16,
        max_loaned: 2,
        max_borrowed: 2,
    };
    /// A 100 Hz topic: 1024 samples (10 s in real time, 0.5 s of wall time at 20x).
    pub const MEDIUM: Qos = Qos {
        subscriber_buffer: 1024,
        ..Qos::FAST
    };
    /// A 1 kHz sensor stream whose recent past a restarted consumer needs: the newest
    /// 256 samples (256 ms) go to a subscriber that connects late, so that an estimator
    /// restarted warm (from its checkpoint) catches up through the samples it missed
    /// while it was down, as if it had not stopped.
    pub const SENSOR_FAST: Qos = Qos {
        history: 256,
        ..Qos::FAST
    };
    /// The same for a 100 Hz sensor stream: the newest 16 samples (160 ms).
    pub const SENSOR_MEDIUM: Qos = Qos {
        history: 16,
        ..Qos::MEDIUM
    };
    /// A sporadic topic whose newest sample a late subscriber needs (history 1).
    pub const LATCHED: Qos = Qos {
        subscriber_buffer: 4,
        history: 1,
        ..Qos::FAST
    };
    /// A sporadic command topic (no history: a restarted consumer must not act on an old
    /// command).
    pub const SPORADIC: Qos = Qos {
        subscriber_buffer: 8,
        history: 0,
        ..Qos::FAST
    };
    /// The shared health topic: one publisher per service, history 1 each so that a late
    /// `aerobat status` sees every service at once.
    pub const HEALTH: Qos = Qos {
        subscriber_buffer: 64,
        history: 1,
        max_publishers: 16,
        max_subscribers: 8,
        max_nodes: 24,
        max_loaned: 2,
        max_borrowed: 2,
    };
}

/// One topic of the bus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Topic {
    /// iceoryx2 service name (publish-subscribe, and the event service that wakes its
    /// subscribers), e.g. `"aerobat/imu"`; also the MCAP channel topic.
    pub service: &'static str,
    /// Payload type name (the `#[type_name]` of the `ZeroCopySend` derive), with version.
    pub type_name: &'static str,
    /// MCAP schema name, ROS 2 style (`"aerobat_msgs/msg/Imu"`).
    pub schema_name: &'static str,
    /// ROS 2 `.msg` text describing the payload's fields in order (MCAP schema encoding
    /// `ros2msg`, message encoding `cdr`), nested types after `MSG:` separators.
    pub schema: &'static str,
    /// Payload size, bytes.
    pub size: usize,
    /// Nominal publish rate, Hz (0: sporadic).
    pub rate_hz: f64,
    /// Quality of service.
    pub qos: Qos,
}

/// MCAP schema encoding of [`Topic::schema`].
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP message encoding of the recorded payloads (after [`CDR_HEADER`]).
pub const MESSAGE_ENCODING: &str = "cdr";

macro_rules! sep {
    () => {
        "================================================================================\n"
    };
}

macro_rules! header_msg {
    () => {
        concat!(
            sep!(),
            "MSG: aerobat_msgs/Header\n",
            "# Stamp, ns on the stack's clock.\n",
            "uint64 stamp_ns\n",
            "# Sequence number per publisher, from 0.\n",
            "uint64 seq\n",
        )
    };
}

const IMU_SCHEMA: &str = concat!(
    "# aerobat::ImuV1: one IMU sample, body frame.\n",
    "aerobat_msgs/Header header\n",
    "# Body rate, rad/s.\n",
    "float64[3] gyro\n",
    "# Specific force, m/s^2.\n",
    "float64[3] accel\n",
    header_msg!(),
);

const MOCAP_SCHEMA: &str = concat!(
    "# aerobat::MocapPoseV1: one motion-capture frame.\n",
    "aerobat_msgs/Header header\n",
    "# Time the frame was taken, ns.\n",
    "uint64 measured_ns\n",
    "# Position, m (inertial, z up).\n",
    "float64[3] position\n",
    "# Attitude [q0 q1 q2 q3], inertial to body (Eq. 1).\n",
    "float64[4] q\n",
    header_msg!(),
);

const SIM_TRUTH_SCHEMA: &str = concat!(
    "# aerobat::SimTruthV1: the simulator's true state.\n",
    "aerobat_msgs/Header header\n",
    "# Position, m (inertial, z up).\n",
    "float64[3] pos\n",
    "# Velocity, m/s (inertial).\n",
    "float64[3] vel\n",
    "# Attitude [q0 q1 q2 q3], inertial to body (Eq. 1).\n",
    "float64[4] q\n",
    "# Body rates, rad/s.\n",
    "float64[3] omega\n",
    "# Motor thrusts, N (motors 1..4).\n",
    "float64[4] thrust\n",
    "# 1 on the ground.\n",
    "uint8 landed\n",
    "uint8[7] pad\n",
    header_msg!(),
);

const ESTIMATE_SCHEMA: &str = concat!(
    "# aerobat::StateEstimateV1: the estimator's output.\n",
    "aerobat_msgs/Header header\n",
    "# Position, m (inertial, z up).\n",
    "float64[3] pos\n",
    "# Velocity, m/s (inertial).\n",
    "float64[3] vel\n",
    "# Attitude [q0 q1 q2 q3], inertial to body (Eq. 1).\n",
    "float64[4] q\n",
    "# Body rates, rad/s.\n",
    "float64[3] omega\n",
    "# Gyro bias, rad/s.\n",
    "float64[3] gyro_bias\n",
    "# Accelerometer bias, m/s^2.\n",
    "float64[3] accel_bias\n",
    "# Position variance, m^2.\n",
    "float64[3] pos_var\n",
    "# Velocity variance, (m/s)^2.\n",
    "float64[3] vel_var\n",
    "# Attitude error variance, rad^2.\n",
    "float64[3] att_var\n",
    "# Gyro bias variance, (rad/s)^2.\n",
    "float64[3] gyro_bias_var\n",
    "# Accelerometer bias variance, (m/s^2)^2.\n",
    "float64[3] accel_bias_var\n",
    "# Time since the newest fused frame, s (-1: none).\n",
    "float64 time_since_mocap\n",
    "uint64 fused\n",
    "uint64 rejected\n",
    "uint32 consecutive_rejected\n",
    "# 0 uninitialised, 1 ok, 2 coasting, 3 diverged.\n",
    "uint8 status\n",
    "uint8[3] pad\n",
    header_msg!(),
);

const TRAJECTORY_SCHEMA: &str = concat!(
    "# aerobat::TrajectoryV1: a whole planned trajectory (at most 64 segments).\n",
    "aerobat_msgs/Header header\n",
    "uint64 trajectory_id\n",
    "uint64 request_id\n",
    "# Stack time of trajectory time 0, ns.\n",
    "uint64 start_ns\n",
    "uint32 segment_count\n",
    "uint8[4] pad\n",
    "aerobat_msgs/TrajectorySegment[64] segments\n",
    header_msg!(),
    sep!(),
    "MSG: aerobat_msgs/TrajectorySegment\n",
    "# Start on the trajectory clock, s.\n",
    "float64 start\n",
    "# Duration, s.\n",
    "float64 duration\n",
    "# Monomial coefficients in normalised time, [axis * 10 + i]: x, y, z (m), yaw (rad).\n",
    "float64[40] coeffs\n",
    "# +1 upright, -1 inverted.\n",
    "float64 sigma\n",
);

const MISSION_SCHEMA: &str = concat!(
    "# aerobat::MissionRequestV1: a mission to plan (at most 32 waypoints).\n",
    "aerobat_msgs/Header header\n",
    "uint64 request_id\n",
    "# Minimum-time settings: tolerance (1), min segment time (s), max total time (s),\n",
    "# thrust margin (N).\n",
    "float64 tolerance\n",
    "float64 min_segment_time\n",
    "float64 max_total_time\n",
    "float64 thrust_margin\n",
    "# Segment durations, s.\n",
    "float64[31] segment_times\n",
    "float64[31] initial_times\n",
    "aerobat_msgs/MissionWaypoint[32] waypoints\n",
    "uint32 max_iterations\n",
    "uint32 samples_per_segment\n",
    "uint32 waypoint_count\n",
    "uint32 segment_times_count\n",
    "uint32 initial_times_count\n",
    "# 0 minimum time, 1 fixed.\n",
    "uint8 timing_mode\n",
    "uint8 has_tolerance\n",
    "uint8 has_max_iterations\n",
    "uint8 has_samples_per_segment\n",
    "uint8 has_min_segment_time\n",
    "uint8 has_max_total_time\n",
    "uint8 has_thrust_margin\n",
    "uint8[5] pad\n",
    "# UTF-8, NUL-padded.\n",
    "uint8[64] name\n",
    header_msg!(),
    sep!(),
    "MSG: aerobat_msgs/MissionWaypoint\n",
    "# Position, m (inertial, z up).\n",
    "float64[3] position\n",
    "float64 yaw_deg\n",
    "# Fixed derivatives: m/s, m/s^2, m/s^3, m/s^4.\n",
    "float64[3] velocity\n",
    "float64[3] acceleration\n",
    "float64[3] jerk\n",
    "float64[3] snap\n",
    "# Attitude constraint: roll, pitch (deg), thrust per mass (m/s^2).\n",
    "float64 roll_deg\n",
    "float64 pitch_deg\n",
    "float64 specific_thrust\n",
    "uint8 has_yaw\n",
    "uint8 has_velocity\n",
    "uint8 has_acceleration\n",
    "uint8 has_jerk\n",
    "uint8 has_snap\n",
    "uint8 has_attitude\n",
    "uint8 free_fall\n",
    "# +1 upright, -1 inverted, 0 unchanged.\n",
    "int8 sigma\n",
);

const PLAN_STATUS_SCHEMA: &str = concat!(
    "# aerobat::PlanStatusV1: the planner's answer.\n",
    "aerobat_msgs/Header header\n",
    "uint64 request_id\n",
    "uint64 trajectory_id\n",
    "# Total time, s.\n",
    "float64 total_time\n",
    "uint32 segment_count\n",
    "# 0 planning, 1 ok, 2 infeasible, 3 invalid, 4 failed.\n",
    "uint8 status\n",
    "uint8[3] pad\n",
    "# UTF-8, NUL-padded.\n",
    "uint8[128] reason\n",
    header_msg!(),
);

const VEHICLE_COMMAND_SCHEMA: &str = concat!(
    "# aerobat::VehicleCommandV1: an operator's command (land, hold, disarm).\n",
    "aerobat_msgs/Header header\n",
    "uint64 request_id\n",
    "# 1 land, 2 hold, 3 disarm.\n",
    "uint8 command\n",
    "# 1: disarm even in the air.\n",
    "uint8 force\n",
    "uint8[6] pad\n",
    header_msg!(),
);

const ATTITUDE_COMMAND_SCHEMA: &str = concat!(
    "# aerobat::AttitudeCommandV2: position-loop output.\n",
    "aerobat_msgs/Header header\n",
    "# Desired attitude [q0 q1 q2 q3], inertial to body (Eq. 1).\n",
    "float64[4] q_d\n",
    "# Desired body rates, rad/s.\n",
    "float64[3] omega_d\n",
    "# Signed total thrust, N.\n",
    "float64 f_total\n",
    "# +1 upright, -1 inverted.\n",
    "float64 sigma\n",
    "uint8 held\n",
    "# 0 idle (motors idle, disarmed), 1 fly.\n",
    "uint8 mode\n",
    "uint8[6] pad\n",
    header_msg!(),
);

const MOTOR_COMMAND_SCHEMA: &str = concat!(
    "# aerobat::MotorCommandV1: motor thrust commands.\n",
    "aerobat_msgs/Header header\n",
    "# Motor thrusts, N (motors 1..4).\n",
    "float64[4] thrust\n",
    "uint8 armed\n",
    "uint8 saturated\n",
    "# 0 none, 1 stale command, 2 bad estimate, 3 landed.\n",
    "uint8 failsafe\n",
    "uint8[5] pad\n",
    header_msg!(),
);

const HEALTH_SCHEMA: &str = concat!(
    "# aerobat::ServiceHealthV1: a service's heartbeat.\n",
    "aerobat_msgs/Header header\n",
    "# Loop rate, Hz.\n",
    "float64 rate_hz\n",
    "# Age of the newest input, s (-1: none).\n",
    "float64 last_input_age\n",
    "uint64 published\n",
    "uint64 received\n",
    "uint64 rejected\n",
    "uint64 errors\n",
    "uint32 pid\n",
    "# 1 sim, 2 estimator, 3 planner, 4 controller, 5 bridge, 6 recorder, 7 supervisor.\n",
    "uint32 service_id\n",
    "# 0 starting, 1 ok, 2 degraded, 3 failsafe, 4 stopping, 5 error.\n",
    "uint8 status\n",
    "uint8[7] pad\n",
    header_msg!(),
);

/// ROS 2 schema of [`AutopilotStatus`].
const AUTOPILOT_STATUS_SCHEMA: &str = concat!(
    "# aerobat::AutopilotStatusV1: link and state machine of an attitude-level autopilot.\n",
    "aerobat_msgs/Header header\n",
    "# Time since the newest packet from the autopilot, s (-1: none).\n",
    "float64 link_age_s\n",
    "uint64 setpoints_sent\n",
    "uint64 packets_received\n",
    "# Garbage or truncated packets, counted and ignored.\n",
    "uint64 packets_bad\n",
    "uint32 custom_mode\n",
    "# PX4 main mode or ArduCopter mode number.\n",
    "uint32 mode\n",
    "uint32 last_ack_command\n",
    "uint32 last_ack_result\n",
    "# 0 disconnected, 1 connected, 2 audit, 3 streaming, 4 mode, 5 arming, 6 flying,\n",
    "# 7 released, 8 refused, 9 landing.\n",
    "uint8 step\n",
    "uint8 armed\n",
    "uint8 in_control_mode\n",
    "# 0 pending, 1 ok, 2 failed.\n",
    "uint8 audit\n",
    "uint8 failsafe\n",
    "uint8 link_alarm\n",
    "uint8 autopilot_failsafe\n",
    "# 1 PX4, 2 ArduPilot, 3 Betaflight.\n",
    "uint8 autopilot\n",
    "# UTF-8, NUL-padded.\n",
    "uint8[128] reason\n",
    header_msg!(),
);

/// ROS 2 schema of [`AutopilotState`].
const AUTOPILOT_STATE_SCHEMA: &str = concat!(
    "# aerobat::AutopilotStateV1: the autopilot's estimate and IMU in Aerobat's frames.\n",
    "aerobat_msgs/Header header\n",
    "# Autopilot's stamp, us (its boot clock).\n",
    "uint64 autopilot_time_us\n",
    "# Receive stamp, ns (bridge monotonic clock).\n",
    "uint64 receive_ns\n",
    "# Attitude [q0 q1 q2 q3], inertial to body (Eq. 1).\n",
    "float64[4] q\n",
    "# Body rates, rad/s.\n",
    "float64[3] omega\n",
    "# Position, m (inertial, z up).\n",
    "float64[3] pos\n",
    "# Velocity, m/s (inertial).\n",
    "float64[3] vel\n",
    "# IMU rate, rad/s, and specific force, m/s^2 (body).\n",
    "float64[3] gyro\n",
    "float64[3] accel\n",
    "# 1 attitude, 2 rates, 4 position, 8 velocity, 16 IMU.\n",
    "uint8 valid\n",
    "uint8[7] pad\n",
    header_msg!(),
);

/// Index of each topic in [`TOPICS`].
mod idx {
    pub const IMU: usize = 0;
    pub const MOCAP: usize = 1;
    pub const SIM_TRUTH: usize = 2;
    pub const ESTIMATE: usize = 3;
    pub const TRAJECTORY: usize = 4;
    pub const MISSION: usize = 5;
    pub const PLAN_STATUS: usize = 6;
    pub const ATTITUDE_COMMAND: usize = 7;
    pub const MOTOR_COMMAND: usize = 8;
    pub const HEALTH: usize = 9;
    pub const AUTOPILOT_STATUS: usize = 10;
    pub const AUTOPILOT_STATE: usize = 11;
    pub const VEHICLE_COMMAND: usize = 12;
}

/// The outer loop's own wake-up: an event service without payload that a publisher of
/// state estimates notifies, besides the estimate topic's own event, when an estimate
/// opens a new outer-loop period (`controller.period_ms`: the first estimate stamped in
/// a later period than the last notified one). The controller's estimate subscriber
/// listens on it instead of the topic's event, so the controller wakes at its 100 Hz
/// rather than at every 1 kHz estimate, and drains the estimates queued since. Its
/// limits are the estimate topic's [`Qos`].
pub const ESTIMATE_PERIOD_EVENT: &str = "aerobat/estimate/period";

/// Every topic of the bus, one entry per payload type.
pub const TOPICS: &[Topic] = &[
    Topic {
        service: "aerobat/imu",
        type_name: "aerobat::ImuV1",
        schema_name: "aerobat_msgs/msg/Imu",
        schema: IMU_SCHEMA,
        size: core::mem::size_of::<Imu>(),
        rate_hz: 1000.0,
        qos: Qos::SENSOR_FAST,
    },
    Topic {
        service: "aerobat/mocap",
        type_name: "aerobat::MocapPoseV1",
        schema_name: "aerobat_msgs/msg/MocapPose",
        schema: MOCAP_SCHEMA,
        size: core::mem::size_of::<MocapPose>(),
        rate_hz: 100.0,
        qos: Qos::SENSOR_MEDIUM,
    },
    Topic {
        service: "aerobat/sim/truth",
        type_name: "aerobat::SimTruthV1",
        schema_name: "aerobat_msgs/msg/SimTruth",
        schema: SIM_TRUTH_SCHEMA,
        size: core::mem::size_of::<SimTruth>(),
        rate_hz: 1000.0,
        qos: Qos::FAST,
    },
    Topic {
        service: "aerobat/estimate",
        type_name: "aerobat::StateEstimateV1",
        schema_name: "aerobat_msgs/msg/StateEstimate",
        schema: ESTIMATE_SCHEMA,
        size: core::mem::size_of::<StateEstimate>(),
        rate_hz: 1000.0,
        qos: Qos::FAST,
    },
    Topic {
        service: "aerobat/trajectory",
        type_name: "aerobat::TrajectoryV1",
        schema_name: "aerobat_msgs/msg/Trajectory",
        schema: TRAJECTORY_SCHEMA,
        size: core::mem::size_of::<Trajectory>(),
        rate_hz: 0.0,
        qos: Qos::LATCHED,
    },
    Topic {
        service: "aerobat/mission",
        type_name: "aerobat::MissionRequestV1",
        schema_name: "aerobat_msgs/msg/MissionRequest",
        schema: MISSION_SCHEMA,
        size: core::mem::size_of::<MissionRequest>(),
        rate_hz: 0.0,
        qos: Qos::SPORADIC,
    },
    Topic {
        service: "aerobat/plan/status",
        type_name: "aerobat::PlanStatusV1",
        schema_name: "aerobat_msgs/msg/PlanStatus",
        schema: PLAN_STATUS_SCHEMA,
        size: core::mem::size_of::<PlanStatus>(),
        rate_hz: 0.0,
        qos: Qos::LATCHED,
    },
    Topic {
        service: "aerobat/attitude_command",
        type_name: "aerobat::AttitudeCommandV2",
        schema_name: "aerobat_msgs/msg/AttitudeCommand",
        schema: ATTITUDE_COMMAND_SCHEMA,
        size: core::mem::size_of::<AttitudeCommand>(),
        rate_hz: 100.0,
        qos: Qos::MEDIUM,
    },
    Topic {
        service: "aerobat/motor_command",
        type_name: "aerobat::MotorCommandV1",
        schema_name: "aerobat_msgs/msg/MotorCommand",
        schema: MOTOR_COMMAND_SCHEMA,
        size: core::mem::size_of::<MotorCommand>(),
        rate_hz: 1000.0,
        qos: Qos::FAST,
    },
    Topic {
        service: "aerobat/health",
        type_name: "aerobat::ServiceHealthV1",
        schema_name: "aerobat_msgs/msg/ServiceHealth",
        schema: HEALTH_SCHEMA,
        size: core::mem::size_of::<ServiceHealth>(),
        rate_hz: 0.0,
        qos: Qos::HEALTH,
    },
    Topic {
        service: "aerobat/autopilot/status",
        type_name: "aerobat::AutopilotStatusV1",
        schema_name: "aerobat_msgs/msg/AutopilotStatus",
        schema: AUTOPILOT_STATUS_SCHEMA,
        size: core::mem::size_of::<AutopilotStatus>(),
        rate_hz: 10.0,
        qos: Qos::MEDIUM,
    },
    Topic {
        service: "aerobat/autopilot/state",
        type_name: "aerobat::AutopilotStateV1",
        schema_name: "aerobat_msgs/msg/AutopilotState",
        schema: AUTOPILOT_STATE_SCHEMA,
        size: core::mem::size_of::<AutopilotState>(),
        rate_hz: 100.0,
        qos: Qos::MEDIUM,
    },
    Topic {
        service: "aerobat/command",
        type_name: "aerobat::VehicleCommandV1",
        schema_name: "aerobat_msgs/msg/VehicleCommand",
        schema: VEHICLE_COMMAND_SCHEMA,
        size: core::mem::size_of::<VehicleCommand>(),
        rate_hz: 0.0,
        qos: Qos::SPORADIC,
    },
];

/// The topic with this iceoryx2 service name.
pub fn topic_by_service(service: &str) -> Option<&'static Topic> {
    TOPICS.iter().find(|t| t.service == service)
}

/// The topic with this payload type name.
pub fn topic_by_type_name(type_name: &str) -> Option<&'static Topic> {
    TOPICS.iter().find(|t| t.type_name == type_name)
}

/// Something done once per message type of the topic table, with the type known
/// ([`for_each_type`], [`visit_topic`]): the one dispatch from topics to types that
/// tools handling every topic share, instead of a match of their own per tool.
pub trait TypeVisitor {
    /// Called with the message type `T` (the payload of `T::TOPIC`).
    fn visit<T: BusMessage + crate::Fields>(&mut self);
}

macro_rules! topic_of {
    ($($t:ident => $i:expr),* $(,)?) => {
        /// A message of any topic of the table, borrowed: what nodes take in and hand
        /// out (`aerobat_nodes::Node`), one variant per message type, named after it.
        #[derive(Clone, Copy, Debug)]
        pub enum Message<'a> {
            $(
                #[doc = concat!("A [`", stringify!($t), "`].")]
                $t(&'a $t),
            )*
        }

        impl<'a> Message<'a> {
            /// The topic it is published on (its entry of [`TOPICS`]).
            pub fn topic(&self) -> &'static Topic {
                match self {
                    $(Message::$t(_) => &TOPICS[$i],)*
                }
            }

            /// The payload bytes (what the bus carries and the recorder writes after
            /// the CDR header).
            pub fn bytes(&self) -> &'a [u8] {
                match self {
                    $(Message::$t(m) => crate::as_bytes(*m),)*
                }
            }

            /// The common header (stamp, sequence number).
            pub fn header(&self) -> &'a Header {
                match self {
                    $(Message::$t(m) => &m.header,)*
                }
            }

            /// Whether the payload holds only valid values (the type's `validate`).
            pub fn validate(&self) -> Result<(), crate::MessageError> {
                match self {
                    $(Message::$t(m) => m.validate(),)*
                }
            }

            /// Whether it is published on `topic` (by service name).
            pub fn is_on(&self, topic: &Topic) -> bool {
                self.topic().service == topic.service
            }
        }

        $(
            impl<'a> From<&'a $t> for Message<'a> {
                fn from(m: &'a $t) -> Self {
                    Message::$t(m)
                }
            }

            /// The message when it is of this type, else itself back.
            impl<'a> TryFrom<Message<'a>> for &'a $t {
                type Error = Message<'a>;
                fn try_from(m: Message<'a>) -> Result<Self, Message<'a>> {
                    match m {
                        Message::$t(t) => Ok(t),
                        other => Err(other),
                    }
                }
            }
        )*

        /// Decodes a payload of the topic whose iceoryx2 service name is `service` and
        /// hands it to `f`; `None` (nothing called) for a name not in [`TOPICS`] or a
        /// payload whose length is not its type's.
        pub fn with_message<R>(service: &str, bytes: &[u8], f: impl FnOnce(Message<'_>) -> R) -> Option<R> {
            $(if service == TOPICS[$i].service {
                return crate::decode::<$t>(bytes).map(|m| f(Message::$t(&m)));
            })*
            None
        }

        /// Calls `v.visit::<T>()` for every message type, in the order of [`TOPICS`].
        pub fn for_each_type(v: &mut impl TypeVisitor) {
            $(v.visit::<$t>();)*
        }

        /// Calls `v.visit::<T>()` for the type of the topic whose iceoryx2 service name
        /// is `service`; false (nothing called) for a name not in [`TOPICS`].
        pub fn visit_topic(service: &str, v: &mut impl TypeVisitor) -> bool {
            $(if service == TOPICS[$i].service {
                v.visit::<$t>();
                return true;
            })*
            false
        }

        $(
            // SAFETY: every type of this crate is repr(C) plain data without implicit
            // padding, valid when all-zero, and its TOPIC entry names its type (tests).
            unsafe impl BusMessage for $t {
                const TOPIC: &'static Topic = &TOPICS[$i];
                #[inline]
                fn header(&self) -> &Header {
                    &self.header
                }
                #[inline]
                fn header_mut(&mut self) -> &mut Header {
                    &mut self.header
                }
                #[inline]
                fn validate(&self) -> Result<(), crate::MessageError> {
                    <$t>::validate(self)
                }
            }
        )*
    };
}

topic_of!(
    Imu => idx::IMU,
    MocapPose => idx::MOCAP,
    SimTruth => idx::SIM_TRUTH,
    StateEstimate => idx::ESTIMATE,
    Trajectory => idx::TRAJECTORY,
    MissionRequest => idx::MISSION,
    PlanStatus => idx::PLAN_STATUS,
    AttitudeCommand => idx::ATTITUDE_COMMAND,
    MotorCommand => idx::MOTOR_COMMAND,
    ServiceHealth => idx::HEALTH,
    AutopilotStatus => idx::AUTOPILOT_STATUS,
    AutopilotState => idx::AUTOPILOT_STATE,
    VehicleCommand => idx::VEHICLE_COMMAND,
);
