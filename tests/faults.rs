//! Stopped services in a real-time flight: SIGSTOP/SIGCONT that every service survives,
//! and stops long enough for the supervisor's watchdog (no heartbeat for
//! `supervisor.heartbeat_deadline_ms`) to kill and restart the service while the
//! failsafes fly the vehicle. Oracles: process ids (same process, or a new one), the
//! supervisor's log, the flight summary (sim truth: no crash, landed) and the recorded
//! motor commands (the failsafes reached the motors: stamped on the sim's step grid,
//! none refused by the sim as stamped after its step).
//!
//! Its own test binary: it runs on the wall clock (test binaries run one after the other).

use aerobat_messages::{MotorCommand, FAILSAFE_BAD_ESTIMATE, FAILSAFE_STALE_COMMAND};
use std::path::PathBuf;
mod common;
use common::{pid_of, recorded};
use std::process::Command;
use std::time::{Duration, Instant};

fn running(service: &str, config: &str) -> u32 {
    let t0 = Instant::now();
    loop {
        if let Some(p) = pid_of(service, config) {
            return p;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "{service} is not running");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) on a pid the test found for its own flight's service.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

#[test]
fn stopped_services_survive_sigcont_or_are_restarted_by_the_watchdog_and_the_vehicle_lands() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("faults.mcap");
    let summary = dir.path().join("faults.json");
    let resolved = format!("{}.stack.toml", out.display());
    let fly_err = dir.path().join("fly.stderr");
    // the bridge's ride-through off, so that the failsafes (not the ride-through on the
    // newest command) carry the vehicle while the watchdog restarts a service
    let config = common::config_with(
        &root,
        dir.path(),
        "no-ride-through.toml",
        // and a 20 ms command timeout: a hot standby replaces a stopped controller within
        // about 10-25 ms of the watchdog's kill, which at 50 ms left a stale-command
        // failsafe of only a few milliseconds, or none
        &[
            ("ride_through_s = 0.15", "ride_through_s = 0.0"),
            ("command_timeout_s = 0.05", "command_timeout_s = 0.02"),
        ],
    );
    // GIVEN a real-time flight of a long hover (1 m, 14 s)
    let mut fly = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(&root)
        .env("RUST_LOG", "info")
        .args([
            "fly",
            "--realtime",
            "--mission",
            "tests/missions/hover-long.toml",
            "--config",
            &config,
            "--out",
        ])
        .arg(&out)
        .arg("--summary")
        .arg(&summary)
        .stderr(std::fs::File::create(&fly_err).unwrap())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    // WHEN each service is stopped briefly (well within its heartbeat deadline) and
    // continued: 10 ms for the 1 kHz services and the controller, 0.5 s for the planner
    // and the recorder
    for (service, stop_ms) in [
        ("sim", 10),
        ("estimator", 10),
        ("controller", 10),
        ("bridge", 10),
        ("planner", 500),
        ("recorder", 500),
    ] {
        let pid = running(service, &resolved);
        signal(pid, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(stop_ms));
        signal(pid, libc::SIGCONT);
        std::thread::sleep(Duration::from_millis(300));
        // THEN it runs on in the same process (the planner used to exit on SIGCONT)
        assert_eq!(
            pid_of(service, &resolved),
            Some(pid),
            "{service} did not survive SIGSTOP/SIGCONT"
        );
    }
    // WHEN the estimator, the controller and the bridge are each stopped for 2 s
    for service in ["estimator", "controller", "bridge"] {
        let pid = running(service, &resolved);
        signal(pid, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(2000));
        signal(pid, libc::SIGCONT);
        // THEN the watchdog has killed it and the supervisor restarted it
        let again = pid_of(service, &resolved);
        assert!(again.is_some_and(|p| p != pid), "{service} was not restarted");
        std::thread::sleep(Duration::from_millis(500));
    }
    let status = fly.wait().unwrap();
    let log = std::fs::read_to_string(format!("{}.log", out.display())).unwrap_or_default();
    let sup = std::fs::read_to_string(&fly_err).unwrap_or_default();
    // AND the flight ends well: fly exits 0 (it exits 1 on a crash), landed, no crash,
    // three watchdog kills and restarts
    assert!(status.success(), "fly failed: {sup}\nservice log:\n{log}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["crashes"], 0, "{s}");
    assert_eq!(s["landed"], true, "{s}");
    assert_eq!(s["watchdog_kills"], 3, "{s}\n{log}");
    assert_eq!(s["restarts"], 3, "{s}");
    for service in ["estimator", "controller", "bridge"] {
        assert!(
            sup.lines()
                .any(|l| l.contains("watchdog") && l.contains(&format!("service={service}"))),
            "no watchdog line for {service}:\n{sup}"
        );
    }
    // AND the failsafes reached the motors: the recording holds bad-estimate commands
    // (estimator stopped) and stale-command ones (controller stopped), every one stamped
    // on the 1 ms step grid, and the sim refused no motor command
    let rec = aerobat_recording::open(&out).expect("recording opens");
    let cmds: Vec<MotorCommand> = recorded(&rec);
    let bad = cmds
        .iter()
        .filter(|m| m.failsafe == FAILSAFE_BAD_ESTIMATE)
        .count();
    let stale = cmds
        .iter()
        .filter(|m| m.failsafe == FAILSAFE_STALE_COMMAND)
        .count();
    assert!(
        bad >= 20 && stale >= 20,
        "bad-estimate {bad}, stale-command {stale}"
    );
    assert!(cmds.iter().all(|m| m.header.stamp_ns % 1_000_000 == 0));
    // (a restarted estimator catches up through the IMU samples queued for it: the
    // bridge's commands for those estimates are older than the failsafe's newest one, and
    // the sim refuses them as out of order; never one stamped after its step)
    let refused: Vec<&str> = log.lines().filter(|l| l.contains("refused at step")).collect();
    assert!(
        refused.iter().all(|l| l.contains("out of order")),
        "the sim refused motor commands:\n{refused:#?}"
    );
    eprintln!(
        "faults: {bad} bad-estimate and {stale} stale-command motor commands; tracking max {} m; touchdowns {}",
        s["tracking_max_m"], s["touchdowns"]
    );
}
