//! The Zenoh gateway (issue 13): a ground station on Zenoh sees the stack's services and
//! flies a mission on it, and a third-party subscriber decodes what the gateway puts.
//! Oracles: the processes that run (their pids), the messages on the bus (the same
//! sequence numbers, field by field), an independent Zenoh implementation
//! (`eclipse-zenoh`, Python) and an independent CDR decoder (`rosbags`) reading the
//! topic table's ROS 2 schema text, the configured rate, and the planner's answer.

use aerobat_bus::{Bus, BusConfig, Subscriber};
use aerobat_messages::{as_bytes, BusMessage, Fields, MocapPose, StateEstimate};
use serde_json::Value;
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
mod common;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(root()).env("RUST_LOG", "warn");
    c
}

/// The shipped config with no start mission and the gateway of vehicle `testv` listening
/// on `endpoint`, taking commands and putting the estimate and motion capture at 20 Hz,
/// the health at 2 Hz and every plan status.
fn gateway_config(dir: &Path, endpoint: &str, zenoh_config: Option<&Path>) -> PathBuf {
    let zenoh = zenoh_config.map_or("zenoh_config = \"\"".to_string(), |f| {
        format!("zenoh_config = \"{}\"", f.display())
    });
    let gateway = common::Gateway {
        link: common::GatewayLink::Listen(endpoint),
        commands: true,
        publish: &[
            ("aerobat/estimate", 20.0),
            ("aerobat/mocap", 20.0),
            ("aerobat/health", 2.0),
            ("aerobat/plan/status", 0.0),
        ],
    }
    .edits();
    let fixed = [common::NO_START_MISSION, ("zenoh_config = \"\"", &zenoh)];
    let edits = common::borrowed(&fixed, &gateway);
    PathBuf::from(common::config_with(&root(), dir, "stack.toml", &edits))
}

/// Runs `aerobat status --connect` (with the Zenoh client config `client` when given)
/// until it succeeds (or 60 s); its output.
fn remote_status(endpoint: &str, client: Option<&Path>) -> String {
    let t0 = Instant::now();
    loop {
        let out = aerobat()
            .args(["status", "--connect", endpoint, "--vehicle", "testv"])
            .args(
                client
                    .map(|c| vec!["--zenoh-config".as_ref(), c.as_os_str()])
                    .unwrap_or_default(),
            )
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        if out.status.success() && text.contains("gateway") {
            return text;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no remote status within 60 s: {text}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `aerobat mission config/missions/hover.toml --connect ENDPOINT --vehicle testv`, with
/// the Zenoh client config `client` when given.
fn remote_hover(endpoint: &str, client: Option<&Path>) -> std::process::Output {
    remote(&["mission", "config/missions/hover.toml"], endpoint, client)
}

/// `aerobat ARGS --connect ENDPOINT --vehicle testv`, with the Zenoh client config
/// `client` when given.
fn remote(args: &[&str], endpoint: &str, client: Option<&Path>) -> std::process::Output {
    let mut c = aerobat();
    c.args(args).args(["--connect", endpoint, "--vehicle", "testv"]);
    if let Some(f) = client {
        c.arg("--zenoh-config").arg(f);
    }
    c.output().unwrap()
}

/// Every message of the subscriber's queue, by sequence number.
fn drain_into<T: BusMessage>(sub: &Subscriber<T>, into: &mut HashMap<u64, T>) {
    let _ = sub.drain(|m| {
        into.insert(m.header().seq, *m);
    });
}

/// Checks the fields rosbags decoded against the bus message, field by field: every
/// numeric field as the Rust layout places it (`Fields`), the header's two.
fn assert_same_fields<T: BusMessage + Fields>(decoded: &Value, bus: &T) {
    let bytes = as_bytes(bus);
    for f in T::fields() {
        let got = &decoded[f.name];
        if f.name == "header" {
            let h = bus.header();
            assert_eq!(got["stamp_ns"].as_u64(), Some(h.stamp_ns), "header.stamp_ns");
            assert_eq!(got["seq"].as_u64(), Some(h.seq), "header.seq");
            continue;
        }
        let raw = &bytes[f.offset..f.offset + f.size];
        let element = f.ros_type.split('[').next().unwrap();
        let want: Vec<f64> = match element {
            "float64" => raw
                .chunks(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect(),
            "uint64" => raw
                .chunks(8)
                .map(|c| u64::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            "uint32" => raw
                .chunks(4)
                .map(|c| u32::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            "uint8" => raw.iter().map(|b| *b as f64).collect(),
            other => panic!("field {} of type {other}: extend the test", f.name),
        };
        let got: Vec<f64> = match got {
            Value::Array(a) => a.iter().map(|v| v.as_f64().unwrap()).collect(),
            v => vec![v.as_f64().unwrap_or_else(|| panic!("field {}: {v}", f.name))],
        };
        assert_eq!(got, want, "field {} of {}", f.name, T::TOPIC.service);
    }
}

#[test]
fn a_ground_station_on_zenoh_sees_the_stack_and_flies_a_mission_on_it() {
    // GIVEN the shipped lock-step stack waiting on the ground, with its gateway on a
    // loopback Zenoh endpoint, launched under a fresh prefix
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", common::free_port());
    let cfg = gateway_config(dir.path(), &endpoint, None);
    let prefix = aerobat_bus::unique_prefix("gateway");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let bus = Bus::new(BusConfig::new("test").with_prefix(prefix.clone())).unwrap();
    let estimates = bus.polled_subscriber::<StateEstimate>().unwrap();
    let mocaps = bus.polled_subscriber::<MocapPose>().unwrap();
    let mut launch = common::launch(&cfg, &prefix);

    // WHEN the ground asks for the status over Zenoh
    let status = remote_status(&endpoint, None);
    // THEN it lists every service that runs, each with its process id
    for service in [
        "recorder",
        "gateway",
        "planner",
        "estimator",
        "controller",
        "bridge",
        "sim",
    ] {
        let pid = common::pid_of(service, &cfg.display().to_string()).expect("the service runs");
        assert!(
            status.lines().any(|l| {
                let w: Vec<&str> = l.split_whitespace().collect();
                w.len() > 2 && w[0] == service && w[1] == pid.to_string()
            }),
            "{service} (pid {pid}) missing from the remote status:\n{status}"
        );
    }

    // WHEN a third-party Zenoh subscriber listens to the estimate and motion capture
    let schemas = dir.path().join("schemas.json");
    let schema = |t: &aerobat_messages::Topic| serde_json::json!({"name": t.schema_name, "text": t.schema});
    let table = serde_json::json!({
        "aerobat/estimate": schema(StateEstimate::TOPIC),
        "aerobat/mocap": schema(MocapPose::TOPIC),
    });
    std::fs::write(&schemas, table.to_string()).unwrap();
    let mut py = Command::new("python3")
        .arg(root().join("tests/python/zenoh_decode.py"))
        .args([&endpoint, "testv"])
        .arg(&schemas)
        .args(["15", "90"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    let mut lines = BufReader::new(py.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");
    let reader = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<String>>());
    // AND the ground sends a mission over Zenoh, while the test keeps what the bus carries
    let ground = std::thread::spawn({
        let endpoint = endpoint.clone();
        move || remote_hover(&endpoint, None)
    });
    let (mut bus_est, mut bus_mocap) = (HashMap::new(), HashMap::new());
    while !reader.is_finished() {
        drain_into(&estimates, &mut bus_est);
        drain_into(&mocaps, &mut bus_mocap);
        std::thread::sleep(Duration::from_millis(2));
    }
    drain_into(&estimates, &mut bus_est);
    drain_into(&mocaps, &mut bus_mocap);
    let answer = ground.join().unwrap();
    let decoded = reader.join().unwrap();
    assert!(py.wait().unwrap().success(), "the Python subscriber failed");

    // THEN the planner's answer came back to the ground
    let text = common::ok(answer);
    assert!(
        text.contains("mission `hover`") && text.contains("planned"),
        "{text}"
    );
    // AND every message the third party decoded is the bus message of its sequence
    // number, field by field, under the vehicle's key, as CDR with its ROS 2 type name
    let mut stamps: HashMap<String, Vec<u64>> = HashMap::new();
    for line in &decoded {
        let m: Value = serde_json::from_str(line).unwrap();
        let topic = m["topic"].as_str().unwrap();
        let fields = &m["fields"];
        let seq = fields["header"]["seq"].as_u64().unwrap();
        assert_eq!(m["key"], format!("aerobat/testv/{}", &topic["aerobat/".len()..]));
        let encoding = m["encoding"].as_str().unwrap();
        match topic {
            "aerobat/estimate" => {
                assert_eq!(
                    encoding,
                    format!("application/cdr;{}", StateEstimate::TOPIC.schema_name)
                );
                assert_same_fields(fields, bus_est.get(&seq).expect("an estimate the bus carried"));
            }
            "aerobat/mocap" => {
                assert_eq!(
                    encoding,
                    format!("application/cdr;{}", MocapPose::TOPIC.schema_name)
                );
                assert_same_fields(fields, bus_mocap.get(&seq).expect("a frame the bus carried"));
            }
            other => panic!("unexpected topic {other}"),
        }
        stamps
            .entry(topic.to_string())
            .or_default()
            .push(fields["header"]["stamp_ns"].as_u64().unwrap());
    }
    // AND each topic came thinned to its configured 20 Hz by stamp: 50 ms apart (the
    // 100 Hz motion capture: within 10 ms of it)
    for (topic, s) in &stamps {
        assert!(s.len() >= 15, "{topic}: {} messages", s.len());
        for w in s.windows(2) {
            let dt = w[1].saturating_sub(w[0]);
            assert!(
                (49_500_000..=60_000_000).contains(&dt),
                "{topic}: {dt} ns between two"
            );
        }
    }
    let _ = Command::new("kill")
        .args(["-TERM", &launch.0.id().to_string()])
        .status();
    assert!(launch.0.wait().unwrap().success());
}

#[test]
fn a_remote_mission_without_a_vehicle_or_to_nobody_is_an_error_naming_why() {
    // GIVEN no stack at all on a loopback endpoint's port
    let endpoint = format!("tcp/127.0.0.1:{}", common::free_port());
    // WHEN a mission is sent without --vehicle
    let out = aerobat()
        .args(["mission", "config/missions/hover.toml", "--connect", &endpoint])
        .output()
        .unwrap();
    // THEN it is a usage error naming the option, before any network
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--vehicle"));
    // WHEN the status is asked of an endpoint nobody listens on
    let out = aerobat()
        .args(["status", "--connect", &endpoint])
        .output()
        .unwrap();
    // THEN it fails (exit 1) naming the endpoint
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains(&endpoint));
}

/// A fresh password: the test's process id and the clock's nanoseconds, as hex.
fn password(tag: &str) -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap();
    format!("{tag}-{:x}{:x}", std::process::id(), t.as_nanos())
}

/// The shipped `config/zenoh/NAME.example.json5` with `edits` made (from, to), as
/// `dir/NAME-TAG.json5`.
fn zenoh_file(dir: &Path, name: &str, tag: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text =
        std::fs::read_to_string(root().join(format!("config/zenoh/{name}.example.json5"))).unwrap();
    for (from, to) in edits {
        assert!(
            text.contains(from),
            "config/zenoh/{name}.example.json5 has no `{from}`"
        );
        text = text.replace(from, to);
    }
    let p = dir.join(format!("{name}-{tag}.json5"));
    std::fs::write(&p, text).unwrap();
    p
}

/// The `rejected` count of the gateway's row of a status table (its next-to-last column).
fn gateway_rejected(status: &str) -> u64 {
    let head = status.lines().find(|l| l.contains("rejected")).unwrap();
    assert_eq!(head.split_whitespace().rev().nth(1), Some("rejected"), "{head}");
    let row = status
        .lines()
        .find(|l| l.split_whitespace().next() == Some("gateway"))
        .unwrap();
    row.split_whitespace().rev().nth(1).unwrap().parse().unwrap()
}

#[test]
fn commands_come_only_from_an_authenticated_operator_and_refusals_are_counted() {
    // GIVEN the shipped lock-step stack whose gateway runs the shipped example Zenoh
    // config (user/password authentication, access control) with a users file of an
    // operator and a viewer
    let dir = tempfile::tempdir().unwrap();
    let (op_pw, viewer_pw) = (password("op"), password("viewer"));
    let users = dir.path().join("users.txt");
    std::fs::write(&users, format!("operator:{op_pw}\nviewer:{viewer_pw}\n")).unwrap();
    let users_path = users.display().to_string();
    let server = zenoh_file(
        dir.path(),
        "gateway",
        "vehicle",
        &[("/etc/aerobat/zenoh-users.txt", &users_path)],
    );
    let endpoint = format!("tcp/127.0.0.1:{}", common::free_port());
    let cfg = gateway_config(dir.path(), &endpoint, Some(&server));
    let client = |user: &str, pw: &str| {
        let (user_line, pw_line) = (format!("user: \"{user}\""), format!("password: \"{pw}\""));
        let edits = [
            ("user: \"operator\"", user_line.as_str()),
            ("password: \"\"", pw_line.as_str()),
        ];
        zenoh_file(dir.path(), "ground", user, &edits)
    };
    let (operator, viewer) = (client("operator", &op_pw), client("viewer", &viewer_pw));
    let prefix = aerobat_bus::unique_prefix("gwacl");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let _launch = common::launch(&cfg, &prefix);

    // WHEN a viewer (authenticated, not an operator) asks for the status
    let status = remote_status(&endpoint, Some(&viewer));
    // THEN it reads the public telemetry, with no command refused yet
    assert_eq!(gateway_rejected(&status), 0, "{status}");
    // WHEN a peer without credentials asks for the status or sends a mission
    let anon_status = aerobat()
        .args(["status", "--connect", &endpoint, "--vehicle", "testv"])
        .output()
        .unwrap();
    // THEN its connection is refused: it fails naming the endpoint
    assert_eq!(anon_status.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&anon_status.stderr).contains(&endpoint));
    let anon = remote_hover(&endpoint, None);
    assert_eq!(anon.status.code(), Some(1));
    // WHEN the viewer sends a mission
    let refused = remote_hover(&endpoint, Some(&viewer));
    // THEN it is refused (no gateway answers it) and the vehicle's gateway counts it
    assert_eq!(
        refused.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&refused.stdout)
    );
    assert!(String::from_utf8_lossy(&refused.stderr).contains("access control"));
    let t0 = Instant::now();
    let mut rejected = 0;
    while rejected == 0 && t0.elapsed() < Duration::from_secs(10) {
        rejected = gateway_rejected(&remote_status(&endpoint, Some(&operator)));
    }
    assert!(rejected >= 1, "the refused mission is not counted");
    // WHEN the viewer sends a disarm THEN it is refused and counted as well
    let refused = remote(&["disarm"], &endpoint, Some(&viewer));
    assert_eq!(refused.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("access control"));
    let t0 = Instant::now();
    let before = rejected;
    while rejected == before && t0.elapsed() < Duration::from_secs(10) {
        rejected = gateway_rejected(&remote_status(&endpoint, Some(&operator)));
    }
    assert!(rejected > before, "the refused disarm is not counted");
    // WHEN the operator disarms the vehicle on the ground THEN the planner's answer comes
    let text = common::ok(remote(&["disarm"], &endpoint, Some(&operator)));
    assert!(text.contains("disarmed on the ground"), "{text}");
    // WHEN the operator sends the same mission
    let text = common::ok(remote_hover(&endpoint, Some(&operator)));
    // THEN the planner's answer comes back
    assert!(
        text.contains("mission `hover`") && text.contains("planned"),
        "{text}"
    );
}
