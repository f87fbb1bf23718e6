//! The autopilot link: where the bridge's motor commands go.

use aerobat_bus::{Bus, BusError, Publisher};
use aerobat_messages::MotorCommand;
use aerobat_nodes::bridge::BackendKind;

/// Why a backend could not send a motor command.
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
    #[error("backend `{backend}`: motor command refused: {why}")]
    Refused {
        /// The backend's name.
        backend: &'static str,
        /// Why.
        why: String,
    },
}

/// The seam between the bridge and an autopilot. The bridge hands every backend motor
/// commands that are already final: stamped (simulated or monotonic time, ns), sequenced,
/// every thrust finite (never NaN) and clamped to the vehicle's `[f_min, f_max]` (N), with
/// `armed` (0: the motors must not spin, whatever `thrust` says) and the failsafe code.
///
/// [`SimBackend`] publishes them to the simulator. A real-autopilot backend (PX4 actuator
/// setpoints over uORB/MAVLink, a serial ESC link...) implements this trait next: convert
/// the thrusts to its actuator units, honour `armed`, and return [`BackendError::Link`]
/// when the link is down (the bridge counts the error and goes on with the next command;
/// the autopilot's own failsafe covers a dead link).
pub trait AutopilotBackend {
    /// A short name for logs (`"sim"`).
    fn name(&self) -> &'static str;
    /// Sends one motor command (already clamped, never NaN).
    fn send(&mut self, cmd: &MotorCommand) -> Result<(), BackendError>;
}

/// Motor commands to the simulator over the bus (`aerobat/motor_command`), header as
/// the bridge node set it.
pub struct SimBackend {
    publisher: Publisher<MotorCommand>,
}

impl SimBackend {
    /// Opens `aerobat/motor_command` on `bus`.
    pub fn new(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            publisher: bus.publisher::<MotorCommand>()?,
        })
    }
}

impl AutopilotBackend for SimBackend {
    fn name(&self) -> &'static str {
        "sim"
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

/// The backend `config.bridge.backend` names.
pub fn open(kind: BackendKind, bus: &Bus) -> Result<Box<dyn AutopilotBackend>, BusError> {
    Ok(match kind {
        BackendKind::Sim => Box::new(SimBackend::new(bus)?),
    })
}
