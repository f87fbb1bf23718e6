//! Write, then read back with this crate's reader: bit-exact payloads, times and sequence
//! numbers, schemas, monotonic log times, gap and restart counters.

mod common;

use aerobat_recording::{open, Compression, Recorder, RecorderOptions, Recording};
use common::*;

fn assert_bit_exact(recording: &Recording, written: &[Written]) {
    let messages = recording.messages();
    assert_eq!(messages.len(), written.len(), "message count");
    for (i, (got, want)) in messages.iter().zip(written).enumerate() {
        assert_eq!(&*got.topic, want.topic, "message {i}: topic");
        assert_eq!(got.seq, want.seq, "message {i}: seq");
        assert_eq!(got.log_time_ns, want.log_time, "message {i}: log time");
        assert_eq!(
            got.publish_time_ns, want.publish_time,
            "message {i}: publish time"
        );
        assert_eq!(got.payload, want.payload(), "message {i}: payload bytes");
        let decoded = match &want.sample {
            Sample::Imu(_) => Sample::Imu(from_bytes(&got.payload)),
            Sample::Pose(_) => Sample::Pose(from_bytes(&got.payload)),
            Sample::Motor(_) => Sample::Motor(from_bytes(&got.payload)),
        };
        // Compare as bytes again through the struct (catches -0.0 vs 0.0 via bytes_of).
        let redone = Written {
            sample: decoded,
            ..want.clone()
        };
        assert_eq!(redone.payload(), want.payload(), "message {i}: struct");
    }
}

#[test]
fn three_topics_read_back_bit_exact_through_the_summary() {
    // GIVEN a 2.5 s flight on three topics (IMU 1 kHz, motors 500 Hz, pose 100 Hz) with
    // ros2msg schemas, recorded with the default options (zstd, flush every second)
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.mcap");
    let written = test_flight(2500);
    write_file(&path, RecorderOptions::default(), &written);

    // WHEN it is opened
    let recording = open(&path).unwrap();

    // THEN it is complete, read through the summary, and every message comes back with its
    // topic, sequence, log and publish times and payload bytes unchanged, in log-time order
    let recovery = recording.recovery();
    assert!(recovery.complete, "{recovery}");
    assert!(recovery.via_summary);
    assert_eq!(recovery.error, None);
    assert_eq!(recovery.messages_recovered, written.len() as u64);
    assert_eq!(recovery.messages_expected, Some(written.len() as u64));
    // one chunk per flush: the first maybe_flush flushes at once (t = 1 s, one message), then
    // t = 2 s and 3 s, and finish ends the last one
    assert_eq!(recovery.chunks_recovered, 4, "{recovery}");
    assert_bit_exact(&recording, &written);

    // AND the topics carry their schemas and counts, in the order they were added
    let names: Vec<_> = recording.topics().iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["/imu", "/mocap/pose", "/motor"]);
    let imu = recording.topic("/imu").unwrap();
    assert_eq!(imu.messages, 2500);
    assert_eq!(imu.message_encoding, "cdr");
    let schema = recording.schema("/imu").unwrap();
    assert_eq!(schema.name, IMU_SCHEMA_NAME);
    assert_eq!(schema.encoding, "ros2msg");
    assert_eq!(schema.text, IMU_SCHEMA);
    assert_eq!(recording.schema("/motor").unwrap().text, MOTOR_SCHEMA);
    assert_eq!(recording.topic_messages("/mocap/pose").count(), 250);
    assert_eq!(recording.topic_messages("/motor").count(), 1250);
}

#[test]
fn small_chunks_and_uncompressed_chunks_read_back_bit_exact() {
    // GIVEN the same flight recorded with 4 KiB chunks, zstd and uncompressed
    for compression in [Compression::Zstd, Compression::None] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("flight.mcap");
        let written = test_flight(1200);
        let options = RecorderOptions {
            chunk_size: 4096,
            compression,
            ..RecorderOptions::default()
        };
        write_file(&path, options, &written);

        // WHEN it is opened
        let recording = open(&path).unwrap();

        // THEN many chunks were written and every message is back unchanged
        let recovery = recording.recovery();
        assert!(recovery.complete, "{compression:?}: {recovery}");
        assert!(recovery.chunks_recovered > 20, "{compression:?}: {recovery}");
        assert_bit_exact(&recording, &written);
    }
}

#[test]
fn zstd_compresses_the_flight() {
    // GIVEN the same flight recorded compressed and uncompressed
    let dir = tempfile::tempdir().unwrap();
    let written = test_flight(3000);
    let mut sizes = Vec::new();
    for compression in [Compression::Zstd, Compression::None] {
        let path = dir.path().join(format!("{compression:?}.mcap"));
        let options = RecorderOptions {
            compression,
            ..RecorderOptions::default()
        };
        write_file(&path, options, &written);
        sizes.push(std::fs::metadata(&path).unwrap().len());
    }
    // THEN the zstd file is clearly smaller (the test floats are mostly noise-like mantissas,
    // as real sensor data is: about 1.8x here)
    assert!(
        sizes[0] * 4 < sizes[1] * 3,
        "zstd {} vs none {}",
        sizes[0],
        sizes[1]
    );
}

#[test]
fn an_older_log_time_is_written_with_the_latest_and_counted() {
    // GIVEN messages whose log times go back twice, once across topics
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clamp.mcap");
    let mut recorder = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let topics = add_test_topics(&mut recorder);
    let motor = TestMotor {
        stamp_ns: 0,
        thrust: [0.0; 4],
        armed: 0,
        mode: 0,
        reserved: [0; 6],
    };
    let payload = bytes_of(&motor);
    let plan = [
        (topics.imu, 0, 100),
        (topics.imu, 1, 200),
        (topics.imu, 2, 150), // back on the same topic
        (topics.motor, 0, 300),
        (topics.imu, 3, 250), // back across topics
        (topics.imu, 4, 400),
    ];
    // WHEN they are recorded and the file finished
    for (topic, seq, t) in plan {
        recorder.record(topic, seq, t, t, payload).unwrap();
    }
    let stats = recorder.finish().unwrap();

    // THEN nothing is reordered: the late ones carry the latest log time (their publish time
    // is kept), and they are counted per topic and in total
    let recording = open(&path).unwrap();
    let log_times: Vec<_> = recording.messages().iter().map(|m| m.log_time_ns).collect();
    assert_eq!(log_times, [100, 200, 200, 300, 300, 400]);
    let seqs: Vec<_> = recording.messages().iter().map(|m| m.seq).collect();
    assert_eq!(seqs, [0, 1, 2, 0, 3, 4]);
    let publish: Vec<_> = recording.messages().iter().map(|m| m.publish_time_ns).collect();
    assert_eq!(publish, [100, 200, 150, 300, 250, 400]);
    assert_eq!(stats.log_time_clamped, 2);
    assert_eq!(stats.topic("/imu").unwrap().log_time_clamped, 2);
    assert_eq!(stats.topic("/motor").unwrap().log_time_clamped, 0);
}

#[test]
fn gaps_and_restarts_are_counted_per_topic() {
    // GIVEN an IMU publisher that loses messages 3-4, is restarted (sequence back to 0), then
    // loses one more, and a motor publisher that repeats a number
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gaps.mcap");
    let mut recorder = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let topics = add_test_topics(&mut recorder);
    let payload = [0u8; 72];
    let imu_seqs = [0u64, 1, 2, 5, 6, 0, 1, 3, 4];
    let motor_seqs = [10u64, 11, 11, 12];
    let mut t = 0;
    // WHEN they are recorded
    for &seq in &imu_seqs {
        t += 1000;
        recorder.record(topics.imu, seq, t, t, &payload).unwrap();
    }
    for &seq in &motor_seqs {
        t += 1000;
        recorder.record(topics.motor, seq, t, t, &payload[..32]).unwrap();
    }
    // THEN the counters say so while recording ...
    let imu = recorder.topic_stats(topics.imu).unwrap();
    assert_eq!((imu.gaps, imu.missing, imu.restarts), (2, 3, 1));
    assert_eq!((imu.first_seq, imu.last_seq), (Some(0), Some(4)));
    // ... and at finish, where the totals add up and the clean topic shows nothing
    let stats = recorder.finish().unwrap();
    assert_eq!((stats.gaps(), stats.restarts()), (2, 1));
    let motor = stats.topic("/motor").unwrap();
    assert_eq!((motor.gaps, motor.restarts, motor.backwards), (0, 0, 1));
    let pose = stats.topic("/mocap/pose").unwrap();
    assert_eq!((pose.messages, pose.gaps, pose.restarts), (0, 0, 0));
    assert_eq!(stats.messages, 13);
    // AND the file keeps every message with its sequence number as given
    let recording = open(&path).unwrap();
    let got: Vec<_> = recording.topic_messages("/imu").map(|m| m.seq).collect();
    assert_eq!(got, imu_seqs);
}

#[test]
fn flushes_follow_the_interval_on_the_callers_clock() {
    // GIVEN a recorder with a 1 s flush interval
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flush.mcap");
    let mut recorder = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let topics = add_test_topics(&mut recorder);
    // WHEN maybe_flush is called at various times
    // THEN the first call flushes, then only a call 1 s or more after the last flush does,
    // and a clock that steps back restarts the interval without flushing
    let s = 1_000_000_000;
    assert!(recorder.maybe_flush(5 * s).unwrap());
    recorder.record(topics.imu, 0, 1, 1, &[0; 72]).unwrap();
    assert_eq!(recorder.unflushed_messages(), 1);
    assert!(!recorder.maybe_flush(5 * s + s / 2).unwrap());
    assert!(!recorder.maybe_flush(6 * s - 1).unwrap());
    assert!(recorder.maybe_flush(6 * s).unwrap());
    assert_eq!(recorder.unflushed_messages(), 0);
    assert!(!recorder.maybe_flush(2 * s).unwrap()); // stepped back
    assert!(!recorder.maybe_flush(3 * s - 1).unwrap());
    assert!(recorder.maybe_flush(3 * s).unwrap());
    let stats = recorder.finish().unwrap();
    // three timed flushes and the final one
    assert_eq!(stats.flushes, 4);
    assert_eq!(stats.bytes_written, std::fs::metadata(&path).unwrap().len());
}

#[test]
fn topics_are_checked_when_added() {
    // GIVEN a recorder with one topic
    let dir = tempfile::tempdir().unwrap();
    let mut recorder = Recorder::create(dir.path().join("t.mcap"), RecorderOptions::default()).unwrap();
    let imu = recorder
        .add_topic("/imu", IMU_SCHEMA_NAME, IMU_SCHEMA, "cdr")
        .unwrap();
    // WHEN the same topic is added again, or with another schema, or a non-cdr encoding
    // THEN the same schema gives the same id, and the rest are refused naming the topic
    assert_eq!(
        recorder
            .add_topic("/imu", IMU_SCHEMA_NAME, IMU_SCHEMA, "cdr")
            .unwrap(),
        imu
    );
    let err = recorder
        .add_topic("/imu", POSE_SCHEMA_NAME, POSE_SCHEMA, "cdr")
        .unwrap_err();
    assert!(err.to_string().contains("\"/imu\""), "{err}");
    let err = recorder
        .add_topic("/pose", POSE_SCHEMA_NAME, POSE_SCHEMA, "json")
        .unwrap_err();
    assert!(err.to_string().contains("\"json\""), "{err}");
    assert!(!err.is_fatal());
    // AND the recorder goes on
    recorder.record(imu, 0, 0, 0, &[0; 72]).unwrap();
    assert_eq!(recorder.finish().unwrap().messages, 1);
    // AND after finish it refuses to record
    let err = recorder.record(imu, 1, 1, 1, &[0; 72]).unwrap_err();
    assert!(err.to_string().contains("already finished"), "{err}");
}

#[test]
fn a_recorder_dropped_while_open_finishes_its_file() {
    // GIVEN a recorder that is dropped without finish (a clean shutdown path)
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drop.mcap");
    let written = test_flight(300);
    {
        let mut recorder = Recorder::create(&path, RecorderOptions::default()).unwrap();
        let topics = add_test_topics(&mut recorder);
        record_all(&mut recorder, &topics, &written);
    }
    // WHEN the file is opened
    let recording = open(&path).unwrap();
    // THEN it is complete
    assert!(recording.recovery().complete, "{}", recording.recovery());
    assert_bit_exact(&recording, &written);
}
