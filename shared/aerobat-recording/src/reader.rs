//! The reading side: [`open`] a recording, whole or damaged, and say what was recovered.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{self, op, Record};
use mcap::Summary;

use crate::{AttachmentRecord, Embedded, MetadataRecord, CDR_LE_HEADER, MESSAGE_ENCODING_CDR};

/// Why a file could not be read at all.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read recording {}: {source}", path.display())]
    Io {
        /// The recording's path.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic (empty, or not an MCAP file).
    #[error("{} is not an MCAP recording: {reason}", path.display())]
    NotMcap {
        /// The recording's path.
        path: PathBuf,
        /// What was found instead.
        reason: String,
    },
}

/// What [`open`] could recover from a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovery {
    /// The file was finished (summary, statistics and footer intact and CRC-checked), every
    /// chunk passed its CRC, and every message the statistics count was read.
    pub complete: bool,
    /// Messages read (from chunks whose CRC matched).
    pub messages_recovered: u64,
    /// What went wrong, when something did: a truncation (where, and why it looks like a
    /// killed recorder), a rejected chunk (where, which CRC), a summary that could not be used.
    pub error: Option<String>,
    /// Whether the messages were found through the summary's chunk indexes (a finished file)
    /// rather than by scanning the file from its start.
    pub via_summary: bool,
    /// Chunks whose messages were read.
    pub chunks_recovered: u64,
    /// Chunks skipped because their CRC or contents were wrong.
    pub chunks_rejected: u64,
    /// Messages the file's statistics count, when its summary could be read.
    pub messages_expected: Option<u64>,
}

impl fmt::Display for Recovery {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.complete {
            write!(
                f,
                "complete: {} messages in {} chunks",
                self.messages_recovered, self.chunks_recovered
            )
        } else {
            write!(
                f,
                "incomplete: recovered {} messages from {} chunks",
                self.messages_recovered, self.chunks_recovered
            )?;
            if let Some(expected) = self.messages_expected {
                write!(f, " (of {expected} recorded)")?;
            }
            if self.chunks_rejected > 0 {
                write!(f, ", {} chunks rejected", self.chunks_rejected)?;
            }
            if let Some(error) = &self.error {
                write!(f, ": {error}")?;
            }
            Ok(())
        }
    }
}

/// The schema of a topic, as stored in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaInfo {
    /// Schema name, like `aerobat_msgs/msg/Imu`.
    pub name: String,
    /// Schema encoding (`ros2msg` for the recorder's files).
    pub encoding: String,
    /// The schema text (`.msg` definition), decoded as UTF-8 (lossily, should it not be).
    pub text: String,
    /// The schema bytes as stored (a binary `FileDescriptorSet` for protobuf schemas).
    pub data: Vec<u8>,
}

/// One topic of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// The topic name.
    pub name: String,
    /// Its schema (`None` for a schemaless channel, which the recorder never writes).
    pub schema: Option<SchemaInfo>,
    /// Message encoding (`cdr` for the recorder's files).
    pub message_encoding: String,
    /// Messages recovered on this topic.
    pub messages: u64,
}

/// One recovered message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMessage {
    /// Its topic.
    pub topic: Arc<str>,
    /// Its sequence number as stored (MCAP keeps 32 bits: `seq mod 2^32`).
    pub seq: u64,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// Publish time, ns.
    pub publish_time_ns: u64,
    /// The payload without the 4-byte CDR encapsulation header (for `cdr` topics).
    pub payload: Vec<u8>,
}

/// A recording read by [`open`]: its topics and schemas, its recovered messages in log-time
/// order, and the [`Recovery`] report.
#[derive(Debug, Clone)]
pub struct Recording {
    path: PathBuf,
    topics: Vec<TopicInfo>,
    metadata: Vec<MetadataRecord>,
    attachments: Vec<AttachmentRecord>,
    messages: Vec<RecordedMessage>,
    recovery: Recovery,
}

/// Reads the recording at `path`.
///
/// A finished file is read through its summary (chunk indexes, statistics, CRCs of the
/// summary, the data section and every chunk). A file without a usable summary (a killed
/// recorder, a cut copy) or with a damaged part is scanned from the start record by record:
/// every chunk whose CRC matches is read, a damaged chunk is skipped, and the scan stops where
/// the file ends in the middle of a record. Either way the result holds every message that is
/// complete and intact, and [`Recording::recovery`] says what happened. Only a file that cannot
/// be read or is not MCAP at all is an error.
pub fn open(path: impl AsRef<Path>) -> Result<Recording, ReadError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Recording::from_bytes(path, &bytes)
}

impl Recording {
    /// Reads a recording held in memory; `path` only names it in errors.
    pub fn from_bytes(path: impl AsRef<Path>, bytes: &[u8]) -> Result<Self, ReadError> {
        let path = path.as_ref().to_path_buf();
        if bytes.len() < mcap::MAGIC.len() || !bytes.starts_with(mcap::MAGIC) {
            let reason = if bytes.is_empty() {
                "the file is empty (a recorder killed before its first flush leaves nothing)".to_owned()
            } else {
                format!(
                    "the file ({} bytes) does not start with the MCAP magic",
                    bytes.len()
                )
            };
            return Err(ReadError::NotMcap { path, reason });
        }
        let scan = match indexed(bytes) {
            Ok(scan) => scan,
            Err(why_not) => {
                let mut scan = streamed(bytes);
                scan.problems.insert(0, why_not);
                scan
            }
        };
        Ok(scan.into_recording(path))
    }

    /// The file this recording came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What was recovered.
    pub fn recovery(&self) -> &Recovery {
        &self.recovery
    }

    /// The topics, in the order the file defines them.
    pub fn topics(&self) -> &[TopicInfo] {
        &self.topics
    }

    /// The topic named `name`.
    pub fn topic(&self, name: &str) -> Option<&TopicInfo> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// The schema of topic `name`.
    pub fn schema(&self, name: &str) -> Option<&SchemaInfo> {
        self.topic(name).and_then(|t| t.schema.as_ref())
    }

    /// Every recovered message, in log-time order (file order among equal log times, so each
    /// topic keeps its recorded order).
    pub fn messages(&self) -> &[RecordedMessage] {
        &self.messages
    }

    /// The recovered messages of topic `name`, in log-time order.
    pub fn topic_messages<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a RecordedMessage> + 'a {
        self.messages.iter().filter(move |m| &*m.topic == name)
    }

    /// The metadata records, in file order.
    pub fn metadata(&self) -> &[MetadataRecord] {
        &self.metadata
    }

    /// The attachments whose CRC matched, in file order.
    pub fn attachments(&self) -> &[AttachmentRecord] {
        &self.attachments
    }

    /// The stack's embedded copies (config, vehicle, mission, version), as far as present.
    pub fn embedded(&self) -> Embedded {
        Embedded::find(&self.metadata, &self.attachments)
    }

    /// Takes the messages out.
    pub fn into_messages(self) -> Vec<RecordedMessage> {
        self.messages
    }
}

/// A channel as the file defines it.
#[derive(Clone)]
struct Channel {
    topic: Arc<str>,
    schema_id: u16,
    message_encoding: String,
}

/// Everything one pass over the file found.
#[derive(Default)]
struct Scan {
    schemas: HashMap<u16, SchemaInfo>,
    channels: HashMap<u16, Channel>,
    /// Channel ids in order of definition.
    channel_order: Vec<u16>,
    messages: Vec<RecordedMessage>,
    metadata: Vec<MetadataRecord>,
    attachments: Vec<AttachmentRecord>,
    problems: Vec<String>,
    via_summary: bool,
    chunks_recovered: u64,
    chunks_rejected: u64,
    messages_expected: Option<u64>,
    /// The pass read everything the file declares (footer reached, counts match).
    reached_end: bool,
}

/// A message read from a chunk, before its channel is resolved.
struct RawMessage<'a> {
    header: records::MessageHeader,
    data: Cow<'a, [u8]>,
}

impl Scan {
    fn add_schema(&mut self, header: records::SchemaHeader, data: &[u8]) {
        self.schemas.entry(header.id).or_insert_with(|| SchemaInfo {
            name: header.name,
            encoding: header.encoding,
            text: String::from_utf8_lossy(data).into_owned(),
            data: data.to_vec(),
        });
    }

    /// Keeps a metadata or attachment record (the parser checked an attachment's CRC);
    /// any other record is ignored, an unparsable one is a problem named by its offset.
    fn side_record(&mut self, opcode: u8, body: &[u8], offset: usize) {
        match mcap::parse_record(opcode, body) {
            Ok(Record::Metadata(m)) => self.metadata.push(MetadataRecord {
                name: m.name,
                entries: m.metadata,
            }),
            Ok(Record::Attachment { header, data, .. }) => self.attachments.push(AttachmentRecord {
                name: header.name,
                media_type: header.media_type,
                log_time_ns: header.log_time,
                create_time_ns: header.create_time,
                data: data.into_owned(),
            }),
            Ok(_) => {}
            Err(err) => self.problems.push(format!(
                "the {} record at byte {offset} was skipped: {err}",
                opcode_name(opcode)
            )),
        }
    }

    fn add_channel(&mut self, channel: records::Channel) {
        if self.channels.contains_key(&channel.id) {
            return;
        }
        self.channel_order.push(channel.id);
        self.channels.insert(
            channel.id,
            Channel {
                topic: Arc::from(channel.topic.as_str()),
                schema_id: channel.schema_id,
                message_encoding: channel.message_encoding,
            },
        );
    }

    /// Reads one chunk record body (header + compressed records). Its records are kept only
    /// if the whole chunk decompresses and its CRC matches; otherwise it counts as rejected.
    fn read_chunk(&mut self, body: &[u8], offset: usize) {
        match chunk_records(body) {
            Ok(records) => {
                let mut unknown = 0u64;
                let mut malformed = 0u64;
                for record in records {
                    match record {
                        Record::Schema { header, data } => self.add_schema(header, &data),
                        Record::Channel(channel) => self.add_channel(channel),
                        Record::Message { header, data } => match self.message(RawMessage { header, data }) {
                            Ok(()) => {}
                            Err(MessageProblem::UnknownChannel) => unknown += 1,
                            Err(MessageProblem::NotCdr) => malformed += 1,
                        },
                        _ => {}
                    }
                }
                self.chunks_recovered += 1;
                if unknown > 0 {
                    self.problems.push(format!(
                        "chunk at byte {offset}: {unknown} messages on channels the file never \
                         defines (defined in a rejected chunk?) were skipped"
                    ));
                }
                if malformed > 0 {
                    self.problems.push(format!(
                        "chunk at byte {offset}: {malformed} cdr messages without a \
                         little-endian CDR header were skipped"
                    ));
                }
            }
            Err(err) => {
                self.chunks_rejected += 1;
                self.problems
                    .push(format!("chunk at byte {offset} rejected: {err}"));
            }
        }
    }

    fn message(&mut self, raw: RawMessage<'_>) -> Result<(), MessageProblem> {
        let channel = self
            .channels
            .get(&raw.header.channel_id)
            .ok_or(MessageProblem::UnknownChannel)?;
        let payload = if channel.message_encoding == MESSAGE_ENCODING_CDR {
            // Byte 0 is reserved, byte 1 the representation (1 = CDR little-endian); bytes 2-3
            // are options, which plain CDR leaves at 0.
            match &*raw.data {
                [h0, h1, _, _, rest @ ..] if [*h0, *h1] == CDR_LE_HEADER[..2] => rest.to_vec(),
                _ => return Err(MessageProblem::NotCdr),
            }
        } else {
            raw.data.into_owned()
        };
        self.messages.push(RecordedMessage {
            topic: Arc::clone(&channel.topic),
            seq: u64::from(raw.header.sequence),
            log_time_ns: raw.header.log_time,
            publish_time_ns: raw.header.publish_time,
            payload,
        });
        Ok(())
    }

    fn into_recording(mut self, path: PathBuf) -> Recording {
        // Stable: equal log times keep file order.
        self.messages.sort_by_key(|m| m.log_time_ns);
        let mut counts: HashMap<&str, u64> = HashMap::new();
        for m in &self.messages {
            *counts.entry(&m.topic).or_default() += 1;
        }
        let topics = self
            .channel_order
            .iter()
            .map(|id| {
                let channel = &self.channels[id];
                TopicInfo {
                    name: channel.topic.to_string(),
                    schema: self.schemas.get(&channel.schema_id).cloned(),
                    message_encoding: channel.message_encoding.clone(),
                    messages: counts.get(&*channel.topic).copied().unwrap_or(0),
                }
            })
            .collect();
        let messages_recovered = self.messages.len() as u64;
        if let Some(expected) = self.messages_expected {
            if expected != messages_recovered && self.problems.is_empty() {
                self.problems.push(format!(
                    "the statistics count {expected} messages, {messages_recovered} were read"
                ));
            }
        }
        let complete = self.reached_end && self.problems.is_empty();
        let recovery = Recovery {
            complete,
            messages_recovered,
            error: (!self.problems.is_empty()).then(|| self.problems.join("; ")),
            via_summary: self.via_summary,
            chunks_recovered: self.chunks_recovered,
            chunks_rejected: self.chunks_rejected,
            messages_expected: self.messages_expected,
        };
        if !recovery.complete {
            tracing::warn!(path = %path.display(), "{recovery}");
        }
        Recording {
            path,
            topics,
            metadata: self.metadata,
            attachments: self.attachments,
            messages: self.messages,
            recovery,
        }
    }
}

enum MessageProblem {
    UnknownChannel,
    NotCdr,
}

/// Decompresses a chunk record body and returns its records, or the first error (bad CRC,
/// decompression failure, a record cut by the chunk's end).
/// Largest uncompressed chunk accepted, bytes: a damaged header can claim any size, and
/// the decompressor reserves what it claims (the recorder's chunks are about 1 MiB).
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// The records of one chunk. The chunk is decompressed and its CRC checked before any
/// record in it is parsed, and every record length is checked against what is left: a
/// damaged chunk (a flipped bit in its header or its compressed bytes) is refused with
/// the reason, never trusted for an allocation size.
fn chunk_records(body: &[u8]) -> Result<Vec<Record<'static>>, String> {
    let Record::Chunk { header, data } = mcap::parse_record(op::CHUNK, body).map_err(|e| e.to_string())?
    else {
        return Err("not a chunk record".into());
    };
    if header.uncompressed_size > MAX_CHUNK_BYTES || header.compressed_size > body.len() as u64 {
        return Err(format!(
            "implausible chunk header (uncompressed {} bytes, compressed {} bytes in a {}-byte record)",
            header.uncompressed_size,
            header.compressed_size,
            body.len()
        ));
    }
    let raw: Cow<'_, [u8]> = match header.compression.as_str() {
        "" => Cow::Borrowed(&data[..]),
        "zstd" => Cow::Owned(
            zstd::bulk::decompress(&data, header.uncompressed_size as usize)
                .map_err(|e| format!("zstd: {e}"))?,
        ),
        other => return Err(format!("compression `{other}` is not supported (zstd or none)")),
    };
    if raw.len() as u64 != header.uncompressed_size {
        return Err(format!(
            "chunk decompressed to {} bytes, its header says {}",
            raw.len(),
            header.uncompressed_size
        ));
    }
    if header.uncompressed_crc != 0 {
        let got = crc32(&raw);
        if got != header.uncompressed_crc {
            return Err(format!(
                "Chunk CRC failed (expected {:08X}, got {got:08X})",
                header.uncompressed_crc
            ));
        }
    }
    let mut records = Vec::new();
    let mut rest = &raw[..];
    while !rest.is_empty() {
        let (Some(&opcode), Some(len)) = (rest.first(), rest.get(1..9)) else {
            return Err(format!(
                "a record header cut short ({} bytes left in the chunk)",
                rest.len()
            ));
        };
        let len = u64::from_le_bytes(len.try_into().unwrap_or([0xFF; 8]));
        let Some(body) = usize::try_from(len).ok().and_then(|n| rest.get(9..9 + n)) else {
            return Err(format!(
                "a record of {len} bytes with {} left in the chunk",
                rest.len() - 9
            ));
        };
        records.push(
            mcap::parse_record(opcode, body)
                .map_err(|e| e.to_string())?
                .into_owned(),
        );
        rest = &rest[9 + body.len()..];
    }
    Ok(records)
}

/// Reads a finished file through its summary. `Err` says why it cannot (no footer, no
/// summary, a summary CRC mismatch, no chunk indexes): then the file is scanned instead.
fn indexed(bytes: &[u8]) -> Result<Scan, String> {
    const DATA_END_RECORD_LEN: usize = 1 + 8 + 4;
    let footer = mcap::read::footer(bytes).map_err(|err| {
        format!(
            "no footer ({err}): the recorder did not finish the file (killed, or the file was \
             cut); read by scanning from the start"
        )
    })?;
    let footer_start = bytes.len() - mcap::MAGIC.len() - (1 + 8 + 20);
    let summary_start = usize::try_from(footer.summary_start).unwrap_or(usize::MAX);
    if summary_start == 0 || summary_start > footer_start {
        return Err("the file has no summary section; read by scanning".to_owned());
    }
    if footer.summary_crc != 0 {
        // The summary CRC covers the summary section and the footer up to the CRC field.
        let calculated = crc32(&bytes[summary_start..bytes.len() - mcap::MAGIC.len() - 4]);
        if calculated != footer.summary_crc {
            return Err(format!(
                "summary CRC mismatch (stored {:08x}, computed {calculated:08x}); read by scanning",
                footer.summary_crc
            ));
        }
    }
    let summary = match Summary::read(bytes) {
        Ok(Some(summary)) => summary,
        Ok(None) => return Err("the file has no summary; read by scanning".to_owned()),
        Err(err) => return Err(format!("the summary cannot be read ({err}); read by scanning")),
    };
    let expected = summary.stats.as_ref().map(|s| s.message_count);
    if summary.chunk_indexes.is_empty() && expected.unwrap_or(0) > 0 {
        return Err("the summary has no chunk indexes; read by scanning".to_owned());
    }

    let mut scan = Scan {
        via_summary: true,
        messages_expected: expected,
        ..Scan::default()
    };
    let mut schema_ids: Vec<_> = summary.schemas.keys().copied().collect();
    schema_ids.sort_unstable();
    for id in schema_ids {
        let schema = &summary.schemas[&id];
        scan.schemas.insert(
            id,
            SchemaInfo {
                name: schema.name.clone(),
                encoding: schema.encoding.clone(),
                text: String::from_utf8_lossy(&schema.data).into_owned(),
                data: schema.data.to_vec(),
            },
        );
    }
    let mut channel_ids: Vec<_> = summary.channels.keys().copied().collect();
    channel_ids.sort_unstable();
    for id in channel_ids {
        let channel = &summary.channels[&id];
        scan.add_channel(records::Channel {
            id,
            schema_id: channel.schema.as_ref().map_or(0, |s| s.id),
            topic: channel.topic.clone(),
            message_encoding: channel.message_encoding.clone(),
            metadata: Default::default(),
        });
    }

    // The data section ends with the data end record, just before the summary.
    if let Some(data_end) = summary_start.checked_sub(DATA_END_RECORD_LEN) {
        let record = &bytes[data_end..summary_start];
        if record[0] == op::DATA_END {
            let saved = u32::from_le_bytes(record[9..13].try_into().expect("4 bytes"));
            let calculated = crc32(&bytes[..data_end]);
            if saved != 0 && saved != calculated {
                scan.problems.push(format!(
                    "data section CRC mismatch (stored {saved:08x}, computed {calculated:08x})"
                ));
            }
        }
    }

    // Metadata and attachments sit between the chunks, found through their indexes.
    let side = summary.metadata_indexes.iter().map(|m| (m.offset, m.length));
    let side = side.chain(summary.attachment_indexes.iter().map(|a| (a.offset, a.length)));
    let mut side: Vec<_> = side.collect();
    side.sort_unstable();
    for (offset, length) in side {
        let start = usize::try_from(offset).unwrap_or(usize::MAX);
        let end = start.saturating_add(usize::try_from(length).unwrap_or(usize::MAX));
        if end > summary_start || end < start.saturating_add(9) {
            scan.problems.push(format!(
                "a metadata or attachment index points at byte {start}, past the data"
            ));
            continue;
        }
        scan.side_record(bytes[start], &bytes[start + 9..end], start);
    }

    let mut chunks = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    for index in &chunks {
        let start = usize::try_from(index.chunk_start_offset).unwrap_or(usize::MAX);
        let end = start.saturating_add(usize::try_from(index.chunk_length).unwrap_or(usize::MAX));
        if end > summary_start || end < start + 9 || bytes[start] != op::CHUNK {
            scan.chunks_rejected += 1;
            scan.problems.push(format!(
                "the chunk index points at byte {start}, where no chunk is"
            ));
            continue;
        }
        scan.read_chunk(&bytes[start + 9..end], start);
    }
    scan.reached_end = true;
    Ok(scan)
}

/// Scans the file record by record from its start, as a streaming reader does: chunks are
/// read (and CRC-checked) as they come, schemas and channels collected, and the scan ends at
/// the footer, or where a record is cut off by the end of the file.
fn streamed(bytes: &[u8]) -> Scan {
    let mut scan = Scan::default();
    let mut pos = mcap::MAGIC.len();
    loop {
        if pos == bytes.len() {
            scan.problems.push(format!(
                "the file ends after {pos} bytes, at a record boundary, without a data end \
                 record or footer: the recorder did not finish it (killed?)"
            ));
            break;
        }
        if pos + 9 > bytes.len() {
            scan.problems.push(format!(
                "the file ends after {} bytes, inside the record header at byte {pos}: the \
                 recorder did not finish it (killed?) or the file was cut",
                bytes.len()
            ));
            break;
        }
        let opcode = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let end = usize::try_from(len)
            .ok()
            .and_then(|len| (pos + 9).checked_add(len))
            .filter(|&end| end <= bytes.len());
        let Some(end) = end else {
            scan.problems.push(format!(
                "the file ends after {} bytes, inside a {} record starting at byte {pos} \
                 ({len} bytes long): the recorder did not finish it (killed?) or the file \
                 was cut",
                bytes.len(),
                opcode_name(opcode)
            ));
            break;
        };
        let body = &bytes[pos + 9..end];
        match opcode {
            op::CHUNK => scan.read_chunk(body, pos),
            op::SCHEMA | op::CHANNEL | op::MESSAGE => match mcap::parse_record(opcode, body) {
                Ok(Record::Schema { header, data }) => scan.add_schema(header, &data),
                Ok(Record::Channel(channel)) => scan.add_channel(channel),
                Ok(Record::Message { header, data }) => {
                    if scan.message(RawMessage { header, data }).is_err() {
                        scan.problems
                            .push(format!("the message at byte {pos} was skipped"));
                    }
                }
                Ok(_) => {}
                Err(err) => scan.problems.push(format!(
                    "the {} record at byte {pos} was skipped: {err}",
                    opcode_name(opcode)
                )),
            },
            op::METADATA | op::ATTACHMENT => scan.side_record(opcode, body, pos),
            op::DATA_END => {
                if let Ok(Record::DataEnd(data_end)) = mcap::parse_record(opcode, body) {
                    let calculated = crc32(&bytes[..pos]);
                    let saved = data_end.data_section_crc;
                    if saved != 0 && saved != calculated {
                        scan.problems.push(format!(
                            "data section CRC mismatch (stored {saved:08x}, computed {calculated:08x})"
                        ));
                    }
                }
            }
            op::STATISTICS => {
                if let Ok(Record::Statistics(stats)) = mcap::parse_record(opcode, body) {
                    scan.messages_expected = Some(stats.message_count);
                }
            }
            op::FOOTER => {
                if bytes.len() != end + mcap::MAGIC.len() || !bytes.ends_with(mcap::MAGIC) {
                    scan.problems
                        .push(format!("bad end magic after the footer at byte {pos}"));
                }
                scan.reached_end = true;
                break;
            }
            _ => {}
        }
        pos = end;
    }
    scan
}

fn opcode_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::STATISTICS => "statistics",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        op::METADATA => "metadata",
        op::ATTACHMENT => "attachment",
        _ => "unknown",
    }
}

/// The CRC-32 (IEEE) of MCAP.
fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}
