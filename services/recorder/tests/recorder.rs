//! The recorder binary against an isolated bus: what the test publishes must come back
//! from the MCAP file byte for byte, with no gap; cut into parts by the size and span
//! limits (read back by the Python `mcap` reader, a third-party implementation), the
//! newest parts kept by the ring, and stopped cleanly by the free-space floor.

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

/// A stack config for the recorder in `dir` with `prefix`; `extra` goes into `[recorder]`.
fn write_config(dir: &Path, prefix: &str, recordings: &Path, file: &str, extra: &str) -> std::path::PathBuf {
    let vehicle = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/vehicles/acl-variable-pitch.toml")
        .canonicalize()
        .unwrap();
    let text = format!(
        "[stack]\nvehicle = {:?}\nrecordings = {:?}\nprefix = {:?}\n\n[recorder]\nfile = {:?}\ndrain_period_ms = 5\n{extra}",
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
    let config = write_config(dir.path(), &prefix, dir.path(), "test.mcap", "");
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
    let config = write_config(dir.path(), &prefix, dir.path(), "blocked.mcap", "");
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

/// The Python `mcap` reader's view of each file (tests/python/read_parts.py).
fn read_parts(files: &[std::path::PathBuf]) -> Vec<serde_json::Value> {
    let out = Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/read_parts.py"))
        .args(files)
        .output()
        .expect("python3 (with mcap: .ci/run installs it)");
    assert!(
        out.status.success(),
        "the Python mcap reader refused a part: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<Vec<serde_json::Value>>(&out.stdout).unwrap()
}

fn sidecar_of(part: &Path) -> serde_json::Value {
    let mut s = part.as_os_str().to_owned();
    s.push(".json");
    serde_json::from_str(&std::fs::read_to_string(&s).unwrap()).unwrap()
}

/// `n` IMU samples stamped `k` ms, `seq` `k`, published as a 1 kHz sim would (paced so
/// the recorder drains meanwhile); returns them.
fn publish_imu(p: &Publisher<Imu>, n: u64) -> Vec<Imu> {
    (0..n)
        .map(|k| {
            let x = k as f64;
            // varied values: the chunks do not compress to nothing
            let imu = Imu {
                header: Header::new(k * MS, k),
                gyro: [x.sin(), x.cos(), (0.37 * x).sin()],
                accel: [(1.3 * x).cos(), 0.01 * x, 9.81 + (0.7 * x).sin()],
            };
            p.publish(&imu).unwrap();
            if k % 100 == 99 {
                std::thread::sleep(Duration::from_millis(2));
            }
            imu
        })
        .collect()
}

/// A recording `rec.mcap` of `n` IMU samples by the recorder binary with `extra` in
/// `[recorder]` (the config lives outside the recordings folder `rec/`, which holds
/// the empty files `foreign` at the start); the folder, what was sent, stderr.
fn record_imu(name: &str, n: u64, extra: &str, foreign: &[&str]) -> (tempfile::TempDir, Vec<Imu>, String) {
    let dir = tempfile::tempdir().unwrap();
    let recordings = dir.path().join("rec");
    std::fs::create_dir(&recordings).unwrap();
    for f in foreign {
        std::fs::write(recordings.join(f), b"").unwrap();
    }
    let bus = Bus::new(BusConfig::isolated(name)).unwrap();
    let prefix = bus.prefix().to_string();
    let config = write_config(dir.path(), &prefix, &recordings, "rec.mcap", extra);
    let imu_pub = bus.publisher::<Imu>().unwrap();
    let child = start(&config, &prefix);
    wait_subscribed(&imu_pub);
    let sent = publish_imu(&imu_pub, n);
    let (status, stderr) = stop(child);
    assert!(status.success(), "exit {status}: {stderr}");
    (dir, sent, stderr)
}

/// The part files in `dir` (`rec.mcap`, `rec.N.mcap`), in part order.
fn parts_in(dir: &Path) -> Vec<(u32, std::path::PathBuf)> {
    let mut parts: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let index = match name.as_str() {
                "rec.mcap" => 0,
                _ => name.strip_prefix("rec.")?.strip_suffix(".mcap")?.parse().ok()?,
            };
            Some((index, e.path()))
        })
        .collect();
    parts.sort();
    parts
}

/// The IMU messages of the parts read by Python, in part order: (seq, log time, bytes).
fn imu_of(parts: &[serde_json::Value]) -> Vec<(u64, u64, Vec<u8>)> {
    parts
        .iter()
        .flat_map(|p| {
            p["messages"]["aerobat/imu"]
                .as_array()
                .cloned()
                .unwrap_or_default()
        })
        .map(|m| {
            let hex = m[2].as_str().unwrap();
            let bytes = (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
                .collect();
            (m[0].as_u64().unwrap(), m[1].as_u64().unwrap(), bytes)
        })
        .collect()
}

/// Each part read by Python is self-contained: the `aerobat` metadata naming its part,
/// the embedded config and vehicle, a channel for every topic.
fn assert_self_contained(parts: &[(u32, std::path::PathBuf)], read: &[serde_json::Value]) {
    for ((index, path), r) in parts.iter().zip(read) {
        assert_eq!(
            r["metadata"]["aerobat"]["part"],
            index.to_string(),
            "{}",
            path.display()
        );
        assert_eq!(r["metadata"]["aerobat"]["recording"], "rec.mcap");
        let atts: Vec<_> = r["attachments"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_str().unwrap())
            .collect();
        assert!(
            atts.contains(&"aerobat/stack.toml") && atts.contains(&"aerobat/vehicle.toml"),
            "{}: {atts:?}",
            path.display()
        );
        for t in TOPICS {
            assert!(
                r["channels"].as_array().unwrap().iter().any(|c| c == t.service),
                "{}: no channel {}",
                path.display(),
                t.service
            );
        }
    }
}

/// The CDR bytes of an IMU message as the recorder writes them.
fn cdr(imu: &Imu) -> Vec<u8> {
    let mut b = vec![0, 1, 0, 0];
    b.extend(bytes_of(imu));
    b
}

#[test]
fn a_size_limit_cuts_the_recording_into_parts_that_lose_and_repeat_nothing() {
    // GIVEN a recorder with 0.1 MB parts (the smallest limit; chunks of 1/16 of it)
    let limit = 100_000u64;
    let chunk = limit / 16;
    // WHEN 30000 IMU samples are published (about 3 MB of CDR records)
    let (dir, sent, stderr) = record_imu("recsize", 30_000, "max_file_mb = 0.1\n", &[]);
    let parts = parts_in(&dir.path().join("rec"));
    // THEN there are several parts, numbered without a hole from the first file
    assert!(parts.len() >= 4, "{parts:?}\n{stderr}");
    for (i, (index, _)) in parts.iter().enumerate() {
        assert_eq!(*index as usize, i, "{parts:?}");
    }
    // AND every part opens in the Python mcap reader (CRCs, summary) and is self-contained
    let files: Vec<_> = parts.iter().map(|(_, p)| p.clone()).collect();
    let read = read_parts(&files);
    assert_self_contained(&parts, &read);
    // AND the union of the parts is exactly what was published: each sample once, in
    // order, byte-identical, its MCAP sequence number running on across the cuts
    let got = imu_of(&read);
    assert_eq!(got.len(), sent.len(), "messages lost or repeated");
    for ((seq, log, bytes), s) in got.iter().zip(&sent) {
        assert_eq!(*seq, s.header.seq);
        assert_eq!(*log, s.header.stamp_ns);
        assert_eq!(*bytes, cdr(s), "seq {seq}");
    }
    // AND each part, summary included, is below the limit plus one chunk, and each but
    // the last was cut near the limit, not early
    let last = read.len() - 1;
    for (i, r) in read.iter().enumerate() {
        let size = r["size"].as_u64().unwrap();
        assert!(size < limit + chunk, "part {i}: {size} bytes");
        if i < last {
            assert!(size > limit * 3 / 4, "part {i} cut early: {size} bytes");
        }
    }
    // AND each sidecar names its part, why it ended and the next part
    for (i, (_, path)) in parts.iter().enumerate() {
        let side = sidecar_of(path);
        assert_eq!(side["part"], i, "{side}");
        assert_eq!(side["finished"], true, "{side}");
        if i < last {
            assert_eq!(side["ended"], "max_file_mb", "{side}");
            assert_eq!(side["next"], format!("rec.{}.mcap", i + 1), "{side}");
        } else {
            assert_eq!(side["ended"], "stopped", "{side}");
            assert!(side["next"].is_null(), "{side}");
        }
        let imu = side["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["topic"] == "aerobat/imu")
            .unwrap();
        let in_part = read[i]["messages"]["aerobat/imu"]
            .as_array()
            .map_or(0, |m| m.len());
        assert_eq!(imu["recorded"], in_part, "part {i}: {side}");
    }
}

#[test]
fn a_span_limit_starts_a_part_at_each_second_of_stack_time() {
    // GIVEN 1 s parts WHEN 3500 samples stamped 0..3499 ms are published
    let (dir, sent, stderr) = record_imu("recspan", 3_500, "max_file_s = 1.0\n", &[]);
    let parts = parts_in(&dir.path().join("rec"));
    // THEN there are 4 parts and part n holds exactly the samples of [n s, n + 1 s)
    // (the first message at or past the span opens the next part)
    assert_eq!(parts.len(), 4, "{parts:?}\n{stderr}");
    let files: Vec<_> = parts.iter().map(|(_, p)| p.clone()).collect();
    let read = read_parts(&files);
    assert_self_contained(&parts, &read);
    for (n, r) in read.iter().enumerate() {
        let part = imu_of(std::slice::from_ref(r));
        let want: Vec<u64> = (n as u64 * 1000..((n as u64 + 1) * 1000).min(3_500)).collect();
        assert_eq!(part.iter().map(|m| m.0).collect::<Vec<_>>(), want, "part {n}");
        // and every message of the part (health too) lies within its second
        for msgs in r["messages"].as_object().unwrap().values() {
            for m in msgs.as_array().unwrap() {
                let t = m[1].as_u64().unwrap();
                assert!(
                    t >= n as u64 * 1000 * MS && t < (n as u64 + 1) * 1000 * MS,
                    "part {n}: {t}"
                );
            }
        }
    }
    assert_eq!(imu_of(&read).len(), sent.len());
    assert_eq!(sidecar_of(&files[0])["ended"], "max_file_s");
}

#[test]
fn the_ring_keeps_only_the_newest_parts_of_the_recording() {
    // GIVEN 0.1 MB parts, keep 3, and in the folder files the recorder did not write: a
    // part of another recording and its sidecar
    // WHEN 30000 samples are published (more than 3 parts' worth)
    let foreign = ["other.1.mcap", "other.1.mcap.json"];
    let (dir, sent, stderr) = record_imu("recring", 30_000, "max_file_mb = 0.1\nkeep_files = 3\n", &foreign);
    let rec = dir.path().join("rec");
    let parts = parts_in(&rec);
    // THEN exactly 3 parts remain, the newest: the last one's index says how many were made
    assert_eq!(parts.len(), 3, "{parts:?}\n{stderr}");
    let made = sidecar_of(&parts[2].1)["part"].as_u64().unwrap() as u32 + 1;
    assert!(made >= 5, "only {made} parts were made");
    let indexes: Vec<u32> = parts.iter().map(|p| p.0).collect();
    assert_eq!(indexes, vec![made - 3, made - 2, made - 1]);
    // AND nothing else is left in the folder but their sidecars and the files the
    // recorder did not write; the deletions were logged
    let mut names: Vec<String> = std::fs::read_dir(&rec)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut want: Vec<String> = indexes
        .iter()
        .flat_map(|i| [format!("rec.{i}.mcap"), format!("rec.{i}.mcap.json")])
        .chain(foreign.iter().map(|f| f.to_string()))
        .collect();
    want.sort();
    assert_eq!(names, want);
    assert!(stderr.contains("deleted the oldest part"), "{stderr}");
    // AND the parts kept hold the newest samples without a hole up to the last one
    let files: Vec<_> = parts.iter().map(|(_, p)| p.clone()).collect();
    let got = imu_of(&read_parts(&files));
    let first = got[0].0;
    assert!(first > 0, "the oldest samples were deleted");
    assert_eq!(
        got.iter().map(|m| m.0).collect::<Vec<_>>(),
        (first..sent.len() as u64).collect::<Vec<_>>()
    );
}

#[test]
fn below_the_free_space_floor_the_recorder_finishes_the_file_and_keeps_running() {
    // GIVEN a floor above any disk's free space (10^12 MB)
    let dir = tempfile::tempdir().unwrap();
    let recordings = dir.path().join("rec");
    std::fs::create_dir(&recordings).unwrap();
    let bus = Bus::new(BusConfig::isolated("recfloor")).unwrap();
    let prefix = bus.prefix().to_string();
    let config = write_config(
        dir.path(),
        &prefix,
        &recordings,
        "rec.mcap",
        "min_free_mb = 1e12\n",
    );
    let imu_pub = bus.publisher::<Imu>().unwrap();
    let health = bus.subscriber::<ServiceHealth>().unwrap();
    let mut child = start(&config, &prefix);
    wait_subscribed(&imu_pub);
    // WHEN samples are published and the recorder runs on for a while
    let sent = publish_imu(&imu_pub, 2_000);
    let mut statuses = Vec::new();
    let t0 = Instant::now();
    while statuses.len() < 5 && t0.elapsed() < Duration::from_secs(20) {
        health
            .drain(|h| {
                if h.service_id == SERVICE_RECORDER {
                    statuses.push(h.status);
                }
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    // THEN it is still up, reporting ERROR
    assert!(child.try_wait().unwrap().is_none(), "the recorder exited");
    assert!(statuses.len() >= 5, "no health from the recorder: {statuses:?}");
    assert_eq!(statuses.last(), Some(&HEALTH_ERROR), "{statuses:?}");
    // AND it exits 0 on SIGTERM, the error naming the folder, free space and floor
    let (status, stderr) = stop(child);
    assert!(status.success(), "exit {status}: {stderr}");
    assert!(
        stderr.contains("ERROR")
            && stderr.contains("min_free_mb")
            && stderr.contains(&recordings.display().to_string()),
        "{stderr}"
    );
    // AND the file it wrote is finished and readable by the Python reader, with no
    // message: the floor was checked before the first one was written
    let read = read_parts(&[recordings.join("rec.mcap")]);
    assert!(
        read[0]["messages"].as_object().unwrap().is_empty(),
        "{}",
        read[0]["messages"]
    );
    assert!(read[0]["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a == "aerobat/stack.toml"));
    // AND the sidecar says why: the floor, finished, everything received and dropped
    let side = sidecar_of(&recordings.join("rec.mcap"));
    assert_eq!(side["finished"], true, "{side}");
    assert_eq!(side["ended"], "min_free_mb", "{side}");
    assert_eq!(side["messages"], 0, "{side}");
    let err = side["error"].as_str().unwrap_or_default();
    assert!(
        err.contains("min_free_mb") && err.contains("1000000000000"),
        "{side}"
    );
    assert!(side["received"].as_u64().unwrap() >= sent.len() as u64, "{side}");
    // AND no other file was written
    assert_eq!(parts_in(&recordings).len(), 1);
}

/// A temporary folder, an isolated bus `name` and a recorder config writing `file` there.
fn isolated_recorder(name: &str, file: &str) -> (tempfile::TempDir, Bus, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::new(BusConfig::isolated(name)).unwrap();
    let config = write_config(dir.path(), bus.prefix(), dir.path(), file, "");
    (dir, bus, config)
}

#[test]
fn interleaved_health_publishers_are_numbered_in_the_order_they_are_written() {
    // GIVEN a recorder, the IMU as the stack's clock, and two services' health
    // publishers on the one health topic
    let (dir, bus, config) = isolated_recorder("rechealth", "health.mcap");
    let imu_pub = bus.publisher::<Imu>().unwrap();
    let (a, b) = (
        bus.publisher::<ServiceHealth>().unwrap(),
        bus.publisher::<ServiceHealth>().unwrap(),
    );
    let child = start(&config, bus.prefix());
    wait_subscribed(&imu_pub);
    wait_subscribed(&a);
    // WHEN every 10 ms service 1 reports, then service 2 with a stamp 5 ms older (its
    // newest input lags), so a drain holds them out of stamp order
    let health = |service_id, seq, stamp_ns| ServiceHealth {
        header: Header::new(stamp_ns, seq),
        service_id,
        ..ServiceHealth::default()
    };
    let mut sent = 0;
    for k in 0..600u64 {
        imu_pub
            .publish(&Imu {
                header: Header::new(k * MS, k),
                accel: [0.0, 0.0, 9.81],
                ..Imu::default()
            })
            .unwrap();
        if k % 10 == 9 {
            a.publish(&health(SERVICE_SIM, k / 10, k * MS)).unwrap();
            b.publish(&health(SERVICE_ESTIMATOR, k / 10, (k - 5) * MS))
                .unwrap();
            sent += 2;
            std::thread::sleep(Duration::from_millis(3));
        }
    }
    let (status, stderr) = stop(child);
    // THEN every report is there, and in the file's (log-time) order the MCAP sequence
    // counts 0, 1, 2, ... with no gap and no step back, and nothing warned about it
    assert!(status.success(), "exit {status}: {stderr}");
    let rec = aerobat_recording::open(dir.path().join("health.mcap")).unwrap();
    let recorded: Vec<_> = rec.topic_messages(ServiceHealth::TOPIC.service).collect();
    let ours = recorded
        .iter()
        .filter_map(|m| decode::<ServiceHealth>(&m.payload))
        .filter(|h| [SERVICE_SIM, SERVICE_ESTIMATOR].contains(&h.service_id))
        .count();
    assert_eq!(ours, sent, "the recorder's own reports come on top");
    let seqs: Vec<u64> = recorded.iter().map(|m| m.seq).collect();
    assert_eq!(seqs, (0..seqs.len() as u64).collect::<Vec<_>>());
    assert!(!stderr.contains("sequence"), "{stderr}");
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("health.mcap.json")).unwrap()).unwrap();
    assert_eq!(side["gaps"], 0, "{side}");
}

#[test]
fn a_service_running_a_few_steps_behind_the_clock_is_logged_at_its_stamps() {
    // GIVEN a recorder, the IMU and the motor commands as the stack's clock
    let (dir, bus, config) = isolated_recorder("reclag", "lag.mcap");
    let imu_pub = bus.publisher::<Imu>().unwrap();
    let motor_pub = bus.publisher::<MotorCommand>().unwrap();
    let cmd_pub = bus.publisher::<AttitudeCommand>().unwrap();
    let child = start(&config, bus.prefix());
    wait_subscribed(&imu_pub);
    wait_subscribed(&cmd_pub);
    // WHEN the attitude command of each 10 ms period comes 8 ms late, after the clock's
    // topics passed its stamp (a descheduled controller on a loaded real-time stack),
    // and the recorder drains (every 5 ms) in between
    let mut sent = 0;
    for k in 0..800u64 {
        imu_pub
            .publish(&Imu {
                header: Header::new(k * MS, k),
                ..Imu::default()
            })
            .unwrap();
        motor_pub
            .publish(&MotorCommand {
                header: Header::new(k * MS, k),
                ..MotorCommand::default()
            })
            .unwrap();
        if k % 10 == 8 {
            let c = AttitudeCommand {
                header: Header::new((k - 8) * MS, k / 10),
                q_d: [1.0, 0.0, 0.0, 0.0],
                sigma: 1.0,
                ..AttitudeCommand::default()
            };
            cmd_pub.publish(&c).unwrap();
            sent += 1;
        }
        if k % 4 == 0 {
            std::thread::sleep(Duration::from_millis(3));
        }
    }
    let (status, stderr) = stop(child);
    // THEN every command is logged at its own stamp (no log time clamped), in order
    assert!(status.success(), "exit {status}: {stderr}");
    let rec = aerobat_recording::open(dir.path().join("lag.mcap")).unwrap();
    let cmds: Vec<_> = rec.topic_messages(AttitudeCommand::TOPIC.service).collect();
    assert_eq!(cmds.len(), sent);
    for m in &cmds {
        assert_eq!(m.log_time_ns, m.publish_time_ns, "seq {}", m.seq);
    }
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("lag.mcap.json")).unwrap()).unwrap();
    assert_eq!(side["log_time_clamped"], 0, "{side}");
    assert!(!stderr.contains("older than"), "{stderr}");
}
