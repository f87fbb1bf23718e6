//! `[bridge.betaflight]`: the Betaflight backend's link and the firmware settings it
//! relies on (`aerobat_betaflight`).

use serde::{Deserialize, Serialize};

pub use aerobat_betaflight::sticks::FirmwareProfile;

/// `[bridge.betaflight]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BetaflightConfig {
    /// The MSP port: `tcp:HOST:PORT` (SITL: `tcp:127.0.0.1:5761`) or
    /// `serial:DEVICE:BAUD` (a flight controller's USB or UART port, for example
    /// `serial:/dev/ttyACM0:115200`; [`MspLink`]).
    pub msp: String,
    /// Where the RC sticks go: `udp:HOST:PORT` (SITL's RC input, `udp:127.0.0.1:9004`;
    /// the firmware takes it as its receiver by itself at the first packet).
    pub rc: String,
    /// RC packets per second (the controller's rate is 100 Hz).
    pub rc_rate_hz: f64,
    /// Write the settings of `profile` when the flight controller's craft name does not
    /// carry their marker (the CLI's `save` reboots it; SITL exits and is restarted by
    /// its launcher). False: refuse to arm a flight controller that is not configured.
    pub configure: bool,
    /// No MSP reply for this long: link alarm, s.
    pub link_timeout_s: f64,
    /// Thrust of one motor at full output, N (default: the vehicle's `f_max`, what the
    /// hardware-in-the-loop physics gives).
    pub full_thrust_n: Option<f64>,
    /// The firmware settings the stick and throttle maps assume.
    pub profile: FirmwareProfile,
    /// `MSP_RAW_IMU`'s gyro units per deg/s: 16.4 in SITL (what its state input is
    /// scaled by); 16.384 on a flight controller (every gyro driver at 2000 deg/s).
    pub gyro_per_dps: f64,
    /// `MSP_RAW_IMU`'s accelerometer units per g (the sensor's `acc_1G`): 256 in SITL;
    /// 2048 on most flight controllers (MPU6000, ICM-426xx, BMI270 at 16 g). A value
    /// that does not give 1 g at rest is logged when the link comes up.
    pub acc_1g: f64,
}

impl Default for BetaflightConfig {
    fn default() -> Self {
        Self {
            msp: "tcp:127.0.0.1:5761".into(),
            rc: "udp:127.0.0.1:9004".into(),
            rc_rate_hz: 100.0,
            configure: true,
            link_timeout_s: 0.3,
            full_thrust_n: None,
            profile: FirmwareProfile::default(),
            gyro_per_dps: 16.4,
            acc_1g: 256.0,
        }
    }
}

/// Where the MSP link goes (`bridge.betaflight.msp`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MspLink {
    /// `tcp:HOST:PORT`: SITL, or a TCP-to-serial bridge; the `HOST:PORT`.
    Tcp(String),
    /// `serial:DEVICE:BAUD`: a serial device, opened raw (8N1, no flow control).
    Serial {
        /// The device path.
        device: String,
        /// Bits per second.
        baud: u32,
    },
}

impl MspLink {
    /// Parses `tcp:HOST:PORT` or `serial:DEVICE:BAUD`; the error says what was expected.
    pub fn parse(url: &str) -> Result<Self, String> {
        if let Some(rest) = url.strip_prefix("serial:") {
            let bad = || format!("`{url}`: expected `serial:DEVICE:BAUD` with BAUD a number > 0");
            let (device, baud) = rest.rsplit_once(':').ok_or_else(bad)?;
            let baud = baud.parse::<u32>().ok().filter(|b| *b > 0).ok_or_else(bad)?;
            if device.is_empty() {
                return Err(bad());
            }
            return Ok(Self::Serial {
                device: device.into(),
                baud,
            });
        }
        address(url, "tcp")
            .map(|a| Self::Tcp(a.into()))
            .map_err(|_| format!("`{url}`: expected `tcp:HOST:PORT` or `serial:DEVICE:BAUD`"))
    }
}

/// `HOST:PORT` of `scheme:HOST:PORT`, checked.
pub fn address<'a>(url: &'a str, scheme: &str) -> Result<&'a str, String> {
    let rest = url
        .strip_prefix(scheme)
        .and_then(|r| r.strip_prefix(':'))
        .ok_or_else(|| format!("`{url}`: expected `{scheme}:HOST:PORT`"))?;
    let (_, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| format!("`{url}`: expected `{scheme}:HOST:PORT`"))?;
    port.parse::<u16>()
        .map_err(|_| format!("`{url}`: port `{port}` is not a number in 0..=65535"))?;
    Ok(rest)
}

impl BetaflightConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let f = |name: &str| format!("bridge.betaflight.{name}");
        MspLink::parse(&self.msp).map_err(|why| (f("msp"), why))?;
        address(&self.rc, "udp").map_err(|why| (f("rc"), why))?;
        if !(self.rc_rate_hz >= 50.0 && self.rc_rate_hz <= 1000.0) {
            return Err((f("rc_rate_hz"), format!("{}: 50..=1000 Hz", self.rc_rate_hz)));
        }
        if !(self.link_timeout_s > 0.0 && self.link_timeout_s.is_finite()) {
            return Err((f("link_timeout_s"), "must be finite and > 0 s".into()));
        }
        if let Some(t) = self.full_thrust_n {
            if !(t > 0.0 && t.is_finite()) {
                return Err((f("full_thrust_n"), format!("{t}: must be finite and > 0 N")));
            }
        }
        for (name, v) in [("gyro_per_dps", self.gyro_per_dps), ("acc_1g", self.acc_1g)] {
            if !(v > 0.0 && v.is_finite()) {
                return Err((f(name), format!("{v}: must be finite and > 0")));
            }
        }
        self.profile.validate()
    }
}
