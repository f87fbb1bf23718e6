//! Restart latency: in a real-time hover flown by `aerobat fly`, each service is killed
//! with SIGKILL several times, and the time from the kill to its replacement's first
//! output is split into its parts (issue 15's target: first output within 20 ms):
//!
//! * reap + backoff: kill to the supervisor's `restarted` log line (the supervisor polls
//!   every 10 ms, cleans the dead node's iceoryx2 resources (timed on its own), waits
//!   `supervisor.restart_backoff_s[0]` and spawns);
//! * start: `restarted` to the new process's first health message (the `pid` field):
//!   exec, config load, bus open, every port, `ready()`;
//! * first output: ready to the first message on the service's output topic (the sim's
//!   IMU, the estimate, the attitude command, the motor command; the planner and the
//!   recorder publish nothing unasked, so their first output is their health).
//!
//! The service's own `ready` log line splits its start into config load, bus open and
//! ports (`aerobat_runtime::Service::ready`); exec is the rest of "start to ready".
//!
//! Every instant is this process's wall clock: the kill, each message received, and the
//! supervisor's `restarted` line as it arrives on `fly`'s stderr (a pipe: well under a
//! millisecond late). The shipped config, with
//! every restart waiting the first backoff (a restart within 10 s of the last one waits
//! longer, by design), and a 40 s hover.
//!
//! `cargo bench --bench restart`

mod common;
#[path = "../tests/common/mod.rs"]
mod test_common;
use aerobat_bus::{Bus, BusConfig, Subscriber};
use aerobat_messages::{AttitudeCommand, BusMessage, Imu, MotorCommand, ServiceHealth, StateEstimate};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Kills per service.
const KILLS: usize = 5;

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The pid of the flight's running `service` (not its standby), by its command line.
fn pid_of(service: &str, prefix: &str) -> Option<u32> {
    test_common::running(&format!("service {service} --config .* --prefix {prefix}"))
}

/// Whether a message came on `sub` (drains it).
fn came<T: BusMessage>(sub: &Subscriber<T>) -> bool {
    sub.drain(|_| {}).unwrap_or(0) > 0
}

thread_local! {
    /// The supervisor's dead-node clean-up times, ms (part of reap + backoff).
    static CLEANUP_MS: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// One kill's parts, s: (reap + backoff, start, first output).
type Parts = (f64, f64, f64);

/// Kills `service` once and times its replacement.
fn kill_once(
    service: &str,
    prefix: &str,
    bus: &Bus,
    output: &dyn Fn() -> bool,
    lines: &mpsc::Receiver<(f64, String)>,
) -> Option<Parts> {
    let health = bus.subscriber::<ServiceHealth>().ok()?;
    let Some(old) = pid_of(service, prefix) else {
        eprintln!("{service}: not running");
        return None;
    };
    while output() {}
    while lines.try_recv().is_ok() {}
    let killed = now_s();
    // SAFETY: kill(2) on a pid this bench found; a stale pid is at worst an ESRCH.
    if unsafe { libc::kill(old as libc::pid_t, libc::SIGKILL) } != 0 {
        return None;
    }
    let t0 = Instant::now();
    let (mut ready, mut first) = (None, None);
    while t0.elapsed() < Duration::from_secs(5) && (ready.is_none() || first.is_none()) {
        let _ = health.drain(|h| {
            if ready.is_none() && h.pid != old && h.status == aerobat_messages::HEALTH_OK {
                let name = aerobat_messages::SERVICE_NAMES
                    .get(h.service_id as usize)
                    .copied();
                if name == Some(service) {
                    ready = Some(now_s());
                }
            }
        });
        if ready.is_some() && first.is_none() && output() {
            first = Some(now_s());
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let seen: Vec<(f64, String)> = lines.try_iter().collect();
    let restarted = seen
        .iter()
        .find(|(_, l)| l.contains("restarted") && l.contains(&format!("service={service}")))
        .map(|(t, _)| *t);
    let cleaned = seen.iter().find_map(|(_, l)| {
        l.split("dead node(s) in ")
            .nth(1)?
            .split(' ')
            .next()?
            .parse::<f64>()
            .ok()
    });
    CLEANUP_MS.with(|c| c.borrow_mut().extend(cleaned));
    let (Some(restarted), Some(ready), Some(first)) = (restarted, ready, first) else {
        eprintln!(
            "{service}: restarted {restarted:?}, ready {ready:?}, first output {first:?}; supervisor said: {:?}",
            seen.iter().rev().take(3).collect::<Vec<_>>()
        );
        return None;
    };
    Some((restarted - killed, ready - restarted, first - ready))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = common::shipped_config_with(dir.path(), "restart", |c| {
        c.supervisor.restart_backoff_s.truncate(1);
    });
    let mission = dir.path().join("hover-40s.toml");
    std::fs::write(
        &mission,
        format!(
            "name = \"hover-40s\"\nvehicle = {:?}\n[timing]\nmode = \"fixed\"\nsegment_times = [40.0]\n\
             [[waypoint]]\nposition = [0.0, 0.0, 1.0]\nyaw_deg = 0.0\n\
             [[waypoint]]\nposition = [0.0, 0.0, 1.0]\nyaw_deg = 30.0\n",
            root.join("config/vehicles/acl-variable-pitch.toml")
        ),
    )
    .unwrap();
    let prefix = aerobat_bus::unique_prefix("restartbench");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let mut fly = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "info")
        .args(["fly", "--realtime", "--config", &config, "--mission"])
        .arg(&mission)
        .arg("--prefix")
        .arg(&prefix)
        .arg("--out")
        .arg(dir.path().join("restart.mcap"))
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("aerobat fly runs");
    let (tx, lines) = mpsc::channel();
    let stderr = fly.stderr.take().unwrap();
    std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send((now_s(), l));
        }
    });
    std::thread::sleep(Duration::from_secs(4));
    if let Ok(Some(status)) = fly.try_wait() {
        let said: Vec<String> = lines.try_iter().map(|(_, l)| l).collect();
        panic!("aerobat fly exited ({status}): {}", said.join("\n"));
    }
    let bus = Bus::new(BusConfig::new("restartbench").with_prefix(prefix.clone())).unwrap();
    let imu = bus.polled_subscriber::<Imu>().unwrap();
    let est = bus.polled_subscriber::<StateEstimate>().unwrap();
    let att = bus.polled_subscriber::<AttitudeCommand>().unwrap();
    let mot = bus.polled_subscriber::<MotorCommand>().unwrap();
    let health = bus.polled_subscriber::<ServiceHealth>().unwrap();
    println!("restart latency, {KILLS} SIGKILLs per service in a real-time hover (median / max, ms):");
    println!(
        "{:<11} {:>17} {:>17} {:>17} {:>17}",
        "service", "reap+backoff", "start to ready", "ready to output", "kill to output"
    );
    for service in ["sim", "estimator", "controller", "bridge", "planner", "recorder"] {
        let output: Box<dyn Fn() -> bool> = match service {
            "sim" => Box::new(|| came(&imu)),
            "estimator" => Box::new(|| came(&est)),
            "controller" => Box::new(|| came(&att)),
            "bridge" => Box::new(|| came(&mot)),
            // health is their only unasked output: the first one is `ready`
            _ => Box::new(|| came(&health)),
        };
        let mut parts = Vec::new();
        for _ in 0..KILLS {
            if let Some(p) = kill_once(service, &prefix, &bus, &*output, &lines) {
                parts.push(p);
            }
            // past the supervisor's 10 s "stable" window is too long for a bench: its
            // backoff then grows, which is itself part of what is measured
            std::thread::sleep(Duration::from_millis(700));
        }
        if parts.is_empty() {
            println!("{service:<11} no restart measured");
            continue;
        }
        let col = |f: &dyn Fn(&Parts) -> f64| {
            let mut v: Vec<f64> = parts.iter().map(f).map(|x| x * 1e3).collect();
            let max = v.iter().copied().fold(f64::MIN, f64::max);
            format!("{:>8.1} / {:>6.1}", median(&mut v), max)
        };
        println!(
            "{service:<11} {} {} {} {}   ({} of {KILLS})",
            col(&|p| p.0),
            col(&|p| p.1),
            col(&|p| p.2),
            col(&|p| p.0 + p.1 + p.2),
            parts.len()
        );
    }
    let _ = Command::new("kill")
        .args(["-INT", &fly.id().to_string()])
        .status();
    let _ = fly.wait();
    let mut cleanup = CLEANUP_MS.with(|c| c.take());
    if !cleanup.is_empty() {
        let max = cleanup.iter().copied().fold(f64::MIN, f64::max);
        println!(
            "of reap + backoff, the supervisor's dead-node clean-up: median {:.1} ms, max {max:.1} ms",
            median(&mut cleanup)
        );
    }
    let log = std::fs::read_to_string(dir.path().join("restart.mcap.log")).unwrap_or_default();
    ready_parts(&log);
}

/// Prints the median parts of the services' `ready` log lines: first starts (config,
/// bus open, ports) and standby take-overs (ports and restore only: the rest was done
/// before the go), with the checkpoint restore on its own.
fn ready_parts(log: &str) {
    let field = |line: &str, k: &str| -> Option<f64> {
        let v = line.split(&format!("{k}=")).nth(1)?;
        v.split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .next()?
            .parse()
            .ok()
    };
    let med = |lines: &[&str], k: &str| {
        let mut v: Vec<f64> = lines.iter().filter_map(|l| field(l, k)).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            median(&mut v)
        }
    };
    println!("in the service, start() (a standby: the go) to ready() (median ms): config, bus open, ports and restore, total");
    for service in aerobat_nodes::SERVICES {
        let ready: Vec<&str> = log
            .lines()
            .filter(|l| l.contains(" ready ") && l.contains(&format!("service=\"{service}\"")))
            .collect();
        // a standby's ready line has no config or bus part (both before the go)
        let (taken, first): (Vec<&str>, Vec<&str>) =
            ready.iter().partition(|l| field(l, "config_ms") == Some(0.0));
        for (kind, lines) in [("first start", &first), ("standby", &taken)] {
            if lines.is_empty() {
                continue;
            }
            println!(
                "{service:<11} {kind:<12} {:>6.1} {:>6.1} {:>6.1} {:>6.1}   ({} starts)",
                med(lines, "config_ms"),
                med(lines, "bus_ms"),
                med(lines, "ports_ms"),
                med(lines, "total_ms"),
                lines.len()
            );
        }
    }
    println!("of which the checkpoint restore (median / max ms):");
    for service in aerobat_nodes::SERVICES {
        let mut v: Vec<f64> = log
            .lines()
            .filter(|l| l.contains("warm restart: resumed from the checkpoint"))
            .filter(|l| l.contains(&format!("service=\"{service}\"")))
            .filter_map(|l| field(l, "restore_ms"))
            .collect();
        if v.is_empty() {
            continue;
        }
        let max = v.iter().copied().fold(f64::MIN, f64::max);
        println!(
            "{service:<11} {:>6.2} / {max:.2}   ({} restores)",
            median(&mut v),
            v.len()
        );
    }
}
