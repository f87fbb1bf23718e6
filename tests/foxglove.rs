//! The Foxglove view with real clients: a recording's Foxglove topics decoded by the
//! Python `mcap` reader with the foxglove-sdk package's own schemas, and a live
//! `fly --realtime --viewer` flight watched by an independent Foxglove WebSocket client
//! (Python `websockets`), whose messages must be the recording's, byte for byte, and
//! whose body transforms must be the simulator's truth. Oracles: the foxglove-sdk
//! schemas, the raw truth topic, the recording written by the same flight.

use std::path::{Path, PathBuf};
mod common;
use common::ok;
use std::process::{Command, Stdio};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(root()).env("RUST_LOG", "warn");
    c
}

fn python(args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let out = Command::new("python3")
        .args(args)
        .output()
        .expect("python3 (with mcap, mcap-ros2-support, foxglove-sdk, websockets: .ci/run installs them)");
    serde_json::from_str(&ok(out)).unwrap()
}

const FOXGLOVE_TOPICS: [&str; 6] = [
    "foxglove/tf",
    "foxglove/vehicle",
    "foxglove/paths",
    "foxglove/attitude_command",
    "foxglove/estimate_error",
    "foxglove/attitude",
];

#[test]
fn every_foxglove_message_of_a_recording_decodes_with_the_sdk_schemas() {
    // GIVEN a lock-step hover recorded by the stack
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("hover.mcap");
    ok(aerobat()
        .args(["fly", "--mission", "config/missions/hover.toml", "--out"])
        .arg(&rec)
        .output()
        .unwrap());
    // WHEN the Python mcap reader decodes it with foxglove-sdk's schemas
    let script = root().join("tests/python/check_recording.py");
    let vehicle = root().join("config/vehicles/acl-variable-pitch.toml");
    let doc = python(&[script.as_os_str(), rec.as_os_str(), vehicle.as_os_str()]);
    // THEN every Foxglove topic is there, each message re-encodes to its own bytes, the
    // body transforms are the truth, and the pose topics run at 50 Hz of stack time
    let imu = doc["counts"]["aerobat/imu"].as_u64().unwrap() as f64;
    for t in FOXGLOVE_TOPICS {
        let n = doc["foxglove"][t].as_u64().unwrap_or(0);
        assert!(n > 0, "{t} missing: {doc}");
    }
    for t in ["foxglove/tf", "foxglove/vehicle", "foxglove/attitude"] {
        let n = doc["foxglove"][t].as_u64().unwrap() as f64;
        // 1 kHz IMU over the flight: 50 Hz is one in 20 (+- the first and last frame)
        assert!((n - imu / 20.0).abs() <= 2.0, "{t}: {n} for {imu} IMU samples");
    }
    assert!(doc["body_transforms_matched"].as_u64().unwrap() > 100, "{doc}");
    let paths = doc["foxglove"]["foxglove/paths"].as_u64().unwrap() as f64;
    assert!(
        paths >= imu / 1000.0 * 2.0 - 1.0,
        "paths at 2 Hz: {paths} for {imu}"
    );
}

#[test]
fn a_live_client_sees_pose_and_path_equal_to_the_recording() {
    // GIVEN a real-time hover serving the live view on a loopback port
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("live.mcap");
    let addr = format!("127.0.0.1:{}", common::free_port());
    let fly = aerobat()
        .args(["fly", "--realtime", "--mission", "config/missions/hover.toml"])
        .args(["--viewer", &addr, "--out"])
        .arg(&rec)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // WHEN a Foxglove WebSocket client subscribes to the pose and the path for the flight
    let script = root().join("tests/python/live_view.py");
    let live = dir.path().join("live.json");
    let client = Command::new("python3")
        .arg(&script)
        .arg("collect")
        .arg(format!("ws://{addr}"))
        .arg(&live)
        .output()
        .expect("python3 with websockets");
    let flown = fly.wait_with_output().unwrap();
    ok(flown);
    ok(client);
    // THEN every message it got is the recording's, byte for byte; the body transforms
    // are the simulator's truth; the paths carry the plan, the flown path, the waypoints
    let doc = python(&[
        script.as_os_str(),
        "compare".as_ref(),
        live.as_os_str(),
        rec.as_os_str(),
    ]);
    let tf = doc["counts"]["foxglove/tf"].as_u64().unwrap_or(0);
    assert!(tf > 100, "{doc}");
    assert!(doc["counts"]["foxglove/paths"].as_u64().unwrap_or(0) > 2, "{doc}");
    assert!(doc["matched_truth"].as_u64().unwrap() > 100, "{doc}");
    // (the frame rate it saw is printed for the README's numbers, not asserted)
    eprintln!("live view: {doc}");
}

#[test]
fn a_stuck_viewer_does_not_hold_up_the_flight() {
    // GIVEN a real-time hover serving the live view, and a client that subscribes to
    // every topic through a 4 KiB receive window and then reads nothing
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("stuck.mcap");
    let addr = format!("127.0.0.1:{}", common::free_port());
    let script = root().join("tests/python/live_view.py");
    let client = Command::new("python3")
        .arg(&script)
        .args(["stall", &format!("ws://{addr}"), "16"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 with websockets");
    // WHEN the flight runs
    let flown = aerobat()
        .args(["fly", "--realtime", "--mission", "config/missions/hover.toml"])
        .args(["--viewer", &addr, "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    let text = ok(flown);
    let stalled: serde_json::Value = serde_json::from_str(&ok(client.wait_with_output().unwrap())).unwrap();
    assert_eq!(stalled["subscribed"], 6, "the client subscribed to every topic");
    // THEN it flies and lands without a gap, and the file still has every Foxglove
    // frame: one per 20 IMU samples (the recorder never waited for the client)
    assert!(text.contains("landed") && text.contains(" 0 gap(s)"), "{text}");
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("stuck.mcap.json")).unwrap()).unwrap();
    let imu = side["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "aerobat/imu")
        .and_then(|t| t["recorded"].as_f64())
        .unwrap();
    let tf = side["foxglove"]["foxglove/tf"].as_f64().unwrap();
    assert!((tf - imu / 20.0).abs() <= 2.0, "{tf} tf for {imu} IMU samples");
}

#[test]
fn a_bad_viewer_address_is_refused_before_the_flight() {
    // GIVEN a viewer address that is not an IP address and port
    // WHEN fly is asked to serve there
    let out = aerobat()
        .args(["fly", "--realtime", "--mission", "config/missions/hover.toml"])
        .args(["--viewer", "my-laptop", "--out"])
        .arg(Path::new("/nonexistent/never.mcap"))
        .output()
        .unwrap();
    // THEN it exits with a usage error naming the option and the value, flying nothing
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--viewer") && err.contains("my-laptop"), "{err}");
}
