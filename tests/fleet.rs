//! `aerobat fleet`: three whole stacks fly a mission each while a ground view over Zenoh
//! sees all of them; one vehicle's estimator is killed with SIGKILL mid-flight and only
//! that vehicle restarts a service. Oracles: each vehicle's own flight summary (its
//! recorder and supervisor), the vehicles the ground view reports.

mod common;

use std::path::PathBuf;
use std::process::Command;

#[test]
fn three_vehicles_fly_a_ground_view_sees_them_and_a_kill_touches_only_its_vehicle() {
    // GIVEN the shipped stack config and a loopback port for the fleet's router
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let listen = format!("tcp/127.0.0.1:{}", common::free_port());
    // WHEN a fleet of three flies the long hover, v2's estimator killed at 6 s
    let run = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(&root)
        .env("RUST_LOG", "warn")
        .args([
            "fleet",
            "--vehicles",
            "3",
            "--mission",
            "tests/missions/hover-long.toml",
        ])
        .args(["--listen", &listen, "--kill", "v2:estimator@6.0", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let text = common::ok(run);
    // THEN the ground view saw every vehicle
    assert!(
        text.contains("ground view saw 3 vehicle(s): v1, v2, v3"),
        "{text}"
    );
    // AND every vehicle flew its hover and landed; v2 alone restarted a service, and the
    // other two flew without a restart or a failsafe, on track
    let summary = |v: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(format!("{v}.json"))).unwrap()).unwrap()
    };
    for v in ["v1", "v2", "v3"] {
        let s = summary(v);
        assert_eq!(s["landed"], true, "{v}: {s}");
        let restarts = s["restarts"].as_u64().unwrap();
        if v == "v2" {
            assert!(restarts >= 1, "{v}: {s}");
        } else {
            assert_eq!(restarts, 0, "{v}: {s}");
            assert_eq!(s["failsafe_episodes"], 0, "{v}: {s}");
            assert!(s["tracking_max_m"].as_f64().unwrap() < 0.05, "{v}: {s}");
        }
    }
}
