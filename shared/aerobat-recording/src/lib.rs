//! Flight recordings in [MCAP](https://mcap.dev): the recorder service's file format and the
//! reader that replay uses.
//!
//! A pure library: it does file I/O and nothing else (no IPC, no clock). Every time is passed
//! in: the log and publish times of each message, and `now` for the flush policy. It does not
//! know the bus message types either: a topic is added with its ROS 2 `.msg` schema text and
//! each message is given as payload bytes.
//!
//! # Writing
//!
//! [`Recorder::create`] opens the file; [`Recorder::add_topic`] adds a topic with a `ros2msg`
//! schema and the `cdr` message encoding, which Foxglove and PlotJuggler decode without
//! plugins; [`Recorder::record`] writes one message as the 4-byte CDR encapsulation header
//! `[0, 1, 0, 0]` (little-endian CDR) followed by the payload bytes unchanged. A `#[repr(C)]`
//! struct of naturally aligned little-endian primitives and fixed arrays is already laid out
//! as CDR (CDR aligns each field to its size, counted from the end of the encapsulation
//! header), so the schema only has to list its fields in order, padding included.
//!
//! **Chunking.** Messages go into chunks (zstd by default, [`RecorderOptions::compression`]),
//! each with a CRC of its uncompressed records and followed by per-topic message indexes. A
//! chunk ends when it grows past [`RecorderOptions::chunk_size`] or at a flush. The writer
//! runs with seeking disabled: a chunk is compressed in memory and written to the file whole
//! when it ends, so the file only grows by complete records, and what is on disk at any time
//! is the header followed by complete chunks (plus, at worst, the one being written).
//!
//! **Flush policy.** [`Recorder::maybe_flush`] (called from the service's timer with its
//! clock) ends the open chunk and hands everything buffered to the file once at least
//! [`RecorderOptions::flush_interval_ns`] (1 s by default) has passed since the last flush. A
//! killed recorder therefore loses at most the messages of the last interval: the kernel
//! keeps what was written, and each flushed chunk is readable by a streaming reader even
//! though the summary is missing. [`RecorderOptions::sync_on_flush`] adds an `fdatasync` at
//! each flush, extending that to a power loss. [`Recorder::finish`] writes the summary
//! (schemas, channels, statistics, chunk indexes) and the footer; dropping an open recorder
//! finishes it too.
//!
//! **Log times** are kept monotonic over the whole file: a message whose log time is older
//! than the latest one written is written with the latest (never reordered) and counted.
//!
//! **Sequence numbers** are followed per topic ([`TopicStats`]): a forward jump is a gap (with
//! the number of messages missing), a return to 0 a publisher restart (the bus restarts a
//! restarted publisher's sequence at 0), any other step back is counted as "backwards". Each
//! is logged through `tracing` (the first 16 per topic at warn level, the rest at debug).
//! MCAP stores 32 bits of the sequence: the file holds `seq mod 2^32`, which wraps after
//! 49 days at 1 kHz; the counters use all 64 bits.
//!
//! **Errors.** An unwritable path is an error of [`Recorder::create`] naming the path. An I/O
//! error while writing (a full disk, `ENOSPC`, is [`RecorderError::DiskFull`]) is returned
//! once, names the path, and leaves the recorder failed: nothing more is written (so the
//! chunks already in the file stay intact and readable), every later call returns
//! [`RecorderError::Failed`] with the first cause, and nothing panics, so the service around
//! it keeps the flight going. The messages of the chunk that was open when it failed are lost
//! ([`Recorder::unflushed_messages`] says how many).
//!
//! **Metadata and attachments.** [`Recorder::add_metadata`] and [`Recorder::add_attachment`]
//! write MCAP metadata records and attachments (outside the chunks, CRC-checked); the
//! stack writes its resolved config, vehicle and mission files and its version before the
//! first message ([`Embedded`]), so a recording replays without any file beside it.
//! Topics in other encodings than `cdr` (the Foxglove schemas, protobuf) are added with
//! [`Recorder::add_topic_encoded`] and their messages written as given.
//!
//! # Reading
//!
//! [`open`] reads a whole file into memory (the reference flights are about 1 MB, a long
//! flight tens of MB) and returns a [`Recording`]: its topics and schemas, its messages in
//! log-time order without the CDR header, and a [`Recovery`] report.
//!
//! **Recovery.** A finished file is read through its summary: the footer and the summary CRC
//! are checked, each chunk is found through its chunk index and read only if its CRC matches,
//! the data section CRC is checked, and the number of messages read is compared with the
//! statistics. A file without a usable summary (killed recorder, cut copy, damaged summary)
//! is scanned from the start record by record like a streaming reader: each chunk is read
//! whole and kept only if it decompresses and its CRC matches, a damaged chunk is skipped
//! (the record lengths still frame the rest of the file), and the scan stops where the file
//! ends inside a record. [`Recovery::complete`] is true only for a finished, intact file with
//! every message read; otherwise [`Recovery::error`] says where it stopped or what was
//! rejected, and the recording holds every message that is complete and intact.
//!
//! # Example
//!
//! ```
//! use aerobat_recording::{open, Recorder, RecorderOptions};
//!
//! let dir = std::env::temp_dir().join(format!("aerobat-recording-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("flight.mcap");
//!
//! let mut recorder = Recorder::create(&path, RecorderOptions::default()).unwrap();
//! let imu = recorder
//!     .add_topic("/imu", "aerobat_msgs/msg/Gyro", "uint64 stamp_ns\nfloat64[3] gyro\n", "cdr")
//!     .unwrap();
//! for seq in 0..10u64 {
//!     let t = seq * 1_000_000; // 1 kHz
//!     let mut payload = t.to_le_bytes().to_vec();
//!     for w in [0.1f64, -0.2, 0.3] {
//!         payload.extend_from_slice(&w.to_le_bytes());
//!     }
//!     recorder.record(imu, seq, t, t, &payload).unwrap();
//!     recorder.maybe_flush(t).unwrap();
//! }
//! recorder.finish().unwrap();
//!
//! let recording = open(&path).unwrap();
//! assert!(recording.recovery().complete);
//! assert_eq!(recording.topic_messages("/imu").count(), 10);
//! assert_eq!(recording.messages()[3].payload.len(), 32);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```

#![warn(missing_docs)]

mod embed;
mod reader;
mod recorder;
mod repack;
mod sink;
mod stats;

pub use embed::{AttachmentRecord, Embedded, MetadataRecord};
pub use reader::{open, ReadError, RecordedMessage, Recording, Recovery, SchemaInfo, TopicInfo};
pub use recorder::{Compression, Recorder, RecorderError, RecorderOptions, TopicId, TopicSchema};
pub use repack::{embed, repack};
pub use stats::{RecorderStats, SeqEvent, TopicStats};

/// The CDR encapsulation header written before every payload: representation `CDR_LE`
/// (`[0x00, 0x01]`) and no options.
pub const CDR_LE_HEADER: [u8; 4] = [0, 1, 0, 0];

/// The message encoding of every topic: ROS 2 CDR.
pub const MESSAGE_ENCODING_CDR: &str = "cdr";

/// The schema encoding of every topic: a ROS 2 `.msg` definition.
pub const SCHEMA_ENCODING_ROS2MSG: &str = "ros2msg";

#[cfg(test)]
mod tests {
    /// The recorder runs on the service's own thread and recordings go to test threads.
    #[test]
    fn recorder_and_recording_are_send() {
        fn send<T: Send>() {}
        send::<crate::Recorder>();
        send::<crate::Recording>();
        send::<crate::RecorderError>();
        send::<crate::ReadError>();
    }
}
