//! The conversions against their sources: every round trip gives back the value it
//! started from (an independent oracle: the library type it came from), and the limits
//! of the fixed-size messages are refused naming the field.

use crate::prelude::*;
use aerobat_math::{Quat, Vec3};
use aerobat_messages::*;

fn field_of(e: MessageError) -> String {
    format!("{}.{}", e.message, e.field)
}

fn planned(n_wp: usize) -> aerobat_planner::Trajectory {
    let wps: Vec<aerobat_planner::Waypoint> = (0..n_wp)
        .map(|i| aerobat_planner::Waypoint {
            position: [i as f64 * 0.5, (i % 2) as f64 * 0.3, 1.0],
            yaw_deg: Some(i as f64 * 10.0),
            ..Default::default()
        })
        .collect();
    let spec = aerobat_planner::PathSpec::from_waypoints(&wps, 9.81).unwrap();
    spec.solve(&vec![0.7; n_wp - 1]).unwrap()
}

#[test]
fn trajectory_round_trip_and_limits() {
    let t = planned(6);
    let m = Trajectory::from_planner(Header::new(5, 1), 9, 4, 1_000, &t).unwrap();
    assert_eq!(m.segment_count, 5);
    assert_eq!((m.trajectory_id, m.request_id, m.start_ns), (9, 4, 1_000));
    assert!((m.duration() - 3.5).abs() < 1e-12);
    assert_eq!(m.to_planner().unwrap(), t);

    // 64 segments fit, 65 do not.
    let t64 = planned(MAX_SEGMENTS + 1);
    assert_eq!(
        Trajectory::from_planner(Header::default(), 1, 0, 0, &t64)
            .unwrap()
            .segment_count,
        64
    );
    let t65 = planned(MAX_SEGMENTS + 2);
    let e = Trajectory::from_planner(Header::default(), 1, 0, 0, &t65).unwrap_err();
    assert_eq!(e.problem, Problem::TooMany { count: 65, max: 64 });
    assert!(e.to_string().contains("Trajectory.segments: 65 entries"), "{e}");

    // Empty, bad numbers.
    let empty = aerobat_planner::Trajectory { segments: vec![] };
    assert!(Trajectory::from_planner(Header::default(), 1, 0, 0, &empty).is_err());
    let mut bad = m;
    bad.segments[3].coeffs[2][5] = f64::NAN;
    assert_eq!(
        field_of(bad.validate().unwrap_err()),
        "Trajectory.segments[3].coeffs[2][5]"
    );
    assert!(bad.to_planner().is_err());
    let mut bad = m;
    bad.segments[1].start += 0.01;
    assert_eq!(
        field_of(bad.validate().unwrap_err()),
        "Trajectory.segments[1].start"
    );
    let mut bad = m;
    bad.segments[2].duration = 0.0;
    assert_eq!(
        field_of(bad.validate().unwrap_err()),
        "Trajectory.segments[2].duration"
    );
    let mut bad = m;
    bad.segments[7].sigma = 1.0;
    assert_eq!(field_of(bad.validate().unwrap_err()), "Trajectory.segments[7]");
    let mut bad = m;
    bad.segment_count = 65;
    assert_eq!(field_of(bad.validate().unwrap_err()), "Trajectory.segment_count");

    // A failed fill leaves the message as it was.
    let mut keep = m;
    assert!(keep.fill_from_planner(&t65).is_err());
    assert_eq!(keep, m);
}

#[test]
fn shipped_missions_round_trip() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/missions");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let mission = aerobat_planner::Mission::from_toml_str(&text).unwrap();
        let req = MissionRequest::from_mission(Header::new(1, 0), 17, &mission)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(req.request_id, 17);
        let back = req.to_mission().unwrap();
        let mut expected = mission.clone();
        expected.description = None;
        expected.vehicle = None;
        expected.waypoint_lines = vec![];
        assert_eq!(back, expected, "{}", path.display());
        n += 1;
    }
    assert!(n >= 3, "found {n} missions");
}

#[test]
fn mission_request_limits() {
    let wp = |x: f64| aerobat_planner::Waypoint {
        position: [x, 0.0, 1.0],
        ..Default::default()
    };
    let mut m = aerobat_planner::Mission {
        name: Some("too-long".into()),
        description: None,
        vehicle: None,
        timing: Default::default(),
        waypoints: (0..33).map(|i| wp(i as f64)).collect(),
        waypoint_lines: vec![],
    };
    let e = MissionRequest::from_mission(Header::default(), 1, &m).unwrap_err();
    assert_eq!(e.problem, Problem::TooMany { count: 33, max: 32 });
    m.waypoints.truncate(32);
    let r = MissionRequest::from_mission(Header::default(), 1, &m).unwrap();
    assert_eq!(r.name(), "too-long");
    m.timing.segment_times = Some(vec![1.0; 3]);
    let e = MissionRequest::from_mission(Header::default(), 1, &m).unwrap_err();
    assert_eq!(e.field, "segment_times");
    m.timing.segment_times = None;
    m.name = Some("x".repeat(64));
    assert_eq!(
        MissionRequest::from_mission(Header::default(), 1, &m)
            .unwrap_err()
            .field,
        "name"
    );

    let mut r2 = r;
    r2.waypoints[4].sigma = 2;
    assert_eq!(
        field_of(r2.validate().unwrap_err()),
        "MissionRequest.waypoints[4].sigma"
    );
    let mut r2 = r;
    r2.waypoints[0].velocity[1] = f64::NAN;
    assert_eq!(
        field_of(r2.validate().unwrap_err()),
        "MissionRequest.waypoints[0].velocity[1]"
    );
    let mut r2 = r;
    r2.waypoint_count = 1;
    assert_eq!(
        field_of(r2.validate().unwrap_err()),
        "MissionRequest.waypoint_count"
    );
    let mut r2 = r;
    r2.timing_mode = 2;
    assert_eq!(field_of(r2.validate().unwrap_err()), "MissionRequest.timing_mode");
    let mut r2 = r;
    r2.segment_times_count = 4;
    assert_eq!(
        field_of(r2.validate().unwrap_err()),
        "MissionRequest.segment_times_count"
    );
}

#[test]
fn control_and_estimator_round_trips() {
    let a = aerobat_control::AttitudeCommand {
        q_d: Quat::from_euler(0.1, -0.2, 0.3),
        omega_d: Vec3::new(1.0, 2.0, 3.0),
        f_total: -4.5,
        sigma: -1.0,
        held: true,
    };
    let m = AttitudeCommand::from_control(Header::new(10, 2), &a);
    m.validate().unwrap();
    assert_eq!(m.to_control(), a);

    let mc = aerobat_control::MotorCommand {
        thrust: [0.1, -2.0, 3.0, 1.5],
        saturated: true,
    };
    let m = MotorCommand::from_control(Header::new(10, 2), &mc, true, FAILSAFE_STALE_COMMAND);
    m.validate().unwrap();
    assert_eq!(m.to_control(), mc);
    assert_eq!((m.armed, m.failsafe), (1, FAILSAFE_STALE_COMMAND));

    let e = aerobat_estimator::Estimate {
        t: 1.5,
        pos: Vec3::new(1.0, 2.0, 3.0),
        vel: Vec3::new(0.1, 0.2, 0.3),
        q: Quat::from_euler(0.3, 0.2, 0.1),
        omega: Vec3::new(0.01, 0.02, 0.03),
        gyro_bias: Vec3::new(1e-3, 2e-3, 3e-3),
        accel_bias: Vec3::new(1e-2, 2e-2, 3e-2),
        pos_var: Vec3::new(1e-6, 2e-6, 3e-6),
        vel_var: Vec3::new(1e-5, 2e-5, 3e-5),
        att_var: Vec3::new(1e-7, 2e-7, 3e-7),
        gyro_bias_var: Vec3::new(1e-8, 2e-8, 3e-8),
        accel_bias_var: Vec3::new(1e-9, 2e-9, 3e-9),
    };
    let h = aerobat_estimator::EstimatorHealth {
        status: aerobat_estimator::Status::Coasting,
        time_since_mocap: Some(0.2),
        fused: 100,
        rejected: 3,
        consecutive_rejected: 1,
        position_std: Vec3::zeros(),
        attitude_std: Vec3::zeros(),
    };
    let m = StateEstimate::from_estimate(Header::new(s_to_ns(1.5), 1500), &e, &h);
    m.validate().unwrap();
    assert_eq!(m.to_estimate(), e);
    assert_eq!(m.status(), Some(aerobat_estimator::Status::Coasting));
    assert!(m.is_usable());
    let c = m.to_control_state();
    assert_eq!((c.pos, c.vel, c.q, c.omega), (e.pos, e.vel, e.q, e.omega));
    let none = aerobat_estimator::EstimatorHealth {
        time_since_mocap: None,
        ..h
    };
    assert_eq!(
        StateEstimate::from_estimate(Header::default(), &e, &none).time_since_mocap,
        -1.0
    );

    let s = aerobat_sensors::ImuSample {
        t: 0.25,
        gyro: Vec3::new(0.1, 0.2, 0.3),
        accel: Vec3::new(0.0, 0.0, 9.81),
    };
    let m = Imu::from_sample(Header::new(s_to_ns(0.25), 250), &s);
    assert_eq!(m.to_sample(), s);
    let f = aerobat_sensors::MocapSample {
        t: 0.24,
        pos: Vec3::new(1.0, 0.0, 1.0),
        q: Quat::from_yaw(0.5),
    };
    let m = MocapPose::from_sample(Header::new(s_to_ns(0.25), 25), &f);
    m.validate().unwrap();
    assert_eq!(m.to_sample(), f);

    let p = aerobat_model::PlantState {
        t: 0.5,
        pos: Vec3::new(0.0, 0.0, 1.0),
        vel: Vec3::new(0.0, 0.0, 0.5),
        q: Quat::from_yaw(1.0),
        omega: Vec3::new(0.0, 0.1, 0.0),
        thrust: [1.4, 1.5, 1.4, 1.5],
    };
    let m = SimTruth::from_plant(Header::new(s_to_ns(0.5), 500), &p, false);
    m.validate().unwrap();
    assert_eq!(m.to_plant(), p);
}
