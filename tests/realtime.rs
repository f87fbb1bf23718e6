//! A real-time flight of the whole stack with nothing attached to it mid-flight: the sim's
//! wall-clock loop, the estimator and the bridge make no heap allocation once warmed up.
//! Oracle: each service's own count (a counting global allocator in the process,
//! `aerobat_runtime::hot`, itself tested against known allocations), reported in the
//! flight's log at stop.
//!
//! Its own test binary: it runs on the wall clock and must not share the CPUs with the
//! lock-step flights of `tests/stack.rs` (test binaries run one after the other).

mod common;

use common::hot_path_report;
use std::path::PathBuf;
use std::process::Command;

#[test]
fn a_real_time_flight_allocates_nothing_in_its_1_khz_loops() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rt.mcap");
    let summary = dir.path().join("rt.json");
    // GIVEN a real-time flight of the hover mission (14 s), services logging their
    // allocation reports
    let st = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(&root)
        .env("RUST_LOG", "warn,aerobat_runtime::hot=info")
        .args([
            "fly",
            "--realtime",
            "--mission",
            "config/missions/hover.toml",
            "--out",
        ])
        .arg(&out)
        .arg("--summary")
        .arg(&summary)
        .output()
        .unwrap();
    let log = std::fs::read_to_string(format!("{}.log", out.display())).unwrap_or_default();
    assert!(
        st.status.success(),
        "fly failed:\n{}\n{log}",
        String::from_utf8_lossy(&st.stderr)
    );
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["landed"], true, "{s}");
    // WHEN it has landed and stopped THEN each 1 kHz loop reports 0 heap allocations
    // over more than 5000 steps. (A failsafe warning on a machine too busy for real
    // time would allocate in the bridge's loop while formatting: the flight must then be
    // failsafe-free for the bridge's count to be the steady state's.)
    let mut services = vec!["sim", "estimator"];
    if s["failsafe_episodes"] == 0 {
        services.push("bridge");
    }
    for service in services {
        let Some((steps, allocs)) = hot_path_report(&log, service) else {
            panic!("no 1 kHz path report from the {service}:\n{log}");
        };
        assert!(steps > 5_000, "{service}: {steps} steps");
        assert_eq!(allocs, 0, "{service}: {allocs} heap allocations in {steps} steps");
    }
}
