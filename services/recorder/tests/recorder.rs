//! The recorder binary against an isolated bus: what the test publishes must come back
//! from the MCAP file byte for byte, with no gap.

use aerobat_bus::{Bus, BusConfig, Publisher};
use aerobat_messages::*;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;

fn bytes_of<T: BusMessage>(m: &T) -> Vec<u8> {
    // SAFETY: bus messages are repr(C) plain data without implicit padding.
    unsafe { std::slice::from_raw_parts((m as *const T).cast::<u8>(), std::mem::size_of::<T>()) }.to_vec()
}

/// A stack config for the recorder in `dir` with `prefix`.
fn write_config(dir: &Path, prefix: &str, recordings: &Path, file: &str) -> std::path::PathBuf {
    let vehicle = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/vehicles/acl-variable-pitch.toml")
        .canonicalize()
        .unwrap();
    let text = format!(
        "[stack]\nvehicle = {:?}\nrecordings = {:?}\nprefix = {:?}\n\n[recorder]\nfile = {:?}\ndrain_period_ms = 5\n",
        vehicle.display().to_string(),
        recordings.display().to_string(),
        prefix,
        file
    );
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn start(config: &Path, prefix: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_aerobat-recorder"))
        .arg("--config")
        .arg(config)
        .arg("--prefix")
        .arg(prefix)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .stderr(Stdio::piped())
        .spawn()
        .expect("recorder starts")
}

/// Readiness, not a timed assertion: wait (up to 20 s) until the recorder subscribed.
fn wait_subscribed<T: BusMessage>(p: &Publisher<T>) {
    let t0 = Instant::now();
    while p.subscribers() == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the recorder never subscribed"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// SIGTERM, then the exit status and stderr (SIGKILL after 20 s).
fn stop(mut child: Child) -> (std::process::ExitStatus, String) {
    let pid = child.id().to_string();
    Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .expect("kill runs");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            child.kill().unwrap();
            panic!("the recorder did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut err = String::new();
    use std::io::Read;
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status, err)
}

#[test]
fn every_published_message_comes_back_byte_identical_without_gaps() {
    // GIVEN an isolated bus, a recorder binary on it writing into a temporary folder
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::new(BusConfig::isolated("rectest")).unwrap();
    let prefix = bus.prefix().to_string();
    let config = write_config(dir.path(), &prefix, dir.path(), "test.mcap");
    let imu_pub = bus.publisher::<Imu>().unwrap();
    let est_pub = bus.publisher::<StateEstimate>().unwrap();
    let cmd_pub = bus.publisher::<AttitudeCommand>().unwrap();
    let motor_pub = bus.publisher::<MotorCommand>().unwrap();
    let child = start(&config, &prefix);
    wait_subscribed(&imu_pub);
    wait_subscribed(&est_pub);
    wait_subscribed(&cmd_pub);
    wait_subscribed(&motor_pub);

    // WHEN the test publishes 1500 IMU samples, 800 estimates and motor commands and 150
    // attitude commands, interleaved as a 1 kHz / 100 Hz stack would
    let (mut imus, mut ests, mut cmds, mut motors) = (vec![], vec![], vec![], vec![]);
    for k in 0..1500u64 {
        let x = k as f64;
        let imu = Imu {
            header: Header::new(k * MS, k),
            gyro: [x, -x, 0.5 * x],
            accel: [0.0, 0.0, 9.81 + x],
        };
        imu_pub.publish(&imu).unwrap();
        imus.push(imu);
        if k < 800 {
            let e = StateEstimate {
                header: Header::new(k * MS, k),
                pos: [x, 2.0 * x, 1.0],
                q: [1.0, 0.0, 0.0, 0.0],
                status: ESTIMATE_OK,
                fused: k,
                ..StateEstimate::default()
            };
            est_pub.publish(&e).unwrap();
            ests.push(e);
            let m = MotorCommand {
                header: Header::new(k * MS, k),
                thrust: [x, 1.0, 2.0, -x],
                armed: 1,
                ..MotorCommand::default()
            };
            motor_pub.publish(&m).unwrap();
            motors.push(m);
        }
        if k % 10 == 0 && k < 1500 {
            let i = k / 10;
            let c = AttitudeCommand {
                header: Header::new(k * MS, i),
                q_d: [1.0, 0.0, 0.0, 0.0],
                f_total: x,
                sigma: 1.0,
                mode: ATTITUDE_MODE_FLY,
                ..AttitudeCommand::default()
            };
            cmd_pub.publish(&c).unwrap();
            cmds.push(c);
        }
        if k % 100 == 0 {
            // a little pacing, so the recorder drains while publishing goes on
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    // and then stops the recorder with SIGTERM
    let (status, stderr) = stop(child);

    // THEN it exits 0, the file is complete and every message of every topic is there,
    // byte-identical to what was published, in sequence order
    assert!(status.success(), "exit {status}: {stderr}");
    let path = dir.path().join("test.mcap");
    let rec = aerobat_recording::open(&path).expect("recording opens");
    assert!(rec.recovery().complete, "{:?}", rec.recovery());
    for t in TOPICS {
        let info = rec
            .topic(t.service)
            .unwrap_or_else(|| panic!("topic {} missing", t.service));
        assert_eq!(info.schema.as_ref().map(|s| s.name.as_str()), Some(t.schema_name));
    }
    fn check<T: BusMessage>(rec: &aerobat_recording::Recording, sent: &[T]) {
        let mut got: Vec<_> = rec.topic_messages(T::TOPIC.service).collect();
        got.sort_by_key(|m| m.seq);
        assert_eq!(got.len(), sent.len(), "{}", T::TOPIC.service);
        for (m, s) in got.iter().zip(sent) {
            assert_eq!(
                m.payload,
                bytes_of(s),
                "{} seq {}",
                T::TOPIC.service,
                s.header().seq
            );
            assert_eq!(m.publish_time_ns, s.header().stamp_ns);
            // merged in stamp order across topics: no log time had to be clamped
            assert_eq!(m.log_time_ns, s.header().stamp_ns);
        }
    }
    check(&rec, &imus);
    check(&rec, &ests);
    check(&rec, &cmds);
    check(&rec, &motors);
    // and the sidecar reports no gap, the counts, and a finished file
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("test.mcap.json")).unwrap()).unwrap();
    assert_eq!(side["finished"], true, "{side}");
    assert_eq!(side["gaps"], 0, "{side}");
    assert_eq!(side["missing"], 0, "{side}");
    assert_eq!(side["log_time_clamped"], 0, "{side}");
    let topic = |name: &str| {
        side["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["topic"] == name)
            .unwrap()
            .clone()
    };
    assert_eq!(topic("aerobat/imu")["received"], 1500);
    assert_eq!(topic("aerobat/imu")["recorded"], 1500);
    assert_eq!(topic("aerobat/attitude_command")["recorded"], 150);
    assert_eq!(topic("aerobat/estimate")["recorded"], 800);
}

#[test]
fn an_unwritable_file_is_an_error_but_the_recorder_runs_and_exits_0() {
    // GIVEN a recording file name that is a directory (cannot be created as a file)
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("blocked.mcap")).unwrap();
    let bus = Bus::new(BusConfig::isolated("recfail")).unwrap();
    let prefix = bus.prefix().to_string();
    let config = write_config(dir.path(), &prefix, dir.path(), "blocked.mcap");
    let imu_pub = bus.publisher::<Imu>().unwrap();
    let child = start(&config, &prefix);
    // WHEN it runs (it still subscribes: draining and dropping) and messages arrive
    wait_subscribed(&imu_pub);
    for k in 0..10u64 {
        imu_pub
            .publish(&Imu {
                header: Header::new(k * MS, k),
                ..Imu::default()
            })
            .unwrap();
    }
    let (status, stderr) = stop(child);
    // THEN the error names the path at error level, it exits 0, and the sidecar says
    // the recording was not finished
    assert!(status.success(), "exit {status}: {stderr}");
    assert!(
        stderr.contains("ERROR") && stderr.contains("blocked.mcap"),
        "{stderr}"
    );
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("blocked.mcap.json")).unwrap())
            .unwrap();
    assert_eq!(side["finished"], false, "{side}");
    assert!(
        side["error"].as_str().is_some_and(|e| e.contains("blocked.mcap")),
        "{side}"
    );
    assert!(side["received"].as_u64().unwrap() >= 10, "{side}");
}
