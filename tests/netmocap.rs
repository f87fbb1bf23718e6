//! Motion capture from the network: a lab's mocap computer (a Python process on Zenoh,
//! `tests/python/zenoh_mocap.py`, encoding with `rosbags`) whose clock runs 20 ms ahead
//! of the stack's publishes poses 5 ms after it sees the vehicle (the simulator's true
//! state, which the gateway puts on Zenoh); the gateway brings them onto the stack's clock
//! and the estimator flies the hover on them. Oracles: the simulator's true state against
//! the estimate at the same stamps, and the gateway's refusal count.

mod common;

use aerobat_bus::{Bus, BusConfig};
use aerobat_messages::{BusMessage, MocapPose, SimTruth, StateEstimate, ESTIMATE_OK};
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn a_hover_on_poses_from_a_mocap_computer_with_its_own_clock_is_estimated_within_5_mm() {
    // GIVEN the shipped stack in real time, waiting on the ground, whose gateway puts the
    // true state on Zenoh at 100 Hz and takes motion capture from it (the sim sends none)
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", common::free_port());
    let gateway = common::Gateway {
        link: common::GatewayLink::Listen(&endpoint),
        commands: false,
        publish: &[("aerobat/sim/truth", 100.0)],
    }
    .edits();
    let fixed = [
        common::NO_START_MISSION,
        common::REALTIME,
        ("mocap_in = false", "mocap_in = true"),
    ];
    let cfg = common::config_with(
        &root(),
        dir.path(),
        "stack.toml",
        &common::borrowed(&fixed, &gateway),
    );
    let prefix = aerobat_bus::unique_prefix("netmocap");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let bus = Bus::new(BusConfig::new("test").with_prefix(prefix.clone())).unwrap();
    let truth = bus.polled_subscriber::<SimTruth>().unwrap();
    let estimates = bus.polled_subscriber::<StateEstimate>().unwrap();
    let log_path = dir.path().join("stack.log");
    let _launch = common::Launched(
        Command::new(env!("CARGO_BIN_EXE_aerobat"))
            .current_dir(root())
            .env("RUST_LOG", "warn,aerobat_service_gateway=info")
            .args(["launch", "--config", &cfg, "--prefix", &prefix])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log_path).unwrap())
            .spawn()
            .unwrap(),
    );

    // AND the mocap computer: 20 ms clock offset, 5 ms from seeing to sending
    let schemas = dir.path().join("schemas.json");
    let schema = |t: &aerobat_messages::Topic| serde_json::json!({"name": t.schema_name, "text": t.schema});
    let table = serde_json::json!({
        "aerobat/sim/truth": schema(SimTruth::TOPIC),
        "aerobat/mocap": schema(MocapPose::TOPIC),
    });
    std::fs::write(&schemas, table.to_string()).unwrap();
    let mut py = Command::new("python3")
        .arg(root().join("tests/python/zenoh_mocap.py"))
        .args([&endpoint, "testv"])
        .arg(&schemas)
        .args(["20", "5", "25"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    let mut lines = BufReader::new(py.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");

    // WHEN the estimator has taken the poses (status ok) and the hover mission is sent
    let t0 = Instant::now();
    while estimates
        .latest()
        .unwrap()
        .is_none_or(|e| e.status != ESTIMATE_OK)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the estimator never initialised"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // (AND the gateway, carrying poses to the estimator, keeps normal scheduling)
    let gateway = common::thread_policies(common::pid_of("gateway", &cfg).unwrap());
    assert!(
        !gateway.is_empty() && gateway.iter().all(|p| *p == libc::SCHED_OTHER as u32),
        "gateway threads' policies {gateway:?}"
    );
    let sent = Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .args(["mission", "config/missions/hover.toml", "--prefix", &prefix])
        .output()
        .unwrap();
    common::ok(sent);
    // THEN through the take-off and the hover (10 s) the estimate is the true state
    // within 5 mm RMS and 2 cm at most, at the same stamps, and the vehicle flies 1 m up
    let (mut true_at, mut errors, mut top) = (HashMap::new(), Vec::new(), 0.0f64);
    let t0 = Instant::now();
    let _ = estimates.drain(|_| {});
    while t0.elapsed() < Duration::from_secs(10) {
        truth
            .drain(|t| {
                true_at.insert(t.header.stamp_ns, t.pos);
                top = top.max(t.pos[2]);
            })
            .unwrap();
        estimates
            .drain(|e| {
                if let Some(p) = true_at.get(&e.header.stamp_ns) {
                    let d: f64 = (0..3).map(|i| (e.pos[i] - p[i]).powi(2)).sum();
                    errors.push(d.sqrt());
                }
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(errors.len() > 5000, "{} estimates matched", errors.len());
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "estimate error over {} stamps: rms {rms} m, max {max} m",
        errors.len()
    );
    assert!(
        rms < 0.005 && max < 0.02,
        "estimate error: rms {rms} m, max {max} m"
    );
    assert!((top - 1.0).abs() < 0.1, "top {top} m");
    // AND the mocap computer sent its poses at the truth's 100 Hz
    let report: serde_json::Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    assert!(py.wait().unwrap().success());
    assert!(report["sent"].as_u64().unwrap() > 1000, "{report}");
    // AND the gateway reported the clock offset: the 20 ms, less the two smallest
    // one-way delays (the mocap computer follows the stack's clock over Zenoh, and the
    // poses come back over it), which one-way stamps cannot tell from an offset
    let log = std::fs::read_to_string(&log_path).unwrap();
    let offsets: Vec<f64> = log
        .lines()
        .filter_map(|l| l.split("clock offset ").nth(1)?.split(" ms").next()?.parse().ok())
        .collect();
    eprintln!("clock offsets reported: {offsets:?} ms");
    let last = *offsets.last().expect("no clock offset in the gateway's log");
    assert!((14.0..=21.0).contains(&last), "clock offset {last} ms:\n{log}");
}
