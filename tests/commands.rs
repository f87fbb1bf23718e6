//! Operator's commands on a running real-time stack, from the command line: `aerobat
//! hold` stops a traverse short and hovers, `disarm` is refused in the air, `land` lands
//! below the stop, `disarm` on the ground is done, and `disarm --force` in the air stops
//! the motors. Oracles: the simulator's true state (position, speed, ground contact) and
//! the motor commands the sim flies.

mod common;

use aerobat_bus::{Bus, BusConfig, Subscriber};
use aerobat_messages::{MotorCommand, SimTruth};
use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `aerobat ARGS --prefix PREFIX`, finished.
fn aerobat(args: &[&str], prefix: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aerobat"))
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .args(args)
        .args(["--prefix", prefix])
        .output()
        .unwrap()
}

/// The newest true state once `until` holds for it (polled every 10 ms, at most `limit`).
fn wait_truth(truth: &Subscriber<SimTruth>, limit: Duration, until: impl Fn(&SimTruth) -> bool) -> SimTruth {
    let t0 = Instant::now();
    let mut last = None;
    while t0.elapsed() < limit {
        if let Some(t) = truth.latest().unwrap() {
            if until(&t) {
                return t;
            }
            last = Some(t);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("not within {limit:?}; last true state {last:?}");
}

fn speed(t: &SimTruth) -> f64 {
    t.vel.iter().map(|v| v * v).sum::<f64>().sqrt()
}

#[test]
fn hold_stops_a_traverse_land_lands_below_it_and_disarm_is_refused_in_the_air_unless_forced() {
    // GIVEN the shipped stack in real time, waiting on the ground, flying a 4 m traverse
    // sent with `aerobat mission`
    let dir = tempfile::tempdir().unwrap();
    let cfg = common::config_with(
        &root(),
        dir.path(),
        "stack.toml",
        &[common::NO_START_MISSION, common::REALTIME],
    );
    let prefix = aerobat_bus::unique_prefix("commands");
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let bus = Bus::new(BusConfig::new("test").with_prefix(prefix.clone())).unwrap();
    let truth = bus.polled_subscriber::<SimTruth>().unwrap();
    let motors = bus.polled_subscriber::<MotorCommand>().unwrap();
    let _launch = common::launch(std::path::Path::new(&cfg), &prefix);
    wait_truth(&truth, Duration::from_secs(30), |_| true);
    let text = common::ok(aerobat(
        &["mission", "tests/missions/traverse-slow.toml"],
        &prefix,
    ));
    assert!(text.contains("planned"), "{text}");

    // WHEN the vehicle is 0.8 m into the traverse and `aerobat hold` is sent
    let moving = wait_truth(&truth, Duration::from_secs(30), |t| t.pos[0] > 0.8);
    assert!(moving.vel[0] > 0.3, "{moving:?}");
    let text = common::ok(aerobat(&["hold"], &prefix));
    assert!(text.contains("stopping, then hovering"), "{text}");
    // THEN it stops well short of the traverse's end (4 m) and hovers there: within
    // 3 cm for a second, 1 m up
    let stopped = wait_truth(&truth, Duration::from_secs(10), |t| speed(t) < 0.05);
    std::thread::sleep(Duration::from_secs(1));
    let later = truth.latest().unwrap().unwrap();
    assert!(stopped.pos[0] < 3.0, "not stopped short: {stopped:?}");
    for ax in 0..3 {
        assert!(
            (later.pos[ax] - stopped.pos[ax]).abs() < 0.03,
            "{stopped:?} -> {later:?}"
        );
    }
    assert!((later.pos[2] - 1.0).abs() < 0.1, "{later:?}");

    // WHEN disarm is asked in the air THEN it is refused (exit 1), saying how to force it
    let refused = aerobat(&["disarm"], &prefix);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{err}");
    assert!(err.contains("flying") && err.contains("force"), "{err}");

    // WHEN `aerobat land` is sent THEN the vehicle lands below where it held
    let text = common::ok(aerobat(&["land"], &prefix));
    assert!(text.contains("landing"), "{text}");
    let down = wait_truth(&truth, Duration::from_secs(20), |t| {
        t.landed == 1 && speed(t) < 0.05
    });
    for ax in 0..2 {
        assert!(
            (down.pos[ax] - later.pos[ax]).abs() < 0.1,
            "{later:?} -> {down:?}"
        );
    }
    // AND on the ground a disarm is done
    let text = common::ok(aerobat(&["disarm"], &prefix));
    assert!(text.contains("disarmed on the ground"), "{text}");

    // WHEN it takes off again and is disarmed with --force half a metre up
    common::ok(aerobat(&["mission", "config/missions/hover.toml"], &prefix));
    wait_truth(&truth, Duration::from_secs(30), |t| t.pos[2] > 0.5);
    let text = common::ok(aerobat(&["disarm", "--force"], &prefix));
    assert!(text.contains("forced"), "{text}");
    // THEN it falls to the ground, every motor disarmed at the same idle thrust from there on
    wait_truth(&truth, Duration::from_secs(5), |t| t.landed == 1);
    let _ = motors.drain(|_| {});
    std::thread::sleep(Duration::from_millis(200));
    let mut seen = 0;
    motors
        .drain(|m| {
            seen += 1;
            assert!(
                m.armed == 0 && m.thrust.iter().all(|f| *f == m.thrust[0]),
                "{m:?}"
            );
            assert!(m.thrust[0] <= 0.0, "not idle: {m:?}");
        })
        .unwrap();
    assert!(seen > 50, "{seen} motor commands in 200 ms");
}
