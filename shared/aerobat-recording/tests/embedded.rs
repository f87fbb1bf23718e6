//! Metadata records and attachments: written before the messages, read back through the
//! summary's indexes and by scanning a cut file, carried over by `repack`, added by
//! `embed` without changing any message.

use aerobat_recording::{embed, open, repack, AttachmentRecord, Embedded, Recorder, RecorderOptions};
use std::collections::BTreeMap;

const SCHEMA: &str = "uint64 stamp_ns\nfloat64 x\n";

fn copies() -> Embedded {
    let mut metadata = BTreeMap::new();
    metadata.insert("version".to_string(), "0.1.0".to_string());
    metadata.insert("host".to_string(), "bench".to_string());
    Embedded {
        stack_config: Some("[stack]\nseed = 7\n".into()),
        vehicle: Some("[vehicle]\nmass = 0.58\n".into()),
        mission: Some("[[waypoint]]\nposition = [0.0, 0.0, 1.0]\n".into()),
        metadata,
    }
}

fn write_flight(path: &std::path::Path, with_copies: bool, finish: bool) {
    let mut r = Recorder::create(path, RecorderOptions::default()).unwrap();
    if with_copies {
        let (meta, files) = copies().records(42);
        r.add_metadata(&meta).unwrap();
        for f in &files {
            r.add_attachment(f).unwrap();
        }
    }
    let t = r.add_topic("/x", "test/msg/X", SCHEMA, "cdr").unwrap();
    for seq in 0..3000u64 {
        let mut payload = (seq * 1_000_000).to_le_bytes().to_vec();
        payload.extend_from_slice(&(seq as f64 * 0.5).to_le_bytes());
        r.record(t, seq, seq * 1_000_000, seq * 1_000_000, &payload)
            .unwrap();
        r.maybe_flush(seq * 1_000_000).unwrap();
    }
    if finish {
        r.finish().unwrap();
    } else {
        r.flush().unwrap();
        std::mem::forget(r); // a killed recorder: no summary, no footer
    }
}

#[test]
fn copies_read_back_through_the_summary_and_by_scanning_a_cut_file() {
    // GIVEN a finished recording and one whose recorder died (no summary), both with the
    // stack's copies written first
    let dir = tempfile::tempdir().unwrap();
    let (done, cut) = (dir.path().join("done.mcap"), dir.path().join("cut.mcap"));
    write_flight(&done, true, true);
    write_flight(&cut, true, false);
    for (path, via_summary) in [(&done, true), (&cut, false)] {
        // WHEN each is read
        let rec = open(path).unwrap();
        // THEN the copies come back whole, found the way the file allows
        assert_eq!(rec.recovery().via_summary, via_summary, "{}", rec.recovery());
        assert_eq!(rec.embedded(), copies(), "{}", path.display());
        assert!(rec.embedded().is_replayable());
        assert_eq!(rec.attachments()[0].create_time_ns, 42);
        assert_eq!(rec.attachments()[0].media_type, "application/toml");
        assert_eq!(rec.topic_messages("/x").count(), 3000);
    }
}

#[test]
fn embed_adds_copies_without_changing_a_message_and_repack_keeps_them() {
    // GIVEN a recording made without copies
    let dir = tempfile::tempdir().unwrap();
    let (old, new, again) = (
        dir.path().join("old.mcap"),
        dir.path().join("new.mcap"),
        dir.path().join("again.mcap"),
    );
    write_flight(&old, false, true);
    let src = open(&old).unwrap();
    assert!(!src.embedded().is_replayable());
    // WHEN the copies are embedded, and the result repacked with other options
    let (meta, files) = copies().records(0);
    embed(&src, &new, RecorderOptions::default(), &[meta], &files).unwrap();
    let with = open(&new).unwrap();
    let opts = RecorderOptions {
        compression_level: 19,
        message_indexes: false,
        ..RecorderOptions::default()
    };
    repack(&with, &again, opts, |_| true).unwrap();
    let repacked = open(&again).unwrap();
    // THEN every message, schema and topic is as before, and the copies are there
    for r in [&with, &repacked] {
        assert_eq!(r.messages(), src.messages());
        assert_eq!(r.topics(), src.topics());
        assert_eq!(r.embedded(), copies());
    }
    // AND embedding again replaces an attachment of the same name (no duplicate)
    let newer = AttachmentRecord {
        data: b"[vehicle]\nmass = 0.6\n".to_vec(),
        ..files[1].clone()
    };
    let third = dir.path().join("third.mcap");
    embed(&repacked, &third, RecorderOptions::default(), &[], &[newer]).unwrap();
    let t = open(&third).unwrap();
    assert_eq!(t.attachments().len(), 3);
    assert_eq!(t.embedded().vehicle.as_deref(), Some("[vehicle]\nmass = 0.6\n"));
    assert_eq!(t.messages(), src.messages());
}
