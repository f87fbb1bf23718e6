//! Telemetry of an attitude-level autopilot backend (MAVLink to PX4 or ArduPilot,
//! Betaflight over MSP): the link and state-machine status (`aerobat/autopilot/status`)
//! and the autopilot's own state estimate and IMU (`aerobat/autopilot/state`), both in
//! Aerobat's frames (inertial x, y, z up; body x forward, y left, z up; the quaternion of
//! Eq. 1), whatever the wire frame was.

use crate::error::Check;
use crate::fields::impl_fields;
use crate::msgs::{Header, Imu, REASON_LEN};
use crate::validate::{read_text, write_text};
use crate::MessageError;
use iceoryx2::prelude::ZeroCopySend;

/// [`AutopilotStatus::step`]: no heartbeat from the autopilot (yet, or for longer than
/// the link timeout).
pub const AP_STEP_DISCONNECTED: u8 = 0;
/// [`AutopilotStatus::step`]: heartbeat seen; requesting the telemetry rates.
pub const AP_STEP_CONNECTED: u8 = 1;
/// [`AutopilotStatus::step`]: reading the safety parameters.
pub const AP_STEP_AUDIT: u8 = 2;
/// [`AutopilotStatus::step`]: audit passed, streaming setpoints, not in control yet
/// (waiting for a take-off, or for the stream to be long enough).
pub const AP_STEP_STREAMING: u8 = 3;
/// [`AutopilotStatus::step`]: asked for the offboard / guided mode, waiting for the
/// acknowledgement and the heartbeat showing it.
pub const AP_STEP_MODE: u8 = 4;
/// [`AutopilotStatus::step`]: in the mode, asked to arm.
pub const AP_STEP_ARMING: u8 = 5;
/// [`AutopilotStatus::step`]: armed in the offboard / guided mode: the bridge flies.
pub const AP_STEP_FLYING: u8 = 6;
/// [`AutopilotStatus::step`]: the autopilot left the mode (or disarmed) on its own; the
/// bridge does not take control back by itself (a new take-off asks again).
pub const AP_STEP_RELEASED: u8 = 7;
/// [`AutopilotStatus::step`]: the parameter audit failed: arming refused (`reason`
/// names the parameter and the value wanted).
pub const AP_STEP_REFUSED: u8 = 8;
/// [`AutopilotStatus::step`]: the bridge asked the autopilot to land (command stale).
pub const AP_STEP_LANDING: u8 = 9;

/// [`AutopilotStatus::audit`]: not read yet.
pub const AP_AUDIT_PENDING: u8 = 0;
/// [`AutopilotStatus::audit`]: every safety parameter as wanted.
pub const AP_AUDIT_OK: u8 = 1;
/// [`AutopilotStatus::audit`]: a parameter differs (or could not be read): see `reason`.
pub const AP_AUDIT_FAILED: u8 = 2;

/// [`AutopilotStatus::autopilot`]: PX4 over MAVLink.
pub const AP_KIND_PX4: u8 = 1;
/// [`AutopilotStatus::autopilot`]: ArduPilot (Copter) over MAVLink.
pub const AP_KIND_ARDUPILOT: u8 = 2;
/// [`AutopilotStatus::autopilot`]: Betaflight over MSP.
pub const AP_KIND_BETAFLIGHT: u8 = 3;

/// [`AutopilotState::valid`] bit: `q` holds the autopilot's attitude.
pub const AP_VALID_ATTITUDE: u8 = 1;
/// [`AutopilotState::valid`] bit: `omega` holds its body rates.
pub const AP_VALID_RATES: u8 = 2;
/// [`AutopilotState::valid`] bit: `pos` holds its local position.
pub const AP_VALID_POSITION: u8 = 4;
/// [`AutopilotState::valid`] bit: `vel` holds its velocity.
pub const AP_VALID_VELOCITY: u8 = 8;
/// [`AutopilotState::valid`] bit: `gyro` and `accel` hold an IMU sample.
pub const AP_VALID_IMU: u8 = 16;
/// [`AutopilotState::valid`] bit: `gyro` and `accel` are a sample that no earlier
/// state on the topic carried (set on the first state that carries it): what an
/// estimator on the autopilot's IMU integrates, once per sample.
pub const AP_VALID_IMU_NEW: u8 = 32;

/// The link to an attitude-level autopilot and the bridge's connection/arming state
/// machine (a few Hz, and at each change of step). Topic `aerobat/autopilot/status`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("aerobat::AutopilotStatusV1")]
pub struct AutopilotStatus {
    /// Stamp (ns, the stack's clock); sequence number.
    pub header: Header,
    /// Time since the newest packet from the autopilot, s (receive clock); -1: none yet.
    pub link_age_s: f64,
    /// Setpoints sent since start, count.
    pub setpoints_sent: u64,
    /// Packets received from the autopilot and decoded, count.
    pub packets_received: u64,
    /// Bytes or packets received that did not decode (garbage, truncated, bad CRC),
    /// counted and ignored, count.
    pub packets_bad: u64,
    /// The autopilot's raw HEARTBEAT `custom_mode`.
    pub custom_mode: u32,
    /// The decoded mode: PX4 main mode (`(custom_mode >> 16) & 0xff`, OFFBOARD 6),
    /// ArduCopter mode number (GUIDED_NOGPS 20).
    pub mode: u32,
    /// Command id (MAV_CMD) of the newest COMMAND_ACK; 0: none yet.
    pub last_ack_command: u32,
    /// Result (MAV_RESULT) of that acknowledgement.
    pub last_ack_result: u32,
    /// State-machine step, `AP_STEP_*`.
    pub step: u8,
    /// 1 when the autopilot reports itself armed.
    pub armed: u8,
    /// 1 when the autopilot is in the offboard / guided mode the bridge flies in.
    pub in_control_mode: u8,
    /// Parameter audit, `AP_AUDIT_*`.
    pub audit: u8,
    /// The bridge's setpoint failsafe, `FAILSAFE_*` (stale command: level descent).
    pub failsafe: u8,
    /// 1 while the link is older than the link timeout (alarm).
    pub link_alarm: u8,
    /// 1 once the autopilot left the control mode on its own (its failsafe, or a pilot).
    pub autopilot_failsafe: u8,
    /// Which autopilot, `AP_KIND_*`.
    pub autopilot: u8,
    /// What the newest step or refusal says (UTF-8, NUL-padded), e.g. the parameter that
    /// failed the audit and the value wanted.
    pub reason: [u8; REASON_LEN],
}
impl_fields!(AutopilotStatus, "AutopilotStatus" {
    header, link_age_s, setpoints_sent, packets_received, packets_bad, custom_mode, mode,
    last_ack_command, last_ack_result, step, armed, in_control_mode, audit, failsafe, link_alarm,
    autopilot_failsafe, autopilot, reason
});

impl Default for AutopilotStatus {
    /// All zero (the bus's rule for a fresh sample): link age 0 until the first report.
    fn default() -> Self {
        Self {
            header: Header::default(),
            link_age_s: 0.0,
            setpoints_sent: 0,
            packets_received: 0,
            packets_bad: 0,
            custom_mode: 0,
            mode: 0,
            last_ack_command: 0,
            last_ack_result: 0,
            step: AP_STEP_DISCONNECTED,
            armed: 0,
            in_control_mode: 0,
            audit: AP_AUDIT_PENDING,
            failsafe: 0,
            link_alarm: 0,
            autopilot_failsafe: 0,
            autopilot: 0,
            reason: [0; REASON_LEN],
        }
    }
}

impl AutopilotStatus {
    /// Sets the reason text (cut at 127 bytes, at a character boundary).
    pub fn set_reason(&mut self, why: &str) {
        write_text(&mut self.reason, why);
    }

    /// The reason text.
    pub fn reason(&self) -> &str {
        read_text(&self.reason)
    }

    /// See [`crate::BusMessage::validate`].
    pub fn validate(&self) -> Result<(), MessageError> {
        const M: &str = "AutopilotStatus";
        let c = Check(M);
        c.finite("link_age_s", self.link_age_s)?;
        if !(self.link_age_s >= 0.0 || self.link_age_s == -1.0) {
            return Err(MessageError::out_of_range(
                M,
                "link_age_s",
                self.link_age_s,
                ">= 0 s, or -1 for none",
            ));
        }
        c.code(
            "step",
            self.step.into(),
            AP_STEP_LANDING.into(),
            "0..=9 (AP_STEP_*)",
        )?;
        c.flag("armed", self.armed)?;
        c.flag("in_control_mode", self.in_control_mode)?;
        c.code(
            "audit",
            self.audit.into(),
            AP_AUDIT_FAILED.into(),
            "0..=2 (AP_AUDIT_*)",
        )?;
        c.code("failsafe", self.failsafe.into(), 3, "0..=3 (FAILSAFE_*)")?;
        c.flag("link_alarm", self.link_alarm)?;
        c.flag("autopilot_failsafe", self.autopilot_failsafe)?;
        c.code(
            "autopilot",
            self.autopilot.into(),
            AP_KIND_BETAFLIGHT.into(),
            "0..=3 (AP_KIND_*)",
        )?;
        c.text("reason", &self.reason)
    }
}

/// The autopilot's own estimate and IMU, converted to Aerobat's frames (fields not
/// reported yet are zero, their `valid` bit clear). Topic `aerobat/autopilot/state`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::AutopilotStateV1")]
pub struct AutopilotState {
    /// Stamp (ns, the stack's clock at receipt); sequence number.
    pub header: Header,
    /// The autopilot's own stamp of the newest sample (its boot clock), us.
    pub autopilot_time_us: u64,
    /// When the bridge received the newest sample, ns on its monotonic clock (freshness
    /// is judged on this stamp only, never on the autopilot's).
    pub receive_ns: u64,
    /// Attitude `[q0 q1 q2 q3]`, inertial to body (Eq. 1), unit norm.
    pub q: [f64; 4],
    /// Body rates, rad/s (body x forward, y left, z up).
    pub omega: [f64; 3],
    /// Local position, m (inertial, z up).
    pub pos: [f64; 3],
    /// Velocity, m/s (inertial, z up).
    pub vel: [f64; 3],
    /// IMU body rate, rad/s (body axes as `omega`).
    pub gyro: [f64; 3],
    /// IMU specific force, m/s^2 (body axes; at rest upright `[0, 0, +g]`).
    pub accel: [f64; 3],
    /// Which fields hold data, `AP_VALID_*` bits.
    pub valid: u8,
    /// Zero.
    pub pad: [u8; 7],
}
impl_fields!(AutopilotState, "AutopilotState" {
    header, autopilot_time_us, receive_ns, q, omega, pos, vel, gyro, accel, valid, pad
});

impl AutopilotState {
    /// The IMU sample this state brings first ([`AP_VALID_IMU_NEW`]), as an [`Imu`]
    /// message stamped with this state's stamp (the stack's clock when the bridge
    /// received it) and sequence number; None when the state brings no new sample.
    pub fn new_imu_sample(&self) -> Option<Imu> {
        (self.valid & AP_VALID_IMU_NEW != 0).then_some(Imu {
            header: self.header,
            gyro: self.gyro,
            accel: self.accel,
        })
    }

    /// See [`crate::BusMessage::validate`] (a zero `q` passes while its valid bit is clear).
    pub fn validate(&self) -> Result<(), MessageError> {
        let c = Check("AutopilotState");
        if self.valid & AP_VALID_ATTITUDE != 0 {
            c.quat("q", &self.q)?;
        } else {
            c.finite_n("q", &self.q)?;
        }
        c.finite_n("omega", &self.omega)?;
        c.finite_n("pos", &self.pos)?;
        c.finite_n("vel", &self.vel)?;
        c.finite_n("gyro", &self.gyro)?;
        c.finite_n("accel", &self.accel)?;
        c.code("valid", self.valid.into(), 63, "0..=63 (AP_VALID_* bits)")?;
        if self.valid & AP_VALID_IMU_NEW != 0 && self.valid & AP_VALID_IMU == 0 {
            return Err(MessageError::out_of_range(
                "AutopilotState",
                "valid",
                f64::from(self.valid),
                "AP_VALID_IMU_NEW only with AP_VALID_IMU",
            ));
        }
        c.pad("pad", &self.pad)
    }
}
