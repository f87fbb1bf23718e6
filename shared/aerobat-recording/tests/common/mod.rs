//! Shared by the integration tests: three `#[repr(C)]` test messages with their ros2msg
//! schemas, a deterministic flight of them, and the Python decoder runner.

#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

use aerobat_recording::{Recorder, RecorderOptions, TopicId};

/// An IMU sample: 72 bytes, no padding.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestImu {
    pub stamp_ns: u64,
    pub seq: u64,
    pub gyro: [f64; 3],
    pub accel: [f64; 3],
    pub temperature: f32,
    pub status: u32,
}

pub const IMU_SCHEMA_NAME: &str = "aerobat_test/msg/Imu";
pub const IMU_SCHEMA: &str = "\
# IMU sample (test message)
uint64 stamp_ns       # ns on the stack clock
uint64 seq
float64[3] gyro       # rad/s, body
float64[3] accel      # m/s^2, body
float32 temperature   # deg C
uint32 status
";

/// A motion-capture pose: 72 bytes with mixed widths at the end, no padding.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestPose {
    pub stamp_ns: u64,
    pub position: [f64; 3],
    pub attitude: [f64; 4],
    pub quality: i32,
    pub source: u16,
    pub valid: u8,
    pub reserved: u8,
}

pub const POSE_SCHEMA_NAME: &str = "aerobat_test/msg/Pose";
pub const POSE_SCHEMA: &str = "\
uint64 stamp_ns
float64[3] position   # m, inertial
float64[4] attitude   # quaternion, scalar first
int32 quality
uint16 source
uint8 valid
uint8 reserved
";

/// A motor command: 32 bytes, the padding described as a reserved array.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestMotor {
    pub stamp_ns: u64,
    pub thrust: [f32; 4],
    pub armed: u8,
    pub mode: u8,
    pub reserved: [u8; 6],
}

pub const MOTOR_SCHEMA_NAME: &str = "aerobat_test/msg/Motor";
pub const MOTOR_SCHEMA: &str = "\
uint64 stamp_ns
float32[4] thrust     # N
uint8 armed
uint8 mode
uint8[6] reserved
";

const _: () = assert!(std::mem::size_of::<TestImu>() == 72);
const _: () = assert!(std::mem::size_of::<TestPose>() == 72);
const _: () = assert!(std::mem::size_of::<TestMotor>() == 32);

/// The bytes of a `#[repr(C)]` test message, as the bus would hand them to the recorder.
pub fn bytes_of<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: the test messages are repr(C) plain data without padding (sizes checked above),
    // so every byte is initialised.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// Reads a test message back from payload bytes.
pub fn from_bytes<T: Copy>(bytes: &[u8]) -> T {
    assert_eq!(bytes.len(), size_of::<T>(), "payload size");
    // SAFETY: the length is checked and every bit pattern is valid for the test messages.
    unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
}

/// One recorded message of the test flight, as written.
#[derive(Debug, Clone, PartialEq)]
pub enum Sample {
    Imu(TestImu),
    Pose(TestPose),
    Motor(TestMotor),
}

#[derive(Debug, Clone)]
pub struct Written {
    pub topic: &'static str,
    pub seq: u64,
    pub log_time: u64,
    pub publish_time: u64,
    pub sample: Sample,
}

impl Written {
    pub fn payload(&self) -> Vec<u8> {
        match &self.sample {
            Sample::Imu(m) => bytes_of(m).to_vec(),
            Sample::Pose(m) => bytes_of(m).to_vec(),
            Sample::Motor(m) => bytes_of(m).to_vec(),
        }
    }
}

/// Topics of the test flight in a recorder.
pub struct TestTopics {
    pub imu: TopicId,
    pub pose: TopicId,
    pub motor: TopicId,
}

pub fn add_test_topics(recorder: &mut Recorder) -> TestTopics {
    TestTopics {
        imu: recorder
            .add_topic("/imu", IMU_SCHEMA_NAME, IMU_SCHEMA, "cdr")
            .unwrap(),
        pose: recorder
            .add_topic("/mocap/pose", POSE_SCHEMA_NAME, POSE_SCHEMA, "cdr")
            .unwrap(),
        motor: recorder
            .add_topic("/motor", MOTOR_SCHEMA_NAME, MOTOR_SCHEMA, "cdr")
            .unwrap(),
    }
}

/// Awkward doubles that must survive bit for bit.
const SPECIAL: [f64; 8] = [
    0.0,
    -0.0,
    f64::MIN_POSITIVE,
    5e-324, // smallest subnormal
    f64::MAX,
    -f64::MAX,
    std::f64::consts::PI,
    -1.0 / 3.0,
];

/// A deterministic test flight: IMU at 1 kHz, pose at 100 Hz, motors at 500 Hz, for `ms`
/// milliseconds, in log-time order. Sequence numbers start at large values on the IMU (to
/// check all bits survive while below 2^32) and at 0 elsewhere.
pub fn test_flight(ms: u64) -> Vec<Written> {
    let mut out = Vec::new();
    for i in 0..ms {
        let t = 1_000_000_000 + i * 1_000_000;
        let x = i as f64 * 1e-3;
        let special = SPECIAL[(i % 8) as usize];
        let seq = 4_000_000_000 + i;
        out.push(Written {
            topic: "/imu",
            seq,
            log_time: t,
            publish_time: t - 150_000,
            sample: Sample::Imu(TestImu {
                stamp_ns: t - 150_000,
                seq,
                gyro: [x.sin(), special, -x.cos() * 1e-7],
                accel: [0.01 * x, -9.81 + 1e-12 * i as f64, 1.0 / (1.0 + x)],
                temperature: 25.0 + (i % 7) as f32 * 0.125,
                status: (i as u32).wrapping_mul(2_654_435_761),
            }),
        });
        if i % 2 == 0 {
            out.push(Written {
                topic: "/motor",
                seq: i / 2,
                log_time: t + 10_000,
                publish_time: t + 5_000,
                sample: Sample::Motor(TestMotor {
                    stamp_ns: t + 5_000,
                    thrust: [1.42, -2.999_999_8, f32::MIN_POSITIVE, i as f32 * 0.001],
                    armed: 1,
                    mode: (i % 3) as u8,
                    reserved: [0, 0, 0, 0, 0, (i % 256) as u8],
                }),
            });
        }
        if i % 10 == 0 {
            let q = [(x * 0.5).cos(), 0.0, (x * 0.5).sin(), -0.0];
            out.push(Written {
                topic: "/mocap/pose",
                seq: i / 10,
                log_time: t + 20_000,
                publish_time: t - 10_000_000,
                sample: Sample::Pose(TestPose {
                    stamp_ns: t - 10_000_000,
                    position: [x, -x * 2.0, 1.0 + special.min(1e300)],
                    attitude: q,
                    quality: -(i as i32),
                    source: 0xBEEF,
                    valid: (i % 20 == 0) as u8,
                    reserved: 0xA5,
                }),
            });
        }
    }
    out
}

/// Writes `messages` into `recorder`, calling `maybe_flush` with each log time; returns how
/// many messages the last flush made durable.
pub fn record_all(recorder: &mut Recorder, topics: &TestTopics, messages: &[Written]) -> usize {
    let mut flushed = 0;
    for (i, w) in messages.iter().enumerate() {
        let id = topic_id(topics, w.topic);
        recorder
            .record(id, w.seq, w.log_time, w.publish_time, &w.payload())
            .unwrap();
        if recorder.maybe_flush(w.log_time).unwrap() {
            flushed = i + 1;
        }
    }
    flushed
}

pub fn topic_id(topics: &TestTopics, topic: &str) -> TopicId {
    match topic {
        "/imu" => topics.imu,
        "/mocap/pose" => topics.pose,
        "/motor" => topics.motor,
        other => panic!("unknown test topic {other}"),
    }
}

/// Records `messages` to a finished file at `path` with `options`.
pub fn write_file(path: &Path, options: RecorderOptions, messages: &[Written]) {
    let mut recorder = Recorder::create(path, options).unwrap();
    let topics = add_test_topics(&mut recorder);
    record_all(&mut recorder, &topics, messages);
    recorder.finish().unwrap();
}

/// The pip line of `.ci/run`, quoted in every failure about the Python decoder.
pub const PIP_LINE: &str = "python3 -m pip install --quiet mcap mcap-ros2-support";

/// Runs tests/decode_mcap.py on `path` and returns its JSON. Panics (fails the test) with a
/// message saying what to install when python3 or its packages are missing: this check must
/// never pass silently.
pub fn python_decode(path: &Path, stream: bool) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/decode_mcap.py");
    let mut command = Command::new("python3");
    command.arg(&script).arg(path);
    if stream {
        command.arg("--stream");
    }
    let output = match command.output() {
        Ok(output) => output,
        Err(err) => panic!(
            "cannot run python3 ({err}): the independent MCAP decoder needs python3 with the \
             `mcap` and `mcap-ros2-support` packages; run `{PIP_LINE}` (the line in .ci/run)"
        ),
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    match output.status.code() {
        Some(0) => {}
        Some(3) => {
            panic!("python3 lacks the decoder's packages: {stderr}\nrun `{PIP_LINE}` (the line in .ci/run)")
        }
        _ => panic!(
            "decode_mcap.py failed ({}) on {}: {stderr}",
            output.status,
            path.display()
        ),
    }
    serde_json::from_slice(&output.stdout).unwrap_or_else(|err| {
        panic!(
            "decode_mcap.py printed no JSON ({err}): {}",
            String::from_utf8_lossy(&output.stdout)
        )
    })
}
