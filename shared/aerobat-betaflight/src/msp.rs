//! MSP v1 (MultiWii Serial Protocol, Betaflight `src/main/msp/msp_serial.c`): a frame is
//! `$`, `M`, a direction byte (`<` to the flight controller, `>` a reply, `!` an error
//! reply: unknown or refused command), the payload size (u8), the command (u8), the
//! payload, and a checksum: the XOR of size, command and payload bytes. Payload fields
//! are little-endian.
//!
//! The same serial port carries the CLI: a `#` outside a frame switches the port to CLI
//! mode (text lines), and `save` (or `exit`) writes the settings and reboots the flight
//! controller; the SITL build exits instead (its supervisor restarts it).

use crate::WireError;
use aerobat_math::Vec3;

/// `MSP_API_VERSION`: protocol version, API major, API minor.
pub const MSP_API_VERSION: u8 = 1;
/// `MSP_FC_VARIANT`: 4 ASCII bytes, `BTFL` for Betaflight.
pub const MSP_FC_VARIANT: u8 = 2;
/// `MSP_NAME`: the craft name (ASCII, no terminator).
pub const MSP_NAME: u8 = 10;
/// `MSP_MODE_RANGES`: per mode slot: box id, AUX channel, start step, end step.
pub const MSP_MODE_RANGES: u8 = 34;
/// `MSP_ATTITUDE`: roll, pitch (i16, 0.1 deg), heading (i16, deg).
pub const MSP_ATTITUDE: u8 = 108;
/// `MSP_RAW_IMU`: accelerometer, gyro and magnetometer, 3 `int16` each ([`RawImu`]).
pub const MSP_RAW_IMU: u8 = 102;
/// `MSP_MULTIPLE_MSP`: the payload lists commands (one byte each, no payload of their
/// own); the reply holds each one's reply payload after a length byte, in order, as
/// many as fit ([`split_multiple`]). One request for several answers matters: the
/// firmware's serial task handles one MSP command per run, at 100 Hz.
pub const MSP_MULTIPLE_MSP: u8 = 230;
/// `MSP_STATUS_EX`: flight modes and arming-disable flags ([`StatusEx`]).
pub const MSP_STATUS_EX: u8 = 150;
/// `MSP_SET_RAW_RC`: RC channels (u16 each, us) for the MSP receiver.
pub const MSP_SET_RAW_RC: u8 = 200;

/// Betaflight's arming-disable flags (`fc/runtime_config.h`), bit and name, for messages.
pub const ARMING_DISABLE_FLAGS: [&str; 29] = [
    "NO_GYRO",
    "FAILSAFE",
    "RX_FAILSAFE",
    "NOT_DISARMED",
    "BOXFAILSAFE",
    "RUNAWAY_TAKEOFF",
    "CRASH_DETECTED",
    "THROTTLE",
    "ANGLE",
    "BOOT_GRACE_TIME",
    "NOPREARM",
    "LOAD",
    "CALIBRATING",
    "CLI",
    "CMS_MENU",
    "BST",
    "MSP",
    "PARALYZE",
    "GPS",
    "RESC",
    "DSHOT_TELEM",
    "REBOOT_REQUIRED",
    "DSHOT_BITBANG",
    "ACC_CALIBRATION",
    "MOTOR_PROTOCOL",
    "CRASHFLIP",
    "ALTHOLD",
    "POSHOLD",
    "ARM_SWITCH",
];

/// `ARMING_DISABLED_ARM_SWITCH`: set with any other flag, and while the arm switch was on
/// when arming became possible (it must be switched off and on again).
pub const ARMING_DISABLED_ARM_SWITCH: u32 = 1 << 28;
/// `ARMING_DISABLED_NOT_DISARMED`.
pub const ARMING_DISABLED_NOT_DISARMED: u32 = 1 << 3;

/// The names of the flags set in `flags`, joined by `|` (`"none"` for 0).
pub fn arming_flag_names(flags: u32) -> String {
    let names: Vec<&str> = (0..32)
        .filter(|b| flags & (1 << b) != 0)
        .map(|b| ARMING_DISABLE_FLAGS.get(b as usize).copied().unwrap_or("?"))
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join("|")
    }
}

/// A request frame for `cmd` with `payload` (at most 255 bytes).
pub fn request(cmd: u8, payload: &[u8]) -> Result<Vec<u8>, WireError> {
    let n = u8::try_from(payload.len())
        .map_err(|_| WireError::Msp(format!("payload of {} bytes: at most 255", payload.len())))?;
    let mut out = Vec::with_capacity(payload.len() + 6);
    out.extend_from_slice(b"$M<");
    out.push(n);
    out.push(cmd);
    out.extend_from_slice(payload);
    out.push(checksum(n, cmd, payload));
    Ok(out)
}

fn checksum(n: u8, cmd: u8, payload: &[u8]) -> u8 {
    payload.iter().fold(n ^ cmd, |c, b| c ^ b)
}

/// The payload of `MSP_SET_RAW_RC` for `channels` (us).
pub fn set_raw_rc(channels: &[u16]) -> Result<Vec<u8>, WireError> {
    let payload: Vec<u8> = channels.iter().flat_map(|c| c.to_le_bytes()).collect();
    request(MSP_SET_RAW_RC, &payload)
}

/// Direction of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// `<`: to the flight controller.
    Request,
    /// `>`: a reply.
    Reply,
    /// `!`: the flight controller refused the command.
    Error,
}

/// One decoded frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Direction.
    pub direction: Direction,
    /// Command.
    pub cmd: u8,
    /// Payload.
    pub payload: Vec<u8>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Idle,
    M,
    Dir,
    Size(Direction),
    Cmd(Direction, u8),
    Payload(Direction, u8, u8),
    Check(Direction, u8, u8),
}

/// A streaming MSP v1 decoder: bytes in, frames out. Bytes outside a frame (CLI text, line
/// noise) are skipped and counted; a frame with a bad checksum is dropped and counted.
#[derive(Clone, Debug)]
pub struct Decoder {
    state: State,
    payload: Vec<u8>,
    /// Bytes skipped outside frames.
    pub skipped: u64,
    /// Frames dropped on their checksum.
    pub bad_checksum: u64,
}

impl Default for Decoder {
    fn default() -> Self {
        Self {
            state: State::Idle,
            payload: Vec::with_capacity(256),
            skipped: 0,
            bad_checksum: 0,
        }
    }
}

impl Decoder {
    /// Feeds bytes; every complete, valid frame goes to `on_frame`.
    pub fn push(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Frame)) {
        for &b in bytes {
            if let Some(f) = self.byte(b) {
                on_frame(f);
            }
        }
    }

    fn byte(&mut self, b: u8) -> Option<Frame> {
        self.state = match self.state {
            State::Idle if b == b'$' => State::M,
            State::Idle => {
                self.skipped += 1;
                State::Idle
            }
            State::M if b == b'M' => State::Dir,
            State::Dir => match b {
                b'<' => State::Size(Direction::Request),
                b'>' => State::Size(Direction::Reply),
                b'!' => State::Size(Direction::Error),
                _ => self.resync(b),
            },
            State::M => self.resync(b),
            State::Size(d) => State::Cmd(d, b),
            State::Cmd(d, n) => {
                self.payload.clear();
                if n == 0 {
                    State::Check(d, n, b)
                } else {
                    State::Payload(d, n, b)
                }
            }
            State::Payload(d, n, cmd) => {
                self.payload.push(b);
                if self.payload.len() == n as usize {
                    State::Check(d, n, cmd)
                } else {
                    State::Payload(d, n, cmd)
                }
            }
            State::Check(d, n, cmd) => {
                self.state = State::Idle;
                if checksum(n, cmd, &self.payload) != b {
                    self.bad_checksum += 1;
                    return None;
                }
                return Some(Frame {
                    direction: d,
                    cmd,
                    payload: self.payload.clone(),
                });
            }
        };
        None
    }

    fn resync(&mut self, b: u8) -> State {
        self.skipped += 1;
        if b == b'$' {
            State::M
        } else {
            State::Idle
        }
    }
}

/// The parts of `MSP_STATUS_EX` the bridge reads (`msp.c`, `MSP_STATUS_EX`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StatusEx {
    /// The first 32 bits of the active flight-mode boxes, in `MSP_BOXIDS` order (bit 0 is
    /// ARM: set while armed).
    pub flight_modes: u32,
    /// The arming-disable flags ([`ARMING_DISABLE_FLAGS`]).
    pub arming_disable: u32,
}

impl StatusEx {
    /// Parses the payload: cycle time u16, I2C errors u16, sensors u16, modes u32, PID
    /// profile u8, load u16, profile count u8, rate profile u8, extra mode bytes (count
    /// u8, then that many), arming-flag count u8, arming flags u32, ...
    pub fn parse(p: &[u8]) -> Result<Self, WireError> {
        let short = || WireError::Msp(format!("MSP_STATUS_EX: {} bytes is too short", p.len()));
        if p.len() < 16 {
            return Err(short());
        }
        let flight_modes = u32::from_le_bytes([p[6], p[7], p[8], p[9]]);
        let extra = p[15] as usize;
        let at = 16 + extra + 1;
        let f = p.get(at..at + 4).ok_or_else(short)?;
        Ok(Self {
            flight_modes,
            arming_disable: u32::from_le_bytes([f[0], f[1], f[2], f[3]]),
        })
    }

    /// True while armed.
    pub fn armed(&self) -> bool {
        self.flight_modes & 1 != 0
    }
}

/// `MSP_ATTITUDE`: roll and pitch in deg, heading in deg.
pub fn parse_attitude(p: &[u8]) -> Result<(f64, f64, f64), WireError> {
    if p.len() < 6 {
        return Err(WireError::Msp(format!(
            "MSP_ATTITUDE: {} bytes is too short",
            p.len()
        )));
    }
    let i = |k: usize| i16::from_le_bytes([p[k], p[k + 1]]);
    Ok((f64::from(i(0)) / 10.0, f64::from(i(2)) / 10.0, f64::from(i(4))))
}

/// The reply payloads of an `MSP_MULTIPLE_MSP` reply, in the order of the request
/// (fewer when the firmware's buffer held fewer); an error when a length runs past the
/// end.
pub fn split_multiple(p: &[u8]) -> Result<Vec<&[u8]>, WireError> {
    let mut out = Vec::with_capacity(4);
    let mut at = 0;
    while at < p.len() {
        let n = p[at] as usize;
        let body = p.get(at + 1..at + 1 + n).ok_or_else(|| {
            WireError::Msp(format!(
                "MSP_MULTIPLE_MSP: reply {} says {n} bytes, {} left",
                out.len(),
                p.len() - at - 1
            ))
        })?;
        out.push(body);
        at += 1 + n;
    }
    Ok(out)
}

/// `MSP_RAW_IMU` as the firmware sends it (`msp.c`): the accelerometer after board
/// alignment, trims and its low-pass (`acc_lpf_hz`), in units of `acc_1G` per g; the
/// gyro after its filters, in sensor units (`gyroRateDps`: deg/s divided by the gyro's
/// scale, 2000 deg/s full scale: 16.384 per deg/s; SITL's virtual gyro is fed 16.4 per
/// deg/s); axes those of the firmware's body frame (forward, left, up: the SITL mapping
/// of `crate::sitl` puts Aerobat's body axes there unchanged).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawImu {
    /// Accelerometer, `acc_1G` per g.
    pub acc: [i16; 3],
    /// Gyro, sensor units.
    pub gyro: [i16; 3],
    /// Magnetometer, raw (zero without one).
    pub mag: [i16; 3],
}

impl RawImu {
    /// Parses the 18-byte payload.
    pub fn parse(p: &[u8]) -> Result<Self, WireError> {
        if p.len() < 18 {
            return Err(WireError::Msp(format!(
                "MSP_RAW_IMU: {} bytes, 18 wanted",
                p.len()
            )));
        }
        let i = |k: usize| i16::from_le_bytes([p[2 * k], p[2 * k + 1]]);
        Ok(Self {
            acc: [i(0), i(1), i(2)],
            gyro: [i(3), i(4), i(5)],
            mag: [i(6), i(7), i(8)],
        })
    }

    /// Body rate, rad/s, with `gyro_per_dps` sensor units per deg/s.
    pub fn gyro_rad_s(&self, gyro_per_dps: f64) -> Vec3 {
        let r = |v: i16| f64::from(v) / gyro_per_dps * std::f64::consts::PI / 180.0;
        Vec3::new(r(self.gyro[0]), r(self.gyro[1]), r(self.gyro[2]))
    }

    /// Specific force, m/s^2, with `acc_1g` units per g (`g` = 9.80665 m/s^2, what the
    /// firmware's SITL scales by).
    pub fn specific_force(&self, acc_1g: f64) -> Vec3 {
        let a = |v: i16| f64::from(v) / acc_1g * 9.806_65;
        Vec3::new(a(self.acc[0]), a(self.acc[1]), a(self.acc[2]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn multiple_msp_reply_splits_in_request_order() {
        // GIVEN a reply to [MSP_ATTITUDE, MSP_RAW_IMU] laid out as msp.c writes it: a
        // length byte before each reply payload
        let att = [1u8, 0, 2, 0, 3, 0];
        let imu = [7u8; 18];
        let mut p = vec![6u8];
        p.extend_from_slice(&att);
        p.push(18);
        p.extend_from_slice(&imu);
        // WHEN split; THEN both payloads, in order
        let parts = split_multiple(&p).unwrap();
        assert_eq!(parts, vec![&att[..], &imu[..]]);
        // AND a length past the end is an error naming the reply, not a panic
        p.truncate(p.len() - 1);
        let e = split_multiple(&p).unwrap_err().to_string();
        assert!(e.contains("reply 1 says 18 bytes, 17 left"), "{e}");
        assert_eq!(split_multiple(&[]).unwrap().len(), 0);
    }

    #[test]
    fn raw_imu_inverts_what_sitl_makes_of_the_state_packet() {
        // GIVEN a body rate and specific force (Aerobat's forward-left-up body axes) and
        // what SITL's updateState (sitl.c) makes of the state packet Aerobat sends:
        // accADC = -accel * 256 / 9.80665, gyroADC = (+g0, -g1, -g2) * 16.4 * RAD2DEG
        let w = [0.3, -1.2, 2.5];
        let f = [0.4, -0.7, 9.9];
        let pkt = crate::sitl::FdmPacket::from_state(
            &aerobat_math::Quat::IDENTITY,
            &Vec3::from(w),
            &Vec3::from(f),
            &Vec3::zeros(),
            &Vec3::zeros(),
        )
        .unwrap();
        let deg = 180.0 / std::f64::consts::PI;
        let acc = pkt.accel.map(|a| (-a * 256.0 / 9.806_65).round() as i16);
        let g = [pkt.gyro[0], -pkt.gyro[1], -pkt.gyro[2]].map(|v| (v * 16.4 * deg).round() as i16);
        let mut payload = Vec::new();
        for v in acc.iter().chain(g.iter()).chain([0i16; 3].iter()) {
            payload.extend_from_slice(&v.to_le_bytes());
        }
        // WHEN parsed with SITL's scales
        let raw = RawImu::parse(&payload).unwrap();
        let (wg, fa) = (raw.gyro_rad_s(16.4), raw.specific_force(256.0));
        // THEN the rate and force come back within the quantisation (1/16.4 deg/s,
        // g/256)
        for i in 0..3 {
            assert!(
                (wg[i] - w[i]).abs() <= 0.5 / 16.4 / deg + 1e-12,
                "gyro {i}: {wg:?}"
            );
            assert!(
                (fa[i] - f[i]).abs() <= 0.5 * 9.806_65 / 256.0 + 1e-12,
                "accel {i}: {fa:?}"
            );
        }
        // AND a short payload is an error naming the size
        assert!(RawImu::parse(&payload[..17])
            .unwrap_err()
            .to_string()
            .contains("17 bytes"));
    }

    #[test]
    fn request_frame_is_the_documented_bytes() {
        // GIVEN MSP_API_VERSION without payload (a well-known frame: 24 4d 3c 00 01 01)
        // WHEN framed; THEN header, size, command and the XOR checksum
        assert_eq!(
            request(MSP_API_VERSION, &[]).unwrap(),
            vec![0x24, 0x4d, 0x3c, 0x00, 0x01, 0x01]
        );
        // AND MSP_SET_RAW_RC of two channels: 1500 = 0x05dc little-endian
        let f = set_raw_rc(&[1500, 1000]).unwrap();
        assert_eq!(
            f,
            vec![
                0x24,
                0x4d,
                0x3c,
                4,
                200,
                0xdc,
                0x05,
                0xe8,
                0x03,
                4 ^ 200 ^ 0xdc ^ 0x05 ^ 0xe8 ^ 0x03
            ]
        );
        assert!(request(1, &[0u8; 256]).is_err());
    }

    #[test]
    fn decoder_skips_text_and_bad_checksums() {
        // GIVEN CLI text, a corrupted frame and a valid reply in one stream
        let mut bytes = b"# cli text $X".to_vec();
        let mut bad = request(MSP_NAME, b"abc").unwrap();
        bad[2] = b'>';
        *bad.last_mut().unwrap() ^= 0xff;
        bytes.extend_from_slice(&bad);
        let mut good = request(MSP_NAME, b"AB12").unwrap();
        good[2] = b'>';
        bytes.extend_from_slice(&good);
        // WHEN decoded one byte at a time
        let mut d = Decoder::default();
        let mut frames = Vec::new();
        for b in &bytes {
            d.push(std::slice::from_ref(b), |f| frames.push(f));
        }
        // THEN only the valid frame comes out, and the rest is counted
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].direction, Direction::Reply);
        assert_eq!(frames[0].payload, b"AB12");
        assert_eq!(d.bad_checksum, 1);
        assert!(d.skipped >= 12);
    }

    proptest! {
        #[test]
        fn any_frame_round_trips(cmd in any::<u8>(), payload in prop::collection::vec(any::<u8>(), 0..255)) {
            // GIVEN any request; WHEN framed and decoded; THEN the same command and payload
            let bytes = request(cmd, &payload).unwrap();
            let mut d = Decoder::default();
            let mut got = Vec::new();
            d.push(&bytes, |f| got.push(f));
            prop_assert_eq!(got.len(), 1);
            prop_assert_eq!(got[0].cmd, cmd);
            prop_assert_eq!(&got[0].payload, &payload);
        }
    }

    #[test]
    fn status_ex_layout() {
        // GIVEN a reply laid out as msp.c writes it: cycle 125 us, no I2C errors, sensors,
        // modes ARM|ANGLE, profile 0, load 10, 4 profiles, rate profile 0, one extra mode
        // byte, 29 arming flags = THROTTLE|ARM_SWITCH, config state
        let mut p = Vec::new();
        p.extend_from_slice(&125u16.to_le_bytes());
        p.extend_from_slice(&0u16.to_le_bytes());
        p.extend_from_slice(&0x21u16.to_le_bytes());
        p.extend_from_slice(&0b11u32.to_le_bytes());
        p.push(0);
        p.extend_from_slice(&10u16.to_le_bytes());
        p.push(4);
        p.push(0);
        p.push(1);
        p.push(0xaa);
        p.push(29);
        p.extend_from_slice(&((1u32 << 7) | (1 << 28)).to_le_bytes());
        p.push(0);
        // WHEN parsed; THEN armed, and the flags by name
        let s = StatusEx::parse(&p).unwrap();
        assert!(s.armed());
        assert_eq!(arming_flag_names(s.arming_disable), "THROTTLE|ARM_SWITCH");
        assert!(StatusEx::parse(&p[..18]).is_err());
        assert_eq!(arming_flag_names(0), "none");
        let a = parse_attitude(&[0x7a, 0x00, 0xf6, 0xff, 0x5a, 0x00]).unwrap();
        assert_eq!(a, (12.2, -1.0, 90.0));
    }
}
