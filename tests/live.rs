//! A running real-time stack: `aerobat status` lists its services, `aerobat mission`
//! gets the planner's refusal of a bad mission while the vehicle keeps hovering, and a
//! NaN attitude command published on its bus is refused by the bridge without effect on
//! the flight. Oracles: the services that must be there, the planner's reason, the
//! reference (tracking), the bridge's health counters.

use aerobat_bus::{Bus, BusConfig};
use aerobat_messages::{AttitudeCommand, Header, ATTITUDE_MODE_FLY};
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")))
        .env("RUST_LOG", "warn");
    c
}

#[test]
fn status_mission_and_a_nan_message_on_a_running_stack() {
    let dir = tempfile::tempdir().unwrap();
    let prefix = aerobat_bus::unique_prefix("live");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let out = dir.path().join("live.mcap");
    let summary = dir.path().join("live.json");
    // GIVEN a real-time hover of the whole stack under a known prefix
    let mut fly = aerobat()
        .args([
            "fly",
            "--realtime",
            "--mission",
            "tests/missions/hover-long.toml",
            "--prefix",
            &prefix,
            "--out",
        ])
        .arg(&out)
        .arg("--summary")
        .arg(&summary)
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    // WHEN `aerobat status` looks at it THEN all six services are listed, running
    let st = aerobat().args(["status", "--prefix", &prefix]).output().unwrap();
    let text = String::from_utf8_lossy(&st.stdout).to_string();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    for s in ["sim", "estimator", "planner", "controller", "bridge", "recorder"] {
        assert!(text.lines().any(|l| l.starts_with(s)), "{s} missing:\n{text}");
    }
    // WHEN a mission the planner must refuse is sent THEN the reason comes back (exit 1)
    let m = aerobat()
        .args(["mission", "tests/missions/bad-sigma.toml", "--prefix", &prefix])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&m.stderr);
    assert_eq!(m.status.code(), Some(1), "{err}");
    assert!(err.contains("refused") && err.contains("sigma"), "{err}");
    // WHEN a NaN attitude command is published on the stack's bus
    let bus = Bus::new(BusConfig::new("test").with_prefix(prefix.clone())).unwrap();
    let p = bus.publisher::<AttitudeCommand>().unwrap();
    let bad = AttitudeCommand {
        header: Header::new(u64::MAX / 2, 0),
        q_d: [f64::NAN, 0.0, 0.0, 0.0],
        mode: ATTITUDE_MODE_FLY,
        ..AttitudeCommand::default()
    };
    p.publish(&bad).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    // THEN the bridge counts it as rejected
    let st = aerobat().args(["status", "--prefix", &prefix]).output().unwrap();
    let text = String::from_utf8_lossy(&st.stdout).to_string();
    let bridge = text
        .lines()
        .find(|l| l.starts_with("bridge"))
        .unwrap()
        .to_string();
    // columns end with "... published received rejected errors"
    let cols: Vec<&str> = bridge.split_whitespace().collect();
    let rejected: u64 = cols[cols.len() - 2].parse().unwrap();
    assert!(rejected >= 1, "{text}");
    drop(p);
    drop(bus);
    // AND the flight went on: it lands on track (on the wall clock, a busy machine may
    // delay one attitude command past the bridge's 50 ms and trip a short stale-command
    // failsafe, so the failsafe count is not the oracle here: the tracking is)
    assert!(fly.wait().unwrap().success());
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert!(s["tracking_max_m"].as_f64().unwrap() <= 0.1, "{s}");
    assert_eq!(s["landed"], true, "{s}");
    assert!(
        s["plan_error"].is_null(),
        "the refused mission did not replace the plan: {s}"
    );
    // AND the recording's log times are the stack's clock throughout: a message out of
    // stamp order (a late estimate after a short failsafe on a busy machine) is clamped
    // now and then, but a motor command stamped on the wall clock before the first
    // estimate once made nearly every later message older than the file's log time, and
    // so did the injected command above (stamped u64::MAX / 2) before the recorder logged
    // far-future stamps at the stack's clock
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{}.json", out.display())).unwrap()).unwrap();
    let clamped = sidecar["log_time_clamped"].as_u64().unwrap();
    let messages = sidecar["messages"].as_u64().unwrap();
    assert!(messages > 50_000, "{sidecar}");
    assert!(
        clamped * 1000 < messages,
        "{clamped} of {messages} log times clamped: {sidecar}"
    );
}
