//! `aerobat launch` with the shipped lock-step config: the start mission is flown, then
//! simulated time pauses on the ground instead of running away (about 36x real time and
//! 50 GB of recording an hour before), and a mission sent later resumes it. Oracles: the
//! planner's own trajectory (its end), the sim's pause rule (`aerobat_service_sim::pause`),
//! the sim's truth on the bus.

use aerobat_bus::{Bus, BusConfig};
use aerobat_messages::{SimTruth, Trajectory};
use std::path::PathBuf;
use std::process::Command;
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

/// The newest truth stamp (ns) and landed flag received since the last call, if any.
fn truth(sub: &aerobat_bus::Subscriber<SimTruth>) -> Option<(u64, bool)> {
    sub.latest()
        .ok()
        .flatten()
        .map(|t| (t.header.stamp_ns, t.landed != 0))
}

/// Polls until no new truth has come for `still` of wall time after at least one came
/// (or `limit` passes); the newest one.
fn wait_still(
    sub: &aerobat_bus::Subscriber<SimTruth>,
    still: Duration,
    limit: Duration,
) -> Option<(u64, bool)> {
    let t0 = Instant::now();
    let mut last: Option<((u64, bool), Instant)> = None;
    while t0.elapsed() < limit {
        match (truth(sub), last) {
            (Some(now), _) => last = Some((now, Instant::now())),
            (None, Some((newest, since))) if since.elapsed() >= still => return Some(newest),
            (None, _) => {}
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

/// The first truth above 0.5 m (within 60 s of wall time).
fn airborne(sub: &aerobat_bus::Subscriber<SimTruth>) -> Option<SimTruth> {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        if let Some(t) = sub.latest().ok().flatten().filter(|t| t.pos[2] > 0.5) {
            return Some(t);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

/// The killed sim's last truth and the restarted sim's first, told apart by the header's
/// sequence number (a new sim process counts from 0; told apart by the new process's pid
/// instead, a restart quicker than this test's poll would mix the two in one drain).
fn truths_across_a_restart(sub: &aerobat_bus::Subscriber<SimTruth>) -> Option<(SimTruth, SimTruth)> {
    let t0 = Instant::now();
    let mut last: Option<SimTruth> = None;
    while t0.elapsed() < Duration::from_secs(20) {
        let mut found = None;
        let _ = sub.drain(|t| {
            if found.is_none() {
                found = last.filter(|l| t.header.seq < l.header.seq).map(|l| (l, *t));
                last = Some(*t);
            }
        });
        if found.is_some() {
            return found;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

#[test]
fn a_lockstep_launch_pauses_once_landed_and_resumes_for_a_new_mission() {
    // GIVEN the shipped stack config (lock-step, start mission climb-1m), recording into
    // a scratch folder, launched under a fresh prefix
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("stack.toml");
    let text = std::fs::read_to_string(root().join("config/stack.toml"))
        .unwrap()
        .replace("\"vehicles/", &format!("\"{}/config/vehicles/", root().display()))
        .replace("\"missions/", &format!("\"{}/config/missions/", root().display()))
        .replace("\"../recordings\"", &format!("\"{}\"", dir.path().display()));
    std::fs::write(&cfg, text).unwrap();
    let prefix = aerobat_bus::unique_prefix("launch");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let bus = Bus::new(BusConfig::new("test").with_prefix(prefix.clone())).unwrap();
    let truths = bus.polled_subscriber::<SimTruth>().unwrap();
    let plans = bus.polled_subscriber::<Trajectory>().unwrap();
    // (stopped if an assertion fails: no stack left running)
    let mut launch = common::launch(&cfg, &prefix);
    // WHEN the start mission has been flown and simulated time stands still
    let stopped = wait_still(&truths, Duration::from_secs(2), Duration::from_secs(120));
    let mut end_ns = None;
    let _ = plans.drain(|t| end_ns = Some(t.start_ns + (t.duration() * 1e9) as u64));
    let (t, landed) = stopped.expect("simulated time never paused");
    let end = end_ns.expect("the start mission was planned");
    // THEN it stopped landed, within a step or two of the rule's instant: the plan's end
    // plus the settle time (the last truth published is that of the step before)
    let want = end + (aerobat_service_sim::pause::SETTLE_S * 1e9) as u64;
    assert!(landed, "paused in the air at {t} ns");
    assert!(
        t + 2_000_000 >= want && t <= want + 5_000_000,
        "paused at {:.3} s, the rule says {:.3} s",
        t as f64 * 1e-9,
        want as f64 * 1e-9
    );
    // WHEN a mission is sent to the paused stack
    let m = aerobat()
        .args(["mission", "config/missions/hover.toml", "--prefix", &prefix])
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    // AND the sim is killed once the vehicle is up
    airborne(&truths).expect("the second mission never took off");
    let sim = common::pid_of("sim", &cfg.display().to_string()).expect("the sim runs");
    assert!(Command::new("kill")
        .args(["-9", &sim.to_string()])
        .status()
        .unwrap()
        .success());
    // THEN the restarted sim resumes the world where the killed one left it (lock-step:
    // the world waited), in the air, not on the ground at t = 0: its first truth is the
    // step after the killed sim's last (a few at most), within 1 cm
    let (before, after) = truths_across_a_restart(&truths).expect("no truth across the restart");
    let moved = (0..3)
        .map(|i| (after.pos[i] - before.pos[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    let dt = after.header.stamp_ns as i64 - before.header.stamp_ns as i64;
    eprintln!("sim restarted: {dt} ns and {moved:.2e} m after the killed sim's last truth");
    assert!(
        (1..=5_000_000).contains(&dt) && after.landed == 0 && moved < 0.01,
        "the killed sim's last truth {before:?}, the restarted one's first {after:?}"
    );
    // AND simulated time goes on: the new flight is flown and it pauses again after it
    let again = wait_still(&truths, Duration::from_secs(2), Duration::from_secs(120));
    let mut end2 = None;
    let _ = plans.drain(|t| end2 = Some(t.start_ns + (t.duration() * 1e9) as u64));
    let (t2, landed2) = again.expect("simulated time never paused after the second mission");
    let end2 = end2.expect("the second mission was planned");
    assert!(end2 > t, "the new plan ends after the pause");
    assert!(landed2 && t2 + 2_000_000 >= end2 + (aerobat_service_sim::pause::SETTLE_S * 1e9) as u64);
    // AND the stack stops cleanly
    let _ = Command::new("kill")
        .args(["-TERM", &launch.0.id().to_string()])
        .status();
    assert!(launch.0.wait().unwrap().success());
}
