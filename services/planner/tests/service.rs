//! The planner service as a process: the start mission's plan reaches a subscriber that
//! connects after it was published (history 1), a request on the bus is answered, and
//! SIGTERM ends the process cleanly.

use aerobat_bus::{unique_prefix, Bus, BusConfig, Subscriber};
use aerobat_convert::prelude::*;
use aerobat_messages::{BusMessage, Header, MissionRequest, PlanStatus, Trajectory, PLAN_INVALID, PLAN_OK};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The newest sample of `sub` satisfying `f`, waiting (on the listener, no polling) at
/// most `limit` of wall time: a bound against a hung test, not a timed assertion.
fn wait<T: BusMessage>(sub: &Subscriber<T>, limit: Duration, f: impl Fn(&T) -> bool) -> Option<T> {
    let end = Instant::now() + limit;
    loop {
        let mut found = None;
        sub.drain(|m| {
            if f(m) {
                found = Some(*m);
            }
        })
        .unwrap();
        if found.is_some() {
            return found;
        }
        let now = Instant::now();
        if now >= end {
            return None;
        }
        sub.wait((end - now).min(Duration::from_millis(200))).unwrap();
    }
}

#[test]
fn the_service_plans_the_start_mission_for_late_subscribers_and_answers_requests() {
    // GIVEN a stack config with the Fig. 2 start mission and a planner process
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = std::env::temp_dir().join(unique_prefix("plannersvc"));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("stack.toml");
    std::fs::write(
        &cfg,
        format!(
            "[stack]\nvehicle = \"{}\"\nmission = \"{}\"\nrecordings = \"{}\"\n",
            root.join("config/vehicles/acl-variable-pitch.toml").display(),
            root.join("config/missions/fig2-free-fall-inversion.toml")
                .display(),
            dir.join("rec").display()
        ),
    )
    .unwrap();
    let prefix = unique_prefix("plannersvc");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let mut child = Command::new(env!("CARGO_BIN_EXE_aerobat-planner"))
        .arg("--config")
        .arg(&cfg)
        .arg("--prefix")
        .arg(&prefix)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let bus = Bus::new(BusConfig::new("plannertest").with_prefix(prefix)).unwrap();
    let requests = bus.publisher::<MissionRequest>().unwrap();
    let statuses = bus.subscriber::<PlanStatus>().unwrap();
    let limit = Duration::from_secs(20);

    // WHEN the test subscribes
    // THEN it gets the plan of request 0: trajectory 1 starting at plan_delay, status OK
    let st = wait(&statuses, limit, |s| s.request_id == 0).expect("status of request 0");
    assert_eq!(st.status, PLAN_OK, "{}", st.reason());
    // AND a trajectory subscriber opened after the status arrived (surely late: the
    // trajectory is published before the status) still gets trajectory 1 (history 1)
    let trajectories = bus.subscriber::<Trajectory>().unwrap();
    let tr = wait(&trajectories, limit, |t| t.trajectory_id == 1).expect("trajectory 1");
    assert_eq!(tr.start_ns, 500_000_000);
    assert_eq!(tr.segment_count, st.segment_count);
    assert_eq!(tr.validate(), Ok(()));

    // AND a request with a NaN sent on the bus is refused, naming the field
    let m = aerobat_nodes::config::load_mission(&root.join("config/missions/climb-1m.toml")).unwrap();
    let mut req = MissionRequest::from_mission(Header::new(1_000_000_000, 0), 42, &m).unwrap();
    req.waypoints[1].position[0] = f64::NAN;
    let answered = {
        let end = Instant::now() + limit;
        let mut got = None;
        while got.is_none() && Instant::now() < end {
            requests.publish(&req).unwrap();
            got = wait(&statuses, Duration::from_millis(500), |s| s.request_id == 42);
        }
        got
    };
    let st = answered.expect("status of request 42");
    assert_eq!(st.status, PLAN_INVALID);
    assert!(
        st.reason().contains("waypoints[1].position[0]"),
        "{}",
        st.reason()
    );

    // AND SIGTERM ends it with success
    let ok = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(ok.success());
    let code = child.wait().unwrap();
    assert!(code.success(), "{code:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
