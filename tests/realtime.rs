//! A real-time flight of the whole stack with nothing attached to it mid-flight: the sim's
//! wall-clock loop, the estimator and the bridge make no heap allocation once warmed up.
//! Oracle: each service's own count (a counting global allocator in the process,
//! `aerobat_runtime::hot`, itself tested against known allocations), reported in the
//! flight's log at stop.
//!
//! Its own test binary: it runs on the wall clock and must not share the CPUs with the
//! lock-step flights of `tests/stack.rs` (test binaries run one after the other).

mod common;

use common::{fly_realtime, hot_path_report};

#[test]
fn a_real_time_flight_allocates_nothing_in_its_1_khz_loops() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rt.mcap");
    // GIVEN a real-time flight of the hover mission (14 s), services logging their
    // allocation reports and the call stacks of the first counted allocations (the
    // diagnosis a failure prints; set before any thread starts)
    std::env::set_var("AEROBAT_HOT_BACKTRACE", "1");
    let flight = fly_realtime(
        "config/missions/hover.toml",
        &out,
        "warn,aerobat_runtime::hot=info",
        &[],
    );
    let (log, s) = (flight.log, flight.summary);
    assert!(
        flight.run.status.success(),
        "fly failed:\n{}\n{log}",
        String::from_utf8_lossy(&flight.run.stderr)
    );
    assert_eq!(s["landed"], true, "{s}");
    // WHEN it has landed and stopped THEN each 1 kHz loop reports 0 heap allocations
    // over more than 5000 steps (steps that handled a fault, such as a frame refused
    // because a loaded machine delivered it late, are counted apart: formatting the
    // error allocates). (A failsafe warning on a machine too busy for real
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
        assert_eq!(
            allocs,
            0,
            "{service}: {allocs} heap allocations in {steps} steps; the flight's warnings and \
             allocation stacks:\n{}",
            diagnosis(&log)
        );
    }
}

/// The log's warnings, errors and allocation call stacks (at most 300 lines).
fn diagnosis(log: &str) -> String {
    let mut out = Vec::new();
    let mut in_stack = false;
    for line in log.lines() {
        in_stack = line.contains("heap allocation in a counted hot-path step")
            || (in_stack && !line.contains(" INFO ") && !line.contains(" WARN "));
        if in_stack || line.contains(" WARN ") || line.contains(" ERROR ") {
            out.push(line);
        }
    }
    out.truncate(300);
    out.join("\n")
}
