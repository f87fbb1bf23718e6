//! The MAVLink backend (`bridge.backend = "mavlink"`, `[bridge.mavlink]`): attitude
//! setpoints to PX4 (OFFBOARD) or ArduPilot (GUIDED_NOGPS) as SET_ATTITUDE_TARGET, a
//! HEARTBEAT at 1 Hz as an onboard controller, the connection and arming state machine
//! of [`machine`], telemetry back onto the bus, motion capture forwarded as ODOMETRY.
//!
//! Threads: the bridge loop only writes the newest setpoint into a mailbox and reads a
//! copy of the telemetry ([`MavlinkBackend::send_attitude`] and
//! [`MavlinkBackend::telemetry`] take one short mutex each, never allocate, never touch
//! the socket). A sender thread wakes on each new setpoint (and at least every 10 ms for
//! the HEARTBEAT and the state machine), encodes and sends; a receiver thread blocks on
//! the link, decodes, and updates the shared state. A packet that does not decode
//! (garbage, truncated, bad CRC) is counted in `AutopilotStatus::packets_bad` and
//! ignored. A new setpoint is sent once: if the bridge loop stalls, the stream stops and
//! the autopilot's own offboard-loss timeout takes over (what it is audited for).

pub mod machine;
pub mod wire;

use crate::backend::{AutopilotBackend, BackendError, Telemetry};
use aerobat_messages::{AutopilotState, MocapPose};
use aerobat_nodes::autopilot::{AttitudeSetpoint, Capabilities, SetpointKind};
use aerobat_nodes::mavlink::MavlinkConfig;
use machine::{Action, Heartbeat, Machine};
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavModeFlag};
use mavlink::{MavConnection, MavHeader};
use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use wire::Target;

/// A gap longer than this in the setpoint stream restarts the "streamed long enough
/// before the mode switch" count, s.
const STREAM_GAP_S: f64 = 0.1;
/// How often the telemetry status is republished without a change, s.
const STATUS_PERIOD_S: f64 = 0.1;

/// The link: a UDP socket of our own (datagram by datagram, so garbage is counted), or
/// the `mavlink` crate's connection for TCP and serial.
enum Link {
    Udp {
        socket: UdpSocket,
        peer: Mutex<Option<SocketAddr>>,
    },
    Crate(Box<dyn MavConnection<MavMessage> + Send + Sync>),
}

impl Link {
    fn open(url: &str) -> std::io::Result<Self> {
        let (scheme, addr) = url.split_once(':').unwrap_or(("", url));
        match scheme {
            "udpin" => Ok(Link::Udp {
                socket: UdpSocket::bind(addr)?,
                peer: Mutex::new(None),
            }),
            "udpout" => {
                let peer: SocketAddr = addr.parse().map_err(|e| {
                    std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("{addr}: {e}"))
                })?;
                let local = if peer.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
                Ok(Link::Udp {
                    socket: UdpSocket::bind(local)?,
                    peer: Mutex::new(Some(peer)),
                })
            }
            _ => {
                let mut c = mavlink::connect::<MavMessage>(url)?;
                c.set_protocol_version(mavlink::MavlinkVersion::V2);
                Ok(Link::Crate(Box::new(c)))
            }
        }
    }

    fn send(&self, header: &MavHeader, msg: &MavMessage) -> Result<(), String> {
        match self {
            Link::Udp { socket, peer } => {
                let Some(to) = *peer.lock().unwrap_or_else(|e| e.into_inner()) else {
                    return Err("no peer yet (udpin: waiting for the autopilot's first packet)".into());
                };
                let mut buf = [0u8; 300];
                let mut w = &mut buf[..];
                let n = mavlink::write_v2_msg(&mut w, *header, msg).map_err(|e| e.to_string())?;
                socket
                    .send_to(&buf[..n], to)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            }
            Link::Crate(c) => c.send(header, msg).map(|_| ()).map_err(|e| e.to_string()),
        }
    }
}

/// What the threads share.
struct Shared {
    /// The newest setpoint from the bridge loop, not sent yet.
    mailbox: Option<AttitudeSetpoint>,
    machine: Machine,
    state: AutopilotState,
    state_new: bool,
    released: bool,
    last_packet: Option<Instant>,
    /// The newest setpoint sent (engage and kind for the state machine).
    last_sent: Option<AttitudeSetpoint>,
    streaming_since: Option<(u64, u64)>,
    mocap: Option<MocapPose>,
    stop: bool,
}

/// The MAVLink backend (see the module docs).
pub struct MavlinkBackend {
    shared: Arc<(Mutex<Shared>, Condvar)>,
    link_timeout: Duration,
    caps: Capabilities,
    last_status: Option<Instant>,
    alarm: bool,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl MavlinkBackend {
    /// Opens the link of `cfg` (validated) and starts the I/O threads; `caps` is what it
    /// reports ([`Capabilities::of`]).
    pub fn open(cfg: &MavlinkConfig, caps: Capabilities) -> Result<Self, BackendError> {
        cfg.validate().map_err(|(f, why)| BackendError::Link {
            backend: "mavlink",
            why: format!("{f}: {why}"),
        })?;
        let link = Arc::new(Link::open(&cfg.url).map_err(|e| BackendError::Link {
            backend: "mavlink",
            why: format!("{}: {e}", cfg.url),
        })?);
        let shared = Arc::new((
            Mutex::new(Shared {
                mailbox: None,
                machine: Machine::new(cfg),
                state: AutopilotState::default(),
                state_new: false,
                released: false,
                last_packet: None,
                last_sent: None,
                streaming_since: None,
                mocap: None,
                stop: false,
            }),
            Condvar::new(),
        ));
        let start = Instant::now();
        let (tx_shared, rx_shared, tx_link, rx_link) = (shared.clone(), shared.clone(), link.clone(), link);
        let (tx_cfg, rx_cfg) = (cfg.clone(), cfg.clone());
        let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(name.into())
                .spawn(f)
                .map_err(|e| BackendError::Link {
                    backend: "mavlink",
                    why: format!("thread: {e}"),
                })
        };
        let threads = vec![
            spawn(
                "mavlink-tx",
                Box::new(move || sender(&tx_cfg, &tx_shared, &tx_link, start)),
            )?,
            spawn(
                "mavlink-rx",
                Box::new(move || receiver(&rx_cfg, &rx_shared, &rx_link, start)),
            )?,
        ];
        tracing::info!(url = %cfg.url, autopilot = ?cfg.autopilot, "MAVLink link open");
        Ok(Self {
            shared,
            link_timeout: Duration::from_secs_f64(cfg.link_timeout_s),
            caps,
            last_status: None,
            alarm: false,
            threads,
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Drop for MavlinkBackend {
    fn drop(&mut self) {
        self.lock().stop = true;
        self.shared.1.notify_all();
        // the receiver may be blocked on the link: it ends with the process
        if let Some(t) = self.threads.drain(..).next() {
            let _ = t.join();
        }
    }
}

impl AutopilotBackend for MavlinkBackend {
    fn name(&self) -> &'static str {
        "mavlink"
    }

    fn capabilities(&self) -> Capabilities {
        self.caps
    }

    fn send_attitude(&mut self, sp: &AttitudeSetpoint) -> Result<(), BackendError> {
        self.lock().mailbox = Some(*sp);
        self.shared.1.notify_one();
        Ok(())
    }

    fn on_mocap(&mut self, pose: &MocapPose) {
        self.lock().mocap = Some(*pose);
    }

    fn telemetry(&mut self) -> Telemetry {
        let now = Instant::now();
        let timeout = self.link_timeout;
        let due = self
            .last_status
            .is_none_or(|t| now.duration_since(t).as_secs_f64() >= STATUS_PERIOD_S);
        let mut sh = self.lock();
        let age = sh.last_packet.map(|t| now.duration_since(t));
        let alarm = age.is_none_or(|a| a > timeout);
        let status_now = sh.machine.take_changed() || due || alarm != self.alarm;
        let mut t = Telemetry {
            released: std::mem::take(&mut sh.released),
            ..Telemetry::default()
        };
        if status_now {
            let st = sh.machine.status_mut();
            st.link_age_s = age.map_or(-1.0, |a| a.as_secs_f64());
            st.link_alarm = u8::from(alarm && age.is_some());
            t.status = Some(*st);
        }
        if std::mem::take(&mut sh.state_new) {
            t.state = Some(sh.state);
            // each IMU sample is new on one state only
            sh.state.valid &= !aerobat_messages::AP_VALID_IMU_NEW;
        }
        drop(sh);
        if status_now {
            self.last_status = Some(now);
        }
        if alarm != self.alarm && age.is_some() {
            if alarm {
                tracing::warn!(timeout = ?timeout, "MAVLink link lost: no packet from the autopilot");
            } else {
                tracing::info!("MAVLink link back");
            }
        }
        self.alarm = alarm;
        t
    }
}

fn header(cfg: &MavlinkConfig, seq: &mut u8) -> MavHeader {
    *seq = seq.wrapping_add(1);
    MavHeader {
        system_id: cfg.system_id.into(),
        component_id: cfg.component_id,
        sequence: *seq,
    }
}

fn ns_since(start: Instant) -> u64 {
    start.elapsed().as_nanos() as u64
}

/// The sender thread: setpoints as they come, HEARTBEAT at 1 Hz, the state machine's
/// commands, ODOMETRY from motion capture.
fn sender(cfg: &MavlinkConfig, shared: &(Mutex<Shared>, Condvar), link: &Link, start: Instant) {
    let target = Target {
        system: cfg.target_system,
        component: cfg.target_component,
    };
    let mut seq = 0u8;
    let mut last_hb: Option<Instant> = None;
    let mut actions = Vec::with_capacity(8);
    let mut refused = 0u64;
    loop {
        let (sp, mocap) = {
            let mut sh = shared.0.lock().unwrap_or_else(|e| e.into_inner());
            if sh.mailbox.is_none() && !sh.stop {
                sh = shared
                    .1
                    .wait_timeout(sh, Duration::from_millis(10))
                    .map(|(g, _)| g)
                    .unwrap_or_else(|e| e.into_inner().0);
            }
            if sh.stop {
                return;
            }
            (sh.mailbox.take(), sh.mocap.take())
        };
        let now_ns = ns_since(start);
        if last_hb.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            let _ = link.send(&header(cfg, &mut seq), &wire::heartbeat());
            last_hb = Some(Instant::now());
        }
        if let Some(sp) = sp {
            let m = wire::attitude_target(&sp, &cfg.thrust_map, target, (now_ns / 1_000_000) as u32);
            match wire::check_attitude_target(&m, &cfg.thrust_map) {
                Ok(()) => {
                    if link
                        .send(&header(cfg, &mut seq), &MavMessage::SET_ATTITUDE_TARGET(m))
                        .is_ok()
                    {
                        note_sent(shared, sp, now_ns);
                    }
                }
                Err(why) => {
                    refused += 1;
                    tracing::warn!(refused, "setpoint not sent: {why}");
                }
            }
        }
        if let Some(odo) = mocap.and_then(|p| wire::odometry(&p, now_ns / 1000)) {
            let _ = link.send(&header(cfg, &mut seq), &odo);
        }
        run_machine(cfg, shared, link, target, now_ns, &mut seq, &mut actions);
    }
}

fn note_sent(shared: &(Mutex<Shared>, Condvar), sp: AttitudeSetpoint, now_ns: u64) {
    let mut sh = shared.0.lock().unwrap_or_else(|e| e.into_inner());
    let gap = (STREAM_GAP_S * 1e9) as u64;
    sh.streaming_since = match sh.streaming_since {
        Some((since, last)) if now_ns.saturating_sub(last) <= gap => Some((since, now_ns)),
        _ => Some((now_ns, now_ns)),
    };
    sh.last_sent = Some(sp);
    sh.machine.status_mut().setpoints_sent += 1;
}

fn run_machine(
    cfg: &MavlinkConfig,
    shared: &(Mutex<Shared>, Condvar),
    link: &Link,
    target: Target,
    now_ns: u64,
    seq: &mut u8,
    actions: &mut Vec<Action>,
) {
    actions.clear();
    {
        let mut sh = shared.0.lock().unwrap_or_else(|e| e.into_inner());
        let gap = (STREAM_GAP_S * 1e9) as u64;
        let since = sh
            .streaming_since
            .filter(|(_, last)| now_ns.saturating_sub(*last) <= gap)
            .map(|(s, _)| s);
        let (engage, kind) = sh
            .last_sent
            .map_or((false, SetpointKind::Idle), |s| (s.engage, s.kind));
        sh.machine.tick(now_ns, since, engage, kind, actions);
    }
    for a in actions.iter() {
        let msg = match *a {
            Action::Command {
                command,
                params,
                try_no,
            } => {
                let c = match command {
                    machine::CMD_DO_SET_MODE => MavCmd::MAV_CMD_DO_SET_MODE,
                    machine::CMD_ARM_DISARM => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    machine::CMD_SET_MESSAGE_INTERVAL => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    _ => continue,
                };
                wire::command_long(target, c, params, try_no)
            }
            Action::ReadParam(name) => wire::param_request(target, name),
        };
        if let Err(e) = link.send(&header(cfg, seq), &msg) {
            tracing::debug!("MAVLink send: {e}");
        }
    }
}

/// The receiver thread: decode, count garbage, update the shared state.
fn receiver(cfg: &MavlinkConfig, shared: &(Mutex<Shared>, Condvar), link: &Link, start: Instant) {
    let mut buf = [0u8; 2048];
    loop {
        match link {
            Link::Udp { socket, peer } => {
                let (n, from) = match socket.recv_from(&mut buf) {
                    Ok(x) => x,
                    Err(_) => {
                        std::thread::sleep(Duration::from_millis(5));
                        continue;
                    }
                };
                let mut reader = mavlink::MavlinkReader::new(&buf[..n]);
                let mut decoded = 0;
                while let Ok((h, msg)) = reader.read_any_message::<MavMessage>() {
                    decoded += 1;
                    if h.system_id == u32::from(cfg.target_system) {
                        *peer.lock().unwrap_or_else(|e| e.into_inner()) = Some(from);
                    }
                    on_message(cfg, shared, &h, &msg, start);
                }
                if decoded == 0 {
                    bad_packet(shared);
                }
            }
            Link::Crate(c) => match c.recv() {
                Ok((h, msg)) => on_message(cfg, shared, &h, &msg, start),
                Err(mavlink::error::MessageReadError::Io(e))
                    if e.kind() != std::io::ErrorKind::InvalidData =>
                {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(_) => bad_packet(shared),
            },
        }
        if shared.0.lock().map(|s| s.stop).unwrap_or(true) {
            return;
        }
    }
}

fn bad_packet(shared: &(Mutex<Shared>, Condvar)) {
    let mut sh = shared.0.lock().unwrap_or_else(|e| e.into_inner());
    sh.machine.status_mut().packets_bad += 1;
}

fn on_message(
    cfg: &MavlinkConfig,
    shared: &(Mutex<Shared>, Condvar),
    h: &MavHeader,
    msg: &MavMessage,
    start: Instant,
) {
    if h.system_id != u32::from(cfg.target_system) {
        return;
    }
    let now_ns = ns_since(start);
    let mut sh = shared.0.lock().unwrap_or_else(|e| e.into_inner());
    sh.last_packet = Some(Instant::now());
    sh.machine.status_mut().packets_received += 1;
    match msg {
        MavMessage::HEARTBEAT(hb) if h.component_id == cfg.target_component => {
            let armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            if sh.machine.on_heartbeat(Heartbeat {
                custom_mode: hb.custom_mode,
                armed,
            }) {
                sh.released = true;
            }
        }
        MavMessage::COMMAND_ACK(a) => sh.machine.on_ack(a.command as u32, a.result as u32, now_ns),
        MavMessage::PARAM_VALUE(p) => {
            let name = p
                .param_id
                .to_str()
                .unwrap_or("")
                .trim_end_matches('\0')
                .to_string();
            let v = wire::param_value(cfg.autopilot, p.param_value, p.param_type);
            sh.machine.on_param(&name, v);
        }
        MavMessage::STATUSTEXT(t) => {
            let text = t.text.to_str().unwrap_or("").trim_end_matches('\0').to_string();
            tracing::info!("autopilot says: {text}");
        }
        m => {
            let mut st = sh.state;
            if wire::fold_state(&mut st, m) {
                st.receive_ns = aerobat_runtime::monotonic_ns();
                sh.state = st;
                sh.state_new = true;
            }
        }
    }
}
