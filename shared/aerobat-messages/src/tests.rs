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
        $m::<VehicleCommand>();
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
    note::<VehicleCommand>(&mut seen);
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

#[test]
fn the_typed_dispatch_visits_every_topic_once_in_table_order_with_its_type() {
    // GIVEN a visitor that notes each type's topic, size and type name
    #[derive(Default)]
    struct Seen(Vec<(&'static str, usize, &'static str)>);
    impl TypeVisitor for Seen {
        fn visit<T: BusMessage + crate::Fields>(&mut self) {
            self.0.push((
                T::TOPIC.service,
                core::mem::size_of::<T>(),
                core::any::type_name::<T>(),
            ));
        }
    }
    // WHEN every type is visited
    let mut all = Seen::default();
    for_each_type(&mut all);
    // THEN each topic of the table comes once, in its order, with a type of its size
    // (the table's sizes are written independently, with size_of of each named type)
    let table: Vec<(&str, usize)> = TOPICS.iter().map(|t| (t.service, t.size)).collect();
    let seen: Vec<(&str, usize)> = all.0.iter().map(|(s, n, _)| (*s, *n)).collect();
    assert_eq!(seen, table);
    // AND a topic visited by name gets the same type; an unknown name none
    for (service, _, type_name) in &all.0 {
        let mut one = Seen::default();
        assert!(visit_topic(service, &mut one));
        assert_eq!(one.0.len(), 1);
        assert_eq!(one.0[0].2, *type_name);
    }
    assert!(!visit_topic("aerobat/nope", &mut Seen::default()));
}
