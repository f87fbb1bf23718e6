//! Restart alone: in a real-time flight every service is killed with SIGKILL in turn; the
//! supervisor restarts it while the others fly on, each as a new process (the stack runs
//! without hot standbys here: `tests/warm.rs` flies with them). Oracle: the planned reference (the
//! vehicle stays within 0.3 m of it throughout), the supervisor's restart count, and the
//! recordings (readable after their recorder was killed).
//!
//! Its own test binary: it runs on the wall clock and must not share the CPUs with the
//! lock-step flights of `tests/stack.rs` (test binaries run one after the other).

use std::path::PathBuf;
mod common;
use common::{config_with, pid_of};
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn every_service_killed_in_turn_is_restarted_and_the_vehicle_stays_on_track() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("restart.mcap");
    let summary = dir.path().join("restart.json");
    let resolved = format!("{}.stack.toml", out.display());
    // GIVEN a real-time flight of a long hover, with no hot standby
    let config = config_with(
        &root,
        dir.path(),
        "stack.toml",
        &[(
            "standby = [\"planner\", \"estimator\", \"controller\", \"bridge\"]",
            "standby = []",
        )],
    );
    let mut fly = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(&root)
        .env("RUST_LOG", "warn")
        .args(["fly", "--realtime", "--config", &config])
        .args(["--mission", "tests/missions/hover-long.toml", "--out"])
        .arg(&out)
        .arg("--summary")
        .arg(&summary)
        .spawn()
        .unwrap();
    // WHEN, once it hovers, each service is killed with SIGKILL in turn
    std::thread::sleep(Duration::from_secs(5));
    let mut killed = Vec::new();
    for service in ["controller", "estimator", "bridge", "planner", "recorder", "sim"] {
        let t0 = Instant::now();
        let pid = loop {
            if let Some(p) = pid_of(service, &resolved) {
                break p;
            }
            assert!(t0.elapsed() < Duration::from_secs(5), "{service} is not running");
            std::thread::sleep(Duration::from_millis(50));
        };
        let ok = Command::new("kill")
            .args(["-9", &pid.to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
        killed.push((service, pid));
        std::thread::sleep(Duration::from_millis(1500));
        // THEN the supervisor has restarted it (a new process)
        let again = pid_of(service, &resolved);
        assert!(again.is_some_and(|p| p != pid), "{service} was not restarted");
    }
    let status = fly.wait().unwrap();
    let log = std::fs::read_to_string(format!("{}.log", out.display())).unwrap_or_default();
    // THEN fly exits 1: the killed recorder lost part of the flight (a lost recording is
    // a failed flight, whatever the vehicle did)
    assert_eq!(status.code(), Some(1), "service log:\n{log}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["recording_whole"], false, "{s}");
    // AND the vehicle stayed within 0.3 m of the reference, landed, and every restart is
    // counted
    let max = s["tracking_max_m"].as_f64().unwrap();
    assert!(max <= 0.3, "tracking max {max} m\n{s}\n{log}");
    assert_eq!(s["restarts"], 6, "{s}");
    assert_eq!(s["landed"], true, "{s}");
    // AND both recordings are readable: the killed recorder's file up to its last flush,
    // the restarted one's (`restart-1.mcap`) complete
    let first = aerobat_recording::open(&out).expect("the killed recorder's file opens");
    assert!(
        first.recovery().messages_recovered > 1000,
        "{:?}",
        first.recovery()
    );
    let second = aerobat_recording::open(dir.path().join("restart-1.mcap")).expect("second file opens");
    assert!(second.recovery().complete, "{:?}", second.recovery());
    assert!(second.messages().len() > 1000);
    // AND the summary's one lost span runs from the killed file's newest state estimate
    // to the restarted file's oldest, as read from the files themselves (the IMU does not
    // date it: a restarted recorder receives its newest 256 ms)
    let imu = |r: &aerobat_recording::Recording| {
        r.topic_messages("aerobat/estimate")
            .map(|m| aerobat_messages::ns_to_s(m.log_time_ns))
            .collect::<Vec<_>>()
    };
    let (a, b) = (imu(&first), imu(&second));
    let lost = s["recording_kept"]["lost"].as_array().unwrap();
    assert_eq!(lost.len(), 1, "{s}");
    let (from, to) = (
        lost[0]["from_s"].as_f64().unwrap(),
        lost[0]["to_s"].as_f64().unwrap(),
    );
    assert_eq!(from, *a.last().unwrap(), "{s}");
    assert_eq!(to, b[0], "{s}");
    // (something was lost; the kill came after a flush at most 1 s old and the restart
    // within the backoff. No lower bound beyond that: a kill just after a flush, with a
    // warm restart of ~30 ms and the history a new subscriber receives, loses ~40 ms)
    assert!(to > from && to - from < 2.0, "lost {from} .. {to}");
    let files = s["recording_kept"]["files"].as_array().unwrap();
    assert_eq!(files.len(), 2, "{s}");
}
