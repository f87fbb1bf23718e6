use crate::schema::{self, PlacedField};
use crate::*;
use aerobat_math::{Quat, Vec3};
use std::collections::HashSet;

/// The Rust layout of `T` as placed fields, to compare with the schema's.
fn rust_layout<T: Fields>() -> Vec<PlacedField> {
    T::fields()
        .into_iter()
        .map(|f| PlacedField {
            name: f.name.to_string(),
            ros_type: f.ros_type,
            offset: f.offset,
            size: f.size,
        })
        .collect()
}

/// No implicit padding: the field sizes add up to the struct size and the fields tile it.
fn assert_no_padding<T: Fields>() {
    let fields = T::fields();
    let mut end = 0;
    for f in &fields {
        assert_eq!(f.offset, end, "{}: gap before field {}", T::ROS_NAME, f.name);
        end = f.offset + f.size;
    }
    assert_eq!(
        end,
        core::mem::size_of::<T>(),
        "{}: trailing padding",
        T::ROS_NAME
    );
}

/// The schema of `T`'s topic describes exactly `T`, nested types included.
fn check_topic<T: BusMessage + Fields>() {
    let topic = T::TOPIC;
    let s = schema::parse(topic.schema).unwrap_or_else(|e| panic!("{}: {e}", topic.service));
    assert_eq!(
        s.layout().unwrap(),
        rust_layout::<T>(),
        "{}: schema vs struct",
        topic.service
    );
    assert_eq!(
        s.cdr_size().unwrap(),
        core::mem::size_of::<T>(),
        "{}: CDR size",
        topic.service
    );
    assert_eq!(topic.size, core::mem::size_of::<T>());
    assert_no_padding::<T>();
    assert_eq!(core::mem::align_of::<T>(), 8, "{}: 8-byte aligned", topic.service);
    // SAFETY: type_name only returns a static string.
    let name = unsafe { <T as ZeroCopySend>::type_name() };
    assert_eq!(name, topic.type_name, "{}: #[type_name] vs table", topic.service);
    assert_eq!(topic.schema_name, format!("aerobat_msgs/msg/{}", T::ROS_NAME));
    assert!(
        topic.schema.starts_with(&format!("# {}:", topic.type_name)),
        "{}: the schema's first line names the type",
        topic.service
    );
    // Every nested definition is one of ours and matches its Rust type.
    for d in &s.deps {
        let placed = s.layout_of(&d.name).unwrap();
        let rust = match d.name.as_str() {
            "aerobat_msgs/Header" => {
                assert_no_padding::<Header>();
                rust_layout::<Header>()
            }
            "aerobat_msgs/TrajectorySegment" => {
                assert_no_padding::<TrajectorySegment>();
                rust_layout::<TrajectorySegment>()
            }
            "aerobat_msgs/MissionWaypoint" => {
                assert_no_padding::<MissionWaypoint>();
                rust_layout::<MissionWaypoint>()
            }
            other => panic!("{}: unknown nested type {other}", topic.service),
        };
        assert_eq!(placed, rust, "{}: nested {}", topic.service, d.name);
    }
    // Every nested type a field uses is defined.
    for f in &s.main.fields {
        if f.element.contains('/') {
            assert!(
                s.dep(&f.element).is_some(),
                "{}: {} undefined",
                topic.service,
                f.element
            );
        }
    }
    assert_eq!(s.main.fields[0].name, "header");
    assert_eq!(s.main.fields[0].element, "aerobat_msgs/Header");
    assert_eq!(core::mem::offset_of!(Header, stamp_ns), 0);
}

macro_rules! all_types {
    ($m:ident) => {
        $m::<Imu>();
        $m::<MocapPose>();
        $m::<SimTruth>();
        $m::<StateEstimate>();
        $m::<Trajectory>();
        $m::<MissionRequest>();
        $m::<PlanStatus>();
        $m::<AttitudeCommand>();
        $m::<MotorCommand>();
        $m::<ServiceHealth>();
        $m::<AutopilotStatus>();
        $m::<AutopilotState>();
    };
}

#[test]
fn every_schema_matches_its_struct() {
    all_types!(check_topic);
}

#[test]
fn every_topic_has_a_type() {
    let mut seen = HashSet::new();
    fn note<T: BusMessage>(seen: &mut HashSet<&'static str>) {
        seen.insert(T::TOPIC.service);
    }
    note::<Imu>(&mut seen);
    note::<MocapPose>(&mut seen);
    note::<SimTruth>(&mut seen);
    note::<StateEstimate>(&mut seen);
    note::<Trajectory>(&mut seen);
    note::<MissionRequest>(&mut seen);
    note::<PlanStatus>(&mut seen);
    note::<AttitudeCommand>(&mut seen);
    note::<MotorCommand>(&mut seen);
    note::<ServiceHealth>(&mut seen);
    note::<AutopilotStatus>(&mut seen);
    note::<AutopilotState>(&mut seen);
    let all: HashSet<_> = TOPICS.iter().map(|t| t.service).collect();
    assert_eq!(seen, all);
}

#[test]
fn names_are_unique_versioned_and_valid() {
    let mut services = HashSet::new();
    let mut types = HashSet::new();
    let mut schemas = HashSet::new();
    for t in TOPICS {
        assert!(services.insert(t.service), "duplicate service {}", t.service);
        assert!(types.insert(t.type_name), "duplicate type {}", t.type_name);
        assert!(
            schemas.insert(t.schema_name),
            "duplicate schema {}",
            t.schema_name
        );
        assert!(t.service.starts_with("aerobat/"), "{}", t.service);
        assert!(
            t.service
                .chars()
                .all(|c| c.is_ascii_lowercase() || c == '/' || c == '_'),
            "{}",
            t.service
        );
        // "aerobat::NameV<digits>"
        let rest = t.type_name.strip_prefix("aerobat::").expect("aerobat:: prefix");
        let v = rest.rfind('V').expect("a version suffix V<n>");
        assert!(
            v > 0 && rest[v + 1..].parse::<u32>().is_ok(),
            "{}: version",
            t.type_name
        );
        assert_eq!(topic_by_service(t.service), Some(t));
        assert_eq!(topic_by_type_name(t.type_name), Some(t));
    }
}

#[test]
fn qos_fits_recorder_and_replay() {
    for t in TOPICS {
        let q = &t.qos;
        assert!(q.subscriber_buffer >= q.history.max(1), "{}", t.service);
        // A subscriber that drains every 100 ms loses nothing at the nominal rate.
        assert!(q.subscriber_buffer as f64 >= 0.1 * t.rate_hz, "{}", t.service);
        assert!(q.max_publishers >= 2, "{}: live + replay", t.service);
        assert!(
            q.max_subscribers >= 4,
            "{}: consumers + recorder + status",
            t.service
        );
        assert!(
            q.max_nodes >= q.max_publishers + q.max_subscribers,
            "{}",
            t.service
        );
        assert!(q.max_loaned >= 1 && q.max_borrowed >= 1);
    }
    assert_eq!(
        Trajectory::TOPIC.qos.history,
        1,
        "a late controller gets the plan"
    );
    assert_eq!(
        MissionRequest::TOPIC.qos.history,
        0,
        "no stale commands after a restart"
    );
}

#[test]
fn schema_parser_refuses_what_is_not_fixed_size() {
    for (text, what) in [
        ("string name\n", "strings"),
        ("float64[] x\n", "fixed arrays"),
        ("float64[<=3] x\n", "fixed arrays"),
        ("uint8 A=1\n", "constants"),
        ("foo x\n", "unknown type"),
        ("float64 X\n", "invalid field name"),
        ("float64 x\nfloat64 x\n", "duplicate"),
        ("float64 x\n====\nnot a msg line\n", "MSG"),
    ] {
        let e = schema::parse(text).expect_err(text);
        assert!(e.to_string().contains(what), "{text:?}: {e}");
    }
    // CDR alignment: a uint8 then a float64 leaves 7 bytes of alignment.
    let s = schema::parse("uint8 a\nfloat64 b\n").unwrap();
    assert_eq!(s.layout().unwrap()[1].offset, 8);
    assert_eq!(s.cdr_size().unwrap(), 16);
    // Nested structs add no padding of their own.
    let s = schema::parse("uint8 a\np/B b\nuint8 c\n====\nMSG: p/B\nuint8 x\nuint16 y\n").unwrap();
    let l = s.layout().unwrap();
    assert_eq!((l[1].offset, l[1].size, l[2].offset), (1, 3, 4));
}

#[test]
fn ros_types_flatten_nested_arrays() {
    assert_eq!(<[[f64; 10]; 4]>::ros_type(), "float64[40]");
    assert_eq!(
        <[TrajectorySegment; 64]>::ros_type(),
        "aerobat_msgs/TrajectorySegment[64]"
    );
    assert_eq!(<[u8; 128]>::ros_type(), "uint8[128]");
}

#[test]
fn cdr_bytes_are_the_payload_bytes() {
    // An independent little-endian CDR encoding of an Imu by hand equals the raw bytes.
    let m = Imu {
        header: Header::new(123_456_789, 42),
        gyro: [0.1, -0.2, 0.3],
        accel: [0.0, 0.5, 9.81],
    };
    let mut cdr = Vec::new();
    cdr.extend_from_slice(&123_456_789u64.to_le_bytes());
    cdr.extend_from_slice(&42u64.to_le_bytes());
    for v in m.gyro.iter().chain(&m.accel) {
        cdr.extend_from_slice(&v.to_le_bytes());
    }
    // SAFETY: Imu is repr(C) plain data without padding (checked above).
    let raw =
        unsafe { core::slice::from_raw_parts(&m as *const Imu as *const u8, core::mem::size_of::<Imu>()) };
    assert_eq!(raw, &cdr[..]);
}

// ---------------------------------------------------------------------------------------
// Validation

fn field_of(e: MessageError) -> String {
    format!("{}.{}", e.message, e.field)
}

#[test]
fn validate_names_the_field() {
    let h = Header::new(1_000_000, 7);
    let mut imu = Imu::new(h, &Vec3::new(0.1, 0.2, 0.3), &Vec3::new(0.0, 0.0, 9.81));
    imu.validate().unwrap();
    imu.accel[2] = f64::NAN;
    let e = imu.validate().unwrap_err();
    assert_eq!(field_of(e.clone()), "Imu.accel[2]");
    assert!(e.to_string().contains("Imu.accel[2]: not finite"), "{e}");

    let mut mocap = MocapPose::new(h, 900_000, &Vec3::new(1.0, 2.0, 3.0), &Quat::IDENTITY);
    mocap.validate().unwrap();
    mocap.q = [0.5, 0.0, 0.0, 0.0];
    assert_eq!(field_of(mocap.validate().unwrap_err()), "MocapPose.q");
    mocap.q = Quat::IDENTITY.to_array();
    mocap.measured_ns = 2_000_000;
    assert_eq!(field_of(mocap.validate().unwrap_err()), "MocapPose.measured_ns");

    let mut att = AttitudeCommand {
        header: h,
        q_d: [1.0, 0.0, 0.0, 0.0],
        sigma: 1.0,
        f_total: 5.7,
        ..Default::default()
    };
    att.validate().unwrap();
    att.sigma = 0.5;
    assert_eq!(field_of(att.validate().unwrap_err()), "AttitudeCommand.sigma");
    att.sigma = -1.0;
    att.f_total = f64::INFINITY;
    assert_eq!(field_of(att.validate().unwrap_err()), "AttitudeCommand.f_total");
    att.f_total = 1.0;
    att.held = 2;
    assert_eq!(field_of(att.validate().unwrap_err()), "AttitudeCommand.held");

    let mut motor = MotorCommand {
        header: h,
        thrust: [1.0; 4],
        armed: 1,
        ..Default::default()
    };
    motor.validate().unwrap();
    motor.failsafe = 9;
    assert_eq!(field_of(motor.validate().unwrap_err()), "MotorCommand.failsafe");
    motor.failsafe = FAILSAFE_NONE;
    motor.thrust[3] = f64::NEG_INFINITY;
    assert_eq!(field_of(motor.validate().unwrap_err()), "MotorCommand.thrust[3]");
    motor.thrust[3] = 0.0;
    motor.pad[0] = 1;
    assert_eq!(field_of(motor.validate().unwrap_err()), "MotorCommand.pad");

    let mut est = StateEstimate {
        header: h,
        q: [1.0, 0.0, 0.0, 0.0],
        status: ESTIMATE_OK,
        time_since_mocap: -1.0,
        ..Default::default()
    };
    est.validate().unwrap();
    est.status = 4;
    assert_eq!(field_of(est.validate().unwrap_err()), "StateEstimate.status");
    est.status = ESTIMATE_COASTING;
    est.pos_var[1] = -1e-3;
    assert_eq!(field_of(est.validate().unwrap_err()), "StateEstimate.pos_var[1]");
    est.pos_var[1] = 0.0;
    est.time_since_mocap = -0.5;
    assert_eq!(
        field_of(est.validate().unwrap_err()),
        "StateEstimate.time_since_mocap"
    );

    let mut truth = SimTruth {
        header: h,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    truth.validate().unwrap();
    truth.landed = 3;
    assert_eq!(field_of(truth.validate().unwrap_err()), "SimTruth.landed");

    let mut health = ServiceHealth {
        header: h,
        service_id: SERVICE_BRIDGE,
        status: HEALTH_OK,
        rate_hz: 1000.0,
        last_input_age: 0.001,
        ..Default::default()
    };
    health.validate().unwrap();
    assert_eq!(health.service_name(), Some("bridge"));
    health.service_id = 0;
    assert_eq!(
        field_of(health.validate().unwrap_err()),
        "ServiceHealth.service_id"
    );
    health.service_id = SERVICE_SIM;
    health.status = 6;
    assert_eq!(field_of(health.validate().unwrap_err()), "ServiceHealth.status");
    health.status = HEALTH_OK;
    health.rate_hz = f64::NAN;
    assert_eq!(field_of(health.validate().unwrap_err()), "ServiceHealth.rate_hz");

    let mut ps = PlanStatus::new(h, 3, PLAN_INFEASIBLE, 0, 0.0, 0, "motor 2 exceeds f_max = 3 N");
    ps.validate().unwrap();
    assert_eq!(ps.reason(), "motor 2 exceeds f_max = 3 N");
    ps.status = 5;
    assert_eq!(field_of(ps.validate().unwrap_err()), "PlanStatus.status");
    ps.status = PLAN_OK;
    ps.reason[100] = b'x';
    assert_eq!(field_of(ps.validate().unwrap_err()), "PlanStatus.reason");
    ps.reason = [0; REASON_LEN];
    ps.reason[0] = 0xff;
    assert_eq!(field_of(ps.validate().unwrap_err()), "PlanStatus.reason");
}

#[test]
fn default_messages_are_all_zero_bytes() {
    // The bus zero-fills loaned samples in place: all-zero must equal Default (apart from
    // the quaternion, whose zero is simply invalid until written).
    fn zero<T: BusMessage + Default + PartialEq>() {
        let d = T::default();
        // SAFETY: plain data without padding (checked in every_schema_matches_its_struct).
        let raw =
            unsafe { core::slice::from_raw_parts(&d as *const T as *const u8, core::mem::size_of::<T>()) };
        assert!(raw.iter().all(|b| *b == 0), "{}", T::TOPIC.service);
    }
    all_types!(zero);
}

#[test]
fn plan_status_reason_is_cut_at_a_char_boundary() {
    let long = "é".repeat(100); // 200 bytes
    let ps = PlanStatus::new(Header::default(), 1, PLAN_FAILED, 0, 0.0, 0, &long);
    assert_eq!(ps.reason().len(), 126);
    assert!(ps.reason[126..].iter().all(|b| *b == 0));
    ps.validate().unwrap();
}

// ---------------------------------------------------------------------------------------
// Conversions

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

#[test]
fn stamps_convert() {
    assert_eq!(s_to_ns(1.5), 1_500_000_000);
    assert_eq!(s_to_ns(-1.0), 0);
    assert_eq!(s_to_ns(f64::NAN), 0);
    assert_eq!(s_to_ns(1e30), u64::MAX);
    assert_eq!(ns_to_s(250_000_000), 0.25);
    for k in [0u64, 1, 999, 1_000_000, 123_456_789_012] {
        assert_eq!(s_to_ns(ns_to_s(k)), k);
    }
}

#[test]
fn fields_of_every_topic_span_its_payload() {
    // GIVEN every topic WHEN its fields are listed by name THEN they end at the payload's
    // size (the topic table's, an independent source) and an unknown topic has none
    for t in TOPICS {
        let f = crate::fields::of_topic(t.service).unwrap_or_else(|| panic!("{}", t.service));
        let end = f.iter().map(|x| x.offset + x.size).max().unwrap();
        assert_eq!(end, t.size, "{}", t.service);
    }
    assert!(crate::fields::of_topic("aerobat/nope").is_none());
}
