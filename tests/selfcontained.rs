//! Self-contained recordings: a flight recorded by the stack embeds its stack config,
//! vehicle, mission, version and host; copied alone into a fresh folder (no side-car, no
//! config tree) it replays bit for bit over the service processes and in-process, and
//! `aerobat info` and `aerobat plot` use the embedded copies. Oracles: the recorded
//! outputs (replay), the files the flight was flown with and the Python `mcap` reader
//! with the foxglove-sdk schemas (tests/python/check_recording.py).

use std::path::{Path, PathBuf};
mod common;
use common::ok;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn aerobat(cwd: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(cwd).env("RUST_LOG", "warn");
    c
}

/// Flies the hover in lock-step into `dir/hover.mcap`.
fn fly_hover(dir: &Path) -> PathBuf {
    let rec = dir.join("hover.mcap");
    ok(aerobat(&root())
        .args(["fly", "--mission", "config/missions/hover.toml", "--out"])
        .arg(&rec)
        .output()
        .unwrap());
    rec
}

#[test]
fn a_recording_copied_alone_to_a_fresh_folder_replays_bit_for_bit() {
    // GIVEN a flight recorded by the stack, copied alone into a fresh folder
    let flown = tempfile::tempdir().unwrap();
    let rec = fly_hover(flown.path());
    let fresh = tempfile::tempdir().unwrap();
    std::fs::copy(&rec, fresh.path().join("copy.mcap")).unwrap();
    drop(flown); // the side-car, the logs and the config tree it named are gone
                 // WHEN it is replayed there over the service processes, and in-process
    let ipc = ok(aerobat(fresh.path())
        .args(["replay", "copy.mcap"])
        .output()
        .unwrap());
    let inp = ok(aerobat(fresh.path())
        .args(["replay", "copy.mcap", "--in-process"])
        .output()
        .unwrap());
    // THEN every service's every output matches, the same way both times
    for service in ["estimator", "controller", "bridge", "planner"] {
        assert!(ipc.contains(&format!("{service}: all ")), "{ipc}");
    }
    assert_eq!(ipc, inp);
    assert!(ipc.lines().all(|l| l.contains("matched bit for bit")), "{ipc}");
    // AND info says it is self-contained and names the version and the vehicle
    let info = ok(aerobat(fresh.path())
        .args(["info", "copy.mcap"])
        .output()
        .unwrap());
    assert!(info.contains("self-contained"), "{info}");
    assert!(
        info.contains(&format!("version: aerobat {}", env!("CARGO_PKG_VERSION"))),
        "{info}"
    );
    assert!(info.contains("name = \"acl-variable-pitch\""), "{info}");
    assert!(
        info.contains("aerobat/imu") && info.contains("1000.0 Hz"),
        "{info}"
    );
    // AND plot finds the vehicle there (no warning about an unknown vehicle)
    let plot = aerobat(fresh.path())
        .args(["plot", "copy.mcap", "--out", "fig", "--figure", "motors"])
        .output()
        .unwrap();
    assert!(plot.status.success());
    assert!(!String::from_utf8_lossy(&plot.stderr).contains("vehicle is unknown"));
}

#[test]
fn python_reads_the_embedded_files_and_decodes_every_message() {
    // GIVEN a flight recorded by the stack
    let dir = tempfile::tempdir().unwrap();
    let rec = fly_hover(dir.path());
    // WHEN the Python mcap reader opens it (CRCs checked)
    let out = Command::new("python3")
        .arg(root().join("tests/python/check_recording.py"))
        .arg(&rec)
        .arg(root().join("config/vehicles/acl-variable-pitch.toml"))
        .arg(root().join("config/missions/hover.toml"))
        .output()
        .expect("python3 (with mcap, mcap-ros2-support, foxglove-sdk: .ci/run installs them)");
    // THEN the embedded vehicle and mission are the files flown, the config is there,
    // every message decodes, and the metadata names this build
    let text = ok(out);
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(doc["metadata"]["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(doc["stack_seed"], 1);
    assert!(doc["counts"]["aerobat/imu"].as_u64().unwrap() > 9000, "{text}");
}

#[test]
fn every_reference_recording_embeds_what_its_replay_needs() {
    // GIVEN the reference recordings
    for name in [
        "hover",
        "climb-vp",
        "climb-fp",
        "fig2-free-fall-inversion",
        "flip-180",
        "backflip-360",
    ] {
        // WHEN info reads one
        let info = ok(aerobat(&root())
            .args(["info", "--brief", &format!("recordings/{name}.mcap")])
            .output()
            .unwrap());
        // THEN it is self-contained
        assert!(info.contains("self-contained"), "{name}: {info}");
    }
}
