//! Two hosts: the stack in one network namespace, the ground in another, a Zenoh router
//! between them (all made by this test; traffic only over their virtual links). A
//! mission is sent from the ground and answered; the vehicle's link is cut for 2 s in
//! the hover; the vehicle flies on, and the ground sees it again within 1 s of the
//! link's return. Oracles: the simulator's true state and the motor commands (on the
//! bus, which the namespaces share), and the arrival times of the ground's samples.
//! Needs root (`ip netns`), as CI and the flight computer's test bench have.

mod common;

use aerobat_bus::{Bus, BusConfig};
use aerobat_messages::{MotorCommand, SimTruth, FAILSAFE_NONE};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `ip ARGS` (in namespace `ns` when given), which must succeed.
fn ip(ns: Option<&str>, args: &[&str]) {
    let mut c = Command::new("ip");
    if let Some(n) = ns {
        c.args(["netns", "exec", n, "ip"]);
    }
    let out = c.args(args).output().expect("`ip` runs (iproute2)");
    assert!(
        out.status.success(),
        "ip {args:?} in {ns:?}: {} (this test makes network namespaces: it needs root)",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Two namespaces, each linked to this one by a veth pair; deleted when dropped.
struct Hosts {
    vehicle: String,
    ground: String,
    /// This side of the vehicle's link (cut by setting it down).
    vehicle_link: String,
}

impl Hosts {
    fn new() -> Self {
        let tag = std::process::id() % 100_000;
        let h = Hosts {
            vehicle: format!("aerobat-veh-{tag}"),
            ground: format!("aerobat-gnd-{tag}"),
            vehicle_link: format!("avr{tag}"),
        };
        for (ns, here, there, net) in [
            (&h.vehicle, format!("avr{tag}"), format!("avv{tag}"), 1),
            (&h.ground, format!("agr{tag}"), format!("agg{tag}"), 2),
        ] {
            ip(None, &["netns", "add", ns]);
            ip(
                None,
                &["link", "add", &here, "type", "veth", "peer", "name", &there],
            );
            ip(None, &["link", "set", &there, "netns", ns]);
            ip(
                None,
                &["addr", "add", &format!("10.231.{net}.1/30"), "dev", &here],
            );
            ip(None, &["link", "set", &here, "up"]);
            ip(
                Some(ns),
                &["addr", "add", &format!("10.231.{net}.2/30"), "dev", &there],
            );
            ip(Some(ns), &["link", "set", &there, "up"]);
            ip(Some(ns), &["link", "set", "lo", "up"]);
        }
        h
    }

    /// `PROGRAM` run inside namespace `ns`.
    fn command(ns: &str, program: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns, program]).current_dir(root());
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // deleting a namespace deletes its end of the veth pair, and so the pair
        for ns in [&self.vehicle, &self.ground] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// CLOCK_MONOTONIC, s (the clock the ground's watcher stamps arrivals with).
fn monotonic() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// A child whose stdout lines are gathered by a thread; `ready` waited for.
fn gathered(mut child: Child) -> (Child, Arc<Mutex<Vec<String>>>) {
    let lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let all = Arc::new(Mutex::new(Vec::new()));
    let (tx, rx) = std::sync::mpsc::channel();
    let sink = all.clone();
    std::thread::spawn(move || {
        for l in lines.map_while(Result::ok) {
            if l == "ready" {
                let _ = tx.send(());
            } else {
                sink.lock().unwrap().push(l);
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(30))
        .expect("the Python peer is ready");
    (child, all)
}

#[test]
fn a_ground_in_another_namespace_flies_a_mission_through_a_router_and_rides_out_a_2_s_cut() {
    // GIVEN a vehicle host and a ground host, each linked to this one, where a Zenoh
    // router listens on both links (UDP: a cut loses telemetry, it queues none)
    let hosts = Hosts::new();
    let port = common::free_port();
    let (veh_ep, gnd_ep) = (format!("udp/10.231.1.1:{port}"), format!("udp/10.231.2.1:{port}"));
    let (mut router, _) = gathered(
        Command::new("python3")
            .arg(root().join("tests/python/zenoh_router.py"))
            .args([&veh_ep, &gnd_ep])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // AND the shipped stack in real time on the vehicle host, its gateway a Zenoh
    // client of the router
    let dir = tempfile::tempdir().unwrap();
    let gateway = common::Gateway {
        link: common::GatewayLink::Client(&veh_ep),
        commands: true,
        publish: &[
            ("aerobat/estimate", 20.0),
            ("aerobat/health", 2.0),
            ("aerobat/plan/status", 0.0),
        ],
    }
    .edits();
    let fixed = [common::NO_START_MISSION, common::REALTIME];
    let cfg = common::config_with(
        &root(),
        dir.path(),
        "stack.toml",
        &common::borrowed(&fixed, &gateway),
    );
    let prefix = aerobat_bus::unique_prefix("twohosts");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let bus = Bus::new(BusConfig::new("test").with_prefix(prefix.clone())).unwrap();
    let truth = bus.polled_subscriber::<SimTruth>().unwrap();
    let motors = bus.polled_subscriber::<MotorCommand>().unwrap();
    let _stack = common::Launched(
        Hosts::command(&hosts.vehicle, env!("CARGO_BIN_EXE_aerobat"))
            .env("RUST_LOG", "warn")
            .args(["launch", "--config", &cfg, "--prefix", &prefix])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // AND the ground host watching the vehicle's estimate through the router
    let (mut watch, seen) = gathered(
        Hosts::command(&hosts.ground, "python3")
            .arg(root().join("tests/python/zenoh_watch.py"))
            .args([&gnd_ep, "aerobat/testv/estimate", "40"])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let t0 = Instant::now();
    while seen.lock().unwrap().is_empty() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the ground never saw the vehicle"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // AND every thread of the gateway (Zenoh's too) runs under SCHED_IDLE, behind the
    // stack's 1 kHz services, which keep normal scheduling
    let policies = |service| common::thread_policies(common::pid_of(service, &cfg).unwrap());
    let gateway = policies("gateway");
    assert!(
        gateway.len() > 1 && gateway.iter().all(|p| *p == libc::SCHED_IDLE as u32),
        "gateway threads' policies {gateway:?}"
    );
    assert!(policies("sim").iter().all(|p| *p == libc::SCHED_OTHER as u32));

    // WHEN the ground sends a long hover from its host
    let sent = Hosts::command(&hosts.ground, env!("CARGO_BIN_EXE_aerobat"))
        .env("RUST_LOG", "warn")
        .args([
            "mission",
            "tests/missions/hover-long.toml",
            "--connect",
            &gnd_ep,
            "--vehicle",
            "testv",
        ])
        .output()
        .unwrap();
    // THEN the planner's answer comes back to it
    let text = common::ok(sent);
    assert!(text.contains("planned"), "{text}");

    // WHEN the vehicle hovers and its link is cut for 2 s
    let t0 = Instant::now();
    while truth.latest().unwrap().is_none_or(|t| t.pos[2] < 0.95) {
        assert!(t0.elapsed() < Duration::from_secs(20), "never reached the hover");
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = motors.drain(|_| {});
    ip(None, &["link", "set", &hosts.vehicle_link, "down"]);
    let cut = monotonic();
    let (mut low, mut high, mut failsafes, mut commands) = (f64::MAX, f64::MIN, 0, 0);
    while monotonic() < cut + 2.0 {
        truth
            .drain(|t| {
                low = low.min(t.pos[2]);
                high = high.max(t.pos[2]);
            })
            .unwrap();
        motors
            .drain(|m| {
                commands += 1;
                failsafes += usize::from(m.failsafe != FAILSAFE_NONE);
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    ip(None, &["link", "set", &hosts.vehicle_link, "up"]);
    let back = monotonic();
    std::thread::sleep(Duration::from_secs(3));

    // THEN the vehicle flew its hover through the cut: 1 m up within 5 cm, every motor
    // command without a failsafe
    assert!(commands > 1500, "{commands} motor commands in 2 s");
    assert_eq!(failsafes, 0);
    assert!(low > 0.95 && high < 1.05, "z in [{low}, {high}] m during the cut");
    // AND the ground saw nothing while it was cut, and the vehicle again within 1 s of
    // its return
    let arrivals: Vec<f64> = seen
        .lock()
        .unwrap()
        .iter()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["t"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert!(
        !arrivals.iter().any(|t| *t > cut + 0.2 && *t < back),
        "samples arrived during the cut"
    );
    let first = arrivals
        .iter()
        .find(|t| **t >= back)
        .expect("nothing after the link came back");
    eprintln!(
        "ground sees the vehicle again {:.3} s after the link's return",
        first - back
    );
    assert!(first - back < 1.0, "{:.3} s", first - back);

    let _ = watch.kill();
    let _ = watch.wait();
    drop(router.stdin.take());
    let _ = router.wait();
}
