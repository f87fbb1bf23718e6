//! End-to-end tests of the flight stack: every service as its own process over iceoryx2,
//! started by `aerobat fly` (the supervisor), recorded to MCAP.
//!
//! Oracles: the planned reference (tracking bounds), the in-process lock-step runner of
//! `aerobat-nodes` (a second implementation of the step protocol: the processes must
//! publish exactly its messages), a second run (determinism), and the files and fields the
//! errors must name.

mod common;

use aerobat_nodes::lockstep::Lockstep;
use aerobat_nodes::StackConfig;
use common::hot_path_report;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Warnings, and the services' heap-allocation reports of their 1 kHz paths.
const RUST_LOG: &str = "warn,aerobat_runtime::hot=info";

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(root()).env("RUST_LOG", RUST_LOG);
    c
}

struct Flight {
    summary: serde_json::Value,
    recording: PathBuf,
    stdout: String,
    stderr: String,
    ok: bool,
}

fn fly(dir: &Path, tag: &str, extra: &[&str]) -> Flight {
    let recording = dir.join(format!("{tag}.mcap"));
    let summary = dir.join(format!("{tag}.json"));
    let out = aerobat()
        .arg("fly")
        .arg("--out")
        .arg(&recording)
        .arg("--summary")
        .arg(&summary)
        .args(extra)
        .output()
        .expect("aerobat runs");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let summary = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    Flight {
        summary,
        recording,
        stdout,
        stderr,
        ok: out.status.success(),
    }
}

fn num(v: &serde_json::Value, k: &str) -> f64 {
    v.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN)
}

/// Per topic, the payloads in recorded order (health is about processes and wall time,
/// not the flight: left out).
fn topics(path: &Path) -> BTreeMap<String, Vec<Vec<u8>>> {
    let rec = aerobat_recording::open(path).expect("recording opens");
    let mut m: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for msg in rec.messages() {
        // the bus topics only: health is on the wall clock, and the Foxglove view
        // (`foxglove/*`) pairs the newest messages of several topics as the recorder's
        // wall-clock drains deliver them (a display, not a protocol output)
        if &*msg.topic != "aerobat/health" && !msg.topic.starts_with("foxglove/") {
            m.entry(msg.topic.to_string())
                .or_default()
                .push(msg.payload.clone());
        }
    }
    m
}

#[test]
fn lockstep_flights_of_the_reference_missions_stay_on_track() {
    // GIVEN the reference missions, WHEN each is flown through all processes in lock-step
    // (take-off, mission, landing), THEN each tracks its reference within its bound, lands,
    // needs no failsafe, and is recorded without a gap
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str], f64); 6] = [
        ("config/missions/hover.toml", &[], 0.05),
        ("config/missions/climb-1m.toml", &[], 0.10),
        (
            "config/missions/climb-1m.toml",
            &["--vehicle", "config/vehicles/acl-fixed-pitch.toml"],
            0.20,
        ),
        ("config/missions/fig2-free-fall-inversion.toml", &[], 0.25),
        ("config/missions/flip-180.toml", &[], 0.30),
        // the motors saturate around the apex of the full turn (its fixed times pass the
        // motor bounds: the planner says so), so its bound is the loosest
        ("config/missions/backflip-360.toml", &[], 0.80),
    ];
    for (i, (mission, extra, bound)) in cases.iter().enumerate() {
        let mut args = vec!["--mission", mission];
        args.extend_from_slice(extra);
        let f = fly(dir.path(), &format!("m{i}"), &args);
        assert!(f.ok, "{mission}: fly failed\n{}\n{}", f.stdout, f.stderr);
        let s = &f.summary;
        let max = num(s, "tracking_max_m");
        assert!(
            max <= *bound,
            "{mission}: tracking max {max} m > {bound} m\n{}",
            f.stdout
        );
        assert!(num(s, "tracking_rms_m") <= bound / 3.0, "{mission}: {}", f.stdout);
        assert_eq!(s["landed"], true, "{mission}: {}", f.stdout);
        assert_eq!(s["failsafe_episodes"], 0, "{mission}: {}", f.stdout);
        assert_eq!(s["gaps"], 0, "{mission}: {}", f.stdout);
        assert!(num(s, "messages_recorded") > 1000.0, "{mission}: {}", f.stdout);
        assert!(f.recording.exists());
        // AND the 1 kHz paths of the sim, the estimator and the bridge made no heap
        // allocation once warmed up (each counts with its process's counting allocator
        // and reports at stop)
        let log = std::fs::read_to_string(format!("{}.log", f.recording.display())).unwrap_or_default();
        for service in ["sim", "estimator", "bridge"] {
            let report = hot_path_report(&log, service);
            let Some((steps, allocs)) = report else {
                panic!("{mission}: no 1 kHz path report from the {service}:\n{log}");
            };
            assert!(steps > 1000, "{mission}: {service} counted {steps} steps");
            assert_eq!(
                allocs, 0,
                "{mission}: {service}: {allocs} heap allocations in {steps} steps"
            );
        }
    }
}

/// config/stack.toml with absolute paths and a 10 s lock-step timeout.
fn patient_config(dir: &Path) -> String {
    common::config_with(
        &root(),
        dir,
        "patient.toml",
        &[("step_timeout_ms = 250", "step_timeout_ms = 10000")],
    )
}

#[test]
fn a_lockstep_flight_is_deterministic_and_equals_the_in_process_runner() {
    // GIVEN one mission and seed flown twice through the processes (with a long step
    // timeout: on a machine loaded by the parallel tests a 250 ms stall must not let
    // simulated time go on without a motor command, which is the one thing lock-step
    // does not make deterministic)
    let dir = tempfile::tempdir().unwrap();
    let cfg = patient_config(dir.path());
    let args = [
        "--mission",
        "config/missions/climb-1m.toml",
        "--seed",
        "7",
        "--config",
        &cfg,
    ];
    let a = fly(dir.path(), "a", &args);
    let b = fly(dir.path(), "b", &args);
    assert!(a.ok && b.ok, "{}\n{}\n{}", a.stdout, a.stderr, b.stderr);
    let ta = topics(&a.recording);
    let tb = topics(&b.recording);
    // THEN every topic holds the same messages, bit for bit (the runs stop at slightly
    // different steps: compare the common length, which covers the whole flight)
    let imu_a = ta["aerobat/imu"].len();
    assert!(imu_a > 4000, "only {imu_a} IMU samples");
    for (topic, ma) in &ta {
        let mb = &tb[topic];
        let n = ma.len().min(mb.len());
        assert!(n * 10 >= ma.len() * 9, "{topic}: {} vs {}", ma.len(), mb.len());
        for k in 0..n {
            assert!(ma[k] == mb[k], "{topic}: message {k} differs between two runs");
        }
    }
    // AND they are exactly the messages of the in-process runner (a second implementation
    // of the protocol) for the same resolved config
    let stack = StackConfig::load(a.recording.with_extension("mcap.stack.toml")).unwrap();
    let mut run = Lockstep::new(&stack).unwrap();
    let mut mine: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for _ in 0..imu_a {
        let errors = run.step(|p| {
            mine.entry(p.topic().service.to_string())
                .or_default()
                .push(p.bytes().to_vec())
        });
        assert!(errors.is_empty(), "{errors:?}");
    }
    for (topic, ma) in &ta {
        let mm = mine
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} not in the runner"));
        let n = ma.len().min(mm.len());
        assert!(n * 10 >= ma.len() * 9, "{topic}: {} vs {}", ma.len(), mm.len());
        for k in 0..n {
            assert!(
                ma[k] == mm[k],
                "{topic}: message {k} differs from the in-process runner"
            );
        }
    }
}

#[test]
fn a_malformed_stack_config_names_the_file_and_the_field() {
    // GIVEN a stack config with a negative timeout
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stack.toml");
    let text = std::fs::read_to_string(root().join("config/stack.toml"))
        .unwrap()
        .replace("command_timeout_s = 0.05", "command_timeout_s = -0.05")
        .replace("\"vehicles/", &format!("\"{}/config/vehicles/", root().display()))
        .replace("\"missions/", &format!("\"{}/config/missions/", root().display()));
    std::fs::write(&p, text).unwrap();
    // WHEN the stack is flown or launched with it
    for cmd in ["fly", "launch"] {
        let out = aerobat().arg(cmd).arg("--config").arg(&p).output().unwrap();
        // THEN it refuses to start (exit 2) naming the file and the field
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {err}");
        assert!(
            err.contains("stack.toml") && err.contains("bridge.command_timeout_s"),
            "{cmd}: {err}"
        );
    }
}

#[test]
fn an_infeasible_start_mission_is_reported_with_the_planners_reason() {
    // GIVEN the free-fall inversion on the fixed-pitch vehicle (no zero thrust)
    let dir = tempfile::tempdir().unwrap();
    let f = fly(
        dir.path(),
        "infeasible",
        &[
            "--mission",
            "config/missions/fig2-free-fall-inversion.toml",
            "--vehicle",
            "config/vehicles/acl-fixed-pitch.toml",
        ],
    );
    // THEN fly fails with the planner's reason, before anything started: no recording,
    // no summary
    assert!(!f.ok);
    assert!(
        f.stderr.contains("the planner refused the mission") && f.stderr.contains("nothing was started"),
        "{}",
        f.stderr
    );
    assert!(f.summary.is_null() && !f.recording.exists());
}
