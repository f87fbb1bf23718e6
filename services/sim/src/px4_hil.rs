//! PX4's simulator MAVLink interface (`src/modules/simulation/simulator_mavlink/
//! SimulatorMavlink.cpp` of PX4), the pure parts: the sensor and GPS messages the
//! physics sends, the actuator message it takes, and the lock-step bookkeeping.
//!
//! * **Transport**: the physics is the TCP server (port [`PORT`], +1 per instance);
//!   PX4 SITL connects as the client (`PX4_SIM_MODEL=none_iris`, airframe 10016, starts
//!   no simulator of its own). MAVLink 2.
//! * **Clock**: PX4 takes its time from `HIL_SENSOR.time_usec` of the `id = 0` sensor
//!   (lock-step): it advances only when a sensor message comes. The physics sends one
//!   every [`SENSOR_STEPS`] 1 ms steps (250 Hz, PX4's `IMU_INTEG_RATE`), stamped with the
//!   sim time plus [`TIME_OFFSET_US`] (PX4 reads a timestamp of 0 as "never").
//! * **Contract** (PX4 PR #13442): one `HIL_ACTUATOR_CONTROLS` per `HIL_SENSOR`, carrying
//!   that sensor's `time_usec`. PX4 does not answer every one (none for its first
//!   packets, none while OFFBOARD has no setpoint stream): the physics waits for the
//!   answer with a bounded timeout and goes on with the motors it holds
//!   ([`Lockstep`] counts answers, late answers and timeouts).
//! * **Sensors** ([`sensor`]): specific force and body rates in FRD from the step's
//!   seeded IMU sample ([`aerobat_math::frames`]), the magnetic field of [`MAG_NED_GAUSS`]
//!   rotated into the body by the true attitude, ISA static pressure (hPa) and
//!   temperature at the home altitude plus the height, `fields_updated` all thirteen.
//! * **GPS** ([`gps`], every [`GPS_STEPS`] steps, 10 Hz): position as latitude and
//!   longitude about [`HOME`] (a flat Earth, radius [`EARTH_RADIUS_M`]: exact to well
//!   under a millimetre over a lab), NED velocity in cm/s, fix 3D.
//! * **Actuators** ([`Actuators::decode`]): `controls[0..4]` are the four motors in PX4's
//!   order, in [0, 1] (reversible motors with `CA_R_REV`: [-1, 1]); armed is the
//!   `MAV_MODE_FLAG_SAFETY_ARMED` bit of `mode`. Aerobat's plus layout is motor 1 left
//!   (+y), 2 back, 3 right, 4 front. PX4's quad "+" geometry (its `quad_+` mixer and the
//!   same `CA_ROTOR*` positions) is output 1 right, 2 left, 3 front, 4 back, as
//!   ArduCopter's plus frame, so Aerobat's motors are outputs `[2, 4, 1, 3]`.

use aerobat_math::frames;

/// TCP port PX4 SITL instance 0 connects to.
pub const PORT: u16 = 4560;
/// 1 ms steps per sensor message (250 Hz).
pub const SENSOR_STEPS: u64 = 4;
/// 1 ms steps per GPS message (10 Hz).
pub const GPS_STEPS: u64 = 100;
/// Added to the sim time for PX4's clock, us.
pub const TIME_OFFSET_US: u64 = 1_000_000;
/// Geodetic origin of the local frame: latitude, longitude (deg), altitude (m AMSL):
/// PX4's default SITL home.
pub const HOME: (f64, f64, f64) = (47.397742, 8.545594, 488.0);
/// Sphere radius of the flat-Earth conversion, m (WGS-84 equatorial).
pub const EARTH_RADIUS_M: f64 = 6_378_137.0;
/// The Earth's field at [`HOME`] in NED, gauss (about 0.21 north, 0.015 east, 0.43 down,
/// WMM at Zurich).
pub const MAG_NED_GAUSS: [f64; 3] = [0.21, 0.015, 0.43];
/// `HIL_SENSOR.fields_updated` with every field of the message fresh (bits 0-12).
pub const ALL_FIELDS: u32 = 0x1FFF;
/// `MAV_MODE_FLAG_SAFETY_ARMED`.
pub const ARMED_FLAG: u8 = 128;
/// Aerobat's motor `i` is PX4 output `MOTOR_OUTPUT[i]` (0-based; module docs).
pub const MOTOR_OUTPUT: [usize; 4] = [1, 3, 0, 2];

/// ISA: sea-level pressure (Pa), temperature (K), lapse rate (K/m), g (m/s^2), molar mass
/// of air (kg/mol), gas constant (J/(mol K)).
const ISA: (f64, f64, f64, f64, f64, f64) = (101_325.0, 288.15, 0.0065, 9.80665, 0.0289644, 8.31447);

/// ISA static pressure at altitude `h_m` (m AMSL), hPa.
pub fn isa_pressure_hpa(h_m: f64) -> f64 {
    let (p0, t0, l, g, m, r) = ISA;
    p0 * (1.0 - l * h_m / t0).powf(g * m / (r * l)) / 100.0
}

/// ISA temperature at altitude `h_m`, degrees Celsius.
pub fn isa_temperature_c(h_m: f64) -> f64 {
    ISA.1 - ISA.2 * h_m - 273.15
}

/// Why a message could not be made: a non-finite input (the field named).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("HIL message not sent: `{0}` is not finite")]
pub struct NotFinite(pub &'static str);

fn finite(name: &'static str, v: &[f64]) -> Result<(), NotFinite> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(NotFinite(name))
    }
}

/// The fields of one `HIL_SENSOR` (units of the message: m/s^2, rad/s, gauss, hPa, m,
/// degC).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor {
    /// PX4 time, us.
    pub time_usec: u64,
    /// Specific force, FRD, m/s^2 (`-g` on z at rest).
    pub accel: [f32; 3],
    /// Body rates, FRD, rad/s.
    pub gyro: [f32; 3],
    /// Magnetic field, FRD, gauss.
    pub mag: [f32; 3],
    /// Static pressure, hPa.
    pub abs_pressure: f32,
    /// Altitude from the pressure, m AMSL.
    pub pressure_alt: f32,
    /// Air temperature, degC.
    pub temperature: f32,
}

/// The sensor message of a step: time `t_ns` (sim time), the step's IMU sample (FLU:
/// gyro rad/s, specific force m/s^2), the true attitude `q` (Eq. 1) and height `z_m`
/// (ENU, above home).
pub fn sensor(
    t_ns: u64,
    gyro_flu: [f64; 3],
    accel_flu: [f64; 3],
    q: [f64; 4],
    z_m: f64,
) -> Result<Sensor, NotFinite> {
    finite("gyro", &gyro_flu)?;
    finite("accel", &accel_flu)?;
    finite("attitude", &q)?;
    finite("height", &[z_m])?;
    let f32s = |v: [f64; 3]| v.map(|x| x as f32);
    // body field: q_NED<-FRD* (x) m (x) q_NED<-FRD
    let r = frames::quat_to_ned_frd(q);
    let rc = [r[0], -r[1], -r[2], -r[3]];
    let m = MAG_NED_GAUSS;
    let b = frames::hamilton(frames::hamilton(rc, [0.0, m[0], m[1], m[2]]), r);
    let h = HOME.2 + z_m;
    Ok(Sensor {
        time_usec: t_ns / 1000 + TIME_OFFSET_US,
        accel: f32s(frames::flu_to_frd(accel_flu)),
        gyro: f32s(frames::flu_to_frd(gyro_flu)),
        mag: f32s([b[1], b[2], b[3]]),
        abs_pressure: isa_pressure_hpa(h) as f32,
        pressure_alt: h as f32,
        temperature: isa_temperature_c(h) as f32,
    })
}

/// The fields of one `HIL_GPS` (units of the message: degE7, mm, cm/s, cdeg).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gps {
    /// PX4 time, us.
    pub time_usec: u64,
    /// Latitude, longitude, degE7.
    pub lat: i32,
    /// Longitude, degE7.
    pub lon: i32,
    /// Altitude AMSL, mm.
    pub alt: i32,
    /// NED velocity, cm/s.
    pub vel_ned: [i16; 3],
    /// Ground speed, cm/s.
    pub vel: u16,
    /// Course over ground, cdeg in [0, 36000).
    pub cog: u16,
}

/// The GPS message at sim time `t_ns` of the true position and velocity (ENU, m, m/s,
/// about home).
pub fn gps(t_ns: u64, pos_enu: [f64; 3], vel_enu: [f64; 3]) -> Result<Gps, NotFinite> {
    finite("position", &pos_enu)?;
    finite("velocity", &vel_enu)?;
    let (lat0, lon0, alt0) = HOME;
    let lat = lat0 + (pos_enu[1] / EARTH_RADIUS_M).to_degrees();
    let lon = lon0 + (pos_enu[0] / (EARTH_RADIUS_M * lat0.to_radians().cos())).to_degrees();
    let v = frames::enu_to_ned(vel_enu);
    let cm = |x: f64| (x * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let ground = (v[0].hypot(v[1]) * 100.0).round().min(u16::MAX as f64 - 1.0) as u16;
    let cog = (v[1].atan2(v[0]).to_degrees().rem_euclid(360.0) * 100.0).round() as u32 % 36000;
    Ok(Gps {
        time_usec: t_ns / 1000 + TIME_OFFSET_US,
        lat: (lat * 1e7).round() as i32,
        lon: (lon * 1e7).round() as i32,
        alt: ((alt0 + pos_enu[2]) * 1000.0).round() as i32,
        vel_ned: v.map(cm),
        vel: ground,
        cog: cog as u16,
    })
}

/// Why an actuator message was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ActuatorError {
    /// A motor output is NaN or infinite.
    #[error("HIL_ACTUATOR_CONTROLS controls[{0}] is not finite")]
    NotFinite(usize),
    /// A motor output outside [0, 1] ([-1, 1] when reversible), beyond rounding.
    #[error("HIL_ACTUATOR_CONTROLS controls[{index}] = {value} outside [{lo}, 1]")]
    Range {
        /// Output index (0-based).
        index: usize,
        /// The value sent.
        value: f32,
        /// The lower bound (0, or -1 when reversible).
        lo: f32,
    },
}

/// One `HIL_ACTUATOR_CONTROLS`, decoded for the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Actuators {
    /// The sensor time it answers, us.
    pub time_usec: u64,
    /// Armed (`MAV_MODE_FLAG_SAFETY_ARMED` in `mode`).
    pub armed: bool,
    /// Aerobat's four motors, fractions of full thrust in [0, 1] ([-1, 1] reversible);
    /// all 0 when disarmed.
    pub fractions: [f64; 4],
}

impl Actuators {
    /// Decodes `controls` and `mode` of a message answering `time_usec`. Outputs within
    /// 1e-3 beyond the range are clamped (float rounding in PX4's mixer); further out, or
    /// non-finite, is refused.
    pub fn decode(
        time_usec: u64,
        controls: &[f32; 16],
        mode: u8,
        reversible: bool,
    ) -> Result<Self, ActuatorError> {
        let lo = if reversible { -1.0f32 } else { 0.0 };
        let mut fractions = [0.0; 4];
        for (i, &out) in MOTOR_OUTPUT.iter().enumerate() {
            let v = controls[out];
            if !v.is_finite() {
                return Err(ActuatorError::NotFinite(out));
            }
            if v < lo - 1e-3 || v > 1.0 + 1e-3 {
                return Err(ActuatorError::Range {
                    index: out,
                    value: v,
                    lo,
                });
            }
            fractions[i] = f64::from(v.clamp(lo, 1.0));
        }
        let armed = mode & ARMED_FLAG != 0;
        Ok(Self {
            time_usec,
            armed,
            fractions: if armed { fractions } else { [0.0; 4] },
        })
    }
}

/// Counts of the lock-step exchange.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LockstepCounts {
    /// Sensor messages sent.
    pub sensors: u64,
    /// Answers carrying the time of the sensor message just sent.
    pub answered: u64,
    /// Answers to an older sensor message (arrived after its timeout): applied.
    pub late: u64,
    /// Sensor messages whose answer did not come within the timeout.
    pub timeouts: u64,
    /// Actuator messages refused (range, non-finite) or undecodable frames.
    pub refused: u64,
    /// Bytes PX4 sent outside valid frames (garbage, bad CRC), counted per connection.
    pub discarded_bytes: u64,
}

/// The lock-step bookkeeping: which sensor time is outstanding and what answered it.
#[derive(Clone, Copy, Debug, Default)]
pub struct Lockstep {
    /// The `time_usec` of the sensor message awaiting its answer.
    pub pending: Option<u64>,
    /// Counts so far.
    pub counts: LockstepCounts,
}

impl Lockstep {
    /// A sensor message of `time_usec` went out.
    pub fn sent(&mut self, time_usec: u64) {
        self.counts.sensors += 1;
        self.pending = Some(time_usec);
    }

    /// An actuator message came: `true` when it answers the outstanding sensor message
    /// (the wait is over).
    pub fn answer(&mut self, a: &Actuators) -> bool {
        if self.pending == Some(a.time_usec) {
            self.counts.answered += 1;
            self.pending = None;
            true
        } else {
            self.counts.late += 1;
            false
        }
    }

    /// The wait for the outstanding answer timed out.
    pub fn timed_out(&mut self) {
        if self.pending.take().is_some() {
            self.counts.timeouts += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isa_matches_the_standard_atmosphere_table() {
        // GIVEN the ISA table (ICAO Doc 7488): 1013.25 hPa at 0 m, 898.76 hPa at 1000 m,
        // 15 degC and 8.5 degC
        // THEN the model gives them
        assert!((isa_pressure_hpa(0.0) - 1013.25).abs() < 1e-9);
        assert!((isa_pressure_hpa(1000.0) - 898.76).abs() < 0.02);
        assert!((isa_temperature_c(1000.0) - 8.5).abs() < 1e-9);
    }

    #[test]
    fn at_rest_level_facing_east_the_sensors_read_gravity_and_the_rotated_field() {
        // GIVEN the vehicle level on the ground, its nose east (Aerobat's identity
        // attitude: body x along ENU x), with the IMU reading +g up (FLU)
        let s = sensor(0, [0.0; 3], [0.0, 0.0, 9.80665], [1.0, 0.0, 0.0, 0.0], 0.0).unwrap();
        // THEN the specific force is -g on FRD z, the time is offset, the baro is ISA
        assert_eq!(s.accel, [0.0, 0.0, -9.80665f32]);
        assert_eq!(s.time_usec, TIME_OFFSET_US);
        assert!((f64::from(s.abs_pressure) - isa_pressure_hpa(HOME.2)).abs() < 1e-3);
        // AND facing east, the field's north component points to the body's left (-y
        // FRD) and its east component along the nose; down stays down
        let m = MAG_NED_GAUSS;
        let want = [m[1], -m[0], m[2]];
        for k in 0..3 {
            assert!(
                (f64::from(s.mag[k]) - want[k]).abs() < 1e-6,
                "{:?} vs {want:?}",
                s.mag
            );
        }
    }

    #[test]
    fn gps_moves_north_and_east_by_the_arc_of_the_offset() {
        // GIVEN 100 m north and 50 m east, 2 m up, flying north at 3 m/s
        let g = gps(2_000_000, [50.0, 100.0, 2.0], [0.0, 3.0, -1.0]).unwrap();
        // THEN latitude grows by 100 m / R (rad), longitude by 50 m / (R cos lat)
        let dlat = (f64::from(g.lat) * 1e-7 - HOME.0).to_radians() * EARTH_RADIUS_M;
        let dlon =
            (f64::from(g.lon) * 1e-7 - HOME.1).to_radians() * EARTH_RADIUS_M * HOME.0.to_radians().cos();
        assert!((dlat - 100.0).abs() < 0.02, "{dlat}");
        assert!((dlon - 50.0).abs() < 0.02, "{dlon}");
        assert_eq!(g.alt, 490_000);
        // AND the velocity is NED cm/s (down positive), course north
        assert_eq!(g.vel_ned, [300, 0, 100]);
        assert_eq!(g.vel, 300);
        assert_eq!(g.cog, 0);
        assert_eq!(g.time_usec, 2000 + TIME_OFFSET_US);
    }

    #[test]
    fn actuators_map_px4_plus_outputs_to_aerobat_motors_and_refuse_bad_values() {
        // GIVEN outputs right 0.1, left 0.2, front 0.3, back 0.4, armed
        let mut c = [0.0f32; 16];
        c[..4].copy_from_slice(&[0.1, 0.2, 0.3, 0.4]);
        let a = Actuators::decode(7, &c, ARMED_FLAG | 1, false).unwrap();
        // THEN Aerobat's left, back, right, front motors get them
        let want = [0.2f32, 0.4, 0.1, 0.3].map(f64::from);
        assert_eq!(a.fractions, want);
        assert!(a.armed);
        // AND disarmed is no thrust, whatever the outputs
        assert_eq!(Actuators::decode(7, &c, 1, false).unwrap().fractions, [0.0; 4]);
        // AND a NaN, or a negative output on a non-reversible vehicle, is refused
        c[2] = f32::NAN;
        assert_eq!(
            Actuators::decode(7, &c, ARMED_FLAG, false),
            Err(ActuatorError::NotFinite(2))
        );
        c[2] = -0.5;
        assert!(Actuators::decode(7, &c, ARMED_FLAG, false).is_err());
        // AND reversible, it is signed thrust on the front motor (output 3, motor 4)
        assert_eq!(
            Actuators::decode(7, &c, ARMED_FLAG, true).unwrap().fractions[3],
            -0.5
        );
    }

    #[test]
    fn lockstep_tells_answers_from_late_ones_and_timeouts() {
        let mut l = Lockstep::default();
        let a = |t| Actuators {
            time_usec: t,
            armed: false,
            fractions: [0.0; 4],
        };
        l.sent(10);
        assert!(!l.answer(&a(6)));
        assert!(l.answer(&a(10)));
        l.sent(14);
        l.timed_out();
        l.sent(18);
        assert!(!l.answer(&a(14)));
        assert_eq!(
            l.counts,
            LockstepCounts {
                sensors: 3,
                answered: 1,
                late: 2,
                timeouts: 1,
                refused: 0,
                discarded_bytes: 0,
            }
        );
    }
}
