//! Unwritable paths and full disks: clear errors naming the path, a failed state that keeps
//! reporting, and no panic.

mod common;

use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use aerobat_recording::{Recorder, RecorderError, RecorderOptions};
use common::*;

fn create_error(path: &Path) -> RecorderError {
    match Recorder::create(path, RecorderOptions::default()) {
        Ok(_) => panic!("{} should not be creatable", path.display()),
        Err(err) => err,
    }
}

#[test]
fn an_unwritable_path_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    // GIVEN a path inside a directory that does not exist, and one whose "directory" is a file
    let missing = dir.path().join("no-such-dir").join("flight.mcap");
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let under_file = file.join("flight.mcap");
    // WHEN recorders are created there
    // THEN each is a Create error whose message names the full path and the OS reason
    for (path, reason) in [
        (&missing, "No such file or directory"),
        (&under_file, "Not a directory"),
    ] {
        let err = create_error(path);
        assert!(matches!(err, RecorderError::Create { .. }), "{err:?}");
        let text = err.to_string();
        assert!(text.contains(&path.display().to_string()), "{text}");
        assert!(text.contains(reason), "{text}");
    }
}

#[test]
fn a_read_only_directory_is_an_error_naming_the_path() {
    // GIVEN a directory without write permission
    let dir = tempfile::tempdir().unwrap();
    let ro = dir.path().join("read-only");
    std::fs::create_dir(&ro).unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    let path = ro.join("flight.mcap");
    // Root (as in CI) ignores permission bits: then /proc, which nobody may create files in,
    // stands in for the read-only directory.
    let probe = ro.join("probe");
    let path = if std::fs::write(&probe, b"").is_ok() {
        std::fs::remove_file(&probe).unwrap();
        Path::new("/proc/aerobat-recording-test.mcap").to_path_buf()
    } else {
        path
    };
    // WHEN a recorder is created in it
    let err = create_error(&path);
    // THEN the error names the path
    assert!(matches!(err, RecorderError::Create { .. }), "{err:?}");
    assert!(err.to_string().contains(&path.display().to_string()), "{err}");
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
}

#[test]
fn a_full_disk_fails_the_recorder_cleanly_and_for_good() {
    // GIVEN a recorder on /dev/full, where every write fails with ENOSPC
    let path = Path::new("/dev/full");
    assert!(path.exists(), "/dev/full is needed to simulate a full disk");
    let mut recorder = Recorder::create(path, RecorderOptions::default()).unwrap();
    let topics = add_test_topics(&mut recorder);
    let written = test_flight(50);
    // WHEN messages are recorded (they are buffered) and the recorder flushes
    for w in &written {
        let id = topic_id(&topics, w.topic);
        recorder
            .record(id, w.seq, w.log_time, w.publish_time, &w.payload())
            .unwrap();
    }
    let err = recorder.maybe_flush(0).unwrap_err();

    // THEN the flush reports a full disk naming the path, and the recorder is failed
    assert!(matches!(err, RecorderError::DiskFull { .. }), "{err:?}");
    assert!(err.is_fatal());
    let text = err.to_string();
    assert!(text.contains("/dev/full") && text.contains("disk full"), "{text}");
    assert!(recorder.is_failed());
    assert!(recorder.failure().unwrap().contains("disk full"));

    // AND every later call reports that first cause instead of writing (or panicking)
    let again = recorder.record(topics.imu, 99, 99, 99, &[0; 72]).unwrap_err();
    assert!(matches!(again, RecorderError::Failed { .. }), "{again:?}");
    assert!(again.to_string().contains("disk full"), "{again}");
    assert!(matches!(
        recorder.flush().unwrap_err(),
        RecorderError::Failed { .. }
    ));
    assert!(matches!(
        recorder.add_topic("/new", "a/msg/B", "uint8 x\n", "cdr"),
        Err(RecorderError::Failed { .. })
    ));
    assert!(matches!(
        recorder.finish().unwrap_err(),
        RecorderError::Failed { .. }
    ));
    // AND the counters say how many messages were refused
    let stats = recorder.stats();
    assert_eq!(stats.messages, written.len() as u64);
    assert_eq!(stats.dropped, 1);
    assert_eq!(stats.bytes_written, 0);
    drop(recorder); // no panic on drop either
}
