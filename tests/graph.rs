//! The dataflow declaration (`aerobat_nodes::dataflow::DATAFLOW`) is true, and
//! `aerobat graph` prints it.
//!
//! Oracles: the live bus (the real stack launched under a fresh prefix, and iceoryx2's own
//! records of which node holds which publisher and subscriber on each topic, through
//! `Bus::port_owners`); and `aerobat graph --format dot` parsed back as edges.

mod common;

use aerobat_bus::{Bus, BusConfig, BusError, PortOwners};
use aerobat_messages::*;
use aerobat_nodes::dataflow::{edges, ports_of, DATAFLOW};
use aerobat_nodes::{StackConfig, SERVICES};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(root()).env("RUST_LOG", "warn");
    c
}

/// The shipped stack config with its paths made absolute, recording into `dir`, with
/// `clock` as the stack's clock and the gateway started too (taking commands and putting
/// two topics, so that its conditional ports are opened and left closed both); written to
/// `dir/stack.toml`.
fn shipped_config(dir: &Path, clock: &str) -> (PathBuf, StackConfig) {
    let text = std::fs::read_to_string(root().join("config/stack.toml"))
        .unwrap()
        .replace("\"vehicles/", &format!("\"{}/config/vehicles/", root().display()))
        .replace("\"missions/", &format!("\"{}/config/missions/", root().display()))
        .replace("\"../recordings\"", &format!("\"{}\"", dir.display()))
        .replace("clock = \"lockstep\"", &format!("clock = \"{clock}\""))
        .replace("commands = false", "commands = true")
        .replace(
            "# [gateway.publish]:",
            "[gateway.publish]\n\"aerobat/imu\" = 1000.0\n\"aerobat/trajectory\" = 0.0\n# ",
        )
        .replace(
            "services = [\"recorder\", ",
            "services = [\"recorder\", \"gateway\", ",
        );
    let path = dir.join("stack.toml");
    std::fs::write(&path, &text).unwrap();
    let cfg = StackConfig::parse(&text, &path).unwrap();
    (path, cfg)
}

/// Who has ports on one topic.
type Owners = fn(&Bus) -> Result<PortOwners, BusError>;

/// Every topic of the table with its typed port listing (a test below checks it is the
/// whole table).
fn listings() -> [(&'static Topic, Owners); 13] {
    [
        (Imu::TOPIC, Bus::port_owners::<Imu>),
        (MocapPose::TOPIC, Bus::port_owners::<MocapPose>),
        (SimTruth::TOPIC, Bus::port_owners::<SimTruth>),
        (StateEstimate::TOPIC, Bus::port_owners::<StateEstimate>),
        (Trajectory::TOPIC, Bus::port_owners::<Trajectory>),
        (MissionRequest::TOPIC, Bus::port_owners::<MissionRequest>),
        (PlanStatus::TOPIC, Bus::port_owners::<PlanStatus>),
        (AttitudeCommand::TOPIC, Bus::port_owners::<AttitudeCommand>),
        (MotorCommand::TOPIC, Bus::port_owners::<MotorCommand>),
        (ServiceHealth::TOPIC, Bus::port_owners::<ServiceHealth>),
        (AutopilotStatus::TOPIC, Bus::port_owners::<AutopilotStatus>),
        (AutopilotState::TOPIC, Bus::port_owners::<AutopilotState>),
        (VehicleCommand::TOPIC, Bus::port_owners::<VehicleCommand>),
    ]
}

/// One service's topics: (reads, writes), sorted, one entry per port.
type Ports = (Vec<&'static str>, Vec<&'static str>);

/// What the live bus says each service holds, in `SERVICES` order.
fn live_ports(bus: &Bus) -> Vec<Ports> {
    let mut out = vec![(Vec::new(), Vec::new()); SERVICES.len()];
    for (topic, list) in listings() {
        let owners = list(bus).unwrap();
        for (i, name) in SERVICES.iter().enumerate() {
            let n = |v: &[String]| v.iter().filter(|o| o == name).count();
            out[i]
                .0
                .extend(std::iter::repeat_n(topic.service, n(&owners.subscribers)));
            out[i]
                .1
                .extend(std::iter::repeat_n(topic.service, n(&owners.publishers)));
        }
    }
    for p in &mut out {
        p.0.sort();
        p.1.sort();
    }
    out
}

/// What the declaration says each service holds for the whole run under `cfg`.
fn declared_ports(cfg: &StackConfig) -> Vec<Ports> {
    SERVICES
        .iter()
        .map(|name| {
            let p = ports_of(name).unwrap();
            let names = |v: Vec<&'static Topic>| {
                let mut v: Vec<&str> = v.iter().map(|t| t.service).collect();
                v.sort();
                v
            };
            (names(p.reads_under(cfg)), names(p.writes_under(cfg)))
        })
        .collect()
}

#[test]
fn the_table_of_listings_is_the_topic_table() {
    // GIVEN the listings this test reads the bus with; WHEN their topics are listed
    let names: Vec<&str> = listings().iter().map(|(t, _)| t.service).collect();
    let table: Vec<&str> = TOPICS.iter().map(|t| t.service).collect();
    // THEN they are every topic of the table (a new topic must be listed here too)
    assert_eq!(names, table);
}

#[test]
fn every_service_holds_on_the_live_bus_exactly_the_ports_it_declares() {
    for clock in ["lockstep", "realtime"] {
        // GIVEN the shipped stack (its start mission) with this clock, launched under a
        // fresh prefix, and an observer node on that prefix
        let dir = tempfile::tempdir().unwrap();
        let (path, cfg) = shipped_config(dir.path(), clock);
        let prefix = aerobat_bus::unique_prefix("graph");
        // owned: its last iceoryx2 files go when this check is done (dropped last)
        let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
        let bus = Bus::new(BusConfig::new("graph-check").with_prefix(prefix.clone())).unwrap();
        let health = bus.polled_subscriber::<ServiceHealth>().unwrap();
        let _stack = common::launch(&path, &prefix);
        // WHEN every service has said it is up (a health message from each)
        let mut up = BTreeSet::new();
        let t0 = Instant::now();
        while up.len() < SERVICES.len() && t0.elapsed() < Duration::from_secs(60) {
            let _ = health.drain(|h| {
                if let Some(n) = SERVICE_NAMES.get(h.service_id as usize) {
                    if SERVICES.contains(n) {
                        up.insert(*n);
                    }
                }
            });
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(up.len(), SERVICES.len(), "{clock}: only {up:?} came up");
        // THEN iceoryx2's records of each service node's publishers and subscribers are
        // the declared ports for this config: at once, or once the services have
        // finished opening them (a service's first heartbeat may come before its last
        // port, and the planner's start-only port closes after it)
        let want = declared_ports(&cfg);
        let t0 = Instant::now();
        let mut got = live_ports(&bus);
        while got != want && t0.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(100));
            got = live_ports(&bus);
        }
        for (i, name) in SERVICES.iter().enumerate() {
            assert_eq!(
                got[i].0, want[i].0,
                "{clock}: {name} reads (live bus vs declaration)"
            );
            assert_eq!(
                got[i].1, want[i].1,
                "{clock}: {name} writes (live bus vs declaration)"
            );
        }
    }
}

/// The edges `"a" -> "b"` of a DOT text (one statement per line, as `aerobat graph`
/// writes them), without their attributes.
fn dot_edges(dot: &str) -> BTreeSet<(String, String)> {
    dot.lines()
        .filter_map(|l| {
            let (a, b) = l.trim().split_once(" -> ")?;
            let unquote = |s: &str| s.trim().trim_matches('"').to_string();
            let b = b.split([' ', ';']).next()?;
            Some((unquote(a), unquote(b)))
        })
        .collect()
}

#[test]
fn graph_dot_has_exactly_the_declared_edges() {
    // GIVEN the shipped config
    let dir = tempfile::tempdir().unwrap();
    let (path, cfg) = shipped_config(dir.path(), "lockstep");
    for all in [false, true] {
        // WHEN `aerobat graph --format dot` prints it (for the config, and for every config)
        let mut c = aerobat();
        c.args(["graph", "--format", "dot", "--config"]).arg(&path);
        if all {
            c.arg("--all");
        }
        let out = common::ok(c.output().unwrap());
        assert!(out.starts_with("digraph aerobat {") && out.trim_end().ends_with('}'));
        let got = dot_edges(&out);
        // THEN its edges are the declared ports: service -> topic for each write, topic
        // -> service for each read, of the ports the config opens (all of them with --all)
        let mut want = BTreeSet::new();
        for s in DATAFLOW.iter() {
            let open = |p: &&aerobat_nodes::dataflow::Port| all || p.opened_by(&cfg);
            for p in s.writes.iter().filter(open) {
                want.insert((s.service.to_string(), p.topic.service.to_string()));
            }
            for p in s.reads.iter().filter(open) {
                want.insert((p.topic.service.to_string(), s.service.to_string()));
            }
        }
        assert_eq!(got, want, "--all: {all}");
        // AND the writer -> topic -> reader paths through it are the declaration's edges
        let paths: BTreeSet<(String, String, String)> = got
            .iter()
            .filter(|(w, _)| SERVICES.contains(&w.as_str()))
            .flat_map(|(w, t)| {
                got.iter()
                    .filter(move |(t2, _)| t2 == t)
                    .map(move |(_, r)| (w.clone(), t.clone(), r.clone()))
            })
            .collect();
        let declared: BTreeSet<(String, String, String)> = edges((!all).then_some(&cfg))
            .iter()
            .map(|e| (e.writer.into(), e.topic.service.into(), e.reader.into()))
            .collect();
        assert_eq!(paths, declared, "--all: {all}");
    }
}

#[test]
fn graph_text_lists_each_topic_with_its_declared_writers_and_readers() {
    // GIVEN the shipped config; WHEN `aerobat graph` prints its table
    let dir = tempfile::tempdir().unwrap();
    let (path, cfg) = shipped_config(dir.path(), "lockstep");
    let out = common::ok(aerobat().args(["graph", "--config"]).arg(&path).output().unwrap());
    // THEN each topic has one row whose writers and readers are the declaration's (marks
    // `^` of start-only ports taken off)
    for t in TOPICS {
        let row = out
            .lines()
            .find(|l| l.split_whitespace().next() == Some(t.service))
            .unwrap_or_else(|| panic!("no row for {}:\n{out}", t.service));
        let cols: Vec<&str> = row.split("  ").map(str::trim).filter(|c| !c.is_empty()).collect();
        assert_eq!(cols.len(), 3, "row `{row}`");
        let users = |text: &str| -> BTreeSet<String> {
            match text {
                "-" => BTreeSet::new(),
                "every service" => SERVICES.iter().map(|s| s.to_string()).collect(),
                t => t
                    .split(", ")
                    .map(|s| s.trim_end_matches('^').to_string())
                    .collect(),
            }
        };
        let declared = |writes: bool| -> BTreeSet<String> {
            DATAFLOW
                .iter()
                .filter(|s| {
                    let ports = if writes { s.writes } else { s.reads };
                    ports.iter().any(|p| p.is_on(t) && p.opened_by(&cfg))
                })
                .map(|s| s.service.to_string())
                .collect()
        };
        assert_eq!(users(cols[1]), declared(true), "{} writers", t.service);
        assert_eq!(users(cols[2]), declared(false), "{} readers", t.service);
    }
}

#[test]
fn graph_refuses_a_bad_format_and_a_missing_config() {
    // GIVEN a format that does not exist and a config that does not exist
    let bad = aerobat().args(["graph", "--format", "svg"]).output().unwrap();
    let missing = aerobat()
        .args(["graph", "--config", "no/such/stack.toml"])
        .output()
        .unwrap();
    // THEN both are usage errors (exit 2) that name what is wrong
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("svg"));
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no/such/stack.toml"));
}
