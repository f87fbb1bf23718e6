//! `[bridge.mavlink]`: the MAVLink backend's settings (PX4 or ArduPilot; the backend
//! itself is `aerobat_service_bridge::mavlink`). Validated with the stack config, so a
//! bad URL, id, rate or thrust map is refused before anything starts.

use crate::autopilot::ThrustMap;
use serde::{Deserialize, Serialize};

/// Which autopilot firmware is on the other end.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AutopilotKind {
    /// PX4: OFFBOARD (custom main mode 6), `COM_OF_LOSS_T` / `COM_OBL_RC_ACT`.
    #[default]
    Px4,
    /// ArduPilot Copter: GUIDED_NOGPS (mode 20), `GUID_TIMEOUT` / `GUID_OPTIONS` bit 3.
    Ardupilot,
}

/// `[bridge.mavlink]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MavlinkConfig {
    /// `"px4"` or `"ardupilot"`.
    pub autopilot: AutopilotKind,
    /// Link address: `udpin:HOST:PORT` (listen), `udpout:HOST:PORT`, `tcpout:HOST:PORT`
    /// or `serial:PORT:BAUD`.
    pub url: String,
    /// Our MAVLink system id (the vehicle's, 1 by convention).
    pub system_id: u8,
    /// Our component id (191, MAV_COMP_ID_ONBOARD_COMPUTER: PX4 drops commands sent
    /// with its own id).
    pub component_id: u8,
    /// The autopilot's system id.
    pub target_system: u8,
    /// The autopilot's component id (1, MAV_COMP_ID_AUTOPILOT1).
    pub target_component: u8,
    /// SET_ATTITUDE_TARGET rate, Hz (>= 100: the floor; the stream period is
    /// also the stale-command deadline's tick).
    pub stream_rate_hz: f64,
    /// No packet from the autopilot for this long: link alarm, s (0.08: with the
    /// detection tick and the status's wake-up the alarm is within the 100 ms;
    /// the autopilot's 100 Hz telemetry makes 80 ms of silence a lost link).
    pub link_timeout_s: f64,
    /// Setpoints streamed at least this long before the mode switch, s (the setpoints
    /// must be streaming before OFFBOARD / GUIDED is asked; the default 1.2 s keeps the
    /// wanted 1 s as the autopilot counts it, with 0.2 s for the link's jitter).
    pub stream_before_mode_s: f64,
    /// A command without COMMAND_ACK after this long is sent again, s.
    pub ack_timeout_s: f64,
    /// Tries of a command before it counts as failed (3).
    pub command_tries: u32,
    /// Telemetry rate asked with SET_MESSAGE_INTERVAL (attitude, IMU, local position),
    /// Hz.
    pub telemetry_rate_hz: f64,
    /// The autopilot's own offboard-loss timeout (PX4 `COM_OF_LOSS_T`, ArduPilot
    /// `GUID_TIMEOUT`) must be within (0, this], s: it is what saves the vehicle when the
    /// bridge dies.
    pub max_offboard_loss_s: f64,
    /// PX4 `COM_OBL_RC_ACT` wanted (4: Land; the default 0, Position, needs RC).
    pub px4_offboard_loss_action: i32,
    /// The thrust map (collective newtons to normalised thrust).
    pub thrust_map: ThrustMap,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            autopilot: AutopilotKind::Px4,
            url: "udpin:127.0.0.1:14540".into(),
            system_id: 1,
            component_id: 191,
            target_system: 1,
            target_component: 1,
            stream_rate_hz: 100.0,
            link_timeout_s: 0.08,
            stream_before_mode_s: 1.2,
            ack_timeout_s: 0.3,
            command_tries: 3,
            telemetry_rate_hz: 100.0,
            max_offboard_loss_s: 0.5,
            px4_offboard_loss_action: 4,
            thrust_map: ThrustMap::default(),
        }
    }
}

impl MavlinkConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let f = |name: &str| format!("bridge.mavlink.{name}");
        check_url(&self.url).map_err(|why| (f("url"), why))?;
        if self.system_id == 0 || self.target_system == 0 {
            return Err((f("system_id"), "system ids must be 1..=255".into()));
        }
        if self.component_id == 0 {
            return Err((f("component_id"), "must be 1..=255 (191 onboard computer)".into()));
        }
        if !(self.stream_rate_hz >= 100.0 && self.stream_rate_hz <= 1000.0) {
            return Err((
                f("stream_rate_hz"),
                format!("must be 100..=1000 Hz, got {}", self.stream_rate_hz),
            ));
        }
        for (name, v) in [
            ("link_timeout_s", self.link_timeout_s),
            ("stream_before_mode_s", self.stream_before_mode_s),
            ("ack_timeout_s", self.ack_timeout_s),
            ("telemetry_rate_hz", self.telemetry_rate_hz),
            ("max_offboard_loss_s", self.max_offboard_loss_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err((f(name), format!("must be finite and > 0, got {v}")));
            }
        }
        if self.command_tries == 0 {
            return Err((f("command_tries"), "must be >= 1".into()));
        }
        if !(0..=7).contains(&self.px4_offboard_loss_action) {
            return Err((
                f("px4_offboard_loss_action"),
                "COM_OBL_RC_ACT is 0..=7 (4: Land)".into(),
            ));
        }
        self.thrust_map.validate("bridge.mavlink")
    }
}

/// Checks a link address: `udpin:`/`udpout:`/`tcpout:HOST:PORT` or `serial:PORT:BAUD`.
pub fn check_url(url: &str) -> Result<(), String> {
    let (scheme, rest) = url
        .split_once(':')
        .ok_or_else(|| format!("`{url}`: expected udpin:, udpout:, tcpout:HOST:PORT or serial:PORT:BAUD"))?;
    let (a, b) = rest
        .rsplit_once(':')
        .ok_or_else(|| format!("`{url}`: missing `:PORT` (or `:BAUD`)"))?;
    match scheme {
        "udpin" | "udpout" | "tcpout" => {
            if a.is_empty() || b.parse::<u16>().is_err() {
                return Err(format!(
                    "`{url}`: expected {scheme}:HOST:PORT with PORT 0..=65535"
                ));
            }
        }
        "serial" => {
            if a.is_empty() || !b.parse::<u32>().is_ok_and(|baud| baud > 0) {
                return Err(format!("`{url}`: expected serial:PORT:BAUD with BAUD > 0"));
            }
        }
        _ => {
            return Err(format!(
                "`{url}`: unknown scheme `{scheme}` (udpin, udpout, tcpout or serial)"
            ))
        }
    }
    Ok(())
}
