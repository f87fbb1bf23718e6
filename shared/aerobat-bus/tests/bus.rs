//! The bus in one process: round trips of every message type, version refusal,
//! isolation by prefix, the event loop (notifications, timers, deadlines, no spinning),
//! history, restart, QoS and the shipped config. Every test has its own prefix.

use aerobat_bus::iceoryx2;
use aerobat_bus::{Bus, BusConfig, BusError, Control, EventLoop, Exit, Wake};
use aerobat_convert::prelude::*;
use aerobat_math::{Quat, Vec3};
use aerobat_messages::*;
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn bus(tag: &str) -> Bus {
    Bus::new(BusConfig::isolated(tag)).expect("bus")
}

fn bus_on(prefix: &str, node: &str) -> Bus {
    Bus::new(BusConfig::new(node).with_prefix(prefix)).expect("bus")
}

fn trajectory(n_wp: usize) -> aerobat_planner::Trajectory {
    let wps: Vec<aerobat_planner::Waypoint> = (0..n_wp)
        .map(|i| aerobat_planner::Waypoint {
            position: [i as f64 * 0.4, 0.1 * i as f64, 1.0 + 0.05 * i as f64],
            ..Default::default()
        })
        .collect();
    aerobat_planner::PathSpec::from_waypoints(&wps, 9.81)
        .unwrap()
        .solve(&vec![0.6; n_wp - 1])
        .unwrap()
}

fn mission() -> aerobat_planner::Mission {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/missions/fig2-free-fall-inversion.toml"
    ))
    .unwrap();
    aerobat_planner::Mission::from_toml_str(&text).unwrap()
}

fn round_trip<T: BusMessage + PartialEq>(bus: &Bus, msg: T) {
    msg.validate()
        .unwrap_or_else(|e| panic!("sample for {} invalid: {e}", T::TOPIC.service));
    let publisher = bus.publisher::<T>().unwrap();
    let subscriber = bus.subscriber::<T>().unwrap();
    assert_eq!(
        publisher.publish(&msg).unwrap(),
        1,
        "{}: delivered to one subscriber",
        T::TOPIC.service
    );
    let mut got = vec![];
    assert_eq!(subscriber.drain(|m| got.push(*m)).unwrap(), 1);
    assert_eq!(got, vec![msg], "{}", T::TOPIC.service);
    assert_eq!(subscriber.receive().unwrap(), None);
}

#[test]
fn every_message_type_round_trips() {
    let bus = bus("roundtrip");
    let h = Header::new(1_234_567_890, 41);
    round_trip(
        &bus,
        Imu::new(h, &Vec3::new(0.1, -0.2, 0.3), &Vec3::new(0.01, 0.02, 9.81)),
    );
    round_trip(
        &bus,
        MocapPose::new(h, 1_224_567_890, &Vec3::new(1.0, 2.0, 3.0), &Quat::from_yaw(0.7)),
    );
    round_trip(
        &bus,
        SimTruth {
            header: h,
            pos: [1.0, 2.0, 3.0],
            vel: [0.1, 0.2, 0.3],
            q: Quat::from_euler(0.1, 0.2, 0.3).to_array(),
            omega: [0.5, 0.6, 0.7],
            thrust: [1.1, 1.2, 1.3, 1.4],
            landed: 1,
            pad: [0; 7],
        },
    );
    round_trip(
        &bus,
        StateEstimate {
            header: h,
            pos: [1.0, 2.0, 3.0],
            vel: [0.1, 0.2, 0.3],
            q: Quat::from_euler(0.3, 0.2, 0.1).to_array(),
            omega: [0.01, 0.02, 0.03],
            gyro_bias: [1e-3; 3],
            accel_bias: [1e-2; 3],
            pos_var: [1e-6; 3],
            vel_var: [1e-5; 3],
            att_var: [1e-7; 3],
            gyro_bias_var: [1e-8; 3],
            accel_bias_var: [1e-9; 3],
            time_since_mocap: 0.004,
            fused: 10,
            rejected: 1,
            consecutive_rejected: 0,
            status: ESTIMATE_OK,
            pad: [0; 3],
        },
    );
    round_trip(
        &bus,
        Trajectory::from_planner(h, 7, 3, 5_000_000_000, &trajectory(9)).unwrap(),
    );
    round_trip(&bus, MissionRequest::from_mission(h, 3, &mission()).unwrap());
    round_trip(&bus, PlanStatus::new(h, 3, PLAN_OK, 7, 1.04, 2, ""));
    round_trip(
        &bus,
        AttitudeCommand::from_control(
            h,
            &aerobat_control::AttitudeCommand {
                q_d: Quat::from_euler(0.0, 0.5, 1.0),
                omega_d: Vec3::new(0.0, 3.0, 0.0),
                f_total: -5.7,
                sigma: -1.0,
                held: false,
            },
        ),
    );
    round_trip(
        &bus,
        MotorCommand {
            header: h,
            thrust: [1.4, 1.5, 1.4, 1.5],
            armed: 1,
            saturated: 0,
            failsafe: 0,
            pad: [0; 5],
        },
    );
    round_trip(
        &bus,
        ServiceHealth {
            header: h,
            rate_hz: 999.8,
            last_input_age: 0.001,
            published: 100,
            received: 200,
            rejected: 0,
            errors: 0,
            pid: std::process::id(),
            service_id: SERVICE_ESTIMATOR,
            status: HEALTH_OK,
            pad: [0; 7],
        },
    );
}

/// A test-only payload with `Imu`'s layout but the next version's name, on Imu's service.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("aerobat::ImuV2")]
struct ImuV2 {
    header: Header,
    gyro: [f64; 3],
    accel: [f64; 3],
}

static IMU_V2_TOPIC: Topic = Topic {
    type_name: "aerobat::ImuV2",
    ..TOPICS[0]
};

// SAFETY: same layout rules as the crate's messages (repr(C), f64/u64 only, no padding).
unsafe impl BusMessage for ImuV2 {
    const TOPIC: &'static Topic = &IMU_V2_TOPIC;
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn validate(&self) -> Result<(), MessageError> {
        Ok(())
    }
}

#[test]
fn another_version_is_refused_at_open() {
    assert_eq!(IMU_V2_TOPIC.service, Imu::TOPIC.service);
    assert_eq!(core::mem::size_of::<ImuV2>(), core::mem::size_of::<Imu>());
    let bus = bus("version");
    let _publisher = bus.publisher::<Imu>().unwrap();
    let err = bus.subscriber::<ImuV2>().unwrap_err();
    match &err {
        BusError::IncompatibleType {
            service,
            ours,
            theirs,
        } => {
            assert_eq!(service, "aerobat/imu");
            assert!(ours.starts_with("aerobat::ImuV2 (64 bytes"), "{ours}");
            assert!(theirs.starts_with("aerobat::ImuV1 (64 bytes"), "{theirs}");
        }
        other => panic!("expected IncompatibleType, got {other:?}"),
    }
    let text = err.to_string();
    assert!(
        text.contains("aerobat/imu") && text.contains("aerobat::ImuV2") && text.contains("aerobat::ImuV1"),
        "{text}"
    );
    // And the other way round: a V2 stack refuses a V1 publisher.
    let bus2 = self::bus("version2");
    let _v2 = bus2.publisher::<ImuV2>().unwrap();
    assert!(matches!(
        bus2.publisher::<Imu>(),
        Err(BusError::IncompatibleType { .. })
    ));
}

#[test]
fn different_prefixes_do_not_see_each_other() {
    let a = bus("isoa");
    let b = bus("isob");
    assert_ne!(a.prefix(), b.prefix());
    let pub_a = a.publisher::<Imu>().unwrap();
    let sub_a = a.subscriber::<Imu>().unwrap();
    let sub_b = b.subscriber::<Imu>().unwrap();
    let pub_b = b.publisher::<Imu>().unwrap();
    let msg = Imu {
        header: Header::new(1, 0),
        ..Default::default()
    };
    assert_eq!(pub_a.publish(&msg).unwrap(), 1, "only a's subscriber");
    assert_eq!(sub_a.receive().unwrap(), Some(msg));
    assert_eq!(sub_b.receive().unwrap(), None);
    assert!(
        !sub_b.wait(Duration::from_millis(20)).unwrap(),
        "b's listener not woken by a"
    );
    let msg_b = Imu {
        header: Header::new(2, 0),
        ..Default::default()
    };
    assert_eq!(pub_b.publish(&msg_b).unwrap(), 1);
    assert_eq!(sub_b.receive().unwrap(), Some(msg_b));
    assert_eq!(sub_a.receive().unwrap(), None);
}

#[test]
fn event_loop_wakes_on_a_notification_from_another_thread() {
    let b = bus("wake");
    let prefix = b.prefix().to_string();
    let sub = b.subscriber::<Imu>().unwrap();
    let (ready_tx, ready_rx) = mpsc::channel();
    let publisher = std::thread::spawn(move || {
        let bus = bus_on(&prefix, "publisher");
        let p = bus.publisher::<Imu>().unwrap();
        ready_rx.recv().unwrap();
        std::thread::sleep(Duration::from_millis(100));
        p.publish(&Imu {
            header: Header::new(99, 0),
            ..Default::default()
        })
        .unwrap();
        // Keep the publisher alive until the subscriber has read.
        std::thread::sleep(Duration::from_millis(300));
    });
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let token = lp.on_message(&sub).unwrap();
    ready_tx.send(()).unwrap();
    let start = Instant::now();
    let mut got = vec![];
    // Only the notification is attached: with a 10 s timeout, only the event can end the
    // wait early.
    let exit = lp
        .run_once(Duration::from_secs(10), |w| {
            assert_eq!(w, Wake::Message(token));
            sub.drain(|m| got.push(m.header.stamp_ns)).unwrap();
            Control::Continue
        })
        .unwrap();
    let waited = start.elapsed();
    assert_eq!(exit, Exit::Handled);
    assert_eq!(got, vec![99]);
    assert!(
        waited >= Duration::from_millis(90) && waited < Duration::from_secs(5),
        "{waited:?}"
    );
    publisher.join().unwrap();
}

/// CPU time of the calling thread, in clock ticks (utime + stime).
fn thread_cpu_ticks() -> u64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // fields 14 and 15 of stat (1-based), i.e. 11 and 12 after "pid (comm) ".
    f[11].parse::<u64>().unwrap() + f[12].parse::<u64>().unwrap()
}

#[test]
fn a_drained_notification_does_not_fire_again_and_idle_does_not_spin() {
    let b = bus("nospin");
    let p = b.publisher::<MotorCommand>().unwrap();
    let sub = b.subscriber::<MotorCommand>().unwrap();
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    let t = lp.on_message(&sub).unwrap();
    // The timer's grid starts when it is attached: take the start before it, so a
    // slow machine between attaching and running cannot make the 400 ms look short.
    let start = Instant::now();
    let stop = lp.every(Duration::from_millis(400)).unwrap();
    p.publish(&MotorCommand::default()).unwrap();
    p.publish(&MotorCommand::default()).unwrap();
    let cpu0 = thread_cpu_ticks();
    let (mut wakes, mut msgs) = (0, 0);
    let exit = lp
        .run(|w| match w {
            Wake::Message(x) if x == t => {
                wakes += 1;
                msgs += sub.drain(|_| {}).unwrap();
                Control::Continue
            }
            Wake::Tick(x) if x == stop => Control::Stop,
            other => panic!("unexpected {other:?}"),
        })
        .unwrap();
    let cpu = thread_cpu_ticks() - cpu0;
    assert_eq!(exit, Exit::Stopped);
    assert!(start.elapsed() >= Duration::from_millis(390));
    assert_eq!(
        (wakes, msgs),
        (1, 2),
        "one wake-up for both samples, none after draining"
    );
    // 400 ms of spinning would be ~40 ticks at 100 Hz.
    assert!(cpu <= 5, "the idle loop used {cpu} ticks of CPU");
}

#[test]
fn timers_tick_and_deadlines_fire_on_silence() {
    let b = bus("timer");
    let sub = b.subscriber::<AttitudeCommand>().unwrap();
    let p = b.publisher::<AttitudeCommand>().unwrap();
    let waitset = b.waitset().unwrap();
    let mut lp = EventLoop::new(&waitset);
    // Before the timer's grid starts, so a slow start cannot add ticks.
    let start = Instant::now();
    let tick = lp.every(Duration::from_millis(10)).unwrap();
    let watchdog = lp
        .on_message_with_deadline(&sub, Duration::from_millis(50))
        .unwrap();
    let (mut ticks, mut missed, mut msgs) = (0, 0, 0);
    lp.run(|w| {
        match w {
            Wake::Tick(t) if t == tick => {
                ticks += 1;
                // Feed the watchdog for the first 100 ms, then go silent.
                if start.elapsed() < Duration::from_millis(100) {
                    p.publish(&AttitudeCommand::default()).unwrap();
                }
            }
            Wake::Message(t) if t == watchdog => msgs += sub.drain(|_| {}).unwrap(),
            Wake::DeadlineMissed(t) if t == watchdog => missed += 1,
            other => panic!("unexpected {other:?}"),
        }
        if start.elapsed() >= Duration::from_millis(300) {
            Control::Stop
        } else {
            Control::Continue
        }
    })
    .unwrap();
    // 300 ms at 10 ms: about 30 ticks (loaded CI machines run late, never early).
    assert!((15..=31).contains(&ticks), "{ticks} ticks");
    assert!(msgs >= 5, "{msgs} messages");
    // Silent from ~100 ms: the 50 ms watchdog misses about 3 times, not while fed.
    assert!((1..=5).contains(&missed), "{missed} missed deadlines");
}

#[test]
fn trajectory_in_place_and_history_for_a_late_subscriber() {
    let b = bus("latched");
    let p = b.publisher::<Trajectory>().unwrap();
    let plan = trajectory(12);
    p.publish_in_place(|m| {
        m.header = Header::new(5, 0);
        m.trajectory_id = 1;
        m.fill_from_planner(&plan)
    })
    .unwrap();
    // A failing fill sends nothing.
    let too_long = trajectory(MAX_SEGMENTS + 2);
    let e = p
        .publish_in_place(|m| m.fill_from_planner(&too_long))
        .unwrap_err();
    assert!(e.to_string().contains("Trajectory.segments"), "{e}");
    assert_eq!(p.sent(), 1);
    // The subscriber connects after the publish and still gets the plan (history 1)
    // once the publisher updates its connections (its heartbeat), which also wakes it.
    let sub = b.subscriber::<Trajectory>().unwrap();
    assert_eq!(sub.receive().unwrap(), None);
    assert!(p.update_connections().unwrap(), "a new subscriber is woken");
    assert!(!p.update_connections().unwrap(), "no change, no wake-up");
    assert!(sub.wait(Duration::from_secs(1)).unwrap());
    let got = sub.latest().unwrap().expect("history delivers the plan");
    assert_eq!(got.trajectory_id, 1);
    assert_eq!(got.to_planner().unwrap(), plan);
    assert_eq!(sub.receive().unwrap(), None);
}

#[test]
fn invalid_messages_are_refused_by_drain_validated() {
    let b = bus("nan");
    let p = b.publisher::<AttitudeCommand>().unwrap();
    let sub = b.subscriber::<AttitudeCommand>().unwrap();
    let good = AttitudeCommand {
        q_d: [1.0, 0.0, 0.0, 0.0],
        sigma: 1.0,
        f_total: 5.7,
        ..Default::default()
    };
    let bad = AttitudeCommand {
        f_total: f64::NAN,
        ..good
    };
    p.publish(&good).unwrap();
    p.publish(&bad).unwrap();
    let mut ok = 0;
    let mut refused = vec![];
    sub.drain_validated(|r| match r {
        Ok(_) => ok += 1,
        Err(e) => refused.push(e.to_string()),
    })
    .unwrap();
    assert_eq!(ok, 1);
    assert_eq!(refused.len(), 1);
    assert!(
        refused[0].starts_with("AttitudeCommand.f_total: not finite"),
        "{}",
        refused[0]
    );
}

#[test]
fn a_restarted_publisher_reaches_the_old_subscriber() {
    let b = bus("restart");
    let prefix = b.prefix().to_string();
    let sub = b.subscriber::<Imu>().unwrap();
    for run in 0..2u64 {
        let prefix = prefix.clone();
        let (done_tx, done_rx) = mpsc::channel::<()>();
        let (sent_tx, sent_rx) = mpsc::channel::<()>();
        let publisher = std::thread::spawn(move || {
            let bus = bus_on(&prefix, "sim");
            let p = bus.publisher::<Imu>().unwrap();
            for seq in 0..3 {
                p.publish(&Imu {
                    header: Header::new(run * 100 + seq, seq),
                    ..Default::default()
                })
                .unwrap();
            }
            sent_tx.send(()).unwrap();
            // Alive until read, then gone (the next run is its restart).
            done_rx.recv().unwrap();
        });
        sent_rx.recv().unwrap();
        let mut seqs = vec![];
        sub.drain(|m| seqs.push(m.header.seq)).unwrap();
        assert_eq!(
            seqs,
            vec![0, 1, 2],
            "run {run}: the new publisher's sequence starts at 0"
        );
        done_tx.send(()).unwrap();
        publisher.join().unwrap();
    }
}

#[test]
fn services_carry_the_table_qos_whoever_opens_first() {
    use iceoryx2::prelude::{MessagingPattern, ServiceName};
    use iceoryx2::service::Service as _;
    let b = bus("qos");
    // A subscriber creates the service; its limits are the table's.
    let _sub = b.subscriber::<StateEstimate>().unwrap();
    let name = ServiceName::new(StateEstimate::TOPIC.service).unwrap();
    let d = aerobat_bus::Service::details(&name, b.iceoryx2_config(), MessagingPattern::PublishSubscribe)
        .unwrap()
        .expect("service exists");
    let ps = d.static_details.publish_subscribe();
    let q = StateEstimate::TOPIC.qos;
    assert_eq!(ps.subscriber_max_buffer_size(), q.subscriber_buffer);
    assert_eq!(ps.history_size(), q.history);
    assert_eq!(ps.max_publishers(), q.max_publishers);
    assert_eq!(ps.max_subscribers(), q.max_subscribers);
    assert_eq!(ps.max_nodes(), q.max_nodes);
    assert!(ps.has_safe_overflow());
    // The buffer holds a quarter second at 1 kHz for a slow reader.
    let p = b.publisher::<StateEstimate>().unwrap();
    let sub2 = b.subscriber::<StateEstimate>().unwrap();
    for seq in 0..q.subscriber_buffer as u64 {
        p.publish(&StateEstimate {
            header: Header::new(seq, seq),
            ..Default::default()
        })
        .unwrap();
    }
    let mut n = 0;
    sub2.drain(|_| n += 1).unwrap();
    assert_eq!(n, q.subscriber_buffer);
}

#[test]
fn prefixes_are_checked() {
    for bad in ["", "with space", "a/b", &"x".repeat(65)] {
        let e = Bus::new(BusConfig::new("t").with_prefix(bad)).unwrap_err();
        assert!(matches!(e, BusError::InvalidPrefix { .. }), "{bad:?}: {e}");
    }
}

#[test]
fn the_shipped_iceoryx2_config_is_complete_and_known() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/iceoryx2.toml");
    let text = std::fs::read_to_string(path).unwrap();
    assert_eq!(
        text,
        aerobat_bus::SHIPPED_ICEORYX2_CONFIG,
        "the compiled-in copy is the file"
    );
    let file: toml::Value = toml::from_str(&text).unwrap();
    let cfg: iceoryx2::config::Config = toml::from_str(&text).unwrap();
    assert_eq!(cfg.global.prefix.as_str(), aerobat_bus::DEFAULT_PREFIX);
    // Every key of the file is one iceoryx2 knows (serde ignores unknown keys silently):
    // it survives a round trip through iceoryx2's Config.
    let back = toml::Value::try_from(&cfg).unwrap();
    fn keys(v: &toml::Value, path: String, out: &mut Vec<String>) {
        if let toml::Value::Table(t) = v {
            for (k, v) in t {
                keys(v, format!("{path}.{k}"), out);
            }
        } else {
            out.push(path);
        }
    }
    let (mut a, mut b) = (vec![], vec![]);
    keys(&file, String::new(), &mut a);
    keys(&back, String::new(), &mut b);
    a.sort();
    b.sort();
    assert_eq!(a, b, "keys of config/iceoryx2.toml vs iceoryx2 0.10's Config");
    assert_eq!(file, back, "values survive the round trip");
    // The file is iceoryx2's defaults apart from the choices its header gives: the
    // prefix, the records in /dev/shm and no dead-node scan at creation or open.
    let mut defaults = iceoryx2::config::Config::default();
    defaults.global.prefix = cfg.global.prefix;
    defaults.global.set_root_path(
        &<iceoryx2::prelude::Path as iceoryx2::prelude::SemanticString<_>>::new(b"/dev/shm/iceoryx2/")
            .unwrap(),
    );
    defaults.global.service.cleanup_dead_nodes_on_open = false;
    defaults.global.node.cleanup_dead_nodes_on_creation = false;
    assert_eq!(cfg, defaults);
}

#[test]
fn explicit_config_files_are_used_or_refused() {
    let dir = std::env::temp_dir().join(format!("aerobat-bus-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("ok.toml");
    std::fs::write(&good, aerobat_bus::SHIPPED_ICEORYX2_CONFIG).unwrap();
    let mut c = BusConfig::isolated("cfg");
    c.iceoryx2_config = Some(good.clone());
    let b = Bus::new(c).unwrap();
    assert_eq!(b.config_origin(), good.display().to_string());
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[global\nprefix = 3").unwrap();
    let mut c = BusConfig::isolated("cfg");
    c.iceoryx2_config = Some(bad.clone());
    let e = Bus::new(c).unwrap_err();
    assert!(
        matches!(&e, BusError::Config { path, .. } if path.contains("bad.toml")),
        "{e}"
    );
    let mut c = BusConfig::isolated("cfg");
    c.iceoryx2_config = Some(dir.join("missing.toml"));
    assert!(matches!(Bus::new(c), Err(BusError::Config { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_separate_root_path_isolates_too() {
    let dir = std::env::temp_dir().join(format!("aerobat-bus-root-{}", std::process::id()));
    let prefix = aerobat_bus::unique_prefix("root");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let mut c = BusConfig::new("a").with_prefix(&prefix);
    c.root_path = Some(dir.clone());
    let a = Bus::new(c).unwrap();
    let b = bus_on(&prefix, "b"); // same prefix, default root path
    let p = a.publisher::<Imu>().unwrap();
    let sub_b = b.subscriber::<Imu>().unwrap();
    assert_eq!(
        p.publish(&Imu::default()).unwrap(),
        0,
        "b lives under another root"
    );
    assert_eq!(sub_b.receive().unwrap(), None);
    assert!(dir.is_dir());
    drop((p, sub_b, a, b));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dead_node_cleanup_and_node_count() {
    let b = bus("nodes");
    assert_eq!(b.alive_nodes().unwrap(), 1);
    let other = bus_on(b.prefix(), "other");
    assert_eq!(b.alive_nodes().unwrap(), 2);
    drop(other);
    assert_eq!(b.alive_nodes().unwrap(), 1);
    assert_eq!(b.cleanup_dead_nodes().unwrap(), 0, "nothing died");
}

#[test]
fn a_period_event_wakes_its_subscriber_once_per_period_and_the_topic_event_every_time() {
    // GIVEN an estimate publisher with a 10 ms period event, a subscriber woken by that
    // event and one woken by the topic's own event
    let b = bus("period");
    let p = b
        .publisher::<StateEstimate>()
        .unwrap()
        .with_period_event(&b, ESTIMATE_PERIOD_EVENT, 10_000_000)
        .unwrap();
    let outer = b
        .subscriber_woken_by::<StateEstimate>(ESTIMATE_PERIOD_EVENT)
        .unwrap();
    let every = b.subscriber::<StateEstimate>().unwrap();
    // (a zero period is refused)
    assert!(b
        .publisher::<StateEstimate>()
        .unwrap()
        .with_period_event(&b, ESTIMATE_PERIOD_EVENT, 0)
        .is_err());
    // WHEN estimates are published at 1 kHz for 0.1 s, with stamps 0.3 ms off the grid
    // (a real-time estimator's), one message per call, each followed by a look at both
    // listeners
    let (mut outer_wakes, mut every_wakes, mut outer_msgs) = (0, 0, 0);
    let mut woken_at = Vec::new();
    for k in 0..100u64 {
        let stamp = k * 1_000_000 + 300_000;
        let e = StateEstimate {
            header: Header::new(stamp, k),
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        p.publish(&e).unwrap();
        if every.clear_events().unwrap() > 0 {
            every_wakes += 1;
        }
        every.drain(|_| {}).unwrap();
        if outer.clear_events().unwrap() > 0 {
            outer_wakes += 1;
            woken_at.push(stamp);
            outer_msgs += outer.drain(|_| {}).unwrap();
        }
    }
    // THEN the topic's event came with every estimate, the period event once per 10 ms
    // period, at the first estimate of each (independent oracle: the stamps' periods)
    assert_eq!(every_wakes, 100);
    assert_eq!(outer_wakes, 10);
    let expected: Vec<u64> = (0..10).map(|i| i * 10_000_000 + 300_000).collect();
    assert_eq!(woken_at, expected);
    // AND the period subscriber got every estimate up to the last period's first one by
    // draining when woken (the 9 after it wait for the next period)
    assert_eq!(outer_msgs, 91);
}

#[test]
fn a_held_cpu_wakeup_latency_is_what_the_kernel_reports() {
    // GIVEN the PM QoS device (root's), WHEN a latency of 0 us is held
    match aerobat_bus::hold_cpu_wakeup_latency(0) {
        Ok(_held) => {
            // THEN the kernel's aggregate request, read back from the device, is 0 us
            // (its default, with no request, is 2000 s)
            let bytes = std::fs::read(aerobat_bus::CPU_DMA_LATENCY).unwrap();
            let now = i32::from_ne_bytes(bytes[..4].try_into().unwrap());
            assert_eq!(now, 0);
        }
        // without the right to the device (or without the device), the error says why
        // (the services then warn)
        Err(e) => assert!(
            matches!(
                e.kind(),
                std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::NotFound
            ),
            "{e}"
        ),
    }
}
