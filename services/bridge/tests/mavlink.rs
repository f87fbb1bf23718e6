//! The bridge binary with `backend = "mavlink"` against the pymavlink autopilot double
//! (`autopilot_double.py`, which enforces PX4's and ArduPilot's documented offboard
//! rules), on an isolated bus and loopback UDP. The test plays the controller (attitude
//! commands at 100 Hz) and reads `aerobat/autopilot/status`.

use aerobat_bus::{Bus, BusConfig, Publisher, Subscriber};
use aerobat_messages::*;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const DOUBLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/autopilot_double.py");

mod common;
use common::have_pymavlink;

struct Double {
    child: Child,
    _stdin: ChildStdin,
    events: Arc<Mutex<Vec<Value>>>,
    port: u16,
}

impl Double {
    fn start(args: &[&str]) -> Double {
        let mut child = Command::new("python3")
            .arg(DOUBLE)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("python3 starts");
        let stdin = child.stdin.take().unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut first = String::new();
        out.read_line(&mut first).unwrap();
        let v: Value = serde_json::from_str(&first).expect("the double prints its port");
        let port = v["port"].as_u64().unwrap() as u16;
        let events = Arc::new(Mutex::new(Vec::new()));
        let ev = events.clone();
        std::thread::spawn(move || {
            for line in out.lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line) {
                    ev.lock().unwrap().push(v);
                }
            }
        });
        Double {
            child,
            _stdin: stdin,
            events,
            port,
        }
    }

    fn all(&self, name: &str) -> Vec<Value> {
        self.events
            .lock()
            .unwrap()
            .iter()
            .filter(|e| e["event"] == name)
            .cloned()
            .collect()
    }

    /// Waits (up to `s` seconds; readiness, not a timing assertion) for an event.
    fn wait(&self, name: &str, s: f64, f: impl Fn(&Value) -> bool) -> Option<Value> {
        let t0 = Instant::now();
        while t0.elapsed().as_secs_f64() < s {
            if let Some(e) = self.all(name).into_iter().find(|e| f(e)) {
                return Some(e);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Double {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn write_config(dir: &Path, prefix: &str, autopilot: &str, port: u16, extra: &str) -> PathBuf {
    let vehicle = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/vehicles/acl-variable-pitch.toml")
        .canonicalize()
        .unwrap();
    let text = format!(
        "[stack]\nclock = \"realtime\"\nvehicle = {:?}\nrecordings = {:?}\nprefix = {prefix:?}\n\n\
         [controller]\nperiod_ms = 10\n\n[bridge]\nbackend = \"mavlink\"\nland_after_s = 1.0\n\n\
         [bridge.mavlink]\nautopilot = {autopilot:?}\nurl = \"udpout:127.0.0.1:{port}\"\n{extra}\n",
        vehicle.display().to_string(),
        dir.display().to_string(),
    );
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn start_bridge(config: &Path, prefix: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_aerobat-bridge"))
        .arg("--config")
        .arg(config)
        .arg("--prefix")
        .arg(prefix)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .stderr(Stdio::null())
        .spawn()
        .expect("bridge starts")
}

/// Hover thrust of the 0.58 kg vehicle, N.
const HOVER_N: f64 = 0.58 * 9.81;

/// The controller: idle for 0.3 s, then fly at hover thrust, at 100 Hz, until `stop`.
fn controller(prefix: String, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut cfg = BusConfig::new("mavtest-controller").with_prefix(prefix);
        cfg.handle_signals = false;
        let bus = Bus::new(cfg).unwrap();
        let cmd: Publisher<AttitudeCommand> = bus.publisher().unwrap();
        let t0 = Instant::now();
        let mut seq = 0;
        while !stop.load(Ordering::Relaxed) {
            let fly = t0.elapsed() > Duration::from_millis(300);
            let c = AttitudeCommand {
                header: Header::new(aerobat_runtime::monotonic_ns(), seq),
                q_d: [1.0, 0.0, 0.0, 0.0],
                f_total: if fly { HOVER_N } else { 0.0 },
                sigma: 1.0,
                mode: if fly {
                    ATTITUDE_MODE_FLY
                } else {
                    ATTITUDE_MODE_IDLE
                },
                ..AttitudeCommand::default()
            };
            let _ = cmd.publish(&c);
            seq += 1;
            std::thread::sleep(Duration::from_millis(10));
        }
    })
}

struct Rig {
    _dir: tempfile::TempDir,
    prefix: String,
    config: PathBuf,
    status: Subscriber<AutopilotStatus>,
    bridge: Child,
    stop: Arc<AtomicBool>,
    ctl: Option<std::thread::JoinHandle<()>>,
    /// Last: it owns the prefix, whose files go once its ports and the bridge are gone.
    bus: Bus,
}

impl Rig {
    fn new(autopilot: &str, port: u16, extra: &str) -> Rig {
        let dir = tempfile::tempdir().unwrap();
        let bus = Bus::new(BusConfig::isolated("mavtest")).unwrap();
        let prefix = bus.prefix().to_string();
        let config = write_config(dir.path(), &prefix, autopilot, port, extra);
        let cmd = bus.publisher::<AttitudeCommand>().unwrap();
        let status = bus.subscriber::<AutopilotStatus>().unwrap();
        let bridge = start_bridge(&config, &prefix);
        let t0 = Instant::now();
        while cmd.subscribers() == 0 {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the bridge never subscribed"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        drop(cmd);
        let stop = Arc::new(AtomicBool::new(false));
        let ctl = Some(controller(prefix.clone(), stop.clone()));
        Rig {
            _dir: dir,
            bus,
            prefix,
            config,
            status,
            bridge,
            stop,
            ctl,
        }
    }

    /// The next status matching `f`, up to `s` seconds (readiness).
    fn status_where(&self, s: f64, f: impl Fn(&AutopilotStatus) -> bool) -> Option<AutopilotStatus> {
        aerobat_runtime::wait_for(&self.status, Duration::from_secs_f64(s), |m| f(m).then_some(*m)).unwrap()
    }

    fn kill_controller(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.ctl.take() {
            h.join().unwrap();
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.kill_controller();
        let _ = self.bridge.kill();
        let _ = self.bridge.wait();
    }
}

fn no_violations(d: &Double) {
    let v = d.all("VIOLATION");
    assert!(v.is_empty(), "setpoints breaking the wire rules: {v:?}");
}

#[test]
fn px4_connects_audits_streams_before_offboard_arms_and_lands_when_commands_stop() {
    if !have_pymavlink() {
        return;
    }
    // GIVEN a PX4 double with COM_OF_LOSS_T 0.3 s and COM_OBL_RC_ACT 4 (Land)
    let d = Double::start(&["--autopilot", "px4", "--duration", "60"]);
    let mut rig = Rig::new("px4", d.port, "");
    // WHEN the controller idles, then flies
    let flying = rig.status_where(20.0, |s| s.step == AP_STEP_FLYING);
    // THEN every step happened in order, as the rules want
    let flying = flying.unwrap_or_else(|| {
        panic!(
            "the bridge reached FLYING; double: {:?}",
            d.events.lock().unwrap()
        )
    });
    assert_eq!(flying.audit, AP_AUDIT_OK);
    assert_eq!((flying.armed, flying.in_control_mode, flying.mode), (1, 1, 6));
    assert_eq!(
        flying.custom_mode,
        6 << 16,
        "PX4 custom_mode: main mode 6 in bits 16-23"
    );
    let hb = d.all("bridge_heartbeat");
    assert_eq!(
        (hb[0]["type"].as_u64(), hb[0]["autopilot"].as_u64()),
        (Some(18), Some(8))
    );
    assert_eq!(hb[0]["compid"].as_u64(), Some(191));
    let intervals: Vec<u64> = d
        .all("interval")
        .iter()
        .map(|e| e["msg"].as_u64().unwrap())
        .collect();
    assert_eq!(intervals, vec![31, 105, 32]);
    assert_eq!(d.all("param_read").len(), 2);
    let req = &d.all("mode_request")[0];
    assert_eq!(req["main"].as_u64(), Some(6));
    assert!(
        req["streamed_s"].as_f64().unwrap() >= 1.0,
        "OFFBOARD asked after a stream of {req}"
    );
    assert!(d.all("mode_rejected").is_empty());
    let sp = d
        .wait("setpoint", 5.0, |e| e["mode"] == 6)
        .expect("setpoints in OFFBOARD");
    let thrust = sp["thrust"].as_f64().unwrap();
    assert!(
        (thrust - HOVER_N / 12.0).abs() < 1e-6,
        "hover thrust {thrust} on the default map"
    );
    // WHEN the controller is killed
    rig.kill_controller();
    // THEN level descent, then the bridge asks PX4 for AUTO.LAND (main 4, sub 6), acknowledged
    let land = d
        .wait("mode", 10.0, |e| e["main"] == 4 && e["sub"] == 6)
        .expect("PX4 in AUTO.LAND");
    assert!(
        d.all("failsafe").is_empty(),
        "the bridge landed before PX4's own failsafe: {land}"
    );
    let landing = rig.status_where(5.0, |s| s.step == AP_STEP_LANDING && s.last_ack_command == 176);
    assert!(
        landing.is_some_and(|s| s.last_ack_result == 0),
        "Land acknowledged"
    );
    no_violations(&d);
}

#[test]
fn a_bad_safety_parameter_refuses_to_arm_naming_it() {
    if !have_pymavlink() {
        return;
    }
    for (ap, args, name, wanted) in [
        ("ardupilot", vec!["--guid-options", "0"], "GUID_OPTIONS", "bit 3"),
        ("px4", vec!["--loss-action", "0"], "COM_OBL_RC_ACT", "want 4"),
        ("px4", vec!["--loss-timeout", "1.0"], "COM_OF_LOSS_T", "<= 0.5"),
    ] {
        // GIVEN an autopilot double with one safety parameter not as wanted
        let mut a = vec!["--autopilot", ap, "--duration", "30"];
        a.extend(args);
        let d = Double::start(&a);
        // WHEN the bridge connects and the controller asks for a take-off
        let rig = Rig::new(ap, d.port, "");
        // THEN arming is refused with the parameter and the value wanted, and nothing is asked
        let s = rig
            .status_where(20.0, |s| s.step == AP_STEP_REFUSED)
            .expect("arming refused");
        assert_eq!(s.audit, AP_AUDIT_FAILED);
        assert!(
            s.reason().contains(name) && s.reason().contains(wanted),
            "{}",
            s.reason()
        );
        std::thread::sleep(Duration::from_millis(1500));
        assert!(
            d.all("mode_request").is_empty() && d.all("armed").is_empty(),
            "{ap}: {name}"
        );
        drop(rig);
    }
}

#[test]
fn ardupilot_guided_nogps_flow_and_garbage_on_the_link_is_counted_and_ignored() {
    if !have_pymavlink() {
        return;
    }
    // GIVEN an ArduCopter double (GUID_OPTIONS 8, GUID_TIMEOUT 0.3 s) that sends 30
    // garbage, truncated and bad-CRC datagrams 3 s after start
    let d = Double::start(&[
        "--autopilot",
        "ardupilot",
        "--garbage",
        "30",
        "--garbage-at",
        "3",
        "--duration",
        "60",
    ]);
    let rig = Rig::new("ardupilot", d.port, "");
    // WHEN the controller takes off
    let flying = rig
        .status_where(20.0, |s| s.step == AP_STEP_FLYING)
        .expect("FLYING");
    // THEN GUIDED_NOGPS (custom_mode 20) was asked after >= 1 s of setpoints, then ARM
    assert_eq!((flying.custom_mode, flying.mode), (20, 20));
    assert!(d.all("mode_request")[0]["streamed_s"].as_f64().unwrap() >= 1.0);
    assert_eq!(d.all("mode_request")[0]["main"].as_u64(), Some(20));
    assert!(!d.all("armed").is_empty());
    // AND the garbage is counted, ignored, and the bridge flies on
    d.wait("garbage_sent", 20.0, |_| true).expect("garbage sent");
    let s = rig
        .status_where(10.0, |s| s.packets_bad >= 30)
        .expect("garbage counted");
    assert_eq!(s.packets_bad, 30, "every bad datagram once");
    assert!(rig.status_where(2.0, |s| s.step == AP_STEP_FLYING).is_some());
    no_violations(&d);
}

#[test]
fn kill_9_of_the_bridge_lets_px4_land_and_the_restarted_bridge_does_not_take_control_back() {
    if !have_pymavlink() {
        return;
    }
    // GIVEN a flying bridge on a PX4 double (COM_OF_LOSS_T 0.3 s, COM_OBL_RC_ACT 4)
    let d = Double::start(&["--autopilot", "px4", "--duration", "60"]);
    let mut rig = Rig::new("px4", d.port, "");
    rig.status_where(20.0, |s| s.step == AP_STEP_FLYING)
        .expect("FLYING");
    // WHEN the bridge is killed with SIGKILL mid-flight
    rig.bridge.kill().unwrap();
    rig.bridge.wait().unwrap();
    // THEN PX4's own offboard-loss failsafe lands it after about COM_OF_LOSS_T
    let fs = d.wait("failsafe", 10.0, |_| true).expect("PX4 failsafe");
    let after = fs["after_s"].as_f64().unwrap();
    assert!(after >= 0.3, "failsafe after {after} s");
    d.wait("mode", 5.0, |e| e["main"] == 4 && e["sub"] == 6)
        .expect("AUTO.LAND");
    // WHEN the bridge restarts while the controller still commands flight
    let requests = d.all("mode_request").len();
    rig.bridge = start_bridge(&rig.config, &rig.prefix);
    // THEN it streams but never asks for OFFBOARD again by itself
    let s = rig
        .status_where(20.0, |s| s.step == AP_STEP_STREAMING)
        .expect("streaming after restart");
    assert_eq!(s.armed, 1);
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(
        d.all("mode_request").len(),
        requests,
        "no re-entry into OFFBOARD unasked"
    );
    let _ = &rig.bus;
    no_violations(&d);
}

#[test]
fn half_a_second_of_lost_packets_raises_the_link_alarm_and_recovers_without_restart() {
    if !have_pymavlink() {
        return;
    }
    // GIVEN a PX4 double with the default COM_OF_LOSS_T 1.0 s that drops every packet
    // both ways for 0.5 s, 6 s after start (the bridge flies by then)
    let d = Double::start(&[
        "--autopilot",
        "px4",
        "--loss-timeout",
        "1.0",
        "--blackout-at",
        "6",
        "--blackout-s",
        "0.5",
        "--duration",
        "60",
    ]);
    let rig = Rig::new("px4", d.port, "max_offboard_loss_s = 1.0\n");
    rig.status_where(20.0, |s| s.step == AP_STEP_FLYING)
        .expect("FLYING");
    // WHEN the link goes quiet for 0.5 s
    // THEN the alarm fires, then clears, and the bridge still flies (no restart)
    let alarm = rig.status_where(20.0, |s| s.link_alarm == 1).expect("link alarm");
    // (the rig keeps the default `bridge.mavlink.link_timeout_s`)
    let timeout = aerobat_nodes::mavlink::MavlinkConfig::default().link_timeout_s;
    assert!(alarm.link_age_s > timeout, "alarm at {} s", alarm.link_age_s);
    let back = rig.status_where(5.0, |s| s.link_alarm == 0).expect("link back");
    assert_eq!(back.step, AP_STEP_FLYING);
    assert!(d.all("failsafe").is_empty(), "PX4's 1 s timeout did not trip");
    no_violations(&d);
}

#[test]
fn the_double_rejects_an_early_offboard_request_while_armed_as_px4_does() {
    if !have_pymavlink() {
        return;
    }
    // GIVEN a PX4 double that is armed (POSCTL) and has had no setpoint stream
    let d = Double::start(&["--autopilot", "px4", "--armed", "--duration", "10"]);
    // WHEN a client asks for OFFBOARD at once (pymavlink client: the double's own rule)
    let script = format!(
        "import os,socket,time\nos.environ['MAVLINK20']='1'\n\
         from pymavlink.dialects.v20 import ardupilotmega as mav\n\
         s=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\nm=mav.MAVLink(None,1,191)\n\
         s.sendto(m.command_long_encode(1,1,176,0,1,6,0,0,0,0,0).pack(m),('127.0.0.1',{}))\n\
         s.settimeout(5)\nwhile True:\n  for x in m.parse_buffer(s.recv(2048)) or []:\n\
         \x20   if x.get_type()=='COMMAND_ACK': print(x.result); raise SystemExit\n",
        d.port
    );
    let out = Command::new("python3").args(["-c", &script]).output().unwrap();
    // THEN it is TEMPORARILY_REJECTED (MAV_RESULT 1), PX4#20371
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "1");
    assert_eq!(
        d.wait("mode_rejected", 2.0, |_| true).map(|e| e["event"].clone()),
        Some("mode_rejected".into())
    );
}

#[test]
fn the_autopilots_imu_goes_out_once_per_sample_in_aerobats_axes_on_the_stack_clock() {
    if !have_pymavlink() {
        return;
    }
    use aerobat_math::{Quat, Vec3};
    // GIVEN a PX4 double streaming HIGHRES_IMU (gyro (0.01, -0.02, 0.03) rad/s, specific
    // force (0.1, -0.2, -9.81) m/s^2, body FRD) beside its attitude and position, and
    // motion capture on a stack clock 5 s ahead of this host's monotonic clock
    let d = Double::start(&["--autopilot", "px4", "--duration", "60"]);
    let rig = Rig::new("px4", d.port, "");
    let states = rig.bus.subscriber::<AutopilotState>().unwrap();
    let mocap = rig.bus.publisher::<MocapPose>().unwrap();
    const AHEAD_NS: u64 = 5_000_000_000;
    let stack_now = || aerobat_runtime::monotonic_ns() + AHEAD_NS;
    // WHEN frames go every 10 ms for 3 s, the states read as they come
    let mut got = Vec::new();
    let t0 = Instant::now();
    let mut seq = 0;
    while t0.elapsed() < Duration::from_secs(3) {
        let now = stack_now();
        let pose = MocapPose::new(Header::new(now, seq), now, &Vec3::zeros(), &Quat::IDENTITY);
        mocap.publish(&pose).unwrap();
        seq += 1;
        states.drain(|s| got.push((*s, stack_now()))).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let fresh: Vec<_> = got
        .iter()
        .filter(|(s, _)| s.valid & AP_VALID_IMU_NEW != 0)
        .collect();
    // THEN samples arrive in Aerobat's body axes (forward, left, up: y and z negated),
    // the specific force reading +g up
    assert!(
        fresh.len() > 20,
        "{} new IMU samples of {} states",
        fresh.len(),
        got.len()
    );
    for (s, _) in &fresh {
        let near = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        assert!(near(s.gyro, [0.01, 0.02, -0.03]), "gyro {:?}", s.gyro);
        assert!(near(s.accel, [0.1, 0.2, 9.81]), "accel {:?}", s.accel);
    }
    // AND each sample is new on one state only: the states that follow it (attitude,
    // position) keep it as valid but not as new
    assert!(
        got.iter()
            .any(|(s, _)| s.valid & AP_VALID_IMU != 0 && s.valid & AP_VALID_IMU_NEW == 0),
        "every state says its IMU sample is new"
    );
    // AND the stamps are strictly increasing and on the stack's clock: never ahead of
    // it, and not the host's clock 5 s behind it
    for w in got.windows(2) {
        assert!(
            w[1].0.header.stamp_ns > w[0].0.header.stamp_ns,
            "stamps went back"
        );
    }
    for (s, read_at) in &fresh {
        let stamp = s.header.stamp_ns;
        assert!(
            stamp <= *read_at,
            "stamped {} ns ahead of the stack clock",
            stamp - read_at
        );
        assert!(
            read_at - stamp < 1_000_000_000,
            "stamped {} ns behind",
            read_at - stamp
        );
    }
    no_violations(&d);
}
