//! Betaflight 4.6 for Aerobat: the wire formats and the maps, pure (no sockets, no clock).
//!
//! Aerobat flies Betaflight two ways at once in simulation, and the first way alone on a
//! vehicle:
//!
//! * **Bridge** (`bridge.backend = "betaflight"`): Betaflight runs the attitude (ANGLE
//!   mode) and rate loops and the mixer; Aerobat's 100 Hz position loop (Sec. III, Eqs.
//!   6-13) produces the attitude command `(q_d, f_total)`, which [`sticks`] turns into
//!   the RC sticks Betaflight's ANGLE mode flies: roll and pitch angle sticks, a yaw rate
//!   stick and a throttle stick from the collective thrust ([`sticks::ThrottleMap`],
//!   derived from the firmware's mixer), plus the arming switch on AUX1. Settings are
//!   written with Betaflight's CLI through the MSP port ([`sticks::cli_script`]) and the
//!   state is read back over MSP v1 ([`msp`]).
//! * **Hardware in the loop** (`sim.hil = "betaflight"`): Aerobat's simulator is the
//!   physics of the SITL firmware: it sends the firmware's `fdm_packet` (IMU, attitude,
//!   pressure) and takes its `servo_packet` motor outputs ([`sitl`]), which go through the
//!   vehicle's actuator model (Eq. 5 bounds, rate limit and lag) into the plant of Eqs.
//!   2-3.
//!
//! ## Frames (checked against the firmware source, `src/platform/SIMULATOR/sitl.c`)
//! Aerobat's body frame is forward-left-up (body z along the thrust), its inertial frame
//! z up, and its quaternion maps inertial to body coordinates (Eq. 1). Betaflight's
//! internal body frame is the same forward-left-up frame (roll right, pitch nose down and
//! yaw left positive as rotations about x, y, z), but the SITL entry point flips the
//! signs of what it reads: gyro y and z, all three accelerometer axes, and two entries of
//! the rotation matrix it builds from the quaternion. [`sitl::FdmPacket::from_state`]
//! undoes each flip so that what the firmware ends up with is the true state.
//!
//! ## Motors
//! Aerobat's vehicle is a plus: motor 1 on +y, 2 on -x, 3 on -y, 4 on +x; 1 and 3 spin
//! opposite to 2 and 4 (Eq. 4). Betaflight's `QUADP` mixer (`mixer_init.c`) numbers them
//! rear (1), right (2), left (3), front (4) with the same spin pairs, and SITL sends
//! motor `k` at packet index `(k + 2) mod 4` (an ordering for Gazebo's ArduCopter
//! plugin). [`sitl::aerobat_motor_order`] undoes both.

#![warn(missing_docs)]

pub mod msp;
pub mod sitl;
pub mod sticks;

/// Why a packet or an input was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// A packet of the wrong length.
    #[error("{what}: {got} bytes, expected {expected}")]
    Length {
        /// The packet kind.
        what: &'static str,
        /// Bytes received.
        got: usize,
        /// Bytes expected.
        expected: usize,
    },
    /// A field that is not finite or out of its range.
    #[error("{what}: field `{field}` is {value}: {why}")]
    Field {
        /// The packet or input kind.
        what: &'static str,
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// An MSP frame that could not be parsed.
    #[error("MSP: {0}")]
    Msp(String),
}
