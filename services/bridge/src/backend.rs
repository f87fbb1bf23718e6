//! The autopilot link: where the bridge's commands go.
//!
//! # The backend seam
//!
//! A backend is one type implementing [`AutopilotBackend`], in one new file of this crate,
//! plus one arm in [`open`] and one variant of `aerobat_nodes::bridge::BackendKind`. It
//! declares its level through [`AutopilotBackend::capabilities`]:
//!
//! * **Motor level** (`attitude_level = false`, [`SimBackend`]): the bridge runs the
//!   paper's 1 kHz attitude loop (Eqs. 14, 20-22) and mixer (Eq. 4) in
//!   `aerobat_nodes::bridge::BridgeNode` and hands the backend one final
//!   `MotorCommand` per estimate through [`AutopilotBackend::send`].
//! * **Attitude level** (`attitude_level = true`, [`crate::mavlink::MavlinkBackend`]; a
//!   Betaflight MSP backend goes here too): the autopilot runs its own attitude loop and
//!   mixer. The bridge runs `aerobat_nodes::autopilot::AttitudeStream` instead: at
//!   `stream_rate_hz` (>= 100 Hz) and on every attitude command it calls
//!   [`AutopilotBackend::send_attitude`] with an `AttitudeSetpoint` in Aerobat's frames
//!   (quaternion of Eq. 1, inertial z up, body z up, collective in N, always finite and
//!   unit), also when the commands stop: a stale command gives level-descent setpoints
//!   on the stream's own deadline, then `SetpointKind::Land` (the backend asks the
//!   autopilot's own Land and keeps streaming). `AttitudeSetpoint::engage` says when
//!   the backend may take control (mode switch, arm): only after a take-off seen by this
//!   process, never by itself after a restart or after the autopilot took control back.
//!
//! `send_attitude` runs on the bridge's loop: it must not block or allocate. A backend
//! hands the setpoint to its own I/O thread (the MAVLink backend: a mutex-protected
//! mailbox read by its sender thread, which keeps its own deadline) and converts frames
//! (`crate::frames`) and thrust units (`aerobat_nodes::autopilot::ThrustMap`) there.
//!
//! Back from the backend, [`AutopilotBackend::telemetry`] (polled every loop turn) gives
//! the newest `AutopilotStatus` (link age, armed, mode, acknowledgements, audit,
//! state-machine step) and `AutopilotState` (the autopilot's attitude, rates, IMU,
//! position, velocity with both stamps), which the bridge publishes on
//! `aerobat/autopilot/status` and `aerobat/autopilot/state` (recorded to MCAP), and
//! whether the autopilot took control away ([`Telemetry::released`]: the stream then
//! stops asking to engage). [`AutopilotBackend::on_mocap`] forwards motion capture (the
//! MAVLink backend sends ODOMETRY, estimator MOCAP, so the autopilot's own failsafes have
//! a position).

use aerobat_bus::{Bus, BusError, Publisher};
use aerobat_messages::{AutopilotState, AutopilotStatus, MocapPose, MotorCommand};
use aerobat_nodes::autopilot::{AttitudeSetpoint, Capabilities};
use aerobat_nodes::bridge::{BackendKind, BridgeConfig};

/// Why a backend could not send a command (or could not open).
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The link to the autopilot failed (bus, serial port, socket...).
    #[error("backend `{backend}`: link failed: {why}")]
    Link {
        /// The backend's name.
        backend: &'static str,
        /// What failed.
        why: String,
    },
    /// The backend refused the command (it cannot express it).
    #[error("backend `{backend}`: command refused: {why}")]
    Refused {
        /// The backend's name.
        backend: &'static str,
        /// Why.
        why: String,
    },
}

impl From<BusError> for BackendError {
    fn from(e: BusError) -> Self {
        BackendError::Link {
            backend: "bus",
            why: e.to_string(),
        }
    }
}

/// What a backend reports back since the previous poll.
#[derive(Clone, Copy, Debug, Default)]
pub struct Telemetry {
    /// A new status to publish (at a few Hz and at each change of step).
    pub status: Option<AutopilotStatus>,
    /// A new state sample to publish.
    pub state: Option<AutopilotState>,
    /// The autopilot took control away (left the mode, disarmed on its own).
    pub released: bool,
}

/// The seam between the bridge and an autopilot (see the module docs).
pub trait AutopilotBackend {
    /// A short name for logs (`"sim"`, `"mavlink"`).
    fn name(&self) -> &'static str;

    /// What it can fly; constant for the backend's life.
    fn capabilities(&self) -> Capabilities;

    /// Motor level: sends one motor command (stamped, sequenced, every thrust finite and
    /// clamped to the vehicle's `[f_min, f_max]`, N; `armed` 0: the motors must not spin).
    /// Return [`BackendError::Link`] when the link is down: the bridge counts the error
    /// and goes on. An attitude-level backend refuses.
    fn send(&mut self, cmd: &MotorCommand) -> Result<(), BackendError> {
        let _ = cmd;
        Err(BackendError::Refused {
            backend: self.name(),
            why: "takes attitude setpoints, not motor commands".into(),
        })
    }

    /// Attitude level: hands over the newest setpoint (never blocks or allocates). A
    /// motor-level backend refuses.
    fn send_attitude(&mut self, sp: &AttitudeSetpoint) -> Result<(), BackendError> {
        let _ = sp;
        Err(BackendError::Refused {
            backend: self.name(),
            why: "takes motor commands, not attitude setpoints".into(),
        })
    }

    /// Motion capture to forward to the autopilot (default: not forwarded).
    fn on_mocap(&mut self, pose: &MocapPose) {
        let _ = pose;
    }

    /// What happened since the previous call (default: nothing to report).
    fn telemetry(&mut self) -> Telemetry {
        Telemetry::default()
    }
}

/// Motor commands to the simulator over the bus (`aerobat/motor_command`), header as
/// the bridge node set it.
pub struct SimBackend {
    publisher: Publisher<MotorCommand>,
    caps: Capabilities,
}

impl SimBackend {
    /// Opens `aerobat/motor_command` on `bus`; `caps` is what it reports
    /// ([`Capabilities::of`]).
    pub fn new(bus: &Bus, caps: Capabilities) -> Result<Self, BusError> {
        Ok(Self {
            publisher: bus.publisher::<MotorCommand>()?,
            caps,
        })
    }
}

impl AutopilotBackend for SimBackend {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn capabilities(&self) -> Capabilities {
        self.caps
    }

    fn send(&mut self, cmd: &MotorCommand) -> Result<(), BackendError> {
        self.publisher
            .publish(cmd)
            .map(|_| ())
            .map_err(|e| BackendError::Link {
                backend: "sim",
                why: e.to_string(),
            })
    }
}

/// The backend `cfg.backend` names, for `vehicle` (its motors' range; the Betaflight
/// backend's thrust and weight), reporting [`Capabilities::of`] the two.
pub fn open(
    cfg: &BridgeConfig,
    bus: &Bus,
    vehicle: &aerobat_model::VehicleParams,
) -> Result<Box<dyn AutopilotBackend>, BackendError> {
    let caps = Capabilities::of(cfg, vehicle.actuator.f_min);
    Ok(match cfg.backend {
        BackendKind::Sim => Box::new(SimBackend::new(bus, caps)?),
        BackendKind::Mavlink => Box::new(crate::mavlink::MavlinkBackend::open(&cfg.mavlink, caps)?),
        BackendKind::Betaflight => Box::new(crate::betaflight::BetaflightBackend::open(
            &cfg.betaflight,
            caps,
            cfg.betaflight.full_thrust_n.unwrap_or(vehicle.actuator.f_max),
            cfg.landed_height_m,
            vehicle.mass * vehicle.gravity,
        )?),
    })
}
