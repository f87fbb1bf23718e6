//! The bridge binary on an isolated bus: the lock-step wait for the outer-step command and
//! the real-time estimate deadline.

use aerobat_bus::{Bus, BusConfig, Publisher, Subscriber};
use aerobat_messages::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;

fn write_config(dir: &Path, prefix: &str, clock: &str, step_timeout_ms: u64) -> PathBuf {
    let vehicle = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/vehicles/acl-variable-pitch.toml")
        .canonicalize()
        .unwrap();
    let text = format!(
        "[stack]\nclock = {clock:?}\nvehicle = {:?}\nrecordings = {:?}\nprefix = {prefix:?}\n\n\
         [lockstep]\nstep_timeout_ms = {step_timeout_ms}\n\n[controller]\nperiod_ms = 10\n",
        vehicle.display().to_string(),
        dir.display().to_string(),
    );
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn start(config: &Path, prefix: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_aerobat-bridge"))
        .arg("--config")
        .arg(config)
        .arg("--prefix")
        .arg(prefix)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .stderr(Stdio::piped())
        .spawn()
        .expect("bridge starts")
}

/// Readiness (not an assertion on timing): up to 20 s for the bridge to subscribe.
fn wait_subscribed<T: BusMessage>(p: &Publisher<T>) {
    let t0 = Instant::now();
    while p.subscribers() == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the bridge never subscribed"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The next motor command matching `f` (up to 20 s).
fn next_motor(sub: &Subscriber<MotorCommand>, f: impl Fn(&MotorCommand) -> bool) -> MotorCommand {
    aerobat_runtime::wait_for(sub, Duration::from_secs(20), |m| f(m).then_some(*m))
        .unwrap()
        .expect("a motor command")
}

fn stop(mut child: Child) -> (std::process::ExitStatus, String) {
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            child.kill().unwrap();
            panic!("the bridge did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut err = String::new();
    use std::io::Read;
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status, err)
}

fn estimate(stamp: u64) -> StateEstimate {
    StateEstimate {
        header: Header::new(stamp, stamp / MS),
        pos: [0.0, 0.0, 1.0],
        q: [1.0, 0.0, 0.0, 0.0],
        status: ESTIMATE_OK,
        ..StateEstimate::default()
    }
}

fn command(stamp: u64, f_total: f64) -> AttitudeCommand {
    AttitudeCommand {
        header: Header::new(stamp, stamp / (10 * MS)),
        q_d: [1.0, 0.0, 0.0, 0.0],
        f_total,
        sigma: 1.0,
        mode: ATTITUDE_MODE_FLY,
        ..AttitudeCommand::default()
    }
}

struct Rig {
    _dir: tempfile::TempDir,
    est: Publisher<StateEstimate>,
    cmd: Publisher<AttitudeCommand>,
    motors: Subscriber<MotorCommand>,
    child: Child,
    m_g: f64,
    g: f64,
    _bus: Bus,
}

fn rig(clock: &str, step_timeout_ms: u64) -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::new(BusConfig::isolated("bridgetest")).unwrap();
    let prefix = bus.prefix().to_string();
    let config = write_config(dir.path(), &prefix, clock, step_timeout_ms);
    let v = aerobat_nodes::StackConfig::load(&config).unwrap().vehicle.vehicle;
    let est = bus.publisher::<StateEstimate>().unwrap();
    let cmd = bus.publisher::<AttitudeCommand>().unwrap();
    let motors = bus.subscriber::<MotorCommand>().unwrap();
    let child = start(&config, &prefix);
    wait_subscribed(&est);
    wait_subscribed(&cmd);
    Rig {
        _dir: dir,
        est,
        cmd,
        motors,
        child,
        m_g: v.mass * v.gravity,
        g: v.gravity,
        _bus: bus,
    }
}

#[test]
fn lockstep_waits_for_the_outer_step_command_then_flies_it() {
    // GIVEN a lock-step bridge (step timeout 1 s, controller period 10 ms)
    let r = rig("lockstep", 1000);
    // WHEN an estimate off the outer steps arrives without any command
    r.est.publish(&estimate(MS)).unwrap();
    // THEN idle (0 N for variable pitch), disarmed, stamped like the estimate
    let m = next_motor(&r.motors, |m| m.header.stamp_ns == MS);
    assert_eq!((m.armed, m.failsafe, m.thrust), (0, FAILSAFE_NONE, [0.0; 4]));

    // WHEN the hover command stamped 10 ms and the estimate 10 ms arrive
    r.cmd.publish(&command(10 * MS, r.m_g)).unwrap();
    r.est.publish(&estimate(10 * MS)).unwrap();
    // THEN m g / 4 per motor (Eq. 4 with zero moments), armed
    let m = next_motor(&r.motors, |m| m.header.stamp_ns == 10 * MS);
    assert_eq!(m.armed, 1);
    for f in m.thrust {
        assert!((f - r.m_g / 4.0).abs() < 1e-12);
    }

    // WHEN the estimate 20 ms (an outer step) comes before its command, which follows a
    // little later with 1.2 m g
    r.est.publish(&estimate(20 * MS)).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    r.cmd.publish(&command(20 * MS, 1.2 * r.m_g)).unwrap();
    // THEN the bridge waited for it: the motor command of 20 ms flies 1.2 m g
    let m = next_motor(&r.motors, |m| m.header.stamp_ns == 20 * MS);
    for f in m.thrust {
        assert!((f - 1.2 * r.m_g / 4.0).abs() < 1e-12, "{:?}", m.thrust);
    }

    // WHEN the command of 30 ms never comes THEN after the step timeout the bridge goes on
    // with the 20 ms command (10 ms old: still fresh)
    r.est.publish(&estimate(30 * MS)).unwrap();
    let m = next_motor(&r.motors, |m| m.header.stamp_ns == 30 * MS);
    assert_eq!((m.armed, m.failsafe), (1, FAILSAFE_NONE));
    for f in m.thrust {
        assert!((f - 1.2 * r.m_g / 4.0).abs() < 1e-12);
    }
    // and the sequence numbers are the bridge's own, from 0
    assert_eq!(m.header.seq, 3);
    let (status, stderr) = stop(r.child);
    assert!(status.success(), "exit {status}: {stderr}");
}

#[test]
fn realtime_estimate_deadline_gives_the_open_loop_failsafe() {
    // GIVEN a real-time bridge flying a hover command on a fresh estimate
    let r = rig("realtime", 250);
    let t = aerobat_runtime::monotonic_ns();
    r.cmd.publish(&command(t, r.m_g)).unwrap();
    r.est.publish(&estimate(t)).unwrap();
    let m = next_motor(&r.motors, |m| m.header.stamp_ns == t);
    assert_eq!((m.armed, m.failsafe), (1, FAILSAFE_NONE));
    // WHEN no estimate follows (deadline bridge.estimate_timeout_s)
    // THEN a bad-estimate failsafe with m (g - 0.5) / 4 on each motor, stamped later
    let m = next_motor(&r.motors, |m| m.failsafe == FAILSAFE_BAD_ESTIMATE);
    assert!(m.header.stamp_ns > t);
    assert_eq!(m.armed, 1);
    let mass = r.m_g / r.g;
    for f in m.thrust {
        assert!((f - mass * (r.g - 0.5) / 4.0).abs() < 1e-12, "{:?}", m.thrust);
    }
    let (status, stderr) = stop(r.child);
    assert!(status.success(), "exit {status}: {stderr}");
}
