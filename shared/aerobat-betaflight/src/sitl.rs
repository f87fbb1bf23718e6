//! Betaflight SITL's UDP packets (`src/platform/SIMULATOR/target/SITL/target.h`), all
//! little-endian, C layout without padding:
//!
//! | packet | port | layout | bytes |
//! |---|---|---|---|
//! | `fdm_packet` (state, to the firmware) | 9003 | 18 `double`: timestamp, gyro[3], accel[3], quat[4], velocity[3], position[3], pressure | 144 |
//! | `servo_packet` (motors, from it) | 9002 | 4 `float` motor_speed | 16 |
//! | `rc_packet` (sticks, to it) | 9004 | `double` timestamp, 16 `uint16` channels | 40 |
//!
//! What the firmware does with the state (`sitl.c`, `updateState`): accelerometer axis
//! `i` becomes `-accel[i] * 256 / 9.80665`; gyro becomes `(+g0, -g1, -g2)` in deg/s; the
//! quaternion goes to `imuSetAttitudeQuat` (the attitude is used as sent; the firmware's
//! own AHRS is off in SITL), whose rotation matrix has entries `[1][0]` and `[2][0]`
//! negated in a simulator build (`imu.c`). The timestamp sets the firmware's clock rate
//! when consecutive ones differ by less than 20 ms; a constant timestamp leaves its clock
//! on the wall clock, which is what Aerobat sends (observed: simulated stamps made the
//! firmware clock jump and once tripped its RX failsafe).

use crate::WireError;
use aerobat_math::{Quat, Vec3};

/// Bytes of an `fdm_packet`.
pub const FDM_LEN: usize = 144;
/// Bytes of a `servo_packet`.
pub const SERVO_LEN: usize = 16;
/// Bytes of an `rc_packet`.
pub const RC_LEN: usize = 40;
/// RC channels in an `rc_packet`.
pub const RC_CHANNELS: usize = 16;

/// UDP port the firmware reads state from.
pub const PORT_STATE: u16 = 9003;
/// UDP port the firmware sends motor outputs to.
pub const PORT_MOTORS: u16 = 9002;
/// UDP port the firmware reads RC from.
pub const PORT_RC: u16 = 9004;
/// TCP port of the firmware's first serial port (MSP, and the CLI through it).
pub const PORT_MSP: u16 = 5761;

/// Sea-level pressure of the ISA atmosphere, Pa.
pub const ISA_P0_PA: f64 = 101_325.0;

/// Pressure of the ISA troposphere at height `h` (m above sea level), Pa.
pub fn isa_pressure(h: f64) -> f64 {
    ISA_P0_PA * (1.0 - 2.255_77e-5 * h).max(0.0).powf(5.255_88)
}

/// One `fdm_packet`, fields as they go on the wire.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FdmPacket {
    /// s (Aerobat sends a constant, see the module docs).
    pub timestamp: f64,
    /// Body rates as the firmware expects them: forward-right-down axes, rad/s.
    pub gyro: [f64; 3],
    /// Minus the specific force in forward-left-up body axes, m/s^2 (the firmware negates
    /// it back).
    pub accel: [f64; 3],
    /// `(w, x, -y, -z)` of the body-to-inertial rotation (see [`FdmPacket::from_state`]).
    pub quat: [f64; 4],
    /// Inertial velocity, m/s (only the firmware's virtual GPS reads it).
    pub velocity: [f64; 3],
    /// Inertial position, m (only the firmware's virtual GPS reads it).
    pub position: [f64; 3],
    /// Static pressure, Pa (the firmware's virtual barometer).
    pub pressure: f64,
}

impl FdmPacket {
    /// The packet of a state in Aerobat's conventions: `q` (Eq. 1, inertial to body),
    /// `gyro` and `specific_force` measured in Aerobat's forward-left-up body axes
    /// (rad/s, m/s^2), inertial `vel` and `pos` (m/s, m, z up). The conversions, each the
    /// inverse of a flip `sitl.c` applies:
    /// * gyro `(p, -q, -r)`: the firmware turns it back into `(p, q, r)`;
    /// * accel `-f`: the firmware negates it back into `f` (`+1 g` on z at rest);
    /// * quaternion `(w, -x, y, z)` of Eq. 1's `q`, which is `(w, x, -y, -z)` of the
    ///   body-to-inertial rotation: with the simulator build's two negated matrix entries
    ///   the firmware's roll, pitch and heading are then the true ones.
    ///
    /// Refuses non-finite input (nothing non-finite reaches the firmware).
    pub fn from_state(
        q: &Quat,
        gyro: &Vec3,
        specific_force: &Vec3,
        vel: &Vec3,
        pos: &Vec3,
    ) -> Result<Self, WireError> {
        let q = q.normalized();
        let p = Self {
            timestamp: 0.0,
            gyro: [gyro.x, -gyro.y, -gyro.z],
            accel: [-specific_force.x, -specific_force.y, -specific_force.z],
            quat: [q.w, -q.x, q.y, q.z],
            velocity: [vel.x, vel.y, vel.z],
            position: [pos.x, pos.y, pos.z],
            pressure: isa_pressure(pos.z),
        };
        p.check()?;
        Ok(p)
    }

    fn fields(&self) -> [f64; 18] {
        let mut f = [0.0; 18];
        f[0] = self.timestamp;
        f[1..4].copy_from_slice(&self.gyro);
        f[4..7].copy_from_slice(&self.accel);
        f[7..11].copy_from_slice(&self.quat);
        f[11..14].copy_from_slice(&self.velocity);
        f[14..17].copy_from_slice(&self.position);
        f[17] = self.pressure;
        f
    }

    fn check(&self) -> Result<(), WireError> {
        const NAMES: [&str; 18] = [
            "timestamp",
            "gyro[0]",
            "gyro[1]",
            "gyro[2]",
            "accel[0]",
            "accel[1]",
            "accel[2]",
            "quat[0]",
            "quat[1]",
            "quat[2]",
            "quat[3]",
            "velocity[0]",
            "velocity[1]",
            "velocity[2]",
            "position[0]",
            "position[1]",
            "position[2]",
            "pressure",
        ];
        for (v, name) in self.fields().iter().zip(NAMES) {
            if !v.is_finite() {
                return Err(WireError::Field {
                    what: "fdm_packet",
                    field: name,
                    value: *v,
                    why: "must be finite",
                });
            }
        }
        Ok(())
    }

    /// The 144 bytes of the packet.
    pub fn encode(&self) -> [u8; FDM_LEN] {
        let mut out = [0u8; FDM_LEN];
        for (i, v) in self.fields().iter().enumerate() {
            out[8 * i..8 * i + 8].copy_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Parses 144 bytes (a firmware double or a test reads them back).
    pub fn decode(b: &[u8]) -> Result<Self, WireError> {
        if b.len() != FDM_LEN {
            return Err(WireError::Length {
                what: "fdm_packet",
                got: b.len(),
                expected: FDM_LEN,
            });
        }
        let f = |i: usize| f64::from_le_bytes(b[8 * i..8 * i + 8].try_into().unwrap_or([0; 8]));
        Ok(Self {
            timestamp: f(0),
            gyro: [f(1), f(2), f(3)],
            accel: [f(4), f(5), f(6)],
            quat: [f(7), f(8), f(9), f(10)],
            velocity: [f(11), f(12), f(13)],
            position: [f(14), f(15), f(16)],
            pressure: f(17),
        })
    }
}

/// A `servo_packet`: the four motor outputs in the firmware's packet order, normalised
/// (`(pwm - min_command) / 1000`: 0..1; with 3D mode `(pwm - 3d_neutral) / 500`, -1..1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoPacket {
    /// Packet order: index `(k + 2) mod 4` holds Betaflight motor `k` (1-based).
    pub motor_speed: [f32; 4],
}

impl ServoPacket {
    /// Parses 16 bytes; refused: another length, or a non-finite value.
    pub fn decode(b: &[u8]) -> Result<Self, WireError> {
        if b.len() != SERVO_LEN {
            return Err(WireError::Length {
                what: "servo_packet",
                got: b.len(),
                expected: SERVO_LEN,
            });
        }
        let mut m = [0f32; 4];
        for (i, v) in m.iter_mut().enumerate() {
            *v = f32::from_le_bytes(b[4 * i..4 * i + 4].try_into().unwrap_or([0; 4]));
            if !v.is_finite() {
                return Err(WireError::Field {
                    what: "servo_packet",
                    field: "motor_speed",
                    value: f64::from(*v),
                    why: "must be finite",
                });
            }
        }
        Ok(Self { motor_speed: m })
    }

    /// The 16 bytes (what the firmware sends; for tests and doubles).
    pub fn encode(&self) -> [u8; SERVO_LEN] {
        let mut out = [0u8; SERVO_LEN];
        for (i, v) in self.motor_speed.iter().enumerate() {
            out[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// The outputs of Aerobat's motors 1..4 ([`aerobat_motor_order`]).
    pub fn aerobat_order(&self) -> [f64; 4] {
        aerobat_motor_order(&self.motor_speed.map(f64::from))
    }
}

/// Packet-order motor outputs to Aerobat's motor order, for Betaflight's `QUADP` mixer.
/// Aerobat motor 1 (+y, left) is Betaflight's LEFT (3, packet index 1), 2 (-x) its REAR
/// (1, index 3), 3 (-y) its RIGHT (2, index 0), 4 (+x) its FRONT (4, index 2).
pub fn aerobat_motor_order(packet: &[f64; 4]) -> [f64; 4] {
    [packet[1], packet[3], packet[0], packet[2]]
}

/// The thrust command of one motor for a firmware output (N), the HIL actuator map: the
/// output is the fraction of full thrust, `f = s f_max` for `s` in [0, 1] (the variable-
/// pitch rotor's collective and the fixed-pitch rotor's throttle both taken as linear in
/// thrust); with `reversible` (Betaflight's 3D mode, `s` in [-1, 1]) negative outputs
/// give `s |f_min|` when the vehicle reverses (`f_min < 0`). The plant's actuator model
/// then applies the rate limit, lag and the bounds of Eq. 5.
pub fn motor_thrust(s: f64, f_min: f64, f_max: f64, reversible: bool) -> f64 {
    if !s.is_finite() {
        return f_min.max(0.0);
    }
    if s >= 0.0 {
        s.min(1.0) * f_max
    } else if reversible && f_min < 0.0 {
        s.max(-1.0) * -f_min
    } else {
        0.0
    }
}

/// One `rc_packet`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RcPacket {
    /// s (the firmware ignores it).
    pub timestamp: f64,
    /// Channels in us (1000..2000), Betaflight's default map `AETR1234`: roll, pitch,
    /// throttle, yaw, then AUX1.. (the firmware's `rcmap`).
    pub channels: [u16; RC_CHANNELS],
}

impl RcPacket {
    /// The 40 bytes.
    pub fn encode(&self) -> [u8; RC_LEN] {
        let mut out = [0u8; RC_LEN];
        out[..8].copy_from_slice(&self.timestamp.to_le_bytes());
        for (i, c) in self.channels.iter().enumerate() {
            out[8 + 2 * i..10 + 2 * i].copy_from_slice(&c.to_le_bytes());
        }
        out
    }

    /// Parses 40 bytes.
    pub fn decode(b: &[u8]) -> Result<Self, WireError> {
        if b.len() != RC_LEN {
            return Err(WireError::Length {
                what: "rc_packet",
                got: b.len(),
                expected: RC_LEN,
            });
        }
        let mut channels = [0u16; RC_CHANNELS];
        for (i, c) in channels.iter_mut().enumerate() {
            *c = u16::from_le_bytes([b[8 + 2 * i], b[9 + 2 * i]]);
        }
        Ok(Self {
            timestamp: f64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8])),
            channels,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The firmware's reading of a packet, transcribed from `sitl.c` (`updateState`) and
    /// `imu.c` (`imuComputeRotationMatrix`, simulator build; `imuUpdateEulerAngles`):
    /// (accel FLU in g, gyro deg/s, roll deg, pitch deg, heading deg).
    fn firmware_reading(p: &FdmPacket) -> ([f64; 3], [f64; 3], f64, f64, f64) {
        let acc = [
            -p.accel[0] / 9.80665,
            -p.accel[1] / 9.80665,
            -p.accel[2] / 9.80665,
        ];
        let r2d = 180.0 / std::f64::consts::PI;
        let gyro = [p.gyro[0] * r2d, -p.gyro[1] * r2d, -p.gyro[2] * r2d];
        let [w, x, y, z] = p.quat;
        let m00 = 1.0 - 2.0 * y * y - 2.0 * z * z;
        let m10 = -2.0 * (x * y + w * z); // negated in a simulator build
        let m20 = -2.0 * (x * z - w * y); // negated in a simulator build
        let m21 = 2.0 * (y * z + w * x);
        let m22 = 1.0 - 2.0 * x * x - 2.0 * y * y;
        let roll = m21.atan2(m22) * r2d;
        let pitch = (std::f64::consts::FRAC_PI_2 - (-m20).clamp(-1.0, 1.0).acos()) * r2d;
        let mut heading = -m10.atan2(m00) * r2d;
        if heading < 0.0 {
            heading += 360.0;
        }
        (acc, gyro, roll, pitch, heading)
    }

    #[test]
    fn byte_layout_is_the_c_struct() {
        // GIVEN a packet with distinct field values
        let p = FdmPacket {
            timestamp: 1.0,
            gyro: [2.0, 3.0, 4.0],
            accel: [5.0, 6.0, 7.0],
            quat: [8.0, 9.0, 10.0, 11.0],
            velocity: [12.0, 13.0, 14.0],
            position: [15.0, 16.0, 17.0],
            pressure: 18.0,
        };
        // WHEN encoded
        let b = p.encode();
        // THEN double i of the C struct (declaration order of target.h) is value i + 1
        for i in 0..18 {
            let v = f64::from_le_bytes(b[8 * i..8 * i + 8].try_into().unwrap());
            assert_eq!(v, (i + 1) as f64, "double {i}");
        }
        assert_eq!(FdmPacket::decode(&b).unwrap(), p);
        // AND the servo and RC packets have the C sizes and offsets
        let s = ServoPacket {
            motor_speed: [0.1, 0.2, 0.3, 0.4],
        };
        let sb = s.encode();
        assert_eq!(f32::from_le_bytes(sb[12..16].try_into().unwrap()), 0.4);
        assert_eq!(ServoPacket::decode(&sb).unwrap(), s);
        let mut ch = [1500u16; RC_CHANNELS];
        ch[15] = 1234;
        let r = RcPacket {
            timestamp: 0.0,
            channels: ch,
        };
        let rb = r.encode();
        assert_eq!(u16::from_le_bytes([rb[38], rb[39]]), 1234);
        assert_eq!(RcPacket::decode(&rb).unwrap(), r);
    }

    #[test]
    fn short_or_non_finite_packets_are_refused() {
        // GIVEN truncated packets and a NaN motor output; WHEN decoded; THEN errors
        assert!(ServoPacket::decode(&[0u8; 15]).is_err());
        assert!(FdmPacket::decode(&[0u8; 143]).is_err());
        assert!(RcPacket::decode(&[0u8; 41]).is_err());
        let nan = ServoPacket {
            motor_speed: [0.0, f32::NAN, 0.0, 0.0],
        };
        assert!(ServoPacket::decode(&nan.encode()).is_err());
        // AND a non-finite state never becomes a packet
        let z = Vec3::zeros();
        let bad = Vec3::new(f64::NAN, 0.0, 0.0);
        assert!(FdmPacket::from_state(&Quat::IDENTITY, &bad, &z, &z, &z).is_err());
    }

    #[test]
    fn level_at_rest_reads_one_g_up_and_zero_angles() {
        // GIVEN the vehicle level at rest, heading 0 (specific force +g along body z)
        let z = Vec3::zeros();
        let p = FdmPacket::from_state(&Quat::IDENTITY, &z, &Vec3::new(0.0, 0.0, 9.80665), &z, &z).unwrap();
        // WHEN the firmware reads it; THEN +1 g on its z axis, level, heading 0
        let (acc, _, roll, pitch, heading) = firmware_reading(&p);
        assert!((acc[2] - 1.0).abs() < 1e-12 && acc[0].abs() < 1e-12);
        assert!(roll.abs() < 1e-9 && pitch.abs() < 1e-9 && heading.abs() < 1e-9);
    }

    #[test]
    fn tilts_read_back_with_betaflight_signs() {
        // GIVEN hand-derived attitudes (Betaflight: roll right positive, pitch nose down
        // positive, heading clockwise from above positive; Aerobat FLU: the same rotations
        // about +x, +y, and yaw about +z counter-clockwise)
        let cases = [
            // (roll, pitch, yaw) Aerobat rad -> (bf roll, bf pitch, bf heading) deg
            ((0.3f64, 0.0, 0.0), (0.3f64.to_degrees(), 0.0, 0.0)),
            ((0.0, 0.4, 0.0), (0.0, 0.4f64.to_degrees(), 0.0)),
            ((0.0, 0.0, 0.5), (0.0, 0.0, 360.0 - 0.5f64.to_degrees())),
            ((0.0, 0.0, -0.5), (0.0, 0.0, 0.5f64.to_degrees())),
            (
                (-0.2, 0.25, 1.0),
                (
                    -0.2f64.to_degrees(),
                    0.25f64.to_degrees(),
                    360.0 - 1.0f64.to_degrees(),
                ),
            ),
        ];
        for ((r, p, y), (er, ep, eh)) in cases {
            let q = Quat::from_euler(r, p, y);
            let z = Vec3::zeros();
            // WHEN packed and read as the firmware reads it
            let pkt = FdmPacket::from_state(&q, &z, &z, &z, &z).unwrap();
            let (_, _, roll, pitch, heading) = firmware_reading(&pkt);
            // THEN the firmware sees the true angles
            assert!((roll - er).abs() < 1e-9, "roll {roll} vs {er} for {r},{p},{y}");
            assert!((pitch - ep).abs() < 1e-9, "pitch {pitch} vs {ep}");
            assert!((heading - eh).abs() < 1e-9, "heading {heading} vs {eh}");
        }
    }

    proptest! {
        #[test]
        fn rates_and_forces_reach_the_firmware_in_flu(
            g in prop::array::uniform3(-30.0f64..30.0), f in prop::array::uniform3(-50.0f64..50.0)
        ) {
            // GIVEN any rate and specific force in Aerobat's body axes
            let z = Vec3::zeros();
            let p = FdmPacket::from_state(&Quat::IDENTITY, &Vec3::from(g), &Vec3::from(f), &z, &z).unwrap();
            // WHEN the firmware reads them
            let (acc, gyro, _, _, _) = firmware_reading(&p);
            // THEN it has the same vector in the same (FLU) axes
            for i in 0..3 {
                prop_assert!((gyro[i] - g[i].to_degrees()).abs() < 1e-9);
                prop_assert!((acc[i] * 9.80665 - f[i]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn motor_order_follows_quadp_and_the_gazebo_remap() {
        // GIVEN Betaflight motors 1..4 (QUADP: rear, right, left, front) outputting
        // 0.1, 0.2, 0.3, 0.4, placed as sitl.c does: speed[3] = m1, [0] = m2, [1] = m3,
        // [2] = m4
        let bf = [0.1, 0.2, 0.3, 0.4];
        let packet = [bf[1], bf[2], bf[3], bf[0]];
        // WHEN reordered for Aerobat (1: +y left, 2: -x rear, 3: -y right, 4: +x front)
        let a = aerobat_motor_order(&packet);
        // THEN left = BF3, rear = BF1, right = BF2, front = BF4
        assert_eq!(a, [0.3, 0.1, 0.2, 0.4]);
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // axis indexes the table and the moments alike
    fn quadp_mixer_moments_match_eq4() {
        // GIVEN Betaflight's QUADP table (mixer_init.c: roll, pitch, yaw per motor
        // rear/right/left/front) and its yaw sign (mixer.c: the yaw PID is negated unless
        // yaw_motors_reversed)
        let quadp = [
            [0.0, 1.0, -1.0],
            [-1.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, -1.0, -1.0],
        ];
        let mixer = aerobat_math::Vec3::new(0.175, 0.175, 0.01);
        for axis in 0..3 {
            // WHEN the firmware asks for a positive correction on one axis (motor k + 1
            // at packet index (k + 3) mod 4)
            let mut packet = [0.0; 4];
            for k in 0..4 {
                let sign = if axis == 2 { -1.0 } else { 1.0 };
                packet[(k + 3) % 4] = 0.5 + 0.1 * sign * quadp[k][axis];
            }
            let f = aerobat_motor_order(&packet);
            // THEN Eq. 4 gives a positive moment about that axis only (roll right, pitch
            // nose down, yaw left: the rotations Betaflight's gyro measures as positive)
            let m = [
                mixer.x * (f[0] - f[2]),
                mixer.y * (f[1] - f[3]),
                mixer.z * (-f[0] + f[1] - f[2] + f[3]),
            ];
            for (j, mj) in m.iter().enumerate() {
                if j == axis {
                    assert!(*mj > 0.0, "axis {axis}: moment {m:?}");
                } else {
                    assert!(mj.abs() < 1e-12, "axis {axis}: moment {m:?}");
                }
            }
        }
    }

    #[test]
    fn motor_thrust_maps_outputs_within_bounds() {
        // GIVEN the variable-pitch bounds +-3 N; WHEN outputs are mapped; THEN linear in
        // [0, 1], negative only in 3D mode, NaN to idle
        assert_eq!(motor_thrust(0.5, -3.0, 3.0, false), 1.5);
        assert_eq!(motor_thrust(1.2, -3.0, 3.0, false), 3.0);
        assert_eq!(motor_thrust(-0.5, -3.0, 3.0, false), 0.0);
        assert_eq!(motor_thrust(-0.5, -3.0, 3.0, true), -1.5);
        assert_eq!(motor_thrust(-0.5, 0.15, 3.0, true), 0.0);
        assert_eq!(motor_thrust(f64::NAN, -3.0, 3.0, true), 0.0);
        assert!((isa_pressure(0.0) - 101_325.0).abs() < 1e-9);
        assert!(isa_pressure(100.0) < isa_pressure(0.0));
    }
}
