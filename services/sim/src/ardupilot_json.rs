//! ArduPilot SITL's JSON physics interface (`libraries/SITL/SIM_JSON.cpp` and
//! `libraries/SITL/examples/JSON/readme.md` of ArduPilot), the pure parts: the servo
//! packet, the frame sequence, the PWM -> thrust map and the JSON state line.
//!
//! * **Servo packet** (SITL -> physics, UDP to [`PORT`]), little-endian, no padding:
//!   `u16 magic, u16 frame_rate, u32 frame_count, u16 pwm[N]` with magic [`MAGIC_16`]
//!   and 16 channels (40 bytes) or [`MAGIC_32`] and 32 channels (72 bytes,
//!   `SERVO_32_ENABLE = 1`). `frame_rate` (Hz) is the time step SITL asks for: the
//!   physics time of the replies advances by exactly `1 / frame_rate` per packet. SITL
//!   moves it by at most 1 Hz per frame towards `SIM_RATE_HZ` (from 1200 at boot), so
//!   it is not always a divisor of the sim's 1 kHz: the sim takes the 1 ms steps that
//!   fit into the physics time ([`PhysicsClock`]; exactly one per packet at 1000 Hz).
//! * **Frames**: `frame_count` goes up by one per packet; SITL re-sends the same packet
//!   (same count) when no reply came, and starts again from 0 when it restarts.
//!   [`Sequencer`] classifies each count: the next one (or a skip forwards) steps the
//!   physics, a repeat re-sends the last reply without stepping, a count going back is
//!   ignored and counted.
//! * **State line** (physics -> SITL, one JSON object per line, "\n" before and after):
//!   `timestamp` (s, absolute physics time), `imu.gyro` (FRD body rates, rad/s),
//!   `imu.accel_body` (FRD specific force, m/s^2: `-g` on z at rest), `position` and
//!   `velocity` (NED, m and m/s), `quaternion` (`w, x, y, z` of the rotation FRD ->
//!   NED). [`JsonState::from_aerobat`] converts Aerobat's ENU/FLU state with
//!   [`aerobat_math::frames`] (the one frames module, shared with the bridge).
//! * **PWM map** ([`PwmMap`]): with `MOT_PWM_MIN = 1000` and `MOT_PWM_MAX = 2000` (the
//!   defaults of `config/ardupilot-sitl.parm`), a fixed-pitch output `pwm` is the
//!   thrust fraction `(pwm - 1000) / 1000` in [0, 1]; a reversible (variable-pitch)
//!   output is signed about the centre 1500 us, `(pwm - 1500) / 500` in [-1, 1]. The
//!   fraction goes through [`aerobat_betaflight::sitl::motor_thrust`] (the same linear
//!   thrust map as Betaflight HIL) into the vehicle's actuator model. A channel at 0 us
//!   (not driven) is no thrust.
//! * **Motor order** ([`aerobat_motor_order`]): ArduCopter `FRAME_CLASS = 1` (quad),
//!   `FRAME_TYPE = 0` (plus): outputs 1-4 are the right (CCW), left (CCW), front (CW)
//!   and back (CW) motors (`AP_MotorsMatrix.cpp`, `MOTOR_FRAME_TYPE_PLUS`). Aerobat's
//!   plus layout is motor 1 left (+y), 2 back (-x), 3 right (-y), 4 front (+x), with
//!   the same spin senses (left/right against front/back), so Aerobat's motors are
//!   outputs `[2, 4, 1, 3]`.

use aerobat_math::frames;

/// UDP port SITL instance 0 sends servo packets to (+10 per `-I` instance).
pub const PORT: u16 = 9002;
/// Magic of a 16-channel servo packet.
pub const MAGIC_16: u16 = 18458;
/// Magic of a 32-channel servo packet (`SERVO_32_ENABLE = 1`).
pub const MAGIC_32: u16 = 29569;
/// Bytes before the PWM values (magic, frame_rate, frame_count).
pub const HEADER_LEN: usize = 8;
/// The sim's step rate, Hz (1 ms steps).
pub const STEP_HZ: u16 = 1000;

/// Why a servo packet was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// Fewer bytes than the magic's layout needs.
    #[error("servo packet of {len} bytes, want {want} (magic {magic})")]
    Short {
        /// Bytes received.
        len: usize,
        /// Bytes the layout needs.
        want: usize,
        /// The magic read (0 when even that was missing).
        magic: u16,
    },
    /// Not one of the two magics.
    #[error("servo packet magic {0}, want {MAGIC_16} (16 channels) or {MAGIC_32} (32 channels)")]
    Magic(u16),
    /// `frame_rate` 0 or not a divisor of the sim's 1000 Hz.
    #[error(
        "servo packet frame_rate {0} Hz: must divide the sim's {STEP_HZ} Hz step rate (set SIM_RATE_HZ)"
    )]
    FrameRate(u16),
}

/// One servo packet, decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServoPacket {
    /// Physics rate SITL asks for, Hz (> 0).
    pub frame_rate: u16,
    /// Packet counter (see [`Sequencer`]).
    pub frame_count: u32,
    /// PWM per output, us; entries past `channels` are 0.
    pub pwm: [u16; 32],
    /// Channels in the packet: 16 or 32.
    pub channels: usize,
}

impl ServoPacket {
    /// Decodes a packet; extra bytes after the layout are ignored (SITL sends none).
    pub fn decode(b: &[u8]) -> Result<Self, PacketError> {
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        if b.len() < 2 {
            return Err(PacketError::Short {
                len: b.len(),
                want: HEADER_LEN,
                magic: 0,
            });
        }
        let magic = u16_at(0);
        let channels = match magic {
            MAGIC_16 => 16,
            MAGIC_32 => 32,
            m => return Err(PacketError::Magic(m)),
        };
        let want = HEADER_LEN + 2 * channels;
        if b.len() < want {
            return Err(PacketError::Short {
                len: b.len(),
                want,
                magic,
            });
        }
        let frame_rate = u16_at(2);
        if frame_rate == 0 {
            return Err(PacketError::FrameRate(frame_rate));
        }
        let frame_count = u32::from_le_bytes([b[4], b[5], b[6], b[7]]);
        let mut pwm = [0u16; 32];
        for (i, p) in pwm.iter_mut().enumerate().take(channels) {
            *p = u16_at(HEADER_LEN + 2 * i);
        }
        Ok(Self {
            frame_rate,
            frame_count,
            pwm,
            channels,
        })
    }

    /// The packet's bytes (for doubles and tests; the sim only decodes).
    pub fn encode(&self) -> Vec<u8> {
        let magic = if self.channels == 32 { MAGIC_32 } else { MAGIC_16 };
        let n = if self.channels == 32 { 32 } else { 16 };
        let mut out = Vec::with_capacity(HEADER_LEN + 2 * n);
        out.extend_from_slice(&magic.to_le_bytes());
        out.extend_from_slice(&self.frame_rate.to_le_bytes());
        out.extend_from_slice(&self.frame_count.to_le_bytes());
        for p in &self.pwm[..n] {
            out.extend_from_slice(&p.to_le_bytes());
        }
        out
    }
}

/// The physics time of the replies: `1 / frame_rate` more per stepped packet, s. The sim
/// steps in 1 ms; [`PhysicsClock::advance`] says how many steps bring it to the newest
/// step at or before the physics time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhysicsClock {
    /// Physics time, s.
    pub t_s: f64,
}

impl PhysicsClock {
    /// Adds one frame of `frame_rate` (> 0); the 1 ms steps to take from step index
    /// `step` (the sim's current one) to reach it.
    pub fn advance(&mut self, frame_rate: u16, step: u64) -> u64 {
        self.t_s += 1.0 / f64::from(frame_rate.max(1));
        // 1e-9 s of slack: 1/1000 added up must land on the step, not just below it
        let target = ((self.t_s + 1e-9) * f64::from(STEP_HZ)).floor() as u64;
        target.saturating_sub(step)
    }
}

/// What a packet's `frame_count` means for the physics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    /// The first packet, or the next count, or a skip forwards (lost packets, counted):
    /// step.
    Step,
    /// The same count as the last one: SITL re-sent it (our reply was lost or late):
    /// re-send the last reply, do not step.
    Repeat,
    /// Older than the last one (a restarted SITL, or a stray packet): ignored.
    Back,
}

/// Packet counts of the link (reported at stop and in tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Packets that stepped the physics.
    pub stepped: u64,
    /// Repeated counts (the last reply re-sent).
    pub repeated: u64,
    /// Counts going back (ignored).
    pub back: u64,
    /// Frames SITL counted that never arrived (skips forwards).
    pub skipped: u64,
    /// Packets refused by [`ServoPacket::decode`].
    pub malformed: u64,
}

/// Classifies `frame_count`s (module docs) and counts them.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sequencer {
    last: Option<u32>,
    /// What was seen so far.
    pub counts: Counts,
}

impl Sequencer {
    /// The meaning of a decoded packet's `frame_count`; the last count moves only on
    /// [`Frame::Step`].
    pub fn classify(&mut self, frame_count: u32) -> Frame {
        match self.last {
            Some(l) if frame_count == l => {
                self.counts.repeated += 1;
                Frame::Repeat
            }
            Some(l) if frame_count < l => {
                self.counts.back += 1;
                Frame::Back
            }
            last => {
                if let Some(l) = last {
                    self.counts.skipped += u64::from(frame_count - l - 1);
                }
                self.last = Some(frame_count);
                self.counts.stepped += 1;
                Frame::Step
            }
        }
    }

    /// Counts a refused packet.
    pub fn malformed(&mut self) {
        self.counts.malformed += 1;
    }
}

/// PWM (us) to a thrust fraction (module docs). ArduPilot's `MOT_PWM_MIN` / `MOT_PWM_MAX`
/// must be `min_us` / `max_us`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PwmMap {
    /// Zero thrust (fixed pitch) / full reverse (reversible), us.
    pub min_us: u16,
    /// Full thrust, us.
    pub max_us: u16,
    /// Signed about the centre `(min + max) / 2` (variable pitch, reversible).
    pub reversible: bool,
}

impl Default for PwmMap {
    /// 1000-2000 us, fixed pitch.
    fn default() -> Self {
        Self {
            min_us: 1000,
            max_us: 2000,
            reversible: false,
        }
    }
}

impl PwmMap {
    /// The thrust fraction of one output: [0, 1], or [-1, 1] when reversible; 0 for a
    /// channel at 0 us (not driven).
    pub fn fraction(&self, pwm: u16) -> f64 {
        let (lo, hi) = (f64::from(self.min_us), f64::from(self.max_us));
        if pwm == 0 || hi <= lo {
            return 0.0;
        }
        let p = f64::from(pwm);
        if self.reversible {
            let c = 0.5 * (lo + hi);
            ((p - c) / (0.5 * (hi - lo))).clamp(-1.0, 1.0)
        } else {
            ((p - lo) / (hi - lo)).clamp(0.0, 1.0)
        }
    }
}

/// ArduCopter quad-plus outputs (packet order) to Aerobat's motor order (module docs).
pub fn aerobat_motor_order(pwm: &[u16; 32]) -> [u16; 4] {
    [pwm[1], pwm[3], pwm[0], pwm[2]]
}

/// A state line refused: a field is not finite.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("ArduPilot JSON state not sent: `{0}` is not finite")]
pub struct StateError(pub &'static str);

/// The state SITL reads, in its frames (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JsonState {
    /// Physics time, s.
    pub timestamp: f64,
    /// Body rates, FRD, rad/s.
    pub gyro: [f64; 3],
    /// Specific force, FRD, m/s^2.
    pub accel_body: [f64; 3],
    /// Position, NED, m.
    pub position: [f64; 3],
    /// Velocity, NED, m/s.
    pub velocity: [f64; 3],
    /// Rotation FRD -> NED, `w, x, y, z`, scalar part >= 0.
    pub quaternion: [f64; 4],
}

impl JsonState {
    /// From Aerobat's conventions: time `t_s` (s), attitude `q` (Eq. 1, ENU/FLU), the
    /// IMU's `gyro` (rad/s) and specific force (m/s^2) in FLU body axes, inertial ENU
    /// `pos` (m) and `vel` (m/s). Refuses non-finite input.
    pub fn from_aerobat(
        t_s: f64,
        q: [f64; 4],
        gyro_flu: [f64; 3],
        accel_flu: [f64; 3],
        pos_enu: [f64; 3],
        vel_enu: [f64; 3],
    ) -> Result<Self, StateError> {
        let finite = |name: &'static str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(StateError(name))
            }
        };
        finite("timestamp", &[t_s])?;
        finite("quaternion", &q)?;
        finite("imu.gyro", &gyro_flu)?;
        finite("imu.accel_body", &accel_flu)?;
        finite("position", &pos_enu)?;
        finite("velocity", &vel_enu)?;
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !(n > 1e-9) {
            return Err(StateError("quaternion"));
        }
        Ok(Self {
            timestamp: t_s,
            gyro: frames::flu_to_frd(gyro_flu),
            accel_body: frames::flu_to_frd(accel_flu),
            position: frames::enu_to_ned(pos_enu),
            velocity: frames::enu_to_ned(vel_enu),
            quaternion: frames::quat_to_ned_frd(q.map(|x| x / n)),
        })
    }

    /// The line as SITL reads it: `"\n{...}\n"` (every number is finite: Rust's shortest
    /// round-trip decimal, valid JSON).
    pub fn to_line(&self) -> String {
        fn arr(v: &[f64]) -> String {
            let parts: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
            format!("[{}]", parts.join(","))
        }
        format!(
            "\n{{\"timestamp\":{:?},\"imu\":{{\"gyro\":{},\"accel_body\":{}}},\"position\":{},\"velocity\":{},\"quaternion\":{}}}\n",
            self.timestamp,
            arr(&self.gyro),
            arr(&self.accel_body),
            arr(&self.position),
            arr(&self.velocity),
            arr(&self.quaternion),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn packet(frame_rate: u16, frame_count: u32, pwm: u16, channels: usize) -> ServoPacket {
        let mut p = [0u16; 32];
        p[..channels].fill(pwm);
        ServoPacket {
            frame_rate,
            frame_count,
            pwm: p,
            channels,
        }
    }

    #[test]
    fn decodes_the_documented_layout_byte_by_byte() {
        // GIVEN a 16-channel packet written by hand from the readme's layout
        let mut b = vec![];
        b.extend_from_slice(&18458u16.to_le_bytes());
        b.extend_from_slice(&1000u16.to_le_bytes());
        b.extend_from_slice(&7u32.to_le_bytes());
        for i in 0..16u16 {
            b.extend_from_slice(&(1000 + i).to_le_bytes());
        }
        // WHEN decoded THEN every field is where the layout puts it (40 bytes)
        assert_eq!(b.len(), 40);
        let p = ServoPacket::decode(&b).unwrap();
        assert_eq!((p.frame_rate, p.frame_count, p.channels), (1000, 7, 16));
        assert_eq!(p.pwm[0], 1000);
        assert_eq!(p.pwm[15], 1015);
        assert_eq!(p.pwm[16], 0);
    }

    #[test]
    fn refuses_wrong_magic_short_and_bad_rate() {
        // GIVEN packets broken one way each; WHEN decoded; THEN each is refused by name
        let good = packet(500, 1, 1500, 32).encode();
        assert_eq!(good.len(), 72);
        assert!(ServoPacket::decode(&good).is_ok());
        assert!(matches!(
            ServoPacket::decode(&good[..71]),
            Err(PacketError::Short {
                len: 71,
                want: 72,
                ..
            })
        ));
        assert!(matches!(
            ServoPacket::decode(&[1]),
            Err(PacketError::Short { .. })
        ));
        let mut bad = good.clone();
        bad[0] ^= 1;
        assert!(matches!(ServoPacket::decode(&bad), Err(PacketError::Magic(_))));
        let b = packet(0, 1, 1500, 16).encode();
        assert_eq!(ServoPacket::decode(&b), Err(PacketError::FrameRate(0)));
    }

    #[test]
    fn physics_clock_steps_what_fits() {
        // GIVEN 1000 Hz frames; THEN one 1 ms step each, 1000 steps in 1 s exactly
        let mut c = PhysicsClock::default();
        let mut k = 0;
        for _ in 0..1000 {
            let n = c.advance(1000, k);
            assert_eq!(n, 1);
            k += n;
        }
        assert_eq!(k, 1000);
        // GIVEN 500 Hz; THEN two steps each; GIVEN 1200 Hz for 1 s; THEN 1000 steps in
        // all, 0 or 1 per frame (the newest step at or before the physics time)
        assert_eq!(c.advance(500, k), 2);
        k += 2;
        let k0 = k;
        for _ in 0..1200 {
            let n = c.advance(1200, k);
            assert!(n <= 1);
            k += n;
        }
        assert_eq!(k - k0, 1000);
    }

    #[test]
    fn sequencer_steps_repeats_and_ignores() {
        // GIVEN counts 0, 1, 1 (re-send), 4 (two lost), 2 (back), 5
        let mut s = Sequencer::default();
        let got: Vec<Frame> = [0, 1, 1, 4, 2, 5].map(|c| s.classify(c)).to_vec();
        // THEN step, step, repeat, step, back, step, with the counts to match
        use Frame::*;
        assert_eq!(got, vec![Step, Step, Repeat, Step, Back, Step]);
        assert_eq!(
            s.counts,
            Counts {
                stepped: 4,
                repeated: 1,
                back: 1,
                skipped: 2,
                malformed: 0
            }
        );
    }

    #[test]
    fn pwm_map_fixed_and_reversible() {
        // GIVEN the 1000-2000 us range; WHEN mapped; THEN linear, clamped, 0 us is none
        let f = PwmMap::default();
        assert_eq!(f.fraction(1000), 0.0);
        assert_eq!(f.fraction(1500), 0.5);
        assert_eq!(f.fraction(2000), 1.0);
        assert_eq!(f.fraction(900), 0.0);
        assert_eq!(f.fraction(2100), 1.0);
        assert_eq!(f.fraction(0), 0.0);
        let r = PwmMap {
            reversible: true,
            ..f
        };
        assert_eq!(r.fraction(1500), 0.0);
        assert_eq!(r.fraction(1250), -0.5);
        assert_eq!(r.fraction(2000), 1.0);
        assert_eq!(r.fraction(1000), -1.0);
        assert_eq!(r.fraction(0), 0.0);
    }

    #[test]
    fn motor_order_is_arducopter_plus() {
        // GIVEN outputs 1..4 = right, left, front, back (AP_MotorsMatrix PLUS)
        let mut pwm = [0u16; 32];
        pwm[..4].copy_from_slice(&[1001, 1002, 1003, 1004]);
        // THEN Aerobat's left, back, right, front
        assert_eq!(aerobat_motor_order(&pwm), [1002, 1004, 1001, 1003]);
    }

    #[test]
    fn state_at_rest_and_level_flight_by_hand() {
        // GIVEN at rest, level, facing east (Aerobat yaw 0 = x east), at ENU (1, 2, 3)
        // moving north at 1 m/s, the IMU reading +g up in FLU
        let s = JsonState::from_aerobat(
            0.25,
            [1.0, 0.0, 0.0, 0.0],
            [0.1, 0.2, 0.3],
            [0.0, 0.0, 9.81],
            [1.0, 2.0, 3.0],
            [0.0, 1.0, 0.0],
        )
        .unwrap();
        // THEN NED: north 2, east 1, down -3; velocity north; accel -g on FRD z; rates
        // FRD (p, -q, -r); heading east is the NED yaw +90 deg: q = (cos 45, 0, 0, sin 45)
        assert_eq!(s.position, [2.0, 1.0, -3.0]);
        assert_eq!(s.velocity, [1.0, 0.0, -0.0]);
        assert_eq!(s.accel_body, [0.0, -0.0, -9.81]);
        assert_eq!(s.gyro, [0.1, -0.2, -0.3]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        for (a, b) in s.quaternion.iter().zip([h, 0.0, 0.0, h]) {
            assert!((a - b).abs() < 1e-12, "{:?}", s.quaternion);
        }
        let line = s.to_line();
        assert!(line.starts_with("\n{") && line.ends_with("}\n"));
        let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
        assert_eq!(v["timestamp"], 0.25);
        assert_eq!(v["imu"]["accel_body"][2], -9.81);
        assert_eq!(v["position"][0], 2.0);
    }

    #[test]
    fn refuses_non_finite_state() {
        // GIVEN a NaN in the gyro; WHEN built; THEN refused, naming the field
        let e = JsonState::from_aerobat(
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0],
            [0.0; 3],
            [0.0; 3],
            [0.0; 3],
        );
        assert_eq!(e, Err(StateError("imu.gyro")));
    }

    proptest! {
        #[test]
        fn decode_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..100)) {
            // GIVEN arbitrary bytes; WHEN decoded; THEN a packet or an error, no panic
            let _ = ServoPacket::decode(&bytes);
        }

        #[test]
        fn encode_decode_round_trip(rate_i in 0usize..6, count in any::<u32>(),
                                    pwm in proptest::array::uniform32(any::<u16>()), wide in any::<bool>()) {
            // GIVEN a valid packet; WHEN encoded and decoded; THEN the same packet
            let rate = [1000u16, 500, 250, 200, 100, 1][rate_i];
            let channels = if wide { 32 } else { 16 };
            let mut p = pwm;
            p[channels..].fill(0);
            let pkt = ServoPacket { frame_rate: rate, frame_count: count, pwm: p, channels };
            prop_assert_eq!(ServoPacket::decode(&pkt.encode()), Ok(pkt));
        }

        #[test]
        fn json_line_parses_back(t in 0.0f64..1e4, g in proptest::array::uniform3(-10.0f64..10.0),
                                 a in proptest::array::uniform3(-50.0f64..50.0),
                                 p in proptest::array::uniform3(-100.0f64..100.0),
                                 q in proptest::array::uniform4(-1.0f64..1.0)) {
            // GIVEN any finite state; WHEN written as a line; THEN serde_json reads back
            // the same numbers and a unit quaternion
            prop_assume!(q.iter().map(|x| x * x).sum::<f64>() > 1e-3);
            let s = JsonState::from_aerobat(t, q, g, a, p, g).unwrap();
            let v: serde_json::Value = serde_json::from_str(s.to_line().trim()).unwrap();
            prop_assert_eq!(v["timestamp"].as_f64(), Some(t));
            for i in 0..3 {
                prop_assert_eq!(v["imu"]["gyro"][i].as_f64(), Some(s.gyro[i]));
                prop_assert_eq!(v["position"][i].as_f64(), Some(s.position[i]));
            }
            let n: f64 = (0..4).map(|i| v["quaternion"][i].as_f64().unwrap().powi(2)).sum();
            prop_assert!((n - 1.0).abs() < 1e-9);
        }
    }
}
