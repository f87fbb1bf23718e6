//! `bridge.backend = "betaflight"`: Betaflight flies the attitude (ANGLE mode) and rate
//! loops and the mixer; the bridge gives it sticks (`aerobat_betaflight::sticks`).
//!
//! One I/O thread per backend, on its own 100 Hz deadline (`bridge.betaflight.rc_rate_hz`):
//!
//! 1. **MSP link** (`bridge.betaflight.msp`: TCP in SITL, a serial device on a vehicle,
//!    opened raw 8N1 with the `serialport` crate): connect (retried), wait for
//!    `MSP_API_VERSION` to answer, check `MSP_FC_VARIANT` is `BTFL`, read the craft name
//!    (`MSP_NAME`). When it does not carry the profile's marker the bridge writes the
//!    profile with the CLI over the same port and `save`s, which reboots the flight
//!    controller (SITL exits; its launcher restarts it) and reconnects; with
//!    `configure = false` it refuses to arm, naming the marker wanted.
//! 2. **Status and IMU**: one `MSP_MULTIPLE_MSP` poll per cycle, at most two waiting
//!    for their answers: `MSP_RAW_IMU`, `MSP_ATTITUDE` (the heading for the yaw loop)
//!    and `MSP_STATUS_EX` (armed, arming-disable flags). The firmware's serial task
//!    answers one command per run (the profile sets it to 1000 Hz, against 100 Hz by
//!    default), so one poll for the three, and a bound on those in flight, read its IMU
//!    as fast as it answers and never queue requests at it. Each answer is published as
//!    `aerobat/autopilot/state` (attitude, and the IMU sample once, `AP_VALID_IMU_NEW`,
//!    for an estimator on it), sampled half a cycle before the answer was read (the
//!    firmware samples as it answers, and the answer waited up to a cycle for the read),
//!    not before the request. A firmware that refuses `MSP_MULTIPLE_MSP` is polled
//!    command by command (status every 50 ms, attitude every 20 ms, no IMU). No reply
//!    for `link_timeout_s`: link alarm.
//! 3. **Sticks** (`bridge.betaflight.rc`, SITL's UDP RC input) every period, from the
//!    newest setpoint of the attitude stream: arming through AUX1 only when the stream may
//!    engage (a take-off this process saw) and Betaflight reports no arming-disable flag,
//!    throttle low while arming (mid-stick in 3D mode); then the mapped sticks. A stale command is the stream's
//!    level descent (level sticks, the descent collective), continued under `Land`
//!    (Betaflight has no land mode) until motion capture shows the vehicle on the ground
//!    (`bridge.landed_height_m`), then disarmed. An idle command disarms. A flight
//!    controller that disarms on its own is reported as released and not re-armed until
//!    the next take-off.
//!
//! RC goes only over a link whose firmware answered MSP (its init is over): SITL's UDP
//! receiver thread runs before its init, and RC packets that early leave the MSP receiver
//! selected (observed: RX_FAILSAFE for good after a restart).
//!
//! Betaflight's UDP receiver never fails safe by itself (it reports a full frame whatever
//! arrives), so a dead bridge leaves the last sticks in force: the supervisor restarts the
//! bridge, and a restarted bridge that finds the flight controller armed (it did not arm
//! it) flies it down level and disarms at touchdown instead of taking the mission back.

use crate::backend::{AutopilotBackend, BackendError, Telemetry};
use aerobat_betaflight::msp::{self, Decoder, Direction, RawImu, StatusEx};
use aerobat_betaflight::sitl::RcPacket;
use aerobat_betaflight::sticks::{StickMap, Sticks};
use aerobat_math::{Quat, Vec3};
use aerobat_messages::*;
use aerobat_nodes::autopilot::{AttitudeSetpoint, Capabilities, SetpointKind};
use aerobat_nodes::betaflight::{address, BetaflightConfig, MspLink};
use aerobat_runtime::monotonic_ns;
use std::io::{ErrorKind, Read, Write};
use std::net::{TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

const NAME: &str = "betaflight";

/// What the bridge's loop and the I/O thread share.
#[derive(Default)]
struct Shared {
    setpoint: Mutex<Option<AttitudeSetpoint>>,
    /// Newest motion-capture height (m) and its stamp (ns).
    height: Mutex<Option<(f64, u64)>>,
    out: Mutex<Telemetry>,
    stop: AtomicBool,
}

/// The Betaflight backend (module docs).
pub struct BetaflightBackend {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
    caps: Capabilities,
}

impl BetaflightBackend {
    /// Starts the I/O thread for `cfg`; `full_thrust_n` is the per-motor thrust at full
    /// output (N), `landed_height_m` the touchdown height of a failsafe descent (m),
    /// `weight_n` the vehicle's `m g` (N); `caps` is what it reports
    /// ([`Capabilities::of`]).
    pub fn open(
        cfg: &BetaflightConfig,
        caps: Capabilities,
        full_thrust_n: f64,
        landed_height_m: f64,
        weight_n: f64,
    ) -> Result<Self, BackendError> {
        let refused = |why: String| BackendError::Refused { backend: NAME, why };
        let map = StickMap::new(&cfg.profile, full_thrust_n).map_err(|e| refused(e.to_string()))?;
        let rc_addr = address(&cfg.rc, "udp").map_err(refused)?.to_string();
        let msp = MspLink::parse(&cfg.msp).map_err(refused)?;
        let link = |why: String| BackendError::Link { backend: NAME, why };
        let rc = UdpSocket::bind("0.0.0.0:0").map_err(|e| link(format!("UDP socket for RC: {e}")))?;
        rc.connect(&rc_addr)
            .map_err(|e| link(format!("RC to {rc_addr}: {e}")))?;
        let shared = Arc::new(Shared::default());
        let mut io = Io::new(cfg, map, rc, msp, landed_height_m, weight_n, shared.clone());
        let thread = std::thread::Builder::new()
            .name("betaflight-io".into())
            .spawn(move || io.run())
            .map_err(|e| link(format!("cannot start the I/O thread: {e}")))?;
        Ok(Self {
            shared,
            thread: Some(thread),
            caps,
        })
    }
}

impl Drop for BetaflightBackend {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl AutopilotBackend for BetaflightBackend {
    fn name(&self) -> &'static str {
        NAME
    }

    fn capabilities(&self) -> Capabilities {
        self.caps
    }

    fn send_attitude(&mut self, sp: &AttitudeSetpoint) -> Result<(), BackendError> {
        if let Ok(mut s) = self.shared.setpoint.lock() {
            *s = Some(*sp);
        }
        Ok(())
    }

    fn on_mocap(&mut self, pose: &MocapPose) {
        if let Ok(mut h) = self.shared.height.lock() {
            *h = Some((pose.position[2], pose.header.stamp_ns));
        }
    }

    fn telemetry(&mut self) -> Telemetry {
        match self.shared.out.lock() {
            Ok(mut t) => std::mem::take(&mut *t),
            Err(_) => Telemetry::default(),
        }
    }
}

/// How long the arm switch is turned off to clear a latched ARMING_DISABLED_ARM_SWITCH,
/// ns: five RC frames at 100 Hz.
const ARM_SWITCH_OFF_NS: u64 = 50_000_000;

/// What every poll asks, in this order (its answers come in it).
const POLL: [u8; 3] = [msp::MSP_RAW_IMU, msp::MSP_ATTITUDE, msp::MSP_STATUS_EX];
/// Polls that may wait for their answers at once: the firmware's round trip is about
/// one 100 Hz cycle (observed in SITL), so two keep one answer per cycle, and the
/// queue at the firmware stays bounded whatever its rate.
const POLLS_IN_FLIGHT: usize = 2;
/// A poll unanswered this long is lost, ns.
const POLL_LOST_NS: u64 = 50_000_000;

/// Where the MSP link is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Link {
    Disconnected,
    /// Waiting for the firmware's main loop (`MSP_API_VERSION`).
    Handshake,
    /// Reading variant and craft name.
    Audit,
    /// Configured; streaming status requests.
    Ready,
    /// Not a Betaflight, or not configured and `configure = false`.
    Refused,
}

struct Io {
    cfg: BetaflightConfig,
    map: StickMap,
    rc: UdpSocket,
    msp: MspLink,
    landed_height_m: f64,
    /// The vehicle's weight `m g`, N.
    weight_n: f64,
    shared: Arc<Shared>,
    port: Option<Port>,
    decoder: Decoder,
    link: Link,
    reason: String,
    configure_tries: u32,
    last_reply_ns: Option<u64>,
    last_try_ns: u64,
    status: Option<StatusEx>,
    attitude: Option<Quat>,
    /// The newest IMU sample (rad/s, m/s^2), not yet published.
    imu: Option<(Vec3, Vec3)>,
    /// When each poll waiting for its answer was sent (monotonic ns), oldest first.
    polls: std::collections::VecDeque<u64>,
    /// The firmware answers `MSP_MULTIPLE_MSP` (false once it refused it).
    multiple: bool,
    /// The at-rest check of `acc_1g` was done on this link.
    acc_checked: bool,
    /// The bridge armed the flight controller (and has not disarmed it).
    armed_by_us: bool,
    /// Found armed without us: fly it down level.
    orphan: bool,
    /// This bridge armed the flight controller at least once.
    ever_armed: bool,
    released: bool,
    arm_since_ns: Option<u64>,
    /// The arm switch is held off until then (monotonic ns): the toggle of a latched
    /// switch.
    arm_off_until_ns: u64,
    cycle: u64,
    packets: u64,
    sent: u64,
    last_step: u8,
}

impl Io {
    fn new(
        cfg: &BetaflightConfig,
        map: StickMap,
        rc: UdpSocket,
        msp: MspLink,
        landed_height_m: f64,
        weight_n: f64,
        shared: Arc<Shared>,
    ) -> Self {
        Self {
            cfg: cfg.clone(),
            map,
            rc,
            msp,
            landed_height_m,
            weight_n,
            shared,
            port: None,
            decoder: Decoder::default(),
            link: Link::Disconnected,
            reason: "connecting".into(),
            configure_tries: 0,
            last_reply_ns: None,
            last_try_ns: 0,
            status: None,
            attitude: None,
            imu: None,
            polls: std::collections::VecDeque::with_capacity(POLLS_IN_FLIGHT),
            multiple: true,
            acc_checked: false,
            armed_by_us: false,
            orphan: false,
            ever_armed: false,
            released: false,
            arm_since_ns: None,
            arm_off_until_ns: 0,
            cycle: 0,
            packets: 0,
            sent: 0,
            last_step: AP_STEP_DISCONNECTED,
        }
    }

    fn run(&mut self) {
        let period = (1e9 / self.cfg.rc_rate_hz) as u64;
        let t0 = monotonic_ns();
        while !self.shared.stop.load(Ordering::Relaxed) {
            let now = monotonic_ns();
            self.service_link(now);
            let sp = self.shared.setpoint.lock().ok().and_then(|s| *s);
            let (sticks, arm) = self.decide(sp.as_ref(), now);
            // RC only to a firmware whose init is over (it answered MSP on this link): a
            // SITL that gets RC before its receiver init keeps MSP as its receiver
            if matches!(self.link, Link::Audit | Link::Ready | Link::Refused) {
                self.send_rc(&sticks, arm);
            }
            self.report(sp.as_ref(), now);
            self.cycle += 1;
            aerobat_runtime::sleep_until_ns(t0 + self.cycle * period);
        }
    }

    /// Connects, reads, and moves the handshake on.
    fn service_link(&mut self, now: u64) {
        if self.port.is_none() {
            if now.saturating_sub(self.last_try_ns) < 200_000_000 {
                return;
            }
            self.last_try_ns = now;
            self.connect();
            return;
        }
        if !self.read(now) {
            // closed by the far end: a firmware that restarted (a power cycle, a crash)
            // is a new process, and may take the settings that an earlier one did not
            self.configure_tries = 0;
            self.disconnect("the MSP link closed");
            return;
        }
        let every = |ms: u64| {
            self.cycle
                .is_multiple_of((ms * self.cfg.rc_rate_hz as u64 / 1000).max(1))
        };
        let (status_due, attitude_due, handshake_due) = (every(50), every(20), every(100));
        match self.link {
            Link::Handshake if handshake_due => self.request(msp::MSP_API_VERSION),
            Link::Ready if self.multiple => self.poll_multiple(now),
            Link::Ready | Link::Refused => {
                if status_due {
                    self.request(msp::MSP_STATUS_EX);
                }
                if attitude_due && self.link == Link::Ready {
                    self.request(msp::MSP_ATTITUDE);
                }
            }
            _ => {}
        }
        let age = self.last_reply_ns.map(|t| now.saturating_sub(t));
        if self.link == Link::Ready && age.is_some_and(|a| a as f64 * 1e-9 > 5.0 * self.cfg.link_timeout_s) {
            self.disconnect("no MSP reply");
        }
    }

    /// Sends this cycle's `MSP_MULTIPLE_MSP` poll, unless [`POLLS_IN_FLIGHT`] wait for
    /// their answers (then none for [`POLL_LOST_NS`]: the oldest is given up, and the
    /// rest with it).
    fn poll_multiple(&mut self, now: u64) {
        if self.polls.len() >= POLLS_IN_FLIGHT {
            if self
                .polls
                .front()
                .is_some_and(|sent| now.saturating_sub(*sent) < POLL_LOST_NS)
            {
                return;
            }
            self.polls.clear();
        }
        if let Ok(frame) = msp::request(msp::MSP_MULTIPLE_MSP, &POLL) {
            self.write(&frame);
            self.polls.push_back(now);
        }
    }

    fn connect(&mut self) {
        match Port::open(&self.msp) {
            Ok(p) => {
                tracing::info!("MSP link to {} open: waiting for the flight controller", p.name);
                self.port = Some(p);
                self.decoder = Decoder::default();
                self.link = Link::Handshake;
                self.reason = "waiting for MSP_API_VERSION".into();
            }
            Err(why) => self.reason = why,
        }
    }

    fn disconnect(&mut self, why: &str) {
        let name = self
            .port
            .as_ref()
            .map_or("the flight controller", |p| p.name.as_str());
        tracing::warn!("{why}: MSP link to {name} down, reconnecting");
        self.port = None;
        self.link = Link::Disconnected;
        self.reason = why.into();
        self.status = None;
        self.polls.clear();
        self.imu = None;
        self.multiple = true;
        self.acc_checked = false;
    }

    fn request(&mut self, cmd: u8) {
        if let Ok(frame) = msp::request(cmd, &[]) {
            self.write(&frame);
        }
    }

    fn write(&mut self, frame: &[u8]) {
        if let Some(p) = self.port.as_mut() {
            if let Err(e) = p.stream.write_all(frame) {
                if !would_block(&e) {
                    self.disconnect(&format!("MSP write: {e}"));
                }
            }
        }
    }

    /// Reads what arrived; false when the link closed.
    fn read(&mut self, now: u64) -> bool {
        let mut buf = [0u8; 512];
        let mut frames = Vec::new();
        loop {
            let Some(p) = self.port.as_mut() else {
                return false;
            };
            match p.stream.read(&mut buf) {
                Ok(0) => return false,
                Ok(n) => self.decoder.push(&buf[..n], |f| frames.push(f)),
                Err(e) if would_block(&e) => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => return false,
            }
        }
        for f in frames {
            self.on_frame(f, now);
        }
        true
    }

    fn on_frame(&mut self, f: msp::Frame, now: u64) {
        self.last_reply_ns = Some(now);
        self.packets += 1;
        if f.direction == Direction::Error && f.cmd == msp::MSP_MULTIPLE_MSP {
            tracing::warn!(
                "the flight controller refuses MSP_MULTIPLE_MSP: polling command by command, without its IMU"
            );
            self.multiple = false;
            self.polls.clear();
        }
        if f.direction != Direction::Reply {
            return;
        }
        match f.cmd {
            msp::MSP_MULTIPLE_MSP => self.on_poll_answer(&f.payload, now),
            msp::MSP_API_VERSION if self.link == Link::Handshake => {
                self.link = Link::Audit;
                self.reason = "reading the flight controller's variant and craft name".into();
                self.request(msp::MSP_FC_VARIANT);
            }
            msp::MSP_FC_VARIANT if f.payload != b"BTFL" => {
                self.link = Link::Refused;
                self.reason = format!(
                    "MSP_FC_VARIANT is `{}`, not `BTFL`: not a Betaflight, not arming",
                    String::from_utf8_lossy(&f.payload)
                );
                tracing::error!("{}", self.reason);
            }
            msp::MSP_FC_VARIANT => self.request(msp::MSP_NAME),
            msp::MSP_NAME => self.audit(&String::from_utf8_lossy(&f.payload)),
            msp::MSP_STATUS_EX | msp::MSP_ATTITUDE => {
                self.on_reply(f.cmd, &f.payload);
                if f.cmd == msp::MSP_ATTITUDE {
                    self.publish_state(now);
                }
            }
            _ => {}
        }
    }

    /// The answers of the poll in flight, each as its own reply; one state published,
    /// sampled as it was answered: on average half a cycle before this read (not
    /// before the request: an answer the firmware was late with is fresh, not old).
    fn on_poll_answer(&mut self, payload: &[u8], now: u64) {
        let Some(sent) = self.polls.pop_front() else {
            return;
        };
        match msp::split_multiple(payload) {
            Ok(parts) => {
                for (cmd, p) in POLL.iter().zip(parts) {
                    self.on_reply(*cmd, p);
                }
                let half_cycle = (5e8 / self.cfg.rc_rate_hz) as u64;
                self.publish_state(now.saturating_sub(half_cycle).max(sent));
            }
            Err(e) => tracing::warn!("{e}"),
        }
    }

    /// One reply of a status, attitude or IMU request.
    fn on_reply(&mut self, cmd: u8, p: &[u8]) {
        match cmd {
            msp::MSP_STATUS_EX => match StatusEx::parse(p) {
                Ok(s) => self.on_status(s),
                Err(e) => tracing::warn!("{e}"),
            },
            msp::MSP_ATTITUDE => match msp::parse_attitude(p) {
                Ok((roll, pitch, heading)) => {
                    let q = Quat::from_euler(roll.to_radians(), pitch.to_radians(), -heading.to_radians());
                    self.attitude = Some(q);
                }
                Err(e) => tracing::warn!("{e}"),
            },
            msp::MSP_RAW_IMU => match RawImu::parse(p) {
                Ok(raw) => {
                    let w = raw.gyro_rad_s(self.cfg.gyro_per_dps);
                    let f = raw.specific_force(self.cfg.acc_1g);
                    if w.iter().chain(f.iter()).all(|v| v.is_finite()) {
                        self.check_acc_scale(&f);
                        self.imu = Some((w, f));
                    }
                }
                Err(e) => tracing::warn!("{e}"),
            },
            _ => {}
        }
    }

    /// Once per link, disarmed: a specific force far from 1 g says `acc_1g` is not the
    /// sensor's (the firmware's `acc_1G` is not on the wire).
    fn check_acc_scale(&mut self, f: &Vec3) {
        if self.acc_checked || self.status.is_none_or(|s| s.armed()) {
            return;
        }
        self.acc_checked = true;
        let n = f.norm() / 9.806_65;
        if !(0.8..=1.2).contains(&n) {
            tracing::warn!(
                "the flight controller's accelerometer reads {n:.3} g disarmed: \
                 bridge.betaflight.acc_1g = {} is probably not its sensor's (SITL 256, most flight \
                 controllers 2048)",
                self.cfg.acc_1g
            );
        }
    }

    fn audit(&mut self, name: &str) {
        let marker = self.cfg.profile.marker();
        if name == marker {
            tracing::info!("flight controller configured (craft name {name}): ready");
            self.link = Link::Ready;
            self.reason = "configured".into();
            return;
        }
        if !self.cfg.configure || self.configure_tries >= CONFIGURE_TRIES {
            self.link = Link::Refused;
            self.reason = format!(
                "craft name `{name}`, not `{marker}`: the flight controller does not have the \
                 settings of bridge.betaflight.profile (set bridge.betaflight.configure = true to write them)"
            );
            tracing::error!("{}: not arming", self.reason);
            return;
        }
        self.configure_tries += 1;
        match self.write_settings() {
            Ok(()) => self.disconnect("settings saved: the flight controller reboots"),
            Err(e) if self.configure_tries < CONFIGURE_TRIES => {
                // `exit` leaves a CLI that may have opened after all (a firmware that
                // answered late), so that the next link speaks MSP; it reboots it
                if let Some(p) = self.port.as_mut() {
                    let _ = p.stream.write_all(b"exit\r\n");
                }
                self.disconnect(&format!("writing the settings failed ({e}): trying again"));
            }
            Err(e) => {
                self.link = Link::Refused;
                self.reason = format!("writing the settings failed: {e}");
                tracing::error!("{}", self.reason);
            }
        }
    }

    /// The profile's CLI script, then `save` (blocking; only before a flight: the
    /// bridge does not arm an unconfigured flight controller). Each line waits for the
    /// CLI's prompt before the next is sent: a firmware slow to answer (a loaded host, a
    /// boot still under way) is waited for instead of having lines lost.
    fn write_settings(&mut self) -> Result<(), String> {
        tracing::info!(
            "writing the Betaflight settings over the CLI (then save: the flight controller reboots)"
        );
        let lines = self.cfg.profile.cli_script();
        let s = &mut self.port.as_mut().ok_or("no link")?.stream;
        // the banner ends with the first prompt; an empty line would get no answer
        cli_exchange(s, "#", CLI_PROMPT, Closed::Fails, CLI_ENTER)
            .map_err(|e| format!("the flight controller did not enter its CLI: {e}"))?;
        for l in &lines {
            let out = cli_exchange(s, &format!("{l}\r\n"), CLI_PROMPT, Closed::Fails, CLI_LINE)?;
            if out.contains("###ERROR") {
                return Err(format!("`{l}`: {}", out.trim()));
            }
        }
        // the firmware reboots: the link may close before `Rebooting` arrives
        let out = cli_exchange(s, "save\r\n", "Rebooting", Closed::Answers, CLI_SAVE)?;
        // what the firmware answered (`saving`, then it reboots): the one trace of a save
        // that did not take, when the craft name is still not the marker afterwards
        tracing::info!("CLI `save`: {:?}", out.trim());
        Ok(())
    }

    fn on_status(&mut self, s: StatusEx) {
        if self.armed_by_us && !s.armed() && self.status.is_some_and(|p| p.armed()) {
            tracing::warn!(
                "the flight controller disarmed on its own (arming flags {}): released, not re-arming \
                 until the next take-off",
                msp::arming_flag_names(s.arming_disable)
            );
            self.armed_by_us = false;
            self.released = true;
            if let Ok(mut t) = self.shared.out.lock() {
                t.released = true;
            }
        }
        // armed at the first status of a link, before this bridge ever armed it: a
        // restarted bridge over a flying vehicle
        if s.armed() && self.status.is_none() && !self.ever_armed && !self.orphan {
            tracing::warn!(
                "the flight controller is armed and this bridge did not arm it: flying it down level"
            );
            self.orphan = true;
        }
        if s.armed() && self.arm_since_ns.is_some() {
            tracing::info!("armed");
            self.armed_by_us = true;
            self.ever_armed = true;
            self.arm_since_ns = None;
        }
        self.status = Some(s);
    }

    /// The newest attitude, and the IMU sample received since the last state, as a
    /// state received at `received_ns` (monotonic).
    fn publish_state(&mut self, received_ns: u64) {
        let Some(q) = self.attitude else { return };
        let imu = self.imu.take();
        let (gyro, accel) = imu.map_or(([0.0; 3], [0.0; 3]), |(w, f)| (w.into(), f.into()));
        let state = AutopilotState {
            header: Header::new(0, 0),
            autopilot_time_us: 0,
            receive_ns: received_ns,
            q: q.to_array(),
            omega: [0.0; 3],
            pos: [0.0; 3],
            vel: [0.0; 3],
            gyro,
            accel,
            valid: AP_VALID_ATTITUDE | imu.map_or(0, |_| AP_VALID_IMU | AP_VALID_IMU_NEW),
            pad: [0; 7],
        };
        if let Ok(mut t) = self.shared.out.lock() {
            t.state = Some(state);
        }
    }

    fn on_ground(&self) -> bool {
        let h = self.shared.height.lock().ok().and_then(|h| *h);
        h.is_some_and(|(z, _)| z < self.landed_height_m)
    }

    /// The sticks and the arm switch for this period.
    fn decide(&mut self, sp: Option<&AttitudeSetpoint>, now: u64) -> (Sticks, bool) {
        let armed = self.status.is_some_and(|s| s.armed());
        let ready = self.link == Link::Ready;
        let kind = sp.map_or(SetpointKind::Idle, |s| s.kind);
        let descending = matches!(kind, SetpointKind::LevelDescent | SetpointKind::Land);
        if (self.orphan || self.armed_by_us && descending) && self.on_ground() && armed {
            tracing::info!("on the ground after a failsafe descent: disarming");
            self.armed_by_us = false;
            self.orphan = false;
            return (self.map.idle(), false);
        }
        if self.orphan {
            return (self.level_descent(sp), true);
        }
        let fly = sp.is_some_and(|s| s.engage && s.kind == SetpointKind::Fly);
        let want = ready && !self.released && (fly || (self.armed_by_us && descending));
        if sp.is_some_and(|s| s.kind == SetpointKind::Idle) {
            self.released = false;
        }
        if !want {
            self.armed_by_us = false;
            self.arm_since_ns = None;
            return (self.map.idle(), false);
        }
        if armed && self.armed_by_us {
            return (self.mapped(sp), true);
        }
        // arming: throttle low; the switch only when nothing else blocks it (a switch
        // turned on while arming is disabled latches ARM_SWITCH until turned off)
        let flags = self.status.map_or(u32::MAX, |s| s.arming_disable);
        let blocked = flags & !msp::ARMING_DISABLED_ARM_SWITCH != 0;
        if blocked {
            self.arm_since_ns = None;
            return (self.map.idle(), false);
        }
        if now < self.arm_off_until_ns {
            return (self.map.idle(), false);
        }
        let since = *self.arm_since_ns.get_or_insert(now);
        if flags & msp::ARMING_DISABLED_ARM_SWITCH != 0 && now - since > 200_000_000 {
            // off for several RC frames: one frame off can be missed by the firmware's
            // receiver task, which leaves the switch latched for another round
            self.arm_since_ns = None;
            self.arm_off_until_ns = now + ARM_SWITCH_OFF_NS;
            return (self.map.idle(), false);
        }
        (self.map.idle(), true)
    }

    fn mapped(&self, sp: Option<&AttitudeSetpoint>) -> Sticks {
        let Some(sp) = sp else {
            return self.map.idle();
        };
        let q_d = Quat::from_array(sp.q);
        let q = self.attitude.unwrap_or(q_d);
        self.map
            .sticks(&q_d, &Vec3::from(sp.omega), sp.f_total, &q)
            .unwrap_or_else(|_| self.map.idle())
    }

    /// Level sticks with the stream's descent collective when it gives one, else a slow
    /// sink (`0.95 m g`, the stream's descent without a vertical velocity).
    fn level_descent(&self, sp: Option<&AttitudeSetpoint>) -> Sticks {
        let descent = sp.filter(|s| matches!(s.kind, SetpointKind::LevelDescent | SetpointKind::Land));
        let f = descent.map_or(0.95 * self.weight_n, |s| s.f_total);
        Sticks {
            throttle: self.map.throttle().stick(f),
            ..Sticks::IDLE
        }
    }

    fn send_rc(&mut self, sticks: &Sticks, arm: bool) {
        let p = RcPacket {
            timestamp: 0.0,
            channels: sticks.channels(arm),
        };
        if self.rc.send(&p.encode()).is_ok() {
            self.sent += 1;
        }
    }

    fn step(&self, sp: Option<&AttitudeSetpoint>) -> u8 {
        let armed = self.status.is_some_and(|s| s.armed());
        match self.link {
            Link::Disconnected => AP_STEP_DISCONNECTED,
            Link::Handshake => AP_STEP_CONNECTED,
            Link::Audit => AP_STEP_AUDIT,
            Link::Refused => AP_STEP_REFUSED,
            Link::Ready if self.released => AP_STEP_RELEASED,
            Link::Ready if armed && sp.is_some_and(|s| s.kind == SetpointKind::Land) => AP_STEP_LANDING,
            Link::Ready if armed => AP_STEP_FLYING,
            Link::Ready if self.arm_since_ns.is_some() => AP_STEP_ARMING,
            // ready to arm only without arming-disable flags
            Link::Ready
                if self
                    .status
                    .is_some_and(|s| s.arming_disable & !msp::ARMING_DISABLED_ARM_SWITCH == 0) =>
            {
                AP_STEP_STREAMING
            }
            Link::Ready => AP_STEP_AUDIT,
        }
    }

    fn report(&mut self, sp: Option<&AttitudeSetpoint>, now: u64) {
        let step = self.step(sp);
        let due = self.cycle.is_multiple_of((self.cfg.rc_rate_hz as u64 / 5).max(1));
        if !(due || step != self.last_step) {
            return;
        }
        if step != self.last_step {
            tracing::info!(step, reason = %self.reason, "autopilot step");
        }
        self.last_step = step;
        let link_age_s = self
            .last_reply_ns
            .map_or(-1.0, |t| now.saturating_sub(t) as f64 * 1e-9);
        let mut s = AutopilotStatus {
            link_age_s,
            setpoints_sent: self.sent,
            packets_received: self.packets,
            packets_bad: self.decoder.bad_checksum,
            mode: self.status.map_or(0, |s| s.flight_modes),
            custom_mode: self.status.map_or(0, |s| s.arming_disable),
            step,
            armed: u8::from(self.status.is_some_and(|s| s.armed())),
            in_control_mode: u8::from(self.armed_by_us),
            audit: match self.link {
                Link::Ready => AP_AUDIT_OK,
                Link::Refused => AP_AUDIT_FAILED,
                _ => AP_AUDIT_PENDING,
            },
            failsafe: sp.map_or(FAILSAFE_NONE, |s| s.failsafe),
            link_alarm: u8::from(link_age_s < 0.0 || link_age_s > self.cfg.link_timeout_s),
            autopilot_failsafe: u8::from(self.released),
            autopilot: AP_KIND_BETAFLIGHT,
            ..AutopilotStatus::default()
        };
        let flags = self.status.map(|st| msp::arming_flag_names(st.arming_disable));
        match (&flags, self.link) {
            (Some(f), Link::Ready) => s.set_reason(&format!("arming disabled: {f}")),
            _ => s.set_reason(&self.reason),
        }
        if let Ok(mut t) = self.shared.out.lock() {
            t.status = Some(s);
        }
    }
}

/// True for the errors of a read or write that found nothing to do (a TCP socket in
/// non-blocking mode says `WouldBlock`, a serial port with a zero timeout `TimedOut`).
fn would_block(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}

/// The prompt Betaflight's CLI prints when it is ready for the next line (`cliPrompt`).
const CLI_PROMPT: &str = "\r\n# ";
/// How long the CLI may take to open after `#`, to answer a line, to save.
const CLI_ENTER: Duration = Duration::from_secs(3);
const CLI_LINE: Duration = Duration::from_secs(2);
const CLI_SAVE: Duration = Duration::from_secs(5);
/// Settings writes per link before the bridge refuses to arm.
const CONFIGURE_TRIES: u32 = 2;

/// What a link closed by the far end means to [`cli_exchange`].
#[derive(Clone, Copy, PartialEq, Eq)]
enum Closed {
    /// An answer (`save`: the firmware reboots).
    Answers,
    /// A failure.
    Fails,
}

/// Send `text` to a CLI, then read until what came back holds `until` (or the link
/// closed, as `closed` says); the answer, or an error naming the line, the wait and
/// what did come back.
fn cli_exchange(
    s: &mut Box<dyn ReadWrite + Send>,
    text: &str,
    until: &str,
    closed: Closed,
    timeout: Duration,
) -> Result<String, String> {
    s.write_all(text.as_bytes())
        .map_err(|e| format!("CLI write of {:?}: {e}", text.trim()))?;
    let since = std::time::Instant::now();
    let mut out = Vec::new();
    let mut buf = [0u8; 1024];
    loop {
        let gone = match s.read(&mut buf) {
            Ok(0) => true,
            Ok(n) => {
                out.extend_from_slice(&buf[..n]);
                false
            }
            Err(e) => !(would_block(&e) || e.kind() == ErrorKind::Interrupted),
        };
        let got = String::from_utf8_lossy(&out);
        if got.contains(until) || (gone && closed == Closed::Answers) {
            return Ok(got.into_owned());
        }
        if gone {
            return Err(format!("the link closed after {:?}: got {got:?}", text.trim()));
        }
        if since.elapsed() > timeout {
            return Err(format!(
                "no answer to {:?} within {} s: got {got:?}",
                text.trim(),
                timeout.as_secs()
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The MSP byte stream: a TCP connection or a serial device, both never blocking.
struct Port {
    /// What it is connected to, for the log.
    name: String,
    stream: Box<dyn ReadWrite + Send>,
}

trait ReadWrite: Read + Write {}
impl<T: Read + Write> ReadWrite for T {}

impl Port {
    /// Opens `link`; the error names it and says why.
    fn open(link: &MspLink) -> Result<Self, String> {
        match link {
            MspLink::Tcp(addr) => {
                let a = match addr.to_socket_addrs().map(|mut a| a.next()) {
                    Ok(Some(a)) => a,
                    _ => return Err(format!("MSP address `{addr}` does not resolve")),
                };
                let s = TcpStream::connect_timeout(&a, Duration::from_millis(100))
                    .map_err(|e| format!("MSP link to {a}: {e}"))?;
                let _ = s.set_nodelay(true);
                s.set_nonblocking(true)
                    .map_err(|e| format!("MSP link to {a}: {e}"))?;
                Ok(Self {
                    name: a.to_string(),
                    stream: Box::new(s),
                })
            }
            // raw 8N1 without flow control, as Betaflight's MSP ports are; a zero
            // timeout makes every read and write return at once
            MspLink::Serial { device, baud } => {
                let p = serialport::new(device, *baud)
                    .data_bits(serialport::DataBits::Eight)
                    .parity(serialport::Parity::None)
                    .stop_bits(serialport::StopBits::One)
                    .flow_control(serialport::FlowControl::None)
                    .timeout(Duration::ZERO)
                    .open_native()
                    .map_err(|e| format!("MSP serial port {device} at {baud} baud: {e}"))?;
                Ok(Self {
                    name: format!("{device} ({baud} baud)"),
                    stream: Box::new(p),
                })
            }
        }
    }
}
