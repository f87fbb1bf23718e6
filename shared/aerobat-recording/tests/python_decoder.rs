//! The independent decoder: Python's `mcap` (CRCs validated) and `mcap-ros2-support` decode
//! every field of every message from the schema text alone, and each field is compared with
//! the value written, floats bit for bit.
//!
//! These tests fail (never skip) when python3 or the packages are missing: `.ci/run`
//! installs them with `python3 -m pip install --quiet mcap mcap-ros2-support`.

mod common;

use aerobat_recording::{Recorder, RecorderOptions};
use common::*;
use serde_json::{json, Value};

fn f64_field(x: f64) -> Value {
    json!({ "f64": x.to_bits() })
}

/// A float32 arrives in Python as the double with the same value.
fn f32_field(x: f32) -> Value {
    f64_field(f64::from(x))
}

/// The fields the ROS 2 decoder must produce for a sample, from the schema's field names.
fn expected_fields(sample: &Sample) -> Value {
    match sample {
        Sample::Imu(m) => json!({
            "stamp_ns": m.stamp_ns,
            "seq": m.seq,
            "gyro": m.gyro.map(f64_field).to_vec(),
            "accel": m.accel.map(f64_field).to_vec(),
            "temperature": f32_field(m.temperature),
            "status": m.status,
        }),
        Sample::Pose(m) => json!({
            "stamp_ns": m.stamp_ns,
            "position": m.position.map(f64_field).to_vec(),
            "attitude": m.attitude.map(f64_field).to_vec(),
            "quality": m.quality,
            "source": m.source,
            "valid": m.valid,
            "reserved": m.reserved,
        }),
        Sample::Motor(m) => json!({
            "stamp_ns": m.stamp_ns,
            "thrust": m.thrust.map(f32_field).to_vec(),
            "armed": m.armed,
            "mode": m.mode,
            "reserved": m.reserved.to_vec(),
        }),
    }
}

fn schema_name(sample: &Sample) -> &'static str {
    match sample {
        Sample::Imu(_) => IMU_SCHEMA_NAME,
        Sample::Pose(_) => POSE_SCHEMA_NAME,
        Sample::Motor(_) => MOTOR_SCHEMA_NAME,
    }
}

/// Compares Python's messages with the written ones, field by field.
fn assert_decoded(decoded: &[Value], written: &[Written]) {
    assert_eq!(decoded.len(), written.len(), "message count");
    for (i, (got, want)) in decoded.iter().zip(written).enumerate() {
        let ctx = format!("message {i} ({} seq {})", want.topic, want.seq);
        assert_eq!(got["topic"], want.topic, "{ctx}: topic");
        assert_eq!(got["schema"], schema_name(&want.sample), "{ctx}: schema");
        assert_eq!(got["message_encoding"], "cdr", "{ctx}: encoding");
        assert_eq!(got["sequence"], want.seq, "{ctx}: sequence");
        assert_eq!(got["log_time"], want.log_time, "{ctx}: log time");
        assert_eq!(got["publish_time"], want.publish_time, "{ctx}: publish time");
        assert_eq!(got["fields"], expected_fields(&want.sample), "{ctx}: fields");
    }
}

#[test]
fn python_decodes_every_field_of_every_message() {
    // GIVEN a 2.2 s three-topic flight recorded with the default options (zstd)
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.mcap");
    let written = test_flight(2200);
    write_file(&path, RecorderOptions::default(), &written);

    // WHEN the Python `mcap` seeking reader (validate_crcs=True) with the ROS 2 decoder
    // factory decodes the file
    let out = python_decode(&path, false);

    // THEN it reads without error, and every message's topic, schema, sequence, times and
    // every field (integers exactly, floats bit for bit) equal what was written
    assert_eq!(out["error"], Value::Null, "{}", out["error"]);
    assert_decoded(out["messages"].as_array().unwrap(), &written);
    // AND the schemas are ros2msg with the texts given
    assert_eq!(out["schemas"][IMU_SCHEMA_NAME]["encoding"], "ros2msg");
    assert_eq!(out["schemas"][IMU_SCHEMA_NAME]["text"], IMU_SCHEMA);
    assert_eq!(out["schemas"][POSE_SCHEMA_NAME]["text"], POSE_SCHEMA);
    assert_eq!(out["schemas"][MOTOR_SCHEMA_NAME]["text"], MOTOR_SCHEMA);
}

#[test]
fn python_streaming_reader_decodes_the_same() {
    // GIVEN a flight recorded in small uncompressed chunks
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.mcap");
    let written = test_flight(600);
    let options = RecorderOptions {
        chunk_size: 2048,
        compression: aerobat_recording::Compression::None,
        ..RecorderOptions::default()
    };
    write_file(&path, options, &written);
    // WHEN Python's streaming reader (chunk and data-section CRCs validated) decodes it
    let out = python_decode(&path, true);
    // THEN everything is there, field by field
    assert_eq!(out["error"], Value::Null, "{}", out["error"]);
    assert_decoded(out["messages"].as_array().unwrap(), &written);
}

#[test]
fn python_reads_a_killed_recording_up_to_the_last_flush() {
    // GIVEN a recorder that flushed every 100 ms of log time and was then abandoned without
    // finish or destructor (what a SIGKILL leaves: the flushed chunks, no summary)
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let written = test_flight(1000);
    let options = RecorderOptions {
        flush_interval_ns: 100_000_000,
        ..RecorderOptions::default()
    };
    let mut recorder = Recorder::create(&path, options).unwrap();
    let topics = add_test_topics(&mut recorder);
    let flushed = record_all(&mut recorder, &topics, &written);
    assert!(flushed > 0 && flushed < written.len());
    std::mem::forget(recorder);

    // WHEN Python's streaming reader decodes it
    let out = python_decode(&path, true);

    // THEN it decodes exactly the messages up to the last flush, field by field, and then
    // reports the missing end of the file
    assert_decoded(out["messages"].as_array().unwrap(), &written[..flushed]);
    assert_ne!(
        out["error"],
        Value::Null,
        "a file without footer must be reported"
    );
}

#[test]
fn python_rejects_a_chunk_with_a_bad_crc() {
    // GIVEN a finished uncompressed recording with one payload byte flipped inside a chunk
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corrupt.mcap");
    let written = test_flight(100);
    let options = RecorderOptions {
        compression: aerobat_recording::Compression::None,
        ..RecorderOptions::default()
    };
    write_file(&path, options, &written);
    let mut bytes = std::fs::read(&path).unwrap();
    let payload = written[written.len() / 2].payload();
    let at = bytes
        .windows(payload.len())
        .position(|w| w == payload)
        .expect("the uncompressed payload is in the file");
    bytes[at + 9] ^= 0x01;
    std::fs::write(&path, &bytes).unwrap();

    // WHEN Python decodes it with CRC validation
    let out = python_decode(&path, false);

    // THEN it reports a CRC error
    let error = out["error"].as_str().unwrap_or_default().to_lowercase();
    assert!(
        error.contains("crc"),
        "expected a CRC error, got {:?}",
        out["error"]
    );
}

#[test]
fn python_decodes_a_repacked_file_without_message_indexes() {
    // GIVEN a flight recorded with the live recorder's options
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.mcap");
    let written = test_flight(3000);
    write_file(&path, RecorderOptions::default(), &written);
    let src = aerobat_recording::open(&path).unwrap();

    // WHEN it is repacked at zstd level 19 without message indexes
    let packed = dir.path().join("packed.mcap");
    let options = RecorderOptions {
        compression_level: 19,
        message_indexes: false,
        ..RecorderOptions::default()
    };
    let stats = aerobat_recording::repack(&src, &packed, options, |_| true).unwrap();

    // THEN the file is smaller, holds every message, and Python's indexed and streaming
    // readers decode every field of every message
    let (before, after) = (
        std::fs::metadata(&path).unwrap().len(),
        std::fs::metadata(&packed).unwrap().len(),
    );
    assert!(after < before, "repacked {after} bytes, recorded {before}");
    assert_eq!(stats.messages, written.len() as u64);
    for streaming in [false, true] {
        let out = python_decode(&packed, streaming);
        assert_eq!(out["error"], Value::Null, "{}", out["error"]);
        assert_decoded(out["messages"].as_array().unwrap(), &written);
    }
}
