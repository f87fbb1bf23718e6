//! Damaged recordings: cut files, killed recorders (no finish, no destructor, a real SIGKILL),
//! corrupted chunks and summaries. The reader returns what is complete and says what happened.

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use aerobat_recording::{open, Compression, ReadError, Recorder, RecorderOptions, Recording};
use common::*;

/// Asserts that `recording` holds exactly the first `n` written messages, bit for bit.
fn assert_prefix(recording: &Recording, written: &[Written], n: usize) {
    let messages = recording.messages();
    assert_eq!(messages.len(), n, "{}", recording.recovery());
    for (i, (got, want)) in messages.iter().zip(written).enumerate() {
        assert_eq!(&*got.topic, want.topic, "message {i}");
        assert_eq!(got.seq, want.seq, "message {i}");
        assert_eq!(got.log_time_ns, want.log_time, "message {i}");
        assert_eq!(got.payload, want.payload(), "message {i}");
    }
}

/// Asserts that `recording` holds every written message except those of the chunk that held
/// messages `lo..hi`, in order and bit for bit.
fn assert_all_but_chunk(recording: &Recording, written: &[Written], lo: usize, hi: usize) {
    let kept: Vec<&Written> = written[..lo].iter().chain(&written[hi..]).collect();
    assert_eq!(recording.messages().len(), kept.len(), "{}", recording.recovery());
    for (got, want) in recording.messages().iter().zip(kept) {
        assert_eq!((&*got.topic, got.seq), (want.topic, want.seq));
        assert_eq!(got.log_time_ns, want.log_time);
        assert_eq!(got.payload, want.payload());
    }
}

/// Records `written` with a flush after every `every` messages; returns, for each flush,
/// (file length after it, messages in the file).
fn record_with_flushes(
    path: &Path,
    options: RecorderOptions,
    written: &[Written],
    every: usize,
) -> Vec<(u64, usize)> {
    let mut recorder = Recorder::create(path, options).unwrap();
    let topics = add_test_topics(&mut recorder);
    let mut flushes = Vec::new();
    for (i, w) in written.iter().enumerate() {
        let id = topic_id(&topics, w.topic);
        recorder
            .record(id, w.seq, w.log_time, w.publish_time, &w.payload())
            .unwrap();
        if (i + 1) % every == 0 {
            recorder.flush().unwrap();
            flushes.push((std::fs::metadata(path).unwrap().len(), i + 1));
        }
    }
    recorder.finish().unwrap();
    flushes.push((std::fs::metadata(path).unwrap().len(), written.len()));
    flushes
}

#[test]
fn a_file_cut_anywhere_gives_back_every_chunk_before_the_cut() {
    // GIVEN a finished recording of 8 flushed chunks, and the file length after each flush
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    let written = test_flight(400);
    let every = written.len() / 8 + 1;
    let flushes = record_with_flushes(&path, RecorderOptions::default(), &written, every);
    let bytes = std::fs::read(&path).unwrap();

    // WHEN the file is cut at hundreds of places, from just after the magic to one byte short
    let cuts: Vec<usize> = (8..bytes.len()).step_by(37).chain([bytes.len() - 1]).collect();
    for cut in cuts {
        let recording = Recording::from_bytes(&path, &bytes[..cut]).unwrap();
        let recovery = recording.recovery();
        // THEN it opens, is reported incomplete with a reason, and holds exactly the
        // messages of the chunks that end before the cut: those of the last flush whose
        // file length fits, or of the next one when the cut only removed that chunk's
        // message indexes (which readers do not need)
        assert!(!recovery.complete, "cut at {cut}");
        assert!(!recovery.via_summary, "cut at {cut}");
        let error = recovery.error.as_deref().unwrap_or_default();
        assert!(error.contains("did not finish"), "cut at {cut}: {error}");
        let before = flushes
            .iter()
            .rev()
            .find(|(len, _)| *len as usize <= cut)
            .map_or(0, |&(_, n)| n);
        let next = flushes
            .iter()
            .find(|(len, _)| *len as usize > cut)
            .map_or(written.len(), |&(_, n)| n);
        let n = recording.messages().len();
        assert!(
            n == before || n == next,
            "cut at {cut}: {n} messages, expected {before} or {next}"
        );
        assert_prefix(&recording, &written, n);
        assert_eq!(recovery.messages_recovered, n as u64);
    }
}

#[test]
fn a_recorder_dropped_without_finish_keeps_every_flushed_chunk() {
    // GIVEN a recorder that flushed on its 1 s timer during a 3.5 s flight and was then
    // forgotten: no finish, no destructor, as after a kill
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("forgotten.mcap");
    let written = test_flight(3500);
    let mut recorder = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let topics = add_test_topics(&mut recorder);
    let flushed = record_all(&mut recorder, &topics, &written);
    let lost = recorder.unflushed_messages();
    assert_eq!(lost as usize, written.len() - flushed);
    std::mem::forget(recorder);

    // WHEN the file is opened
    let recording = open(&path).unwrap();

    // THEN every message up to the last flush is there (at most the last second is lost),
    // and the report says the recorder did not finish
    let recovery = recording.recovery();
    assert_prefix(&recording, &written, flushed);
    assert!(!recovery.complete);
    assert!(
        recovery.error.as_deref().unwrap().contains("did not finish"),
        "{recovery}"
    );
    let last_log = written[flushed - 1].log_time;
    let end_log = written.last().unwrap().log_time;
    assert!(end_log - last_log <= 1_000_000_000, "lost more than 1 s");
    // AND the report renders as one readable line
    let line = recovery.to_string();
    assert!(
        line.starts_with(&format!("incomplete: recovered {flushed} messages")),
        "{line}"
    );
}

/// The child side of the SIGKILL test: records the test flight forever, flushing on a
/// 20 ms timer of log time, and prints how many messages each flush made durable.
#[test]
fn killed_child_process() {
    let Some(path) = std::env::var_os("AEROBAT_RECORDING_KILL_CHILD") else {
        return; // only runs when the parent test starts it
    };
    let written = test_flight(100_000);
    let options = RecorderOptions {
        flush_interval_ns: 20_000_000,
        ..RecorderOptions::default()
    };
    let mut recorder = Recorder::create(&path, options).unwrap();
    let topics = add_test_topics(&mut recorder);
    for (i, w) in written.iter().enumerate() {
        let id = topic_id(&topics, w.topic);
        recorder
            .record(id, w.seq, w.log_time, w.publish_time, &w.payload())
            .unwrap();
        if recorder.maybe_flush(w.log_time).unwrap() {
            println!("flushed {}", i + 1);
        }
        if i % 64 == 0 {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
    }
    panic!("the parent should have killed this process");
}

#[test]
fn a_recorder_killed_with_sigkill_keeps_every_flushed_chunk() {
    // GIVEN a child process recording and flushing, killed with SIGKILL after 5 flushes
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sigkill.mcap");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "killed_child_process",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("AEROBAT_RECORDING_KILL_CHILD", &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut durable = 0;
    let mut flushes = 0;
    while flushes < 5 {
        let line = lines.next().expect("child ended early").unwrap();
        if let Some(n) = line.strip_prefix("flushed ") {
            durable = n.parse::<usize>().unwrap();
            flushes += 1;
        }
    }
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success());

    // WHEN the file is opened
    let recording = open(&path).unwrap();

    // THEN it holds at least every message the last reported flush made durable, as a
    // bit-exact prefix of what the child recorded (later flushes may have landed too)
    let written = test_flight(100_000);
    let n = recording.messages().len();
    assert!(
        n >= durable,
        "{n} messages, {durable} were flushed: {}",
        recording.recovery()
    );
    assert_prefix(&recording, &written, n);
    assert!(!recording.recovery().complete);
}

#[test]
fn a_bad_crc_in_an_uncompressed_chunk_is_reported_and_the_other_chunks_kept() {
    // GIVEN a finished uncompressed recording of 6 chunks with one payload byte flipped in
    // the pose message with seq 7 (its payload bytes located in the file)
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crc.mcap");
    let written = test_flight(300);
    let every = written.len() / 6 + 1;
    let options = RecorderOptions {
        compression: Compression::None,
        ..RecorderOptions::default()
    };
    let flushes = record_with_flushes(&path, options, &written, every);
    let mut bytes = std::fs::read(&path).unwrap();
    let pose7 = written
        .iter()
        .position(|w| w.topic == "/mocap/pose" && w.seq == 7)
        .unwrap();
    let payload = written[pose7].payload();
    let at = bytes
        .windows(payload.len())
        .position(|w| w == payload)
        .expect("the uncompressed payload is in the file");
    bytes[at + 40] ^= 0x40; // inside attitude[1]

    // WHEN it is opened
    let recording = Recording::from_bytes(&path, &bytes).unwrap();

    // THEN the chunk holding that message is rejected with a chunk CRC error, the report is
    // incomplete, and every message of the other chunks is there unchanged
    let recovery = recording.recovery();
    assert!(!recovery.complete);
    assert!(recovery.via_summary);
    assert_eq!(recovery.chunks_rejected, 1);
    let error = recovery.error.as_deref().unwrap();
    assert!(error.contains("Chunk CRC failed"), "{error}");
    assert!(error.contains("data section CRC mismatch"), "{error}");
    let chunk = flushes.iter().position(|&(_, n)| n > pose7).unwrap();
    let lo = if chunk == 0 { 0 } else { flushes[chunk - 1].1 };
    let hi = flushes[chunk].1;
    assert_all_but_chunk(&recording, &written, lo, hi);
    assert_eq!(recovery.messages_expected, Some(written.len() as u64));
}

#[test]
fn a_corrupted_zstd_chunk_is_rejected_and_the_other_chunks_kept() {
    // GIVEN a finished zstd recording of 4 chunks with a byte flipped in the middle of the
    // second chunk's compressed data, in a copy without its summary (so it is scanned)
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("zstd.mcap");
    let written = test_flight(1000);
    let every = written.len() / 4 + 1;
    let flushes = record_with_flushes(&path, RecorderOptions::default(), &written, every);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut chunks = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    assert_eq!(chunks.len(), 4);
    let second = &chunks[1];
    let flip = (second.chunk_start_offset + second.chunk_length / 2) as usize;
    for summary_kept in [true, false] {
        let mut damaged = bytes.clone();
        damaged[flip] ^= 0xFF;
        if !summary_kept {
            damaged.truncate(chunks[3].chunk_start_offset as usize + chunks[3].chunk_length as usize);
        }

        // WHEN it is opened
        let recording = Recording::from_bytes(&path, &damaged).unwrap();

        // THEN the second chunk is rejected (bad CRC or undecodable zstd), the others are read
        let recovery = recording.recovery();
        assert!(!recovery.complete);
        assert_eq!(recovery.via_summary, summary_kept, "{recovery}");
        assert_eq!(recovery.chunks_rejected, 1, "{recovery}");
        assert_eq!(recovery.chunks_recovered, 3, "{recovery}");
        let error = recovery.error.as_deref().unwrap();
        assert!(
            error.contains(&format!("chunk at byte {} rejected", second.chunk_start_offset)),
            "{error}"
        );
        let (lo, hi) = (flushes[0].1, flushes[1].1);
        assert_all_but_chunk(&recording, &written, lo, hi);
    }
}

#[test]
fn a_damaged_summary_falls_back_to_scanning() {
    // GIVEN a finished recording whose summary has a flipped byte
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("summary.mcap");
    let written = test_flight(500);
    write_file(&path, RecorderOptions::default(), &written);
    let mut bytes = std::fs::read(&path).unwrap();
    let footer = mcap::read::footer(&bytes).unwrap();
    bytes[footer.summary_start as usize + 20] ^= 0x10;

    // WHEN it is opened
    let recording = Recording::from_bytes(&path, &bytes).unwrap();

    // THEN the summary CRC mismatch is reported, the file is scanned instead, and every
    // message is recovered
    let recovery = recording.recovery();
    assert!(!recovery.complete);
    assert!(!recovery.via_summary);
    assert!(
        recovery
            .error
            .as_deref()
            .unwrap()
            .contains("summary CRC mismatch"),
        "{recovery}"
    );
    assert_prefix(&recording, &written, written.len());
}

#[test]
fn files_that_are_not_recordings_are_errors_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    // GIVEN an empty file, a text file and a missing file
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let text = dir.path().join("text.mcap");
    std::fs::write(&text, b"hello, not an mcap file").unwrap();
    let missing = dir.path().join("missing.mcap");
    // WHEN they are opened
    // THEN each is an error that names the file and says why
    let err = open(&empty).unwrap_err();
    assert!(matches!(err, ReadError::NotMcap { .. }));
    assert!(err.to_string().contains("empty.mcap") && err.to_string().contains("empty"));
    let err = open(&text).unwrap_err();
    assert!(err.to_string().contains("text.mcap") && err.to_string().contains("magic"));
    let err = open(&missing).unwrap_err();
    assert!(matches!(err, ReadError::Io { .. }));
    assert!(err.to_string().contains("missing.mcap"), "{err}");
}

#[test]
fn a_file_with_only_the_header_has_no_messages() {
    // GIVEN a recorder killed after its first flush, before any message
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("header.mcap");
    let mut recorder = Recorder::create(&path, RecorderOptions::default()).unwrap();
    add_test_topics(&mut recorder);
    recorder.flush().unwrap();
    std::mem::forget(recorder);
    // WHEN it is opened
    let recording = open(&path).unwrap();
    // THEN it has the topics with their schemas but no messages, and is incomplete
    assert_eq!(recording.messages().len(), 0);
    assert_eq!(recording.topics().len(), 3);
    assert_eq!(recording.schema("/motor").unwrap().text, MOTOR_SCHEMA);
    assert!(!recording.recovery().complete);
}

#[test]
fn no_byte_flipped_in_a_chunk_header_makes_the_reader_panic() {
    // GIVEN a finished zstd recording of 4 chunks
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("headers.mcap");
    let written = test_flight(600);
    let every = written.len() / 4 + 1;
    record_with_flushes(&path, RecorderOptions::default(), &written, every);
    let bytes = std::fs::read(&path).unwrap();
    let mut chunks = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes;
    chunks.sort_by_key(|c| c.chunk_start_offset);
    let second = chunks[1].chunk_start_offset as usize;
    let data_end = (chunks[3].chunk_start_offset + chunks[3].chunk_length) as usize;
    // WHEN each byte of the second chunk's record header (opcode, length, times, sizes,
    // CRC, compression name, compressed size and the first compressed bytes: 80 bytes)
    // is flipped in turn, every bit of it (exhaustive over 80 x 8 single-bit faults), and
    // the copy is opened through its summary and, cut before the summary, by scanning
    for at in second..second + 80 {
        for bit in 0..8 {
            let mut damaged = bytes.clone();
            damaged[at] ^= 1 << bit;
            for copy in [&damaged[..], &damaged[..data_end]] {
                // THEN the reader returns (no panic, no huge allocation), never with more
                // messages than were written, and says the file is not complete
                let r = Recording::from_bytes(&path, copy).unwrap();
                assert!(r.messages().len() <= written.len(), "byte {at} bit {bit}");
                assert!(!r.recovery().complete, "byte {at} bit {bit}: {:?}", r.recovery());
            }
        }
    }
}
