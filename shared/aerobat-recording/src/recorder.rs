//! The writing side: [`Recorder`] over mcap's `Writer`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;

use mcap::{McapError, WriteOptions, Writer};

use crate::sink::{Output, Sink, SinkCounters};
use crate::stats::{RecorderStats, SeqEvent, TopicStats};
use crate::{CDR_LE_HEADER, MESSAGE_ENCODING_CDR, SCHEMA_ENCODING_ROS2MSG};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Zstandard, mcap's default level, compressed on the recording thread (no worker threads).
    #[default]
    Zstd,
    /// Uncompressed chunks (still CRC-checked).
    None,
}

/// How a [`Recorder`] writes its file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecorderOptions {
    /// Target uncompressed size of a chunk in bytes: a chunk that has grown past it is closed
    /// before the next message. Timed flushes close chunks too: whichever comes first ends
    /// the chunk. Larger chunks compress better; each is held in memory until it ends.
    pub chunk_size: u64,
    /// Chunk compression.
    pub compression: Compression,
    /// [`Recorder::maybe_flush`] ends the open chunk and hands the file everything once at
    /// least this much time (ns, on the caller's clock) has passed since the last flush.
    pub flush_interval_ns: u64,
    /// Also `fdatasync` the file at each flush, so that a power loss (not only a killed
    /// process, which loses nothing the kernel already has) loses at most one flush interval.
    pub sync_on_flush: bool,
    /// zstd level (1..=22; 0: zstd's default, 3). Higher packs tighter and costs more CPU:
    /// the live recorder keeps the default, [`repack`](crate::repack) of a finished file
    /// can afford 19.
    pub compression_level: u32,
    /// Write a message index after each chunk (16 bytes per message, uncompressed): lets a
    /// reader seek to a time inside a chunk. Readers work without (they read whole chunks,
    /// found through the chunk indexes); off halves a small file.
    pub message_indexes: bool,
}

impl RecorderOptions {
    /// 1 MiB.
    pub const DEFAULT_CHUNK_SIZE: u64 = 1024 * 1024;
    /// 1 s.
    pub const DEFAULT_FLUSH_INTERVAL_NS: u64 = 1_000_000_000;
}

impl Default for RecorderOptions {
    /// 1 MiB zstd chunks at zstd's default level with message indexes, a flush every
    /// second, no `fdatasync`.
    fn default() -> Self {
        Self {
            chunk_size: Self::DEFAULT_CHUNK_SIZE,
            compression: Compression::Zstd,
            flush_interval_ns: Self::DEFAULT_FLUSH_INTERVAL_NS,
            sync_on_flush: false,
            compression_level: 0,
            message_indexes: true,
        }
    }
}

/// The schema of a topic added with [`Recorder::add_topic_encoded`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSchema<'a> {
    /// Schema name, like `foxglove.FrameTransforms`.
    pub name: &'a str,
    /// Schema encoding: `ros2msg`, `protobuf`, `jsonschema`...
    pub encoding: &'a str,
    /// The schema itself (text, or a serialized `FileDescriptorSet` for protobuf).
    pub data: &'a [u8],
}

/// Handle of a topic added with [`Recorder::add_topic`], valid for that recorder only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TopicId(usize);

impl TopicId {
    /// Position of the topic in [`RecorderStats::topics`].
    pub fn index(self) -> usize {
        self.0
    }
}

/// Why the recorder could not do what it was asked. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecorderError {
    /// [`repack`](crate::repack) could not copy a recording faithfully.
    #[error("repacking into {}: {reason}", path.display())]
    Repack {
        /// The new file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The file could not be created (missing or unwritable directory, read-only file system).
    #[error("cannot create recording {}: {source}", path.display())]
    Create {
        /// The recording's path.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: io::Error,
    },
    /// The disk (or quota) is full. The recorder is failed from now on.
    #[error(
        "recording {}: disk full ({source}); recording stopped, the chunks flushed before stay readable",
        path.display()
    )]
    DiskFull {
        /// The recording's path.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: io::Error,
    },
    /// Any other I/O error while writing. The recorder is failed from now on.
    #[error(
        "recording {}: write failed ({source}); recording stopped, the chunks flushed before stay readable",
        path.display()
    )]
    Write {
        /// The recording's path.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: io::Error,
    },
    /// The MCAP writer refused a request that is not an I/O error (for example more than
    /// 65535 topics). The recorder goes on.
    #[error("recording {}: {source}", path.display())]
    Mcap {
        /// The recording's path.
        path: PathBuf,
        /// The MCAP writer's error.
        #[source]
        source: McapError,
    },
    /// The recorder failed earlier and writes nothing more; `cause` is the first error.
    #[error("recording {} stopped after an earlier error: {cause}", path.display())]
    Failed {
        /// The recording's path.
        path: PathBuf,
        /// The error that stopped it.
        cause: String,
    },
    /// [`Recorder::finish`] was called already.
    #[error("recording {} is already finished", path.display())]
    Finished {
        /// The recording's path.
        path: PathBuf,
    },
    /// A [`TopicId`] that this recorder did not hand out.
    #[error("recording {}: unknown topic id {id}", path.display())]
    UnknownTopic {
        /// The recording's path.
        path: PathBuf,
        /// The index in the id.
        id: usize,
    },
    /// A topic that cannot be added as asked.
    #[error("recording {}: topic {topic:?}: {reason}", path.display())]
    InvalidTopic {
        /// The recording's path.
        path: PathBuf,
        /// The topic name.
        topic: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl RecorderError {
    /// Whether the error stopped the recorder for good (an I/O error, or a call after one).
    pub fn is_fatal(&self) -> bool {
        matches!(
            self,
            Self::DiskFull { .. } | Self::Write { .. } | Self::Failed { .. }
        )
    }
}

struct Topic {
    channel_id: u16,
    /// Messages get the CDR encapsulation header (a `cdr` topic).
    cdr: bool,
    schema_name: String,
    schema_data: Vec<u8>,
    stats: TopicStats,
    /// Sequence events logged at warn level so far (later ones go to debug).
    warnings: u32,
}

/// Events per topic logged at warn level before the rest go to debug.
const WARNINGS_PER_TOPIC: u32 = 16;

enum State {
    Open(Box<Writer<Sink>>),
    Failed(String),
    Finished,
}

/// Records topics into one MCAP file (see the crate docs for the design).
///
/// Time is never read inside: log times, publish times and the flush clock are all passed in.
/// Nothing panics on I/O: the first error is returned, the recorder stays failed, and every
/// later call returns [`RecorderError::Failed`] while the file keeps what was flushed before.
pub struct Recorder {
    path: PathBuf,
    options: RecorderOptions,
    state: State,
    topics: Vec<Topic>,
    /// Encapsulation header + payload of the message being written (reused).
    scratch: Vec<u8>,
    last_log_time: Option<u64>,
    last_flush_ns: Option<u64>,
    unflushed_messages: u64,
    messages: u64,
    flushes: u64,
    log_time_clamped: u64,
    dropped: u64,
    /// Bytes the file and the sink have accepted, counted by the sink.
    counters: Arc<SinkCounters>,
    /// Bytes the sink had accepted when the last message was recorded: a change since
    /// means the chunk it went into has been written.
    chunk_mark: u64,
    /// Uncompressed record bytes of the messages in the open chunk and their message
    /// index entries (reset when one ends).
    open_chunk_bytes: u64,
    /// Chunks ended since the first message (seen as the sink growing), count.
    chunks: u64,
    /// Bytes of the schema and channel records and of the metadata and attachment
    /// index entries, which the summary repeats.
    summary_records: u64,
}

/// Bytes of a message record besides its data (opcode, length, channel id, sequence,
/// log time, publish time) plus its message index entry (log time, offset).
const MESSAGE_RECORD_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8 + 16;

/// Bytes of a chunk record besides its records (opcode, length, start and end times,
/// uncompressed size and CRC, compression name, records length) and of a message index
/// record's header per channel, at most.
const CHUNK_OVERHEAD: u64 = 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 8;

/// Bytes of a chunk index record without its per-channel offsets, and per channel.
const CHUNK_INDEX: u64 = 1 + 8 + 8 + 8 + 8 + 8 + 4 + 8 + 4 + 4 + 8 + 8;
const CHUNK_INDEX_PER_CHANNEL: u64 = 2 + 8;

/// Bytes of the summary's fixed records at most: statistics (without per-channel
/// counts), up to 6 summary offsets, the data end, footer and closing magic.
const SUMMARY_FIXED: u64 = (1 + 8 + 8 + 2 + 4 + 4 + 4 + 4 + 8 + 8 + 4) + 6 * 26 + 13 + 29 + 8;

/// Bytes of an mcap string or byte array: a 4-byte length and the bytes.
fn field(len: usize) -> u64 {
    4 + len as u64
}

impl Recorder {
    /// Creates (or truncates) the file at `path` and writes the MCAP header into the buffer.
    pub fn create(path: impl AsRef<Path>, options: RecorderOptions) -> Result<Self, RecorderError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| RecorderError::Create {
            path: path.clone(),
            source,
        })?;
        let recorder = Self::with_output(path, Box::new(file), options)?;
        tracing::info!(path = %recorder.path.display(), "recording started");
        Ok(recorder)
    }

    /// A recorder over any output; `path` only names it in errors and logs.
    pub(crate) fn with_output(
        path: PathBuf,
        output: Box<dyn Output>,
        options: RecorderOptions,
    ) -> Result<Self, RecorderError> {
        let compression = match options.compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::None => None,
        };
        let write_options = WriteOptions::new()
            .compression(compression)
            .compression_threads(0)
            .compression_level(options.compression_level.min(22))
            .emit_message_indexes(options.message_indexes)
            .chunk_size(Some(options.chunk_size.max(1)))
            .disable_seeking(true)
            .library(concat!("aerobat-recording/", env!("CARGO_PKG_VERSION")));
        let counters = Arc::new(SinkCounters::default());
        let sink = Sink::new(output, options.sync_on_flush, Arc::clone(&counters));
        let mut recorder = Self {
            path,
            options,
            state: State::Finished,
            topics: Vec::new(),
            scratch: Vec::new(),
            last_log_time: None,
            last_flush_ns: None,
            unflushed_messages: 0,
            messages: 0,
            flushes: 0,
            log_time_clamped: 0,
            dropped: 0,
            counters,
            chunk_mark: 0,
            open_chunk_bytes: 0,
            chunks: 0,
            summary_records: 0,
        };
        // The header only goes into the sink's buffer here, so this fails only on a
        // misconfiguration; an unwritable file shows at the first flush.
        let writer = write_options.create(sink).map_err(|err| recorder.classify(err))?;
        recorder.state = State::Open(Box::new(writer));
        Ok(recorder)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The options the recorder was created with.
    pub fn options(&self) -> &RecorderOptions {
        &self.options
    }

    /// Adds a topic: its ROS 2 `.msg` schema (`schema_name` like `aerobat_msgs/msg/Imu`,
    /// `schema_text` the definition) and its message encoding, which must be `"cdr"`.
    ///
    /// Adding the same topic again with the same schema returns the same id; with another
    /// schema it is an error. Topics may be added at any time, also after messages.
    pub fn add_topic(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
        message_encoding: &str,
    ) -> Result<TopicId, RecorderError> {
        if message_encoding != MESSAGE_ENCODING_CDR {
            return Err(RecorderError::InvalidTopic {
                path: self.path.clone(),
                topic: topic.to_owned(),
                reason: format!(
                    "message encoding {message_encoding:?} is not supported here: add_topic writes \
                     {MESSAGE_ENCODING_CDR:?} (ROS 2 CDR); other encodings go through add_topic_encoded"
                ),
            });
        }
        self.add_topic_encoded(
            topic,
            &TopicSchema {
                name: schema_name,
                encoding: SCHEMA_ENCODING_ROS2MSG,
                data: schema_text.as_bytes(),
            },
            message_encoding,
        )
    }

    /// Adds a topic with any schema and message encoding, for example a Foxglove schema
    /// (`protobuf` schema encoding, a serialized `FileDescriptorSet`, `protobuf` messages).
    /// Messages of a topic whose encoding is not `cdr` are written by [`Recorder::record`]
    /// as given, without the CDR header. The same rules as [`Recorder::add_topic`] apply to
    /// adding a topic twice.
    pub fn add_topic_encoded(
        &mut self,
        topic: &str,
        schema: &TopicSchema<'_>,
        message_encoding: &str,
    ) -> Result<TopicId, RecorderError> {
        let invalid = |reason: String| RecorderError::InvalidTopic {
            path: self.path.clone(),
            topic: topic.to_owned(),
            reason,
        };
        let (schema_name, schema_text) = (schema.name, schema.data);
        if topic.is_empty() {
            return Err(invalid("the topic name is empty".into()));
        }
        if message_encoding.is_empty() {
            return Err(invalid("the message encoding is empty".into()));
        }
        if schema_name.is_empty() {
            return Err(invalid("the schema name is empty".into()));
        }
        if let Some(index) = self.topics.iter().position(|t| t.stats.topic == topic) {
            let known = &self.topics[index];
            if known.schema_name == schema_name && known.schema_data == schema_text {
                return Ok(TopicId(index));
            }
            return Err(invalid(format!(
                "already added with schema {:?}; a topic has one schema",
                known.schema_name
            )));
        }
        let writer = self.writer()?;
        let added = writer
            .add_schema(schema_name, schema.encoding, schema_text)
            .and_then(|schema_id| writer.add_channel(schema_id, topic, message_encoding, &BTreeMap::new()));
        let channel_id = added.map_err(|err| self.fail_on(err))?;
        // schema (opcode, length, id, name, encoding, data) and channel (opcode, length,
        // id, schema id, topic, encoding, empty metadata) records, as the summary repeats them
        self.summary_records += (1 + 8 + 2 + field(schema_name.len()) + field(schema.encoding.len()))
            + field(schema_text.len())
            + (1 + 8 + 2 + 2 + field(topic.len()) + field(message_encoding.len()) + 4);
        self.topics.push(Topic {
            channel_id,
            cdr: message_encoding == MESSAGE_ENCODING_CDR,
            schema_name: schema_name.to_owned(),
            schema_data: schema_text.to_owned(),
            stats: TopicStats::new(topic),
            warnings: 0,
        });
        tracing::debug!(path = %self.path.display(), topic, schema_name, "topic added");
        Ok(TopicId(self.topics.len() - 1))
    }

    /// Writes a metadata record (a named string map: what `mcap info` and Foxglove show as
    /// the file's metadata). Ends the open chunk first; write metadata before the messages
    /// so that a file cut short still holds it.
    pub fn add_metadata(&mut self, metadata: &crate::MetadataRecord) -> Result<(), RecorderError> {
        let record = mcap::records::Metadata {
            name: metadata.name.clone(),
            metadata: metadata.entries.clone(),
        };
        let writer = self.writer()?;
        let written = writer.write_metadata(&record);
        written.map_err(|err| self.fail_on(err))?;
        // its metadata index entry: opcode, length, offset, length, name
        self.summary_records += 1 + 8 + 8 + 8 + field(metadata.name.len());
        Ok(())
    }

    /// Writes an attachment (a named file with its media type, CRC-checked by readers).
    /// Ends the open chunk first.
    pub fn add_attachment(&mut self, attachment: &crate::AttachmentRecord) -> Result<(), RecorderError> {
        let record = mcap::Attachment {
            log_time: attachment.log_time_ns,
            create_time: attachment.create_time_ns,
            name: attachment.name.clone(),
            media_type: attachment.media_type.clone(),
            data: std::borrow::Cow::Borrowed(&attachment.data),
        };
        let writer = self.writer()?;
        let written = writer.attach(&record);
        written.map_err(|err| self.fail_on(err))?;
        // its attachment index entry: opcode, length, offset, length, times, size, name,
        // media type
        self.summary_records +=
            1 + 8 + 8 * 5 + field(attachment.name.len()) + field(attachment.media_type.len());
        Ok(())
    }

    /// Declares `topic` thinned to every `stride`-th sequence number: its gaps are counted
    /// against that step (a thinned topic has none of its own).
    pub fn set_seq_stride(&mut self, topic: TopicId, stride: u64) {
        if let Some(t) = self.topics.get_mut(topic.0) {
            t.stats.stride = stride.max(1);
        }
    }

    /// Writes one message: the CDR encapsulation header `[0, 1, 0, 0]` (little-endian CDR)
    /// followed by `payload`, which must already be laid out as CDR (a `#[repr(C)]` struct of
    /// little-endian primitives and fixed arrays, padding described in the schema).
    ///
    /// A `log_time_ns` older than the latest one in the file is replaced by the latest (never
    /// reordered) and counted in [`TopicStats::log_time_clamped`]. `seq` feeds the gap and
    /// restart counters; MCAP keeps 32 bits of it, so the file holds `seq mod 2^32`.
    pub fn record(
        &mut self,
        topic: TopicId,
        seq: u64,
        log_time_ns: u64,
        publish_time_ns: u64,
        payload: &[u8],
    ) -> Result<(), RecorderError> {
        let Some(entry) = self.topics.get(topic.0) else {
            return Err(RecorderError::UnknownTopic {
                path: self.path.clone(),
                id: topic.0,
            });
        };
        let (channel_id, cdr) = (entry.channel_id, entry.cdr);
        if !matches!(self.state, State::Open(_)) {
            self.dropped += 1;
            self.topics[topic.0].stats.dropped += 1;
            return Err(self.not_open());
        }
        let log_time = match self.last_log_time {
            Some(last) if log_time_ns < last => {
                self.log_time_clamped += 1;
                let entry = &mut self.topics[topic.0];
                entry.stats.log_time_clamped += 1;
                log_seq_issue(
                    &self.path,
                    entry,
                    format_args!("log time {log_time_ns} ns is older than {last} ns: written as {last} ns"),
                );
                last
            }
            _ => log_time_ns,
        };
        self.scratch.clear();
        if cdr {
            self.scratch.extend_from_slice(&CDR_LE_HEADER);
        }
        self.scratch.extend_from_slice(payload);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: seq as u32,
            log_time,
            publish_time: publish_time_ns,
        };
        let State::Open(writer) = &mut self.state else {
            unreachable!("checked above");
        };
        if let Err(err) = writer.write_to_known_channel(&header, &self.scratch) {
            self.dropped += 1;
            self.topics[topic.0].stats.dropped += 1;
            return Err(self.fail_on(err));
        }
        // mcap ends a chunk past its target size before the next message goes in: when the
        // sink grew, this message opened a new chunk
        let mark = self.counters.accepted.load(Ordering::Relaxed);
        if mark != self.chunk_mark {
            self.chunk_mark = mark;
            self.open_chunk_bytes = 0;
            self.chunks += 1;
        }
        self.open_chunk_bytes += MESSAGE_RECORD_OVERHEAD + self.scratch.len() as u64;
        self.last_log_time = Some(log_time);
        self.messages += 1;
        self.unflushed_messages += 1;
        let entry = &mut self.topics[topic.0];
        entry.stats.messages += 1;
        entry.stats.payload_bytes += payload.len() as u64;
        match entry.stats.observe_seq(seq) {
            SeqEvent::InOrder => {}
            SeqEvent::Gap { expected, missing } => log_seq_issue(
                &self.path,
                entry,
                format_args!("sequence gap: expected {expected}, got {seq} ({missing} missing)"),
            ),
            SeqEvent::Restart { previous } => log_seq_issue(
                &self.path,
                entry,
                format_args!("publisher restart: sequence back to 0 after {previous}"),
            ),
            SeqEvent::Backwards { expected } => log_seq_issue(
                &self.path,
                entry,
                format_args!("sequence went back: expected {expected}, got {seq}"),
            ),
        }
        Ok(())
    }

    /// Flushes (see [`Recorder::flush`]) if at least `flush_interval_ns` has passed on the
    /// caller's clock since the last flush; returns whether it did. Call it from a timer, not
    /// only when messages arrive. The first call flushes and starts the clock; a clock that
    /// steps back restarts it without flushing.
    pub fn maybe_flush(&mut self, now_ns: u64) -> Result<bool, RecorderError> {
        let due = match self.last_flush_ns {
            None => true,
            Some(last) if now_ns < last => {
                self.last_flush_ns = Some(now_ns);
                false
            }
            Some(last) => now_ns - last >= self.options.flush_interval_ns,
        };
        if !due {
            return Ok(false);
        }
        self.flush()?;
        self.last_flush_ns = Some(now_ns);
        Ok(true)
    }

    /// Ends the open chunk (compressing it and writing it with its message indexes) and hands
    /// every buffered byte to the file (`fdatasync` too with
    /// [`RecorderOptions::sync_on_flush`]). A reader then reads every message recorded so
    /// far, even if the process dies before [`Recorder::finish`].
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        let writer = self.writer()?;
        let result = writer.flush();
        let pending = self.unflushed_messages;
        result.map_err(|err| self.fail_on(err))?;
        self.unflushed_messages = 0;
        self.flushes += 1;
        tracing::debug!(
            path = %self.path.display(),
            messages = pending,
            bytes = self.counters.written.load(Ordering::Relaxed),
            "recording flushed"
        );
        Ok(())
    }

    /// Ends the last chunk and writes the summary (schemas, channels, statistics, chunk
    /// indexes) and the footer; returns the final counters. After it, [`Recorder::record`]
    /// returns [`RecorderError::Finished`]. On a failed recorder it returns the failure.
    pub fn finish(&mut self) -> Result<RecorderStats, RecorderError> {
        let state = std::mem::replace(&mut self.state, State::Finished);
        let mut writer = match state {
            State::Open(writer) => writer,
            other => {
                self.state = other;
                return Err(self.not_open());
            }
        };
        if let Err(err) = writer.finish() {
            let err = self.classify(err);
            self.state = State::Failed(err.to_string());
            tracing::error!(path = %self.path.display(), error = %err, "recording failed at finish");
            return Err(err);
        }
        self.flushes += 1;
        self.unflushed_messages = 0;
        drop(writer);
        let stats = self.stats();
        tracing::info!(
            path = %self.path.display(),
            messages = stats.messages,
            bytes = stats.bytes_written,
            gaps = stats.gaps(),
            restarts = stats.restarts(),
            "recording finished"
        );
        Ok(stats)
    }

    /// The counters so far.
    pub fn stats(&self) -> RecorderStats {
        RecorderStats {
            messages: self.messages,
            bytes_written: self.counters.written.load(Ordering::Relaxed),
            flushes: self.flushes,
            log_time_clamped: self.log_time_clamped,
            dropped: self.dropped,
            topics: self.topics.iter().map(|t| t.stats.clone()).collect(),
        }
    }

    /// The size the file would have if it were finished now, bytes, at most: what the
    /// sink has accepted, the open chunk's messages uncompressed (compression only
    /// shrinks them) with their message indexes, and a bound of the summary (schemas,
    /// channels, statistics, a chunk index per chunk, metadata and attachment indexes,
    /// footer). Callers cut files by it (the recorder's size limit).
    pub fn size_bytes(&self) -> u64 {
        let accepted = self.counters.accepted.load(Ordering::Relaxed);
        let channels = self.topics.len() as u64;
        // a chunk ended (flush, metadata, attachment) since the last message: none is open
        let open = if accepted == self.chunk_mark && self.open_chunk_bytes > 0 {
            self.open_chunk_bytes + CHUNK_OVERHEAD + channels * (1 + 8 + 2 + 4)
        } else {
            0
        };
        let chunk_indexes = (self.chunks + 1) * (CHUNK_INDEX + channels * CHUNK_INDEX_PER_CHANNEL);
        let summary = self.summary_records + SUMMARY_FIXED + channels * 10 + chunk_indexes;
        accepted + open + summary
    }

    /// The counters of one topic.
    pub fn topic_stats(&self, topic: TopicId) -> Option<&TopicStats> {
        self.topics.get(topic.0).map(|t| &t.stats)
    }

    /// The error that stopped the recorder, if one did.
    pub fn failure(&self) -> Option<&str> {
        match &self.state {
            State::Failed(cause) => Some(cause),
            _ => None,
        }
    }

    /// Whether an error stopped the recorder.
    pub fn is_failed(&self) -> bool {
        matches!(self.state, State::Failed(_))
    }

    /// Whether [`Recorder::finish`] completed.
    pub fn is_finished(&self) -> bool {
        matches!(self.state, State::Finished)
    }

    /// Messages recorded since the last flush: what a kill now would lose, or, on a failed
    /// recorder, what the failure lost.
    pub fn unflushed_messages(&self) -> u64 {
        self.unflushed_messages
    }

    fn writer(&mut self) -> Result<&mut Writer<Sink>, RecorderError> {
        if !matches!(self.state, State::Open(_)) {
            return Err(self.not_open());
        }
        match &mut self.state {
            State::Open(writer) => Ok(writer),
            _ => unreachable!("checked above"),
        }
    }

    fn not_open(&self) -> RecorderError {
        match &self.state {
            State::Failed(cause) => RecorderError::Failed {
                path: self.path.clone(),
                cause: cause.clone(),
            },
            _ => RecorderError::Finished {
                path: self.path.clone(),
            },
        }
    }

    /// Maps an MCAP error to ours with the path.
    fn classify(&self, err: McapError) -> RecorderError {
        let path = self.path.clone();
        match err {
            McapError::Io(source) if is_disk_full(&source) => RecorderError::DiskFull { path, source },
            McapError::Io(source) => RecorderError::Write { path, source },
            McapError::AttemptedWriteAfterFailure => RecorderError::Write {
                path,
                source: io::Error::other("the MCAP writer failed earlier"),
            },
            source => RecorderError::Mcap { path, source },
        }
    }

    /// Classifies `err`; an I/O error moves the recorder to the failed state for good.
    fn fail_on(&mut self, err: McapError) -> RecorderError {
        let err = self.classify(err);
        if err.is_fatal() {
            // Dropping the writer runs its finish(), which the failed sink refuses: nothing
            // more reaches the file.
            self.state = State::Failed(err.to_string());
            tracing::error!(path = %self.path.display(), error = %err, "recording failed");
        }
        err
    }
}

impl Drop for Recorder {
    /// A recorder dropped while open finishes its file (as a clean shutdown should); errors
    /// are logged. A killed process runs no destructor: its file keeps every flushed chunk.
    fn drop(&mut self) {
        if matches!(self.state, State::Open(_)) {
            if let Err(err) = self.finish() {
                tracing::error!(error = %err, "recording dropped without finish and could not be finished");
            }
        }
    }
}

fn is_disk_full(err: &io::Error) -> bool {
    // ENOSPC and EDQUOT on Linux.
    err.kind() == io::ErrorKind::StorageFull || matches!(err.raw_os_error(), Some(28 | 122))
}

fn log_seq_issue(path: &Path, topic: &mut Topic, what: std::fmt::Arguments<'_>) {
    topic.warnings = topic.warnings.saturating_add(1);
    if topic.warnings <= WARNINGS_PER_TOPIC {
        tracing::warn!(path = %path.display(), topic = %topic.stats.topic, "{what}");
        if topic.warnings == WARNINGS_PER_TOPIC {
            tracing::warn!(
                path = %path.display(),
                topic = %topic.stats.topic,
                "further sequence and log-time events of this topic are logged at debug level"
            );
        }
    } else {
        tracing::debug!(path = %path.display(), topic = %topic.stats.topic, "{what}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Recording;
    use std::io::Write;
    use std::sync::Mutex;

    /// A disk that takes `limit` bytes, then fails every write with ENOSPC.
    struct SmallDisk {
        data: Arc<Mutex<Vec<u8>>>,
        limit: usize,
    }

    impl Write for SmallDisk {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            let mut data = self.data.lock().unwrap();
            let room = self.limit - data.len();
            if room == 0 {
                return Err(io::Error::from_raw_os_error(28));
            }
            let n = room.min(buf.len());
            data.extend_from_slice(&buf[..n]);
            Ok(n)
        }

        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Output for SmallDisk {
        fn sync(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn imu_payload(i: u64) -> Vec<u8> {
        let mut p = i.to_le_bytes().to_vec();
        for k in 0..3 {
            p.extend_from_slice(&((i * 3 + k) as f64 * 0.001).sin().to_le_bytes());
        }
        p
    }

    #[test]
    fn a_disk_filling_up_keeps_the_chunks_written_before() {
        // GIVEN a recorder on a disk with room for a few chunks, flushing every 100 messages
        let data = Arc::new(Mutex::new(Vec::new()));
        let disk = SmallDisk {
            data: Arc::clone(&data),
            limit: 20_000,
        };
        let path = PathBuf::from("/flight/small-disk.mcap");
        let mut recorder = Recorder::with_output(path, Box::new(disk), RecorderOptions::default()).unwrap();
        let imu = recorder
            .add_topic("/imu", "t/msg/Imu", "uint64 t\nfloat64[3] w\n", "cdr")
            .unwrap();
        // WHEN it records until the disk is full
        let mut flushed = 0;
        let mut failure = None;
        for i in 0..100_000u64 {
            if let Err(err) = recorder.record(imu, i, i, i, &imu_payload(i)) {
                failure = Some(err);
                break;
            }
            if i % 100 == 99 {
                match recorder.flush() {
                    Ok(()) => flushed = i + 1,
                    Err(err) => {
                        failure = Some(err);
                        break;
                    }
                }
            }
        }
        // THEN the error is a full disk naming the path, and the recorder is failed
        let err = failure.expect("the disk fills up");
        assert!(matches!(err, RecorderError::DiskFull { .. }), "{err:?}");
        assert!(err.to_string().contains("/flight/small-disk.mcap"), "{err}");
        assert!(recorder.is_failed());
        drop(recorder);
        // AND the bytes on the disk hold every message flushed before the failure
        let bytes = data.lock().unwrap().clone();
        assert_eq!(bytes.len(), 20_000, "nothing is written past the failure");
        let recording = Recording::from_bytes("small-disk.mcap", &bytes).unwrap();
        assert!(flushed > 0);
        assert_eq!(
            recording.messages().len() as u64,
            flushed,
            "{}",
            recording.recovery()
        );
        for (i, m) in recording.messages().iter().enumerate() {
            assert_eq!(m.seq, i as u64);
            assert_eq!(m.payload, imu_payload(i as u64));
        }
        assert!(!recording.recovery().complete);
    }

    #[test]
    fn size_bytes_bounds_the_finished_file_closely() {
        // GIVEN recorders on in-memory disks with 4 KiB chunks, metadata, an attachment
        // and two topics, flushed every 500 messages
        for (n, compression) in [
            (1u64, Compression::Zstd),
            (100, Compression::Zstd),
            (1234, Compression::Zstd),
            (5000, Compression::Zstd),
            (5000, Compression::None),
        ] {
            let data = Arc::new(Mutex::new(Vec::new()));
            let disk = SmallDisk {
                data: Arc::clone(&data),
                limit: usize::MAX,
            };
            let options = RecorderOptions {
                chunk_size: 4096,
                compression,
                ..RecorderOptions::default()
            };
            let mut r = Recorder::with_output("/m.mcap".into(), Box::new(disk), options).unwrap();
            let meta = crate::MetadataRecord {
                name: "aerobat".into(),
                entries: [("k".to_string(), "v".to_string())].into(),
            };
            r.add_metadata(&meta).unwrap();
            r.add_attachment(&crate::AttachmentRecord {
                name: "a.toml".into(),
                media_type: "application/toml".into(),
                log_time_ns: 0,
                create_time_ns: 0,
                data: vec![7; 3000],
            })
            .unwrap();
            let imu = r
                .add_topic("/imu", "t/msg/Imu", "uint64 t\nfloat64[3] w\n", "cdr")
                .unwrap();
            let other = r.add_topic("/other", "t/msg/O", "uint64 t\n", "cdr").unwrap();
            // WHEN n messages are recorded and the file is finished
            for i in 0..n {
                r.record(imu, i, i, i, &imu_payload(i)).unwrap();
                if i % 3 == 0 {
                    r.record(other, i, i, i, &i.to_le_bytes()).unwrap();
                }
                if i % 500 == 499 {
                    r.flush().unwrap();
                }
            }
            let bound = r.size_bytes();
            r.finish().unwrap();
            // THEN the file (the oracle: its bytes on the disk) is at most the bound, and
            // not far below it: within one chunk plus 1 %
            let len = data.lock().unwrap().len() as u64;
            assert!(len <= bound, "{n} {compression:?}: {len} > {bound}");
            assert!(
                bound - len <= 4096 + len / 100,
                "{n} {compression:?}: {len} far below {bound}"
            );
        }
    }

    #[test]
    fn the_sink_writes_nothing_after_its_first_error() {
        // GIVEN a sink over a disk with room for 10 bytes
        let data = Arc::new(Mutex::new(Vec::new()));
        let disk = SmallDisk {
            data: Arc::clone(&data),
            limit: 10,
        };
        let mut sink = Sink::new(Box::new(disk), false, Arc::new(SinkCounters::default()));
        // WHEN 16 bytes are flushed, then more bytes are written after the error
        sink.write_all(&[1; 16]).unwrap();
        let err = sink.flush().unwrap_err();
        assert_eq!(err.raw_os_error(), Some(28));
        // THEN later writes and flushes fail too and nothing more reaches the disk
        assert!(sink.write_all(&[2; 100_000]).is_err());
        assert!(sink.flush().is_err());
        assert_eq!(*data.lock().unwrap(), vec![1; 10]);
    }
}
