//! The connection and arming state machine (autopilot-protocols.md §7.5), pure: events
//! and the time in, commands out, every step in [`Machine::status`].
//!
//! `Disconnected -> (HEARTBEAT) Connected -> SET_MESSAGE_INTERVAL -> Audit
//! (PARAM_REQUEST_READ) -> Streaming -> (engage, >= stream_before_mode_s of setpoints)
//! DO_SET_MODE -> (ACK and HEARTBEAT in the mode) ARM -> (ACK and armed) Flying`.
//! A failed audit is `Refused` (arming refused, the reason names the parameter and the
//! value wanted). A rejected mode or arm goes back to Streaming with the reason and is
//! tried again after another `stream_before_mode_s` of streaming. Commands are resent
//! until their COMMAND_ACK, `command_tries` times. Flying, the autopilot leaving the mode
//! or disarming by itself is `Released`: said, never taken back by the bridge (the
//! stream's engage flag needs a new take-off). A Land setpoint sends the autopilot's Land
//! mode until acknowledged (`Landing`).

use aerobat_messages::{
    AutopilotStatus, AP_AUDIT_FAILED, AP_AUDIT_OK, AP_AUDIT_PENDING, AP_KIND_ARDUPILOT, AP_KIND_PX4,
    AP_STEP_ARMING, AP_STEP_AUDIT, AP_STEP_CONNECTED, AP_STEP_DISCONNECTED, AP_STEP_FLYING, AP_STEP_LANDING,
    AP_STEP_MODE, AP_STEP_REFUSED, AP_STEP_RELEASED, AP_STEP_STREAMING,
};
use aerobat_nodes::autopilot::SetpointKind;
use aerobat_nodes::mavlink::{AutopilotKind, MavlinkConfig};

/// MAV_CMD_DO_SET_MODE.
pub const CMD_DO_SET_MODE: u32 = 176;
/// MAV_CMD_COMPONENT_ARM_DISARM.
pub const CMD_ARM_DISARM: u32 = 400;
/// MAV_CMD_SET_MESSAGE_INTERVAL.
pub const CMD_SET_MESSAGE_INTERVAL: u32 = 511;
/// MAV_RESULT_ACCEPTED.
pub const RESULT_ACCEPTED: u32 = 0;
/// MAV_RESULT_IN_PROGRESS (an intermediate ACK: keep waiting).
pub const RESULT_IN_PROGRESS: u32 = 5;
/// Telemetry asked with SET_MESSAGE_INTERVAL: ATTITUDE_QUATERNION, HIGHRES_IMU,
/// LOCAL_POSITION_NED.
pub const TELEMETRY_IDS: [u32; 3] = [31, 105, 32];
/// PX4 custom main mode OFFBOARD.
pub const PX4_OFFBOARD: u32 = 6;
/// PX4 custom main mode AUTO, sub mode LAND.
pub const PX4_AUTO: u32 = 4;
/// PX4 AUTO sub mode LAND.
pub const PX4_AUTO_LAND: u32 = 6;
/// ArduCopter GUIDED_NOGPS.
pub const AP_GUIDED_NOGPS: u32 = 20;
/// ArduCopter LAND.
pub const AP_LAND: u32 = 9;

/// A command for the I/O thread to send (COMMAND_LONG) or a parameter to read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    /// COMMAND_LONG `command` with these params; `try_no` counts from 0.
    Command {
        /// MAV_CMD id.
        command: u32,
        /// param1..7.
        params: [f32; 7],
        /// Resend number (COMMAND_LONG `confirmation`).
        try_no: u8,
    },
    /// PARAM_REQUEST_READ of this parameter.
    ReadParam(&'static str),
}

#[derive(Clone, Copy, Debug)]
struct Pending {
    command: u32,
    params: [f32; 7],
    tries: u32,
    sent_ns: u64,
}

/// What the state machine saw of the autopilot's HEARTBEAT.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Heartbeat {
    /// `custom_mode`.
    pub custom_mode: u32,
    /// `base_mode & MAV_MODE_FLAG_SAFETY_ARMED`.
    pub armed: bool,
}

/// The safety parameters to read, with what is wanted.
fn audit_params(kind: AutopilotKind) -> &'static [&'static str] {
    match kind {
        AutopilotKind::Px4 => &["COM_OF_LOSS_T", "COM_OBL_RC_ACT"],
        AutopilotKind::Ardupilot => &["GUID_TIMEOUT", "GUID_OPTIONS"],
    }
}

/// The state machine.
#[derive(Clone, Debug)]
pub struct Machine {
    cfg: MavlinkConfig,
    st: AutopilotStatus,
    pending: Option<Pending>,
    /// Telemetry intervals still to ask (index into TELEMETRY_IDS).
    next_interval: usize,
    params: Vec<(&'static str, Option<f64>)>,
    param_sent_ns: u64,
    param_tries: u32,
    /// Streaming may ask for the mode from this time on, ns.
    mode_not_before_ns: Option<u64>,
    /// When the step changed (for reporting), and whether a new status is due.
    changed: bool,
    heartbeat: Option<Heartbeat>,
    /// After a release: the stream's engage flag must be seen false once (a new
    /// take-off) before the mode may be asked again.
    engage_cleared: bool,
}

impl Machine {
    /// A machine for `cfg` (validated).
    pub fn new(cfg: &MavlinkConfig) -> Self {
        let st = AutopilotStatus {
            link_age_s: -1.0,
            autopilot: match cfg.autopilot {
                AutopilotKind::Px4 => AP_KIND_PX4,
                AutopilotKind::Ardupilot => AP_KIND_ARDUPILOT,
            },
            ..AutopilotStatus::default()
        };
        let mut m = Self {
            cfg: cfg.clone(),
            st,
            pending: None,
            next_interval: 0,
            params: audit_params(cfg.autopilot).iter().map(|p| (*p, None)).collect(),
            param_sent_ns: 0,
            param_tries: 0,
            mode_not_before_ns: None,
            changed: true,
            heartbeat: None,
            engage_cleared: true,
        };
        m.st.set_reason("waiting for the autopilot's HEARTBEAT");
        m
    }

    /// The status (step, audit, armed, mode, acknowledgements, reason).
    pub fn status(&self) -> &AutopilotStatus {
        &self.st
    }

    /// Mutable status, for the I/O thread's counters (link age, packets).
    pub fn status_mut(&mut self) -> &mut AutopilotStatus {
        &mut self.st
    }

    /// True once since the previous call when the step or its reason changed.
    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    fn step_to(&mut self, step: u8, why: &str) {
        if self.st.step != step || self.st.reason() != why {
            tracing::info!(step, "autopilot: {why}");
            self.changed = true;
        }
        self.st.step = step;
        self.st.set_reason(why);
    }

    /// True when `custom_mode` is the mode the bridge flies in.
    pub fn in_control_mode(&self, custom_mode: u32) -> bool {
        match self.cfg.autopilot {
            AutopilotKind::Px4 => (custom_mode >> 16) & 0xff == PX4_OFFBOARD,
            AutopilotKind::Ardupilot => custom_mode == AP_GUIDED_NOGPS,
        }
    }

    fn decoded_mode(&self, custom_mode: u32) -> u32 {
        match self.cfg.autopilot {
            AutopilotKind::Px4 => (custom_mode >> 16) & 0xff,
            AutopilotKind::Ardupilot => custom_mode,
        }
    }

    /// An autopilot HEARTBEAT. Returns true when the autopilot took control away (it
    /// left the mode or disarmed while the bridge was flying).
    pub fn on_heartbeat(&mut self, hb: Heartbeat) -> bool {
        self.heartbeat = Some(hb);
        self.st.custom_mode = hb.custom_mode;
        self.st.mode = self.decoded_mode(hb.custom_mode);
        self.st.armed = u8::from(hb.armed);
        let in_mode = self.in_control_mode(hb.custom_mode);
        self.st.in_control_mode = u8::from(in_mode);
        match self.st.step {
            AP_STEP_DISCONNECTED => {
                self.step_to(
                    AP_STEP_CONNECTED,
                    "autopilot HEARTBEAT seen: asking for telemetry rates",
                );
                if hb.armed {
                    // a restart mid-flight: someone else flies; do not engage unasked
                    self.st.autopilot_failsafe = u8::from(!in_mode);
                }
            }
            AP_STEP_FLYING if !in_mode || !hb.armed => {
                self.st.autopilot_failsafe = 1;
                let why = if hb.armed {
                    format!(
                        "the autopilot left {} by itself (mode {}): not taking control back",
                        self.mode_name(),
                        self.st.mode
                    )
                } else {
                    "the autopilot disarmed by itself: not taking control back".to_string()
                };
                self.step_to(AP_STEP_RELEASED, &why);
                self.engage_cleared = false;
                return true;
            }
            AP_STEP_LANDING if !hb.armed => {
                self.step_to(AP_STEP_STREAMING, "landed and disarmed");
            }
            _ => {}
        }
        false
    }

    fn mode_name(&self) -> &'static str {
        match self.cfg.autopilot {
            AutopilotKind::Px4 => "OFFBOARD",
            AutopilotKind::Ardupilot => "GUIDED_NOGPS",
        }
    }

    /// A COMMAND_ACK.
    pub fn on_ack(&mut self, command: u32, result: u32, now_ns: u64) {
        self.st.last_ack_command = command;
        self.st.last_ack_result = result;
        self.changed = true;
        let Some(p) = self.pending else { return };
        if p.command != command || result == RESULT_IN_PROGRESS {
            return;
        }
        self.pending = None;
        let ok = result == RESULT_ACCEPTED;
        match (self.st.step, command) {
            (AP_STEP_CONNECTED, CMD_SET_MESSAGE_INTERVAL) => self.next_interval += 1,
            (AP_STEP_MODE, CMD_DO_SET_MODE) if !ok => self.rejected("mode switch", result, now_ns),
            (AP_STEP_ARMING, CMD_ARM_DISARM) if !ok => self.rejected("arming", result, now_ns),
            _ => {}
        }
    }

    fn rejected(&mut self, what: &str, result: u32, now_ns: u64) {
        let why = format!("{what} rejected (MAV_RESULT {result}): streaming, trying again later");
        self.step_to(AP_STEP_STREAMING, &why);
        self.mode_not_before_ns = Some(now_ns + (self.cfg.stream_before_mode_s * 1e9) as u64);
    }

    /// A PARAM_VALUE (value as the autopilot means it).
    pub fn on_param(&mut self, name: &str, value: f64) {
        if let Some(slot) = self.params.iter_mut().find(|(n, _)| *n == name) {
            slot.1 = Some(value);
        }
    }

    /// Checks the read parameters; `Err` names the parameter and the value wanted.
    fn audit(&self) -> Result<(), String> {
        let get = |n: &str| self.params.iter().find(|(p, _)| *p == n).and_then(|(_, v)| *v);
        let max = self.cfg.max_offboard_loss_s;
        let timeout = |name: &str| -> Result<(), String> {
            let v = get(name).unwrap_or(f64::NAN);
            if v > 0.0 && v <= max + 1e-6 {
                Ok(())
            } else {
                Err(format!(
                    "{name} is {v}, want > 0 and <= {max} s (bridge.mavlink.max_offboard_loss_s)"
                ))
            }
        };
        match self.cfg.autopilot {
            AutopilotKind::Px4 => {
                timeout("COM_OF_LOSS_T")?;
                let want = self.cfg.px4_offboard_loss_action;
                let v = get("COM_OBL_RC_ACT").unwrap_or(f64::NAN);
                if v != want as f64 {
                    return Err(format!("COM_OBL_RC_ACT is {v}, want {want} (4: Land)"));
                }
            }
            AutopilotKind::Ardupilot => {
                timeout("GUID_TIMEOUT")?;
                let v = get("GUID_OPTIONS").unwrap_or(f64::NAN);
                if !(v.is_finite() && (v as i64) & 8 != 0) {
                    return Err(format!(
                        "GUID_OPTIONS is {v}, want bit 3 set (8: thrust as thrust)"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Resends or gives up the pending command; true while one is outstanding.
    fn pending_due(&mut self, now_ns: u64, out: &mut Vec<Action>) -> bool {
        let Some(p) = self.pending.as_mut() else {
            return false;
        };
        if now_ns.saturating_sub(p.sent_ns) < (self.cfg.ack_timeout_s * 1e9) as u64 {
            return true;
        }
        if p.tries >= self.cfg.command_tries {
            let (command, tries) = (p.command, p.tries);
            self.pending = None;
            let why = format!("command {command} not acknowledged after {tries} tries");
            match self.st.step {
                AP_STEP_CONNECTED => {
                    self.next_interval += 1;
                    self.st.set_reason(&why);
                }
                AP_STEP_MODE | AP_STEP_ARMING => self.rejected(&why, u32::MAX, now_ns),
                _ => self.st.set_reason(&why),
            }
            self.changed = true;
            return false;
        }
        p.sent_ns = now_ns;
        out.push(Action::Command {
            command: p.command,
            params: p.params,
            try_no: p.tries as u8,
        });
        p.tries += 1;
        true
    }

    fn send(&mut self, command: u32, params: [f32; 7], now_ns: u64, out: &mut Vec<Action>) {
        self.pending = Some(Pending {
            command,
            params,
            tries: 1,
            sent_ns: now_ns,
        });
        out.push(Action::Command {
            command,
            params,
            try_no: 0,
        });
    }

    fn mode_params(&self, land: bool) -> [f32; 7] {
        let (main, sub) = match (self.cfg.autopilot, land) {
            (AutopilotKind::Px4, false) => (PX4_OFFBOARD, 0),
            (AutopilotKind::Px4, true) => (PX4_AUTO, PX4_AUTO_LAND),
            (AutopilotKind::Ardupilot, false) => (AP_GUIDED_NOGPS, 0),
            (AutopilotKind::Ardupilot, true) => (AP_LAND, 0),
        };
        // param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        [1.0, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0]
    }

    /// One turn at `now_ns`: `streaming_since_ns` is when the current unbroken setpoint
    /// stream began, `engage` and `kind` come from the newest setpoint. Pushes what to
    /// send onto `out`.
    pub fn tick(
        &mut self,
        now_ns: u64,
        streaming_since_ns: Option<u64>,
        engage: bool,
        kind: SetpointKind,
        out: &mut Vec<Action>,
    ) {
        if !engage {
            self.engage_cleared = true;
        }
        if self.pending_due(now_ns, out) {
            return;
        }
        match self.st.step {
            AP_STEP_CONNECTED => self.ask_intervals(now_ns, out),
            AP_STEP_AUDIT => self.read_params(now_ns, out),
            AP_STEP_STREAMING | AP_STEP_RELEASED if engage && self.engage_cleared => {
                self.maybe_mode(now_ns, streaming_since_ns, out)
            }
            AP_STEP_MODE
                if self
                    .heartbeat
                    .is_some_and(|h| self.in_control_mode(h.custom_mode)) =>
            {
                self.step_to(AP_STEP_ARMING, &format!("in {}: arming", self.mode_name()));
                self.send(CMD_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], now_ns, out);
            }
            AP_STEP_ARMING
                if self
                    .heartbeat
                    .is_some_and(|h| h.armed && self.in_control_mode(h.custom_mode)) =>
            {
                self.st.autopilot_failsafe = 0;
                self.step_to(AP_STEP_FLYING, &format!("armed in {}: flying", self.mode_name()));
            }
            AP_STEP_FLYING if kind == SetpointKind::Land => {
                self.step_to(
                    AP_STEP_LANDING,
                    "attitude commands stale: asking the autopilot to land",
                );
                let p = self.mode_params(true);
                self.send(CMD_DO_SET_MODE, p, now_ns, out);
            }
            _ => {}
        }
    }

    fn ask_intervals(&mut self, now_ns: u64, out: &mut Vec<Action>) {
        if let Some(id) = TELEMETRY_IDS.get(self.next_interval) {
            let us = 1e6 / self.cfg.telemetry_rate_hz;
            self.send(
                CMD_SET_MESSAGE_INTERVAL,
                [*id as f32, us as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                now_ns,
                out,
            );
            return;
        }
        self.step_to(AP_STEP_AUDIT, "reading the safety parameters");
        self.st.audit = AP_AUDIT_PENDING;
        self.read_params(now_ns, out);
    }

    fn read_params(&mut self, now_ns: u64, out: &mut Vec<Action>) {
        if self.params.iter().all(|(_, v)| v.is_some()) {
            match self.audit() {
                Ok(()) => {
                    self.st.audit = AP_AUDIT_OK;
                    self.step_to(
                        AP_STEP_STREAMING,
                        "safety parameters as wanted: streaming setpoints",
                    );
                }
                Err(why) => {
                    self.st.audit = AP_AUDIT_FAILED;
                    self.step_to(AP_STEP_REFUSED, &format!("arming refused: {why}"));
                }
            }
            return;
        }
        let due = now_ns.saturating_sub(self.param_sent_ns) >= (self.cfg.ack_timeout_s * 1e9) as u64;
        if self.param_tries > 0 && !due {
            return;
        }
        if self.param_tries >= self.cfg.command_tries {
            let missing = self
                .params
                .iter()
                .find(|(_, v)| v.is_none())
                .map_or("?", |(n, _)| *n);
            self.st.audit = AP_AUDIT_FAILED;
            self.step_to(
                AP_STEP_REFUSED,
                &format!("arming refused: parameter {missing} could not be read"),
            );
            return;
        }
        for (name, v) in &self.params {
            if v.is_none() {
                out.push(Action::ReadParam(name));
            }
        }
        self.param_tries += 1;
        self.param_sent_ns = now_ns;
    }

    fn maybe_mode(&mut self, now_ns: u64, since: Option<u64>, out: &mut Vec<Action>) {
        let long_enough =
            since.is_some_and(|s| now_ns.saturating_sub(s) as f64 * 1e-9 >= self.cfg.stream_before_mode_s);
        let not_before = self.mode_not_before_ns.is_none_or(|t| now_ns >= t);
        if !(long_enough && not_before) {
            return;
        }
        self.step_to(
            AP_STEP_MODE,
            &format!(
                "streamed setpoints for >= {} s: asking for {}",
                self.cfg.stream_before_mode_s,
                self.mode_name()
            ),
        );
        let p = self.mode_params(false);
        self.send(CMD_DO_SET_MODE, p, now_ns, out);
    }
}
