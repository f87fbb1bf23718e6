//! Warm restarts mid-manoeuvre: kill -9 of the estimator, the controller, the bridge or the
//! planner at the apex of the 360 deg backflip (Figs. 3-4, inverted) and at the
//! zero-thrust point of the 180 deg flip (Figs. 7-8), in real-time flights
//! (`aerobat fly --kill`). The
//! restarted service resumes from its checkpoint; the bridge rides through the gap on the
//! newest command. Oracles: the planned reference (the vehicle stays within 0.3 m of it,
//! issue 15's target), the sim truth (no crash, landed; the kill came at the intended
//! moment: inverted at the apex, no thrust at the flip's node), the supervisor (one
//! restart, warm, by the service's hot standby) and the recording (the estimates' stamps
//! never go back).
//!
//! Its own test binary: real-time flights, one at a time.

mod common;

use aerobat_messages::{SimTruth, StateEstimate};
use common::{fly_realtime, recorded};
use std::path::Path;
use std::sync::Mutex;

/// Real-time flights must not share the CPUs with each other.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Tilt of body z from inertial z, deg.
fn tilt_deg(q: [f64; 4]) -> f64 {
    let q = aerobat_math::Quat::from_array(q).normalized();
    q.body_z().z.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Flies `mission` in real time with `--kill SERVICE@WHEN`; asserts the outcome and
/// returns the sim truth at the kill.
fn fly_with_kill(dir: &Path, mission: &str, service: &str, when: &str) -> SimTruth {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tag = format!(
        "{service}-{}",
        Path::new(mission).file_stem().unwrap().to_string_lossy()
    );
    let out = dir.join(format!("{tag}.mcap"));
    let kill = format!("{service}@{when}");
    let flight = fly_realtime(mission, &out, "info", &["--kill", &kill]);
    let (run, log, s) = (flight.run, flight.log, flight.summary);
    let stderr = String::from_utf8_lossy(&run.stderr);
    // THEN fly succeeds (it exits 1 on a crash or a lost recording)
    assert!(run.status.success(), "{tag}: {stderr}\nservice log:\n{log}");
    eprintln!(
        "{tag}: tracking max {:.3} m (rms {:.3} m), failsafe episodes {}, kill {}",
        s["tracking_max_m"].as_f64().unwrap(),
        s["tracking_rms_m"].as_f64().unwrap(),
        s["failsafe_episodes"],
        s["kills"]
    );
    // AND the vehicle stayed within 0.3 m of the plan, did not crash and landed
    assert!(s["tracking_max_m"].as_f64().unwrap() <= 0.3, "{tag}: {s}");
    assert_eq!(
        (s["crashes"].as_u64(), s["landed"].as_bool()),
        (Some(0), Some(true)),
        "{tag}: {s}"
    );
    // AND the service was killed once and restarted once, warm
    assert_eq!(s["kills"].as_array().map(|k| k.len()), Some(1), "{tag}: {s}");
    assert_eq!(s["kills"][0]["service"], service);
    assert_eq!(s["restarts"], 1, "{tag}: {s}");
    let warm = log
        .lines()
        .filter(|l| l.contains("warm restart: resumed from the checkpoint"))
        .count();
    assert_eq!(warm, 1, "{tag}: no warm restart in the log:\n{log}");
    // AND its hot standby took over (`supervisor.standby`), and no process of the flight
    // (service or standby) outlived it
    assert!(
        stderr.contains("restarted (the standby took over)"),
        "{tag}: no standby took over:\n{stderr}"
    );
    let resolved = format!("{}.stack.toml", out.display());
    let left = common::processes_matching(&resolved);
    assert!(left.is_empty(), "{tag}: processes left: {left:?}");
    let rec = aerobat_recording::open(&out).expect("recording opens");
    // AND the estimates never went back in time (a restarted estimator catching up
    // publishes only the newest estimate of its burst)
    let est: Vec<StateEstimate> = recorded(&rec);
    assert!(
        est.windows(2)
            .all(|w| w[1].header.stamp_ns > w[0].header.stamp_ns),
        "{tag}: estimate stamps went back"
    );
    let at_ns = (s["kills"][0]["at_s"].as_f64().unwrap() * 1e9).round() as u64;
    let truth: Vec<SimTruth> = recorded(&rec);
    *truth
        .iter()
        .find(|t| t.header.stamp_ns >= at_ns)
        .expect("truth after the kill")
}

fn backflip_apex(service: &str) {
    let dir = tempfile::tempdir().unwrap();
    // GIVEN a real-time backflip; WHEN `service` is killed in the middle of its inverted
    // segment (segment 3 of the flight: take-off, then the mission's five)
    let t = fly_with_kill(dir.path(), "config/missions/backflip-360.toml", service, "seg3.5");
    // (THEN, above: the outcome) AND the kill came with the vehicle inverted over the apex
    assert!(tilt_deg(t.q) > 150.0, "tilt {} deg at the kill", tilt_deg(t.q));
    // (the plan's apex is 1.6 m up; the vehicle flies it about 0.2 m low there)
    assert!(t.pos[2] > 1.3, "height {} m at the kill", t.pos[2]);
}

fn flip_zero_thrust(service: &str) {
    let dir = tempfile::tempdir().unwrap();
    // GIVEN a real-time 180 deg flip; WHEN `service` is killed at the free-fall node (the
    // start of segment 2: take-off, then the mission's two)
    let t = fly_with_kill(dir.path(), "config/missions/flip-180.toml", service, "seg2");
    // AND the kill came at the apex, rolling over with (almost) no thrust
    let total: f64 = t.thrust.iter().sum();
    assert!(total.abs() < 1.0, "total thrust {total} N at the kill");
    assert!(
        (45.0..135.0).contains(&tilt_deg(t.q)),
        "tilt {} deg",
        tilt_deg(t.q)
    );
}

#[test]
fn estimator_killed_mid_manoeuvre_resumes_and_the_vehicle_flies_on() {
    backflip_apex("estimator");
    flip_zero_thrust("estimator");
}

#[test]
fn controller_killed_mid_manoeuvre_resumes_and_the_vehicle_flies_on() {
    backflip_apex("controller");
    flip_zero_thrust("controller");
}

#[test]
fn bridge_killed_mid_manoeuvre_resumes_and_the_vehicle_flies_on() {
    backflip_apex("bridge");
    flip_zero_thrust("bridge");
}

#[test]
fn planner_killed_mid_manoeuvre_resumes_and_the_vehicle_flies_on() {
    backflip_apex("planner");
    flip_zero_thrust("planner");
}
