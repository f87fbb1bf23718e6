//! Rewriting a recording with other [`RecorderOptions`] (tighter compression, no message
//! indexes), or with metadata and attachments added ([`embed`]): the same topics, schemas,
//! sequence numbers, log and publish times and payloads, in the same order, and the same
//! metadata and attachments first. Lossless by construction and checked by reading the
//! result back.

use crate::reader::{RecordedMessage, Recording};
use crate::recorder::{Recorder, RecorderError, RecorderOptions, TopicSchema};
use crate::stats::RecorderStats;
use crate::{AttachmentRecord, MetadataRecord};
use std::path::Path;

/// Writes the messages of `src` that `keep` keeps (all: `|_| true`) to a new file `dst`
/// with `options`, then reads `dst` back and checks it holds exactly those messages (an
/// error names the first one that differs) and the same metadata and attachments.
/// Returns the new file's stats.
pub fn repack(
    src: &Recording,
    dst: impl AsRef<Path>,
    options: RecorderOptions,
    keep: impl Fn(&RecordedMessage) -> bool,
) -> Result<RecorderStats, RecorderError> {
    write(
        src,
        dst.as_ref(),
        options,
        keep,
        src.metadata(),
        src.attachments(),
    )
}

/// Copies `src` to `dst` with `options`, every message unchanged, and with `metadata` and
/// `attachments` replacing those of `src` of the same name (the others are kept); checked
/// by reading `dst` back. The lossless way to make an existing recording self-contained.
pub fn embed(
    src: &Recording,
    dst: impl AsRef<Path>,
    options: RecorderOptions,
    metadata: &[MetadataRecord],
    attachments: &[AttachmentRecord],
) -> Result<RecorderStats, RecorderError> {
    let mut all_meta: Vec<MetadataRecord> = src
        .metadata()
        .iter()
        .filter(|m| metadata.iter().all(|n| n.name != m.name))
        .cloned()
        .collect();
    all_meta.extend_from_slice(metadata);
    let mut all_att: Vec<AttachmentRecord> = src
        .attachments()
        .iter()
        .filter(|a| attachments.iter().all(|n| n.name != a.name))
        .cloned()
        .collect();
    all_att.extend_from_slice(attachments);
    write(src, dst.as_ref(), options, |_| true, &all_meta, &all_att)
}

fn write(
    src: &Recording,
    dst: &Path,
    options: RecorderOptions,
    keep: impl Fn(&RecordedMessage) -> bool,
    metadata: &[MetadataRecord],
    attachments: &[AttachmentRecord],
) -> Result<RecorderStats, RecorderError> {
    let failed = |reason: String| RecorderError::Repack {
        path: dst.to_path_buf(),
        reason,
    };
    let mut out = Recorder::create(dst, options)?;
    for m in metadata {
        out.add_metadata(m)?;
    }
    for a in attachments {
        out.add_attachment(a)?;
    }
    let mut ids = Vec::with_capacity(src.topics().len());
    for t in src.topics() {
        let schema = t.schema.as_ref().map_or(
            TopicSchema {
                name: "",
                encoding: "",
                data: &[],
            },
            |s| TopicSchema {
                name: &s.name,
                encoding: &s.encoding,
                data: &s.data,
            },
        );
        let id = out.add_topic_encoded(&t.name, &schema, &t.message_encoding)?;
        // a thinned topic keeps its step: the smallest forward step between its messages
        let seqs: Vec<u64> = src.topic_messages(&t.name).map(|m| m.seq).collect();
        let stride = seqs
            .windows(2)
            .filter(|w| w[1] > w[0])
            .map(|w| w[1] - w[0])
            .min()
            .unwrap_or(1);
        out.set_seq_stride(id, stride);
        ids.push((t.name.clone(), id));
    }
    let kept: Vec<&RecordedMessage> = src.messages().iter().filter(|m| keep(m)).collect();
    for m in &kept {
        let Some((_, id)) = ids.iter().find(|(n, _)| *n == *m.topic) else {
            return Err(failed(format!("topic `{}` has no channel", m.topic)));
        };
        out.record(*id, m.seq, m.log_time_ns, m.publish_time_ns, &m.payload)?;
    }
    let stats = out.finish()?;
    let back = crate::open(dst).map_err(|e| failed(e.to_string()))?;
    let b = back.messages();
    if let Some(i) = (0..kept.len().max(b.len())).find(|&i| kept.get(i).copied() != b.get(i)) {
        return Err(failed(format!(
            "message {i} differs after repacking ({} read back of {})",
            b.len(),
            kept.len()
        )));
    }
    if back.metadata() != metadata || back.attachments() != attachments {
        return Err(failed(format!(
            "the metadata or attachments differ after repacking ({} and {} read back of {} and {})",
            back.metadata().len(),
            back.attachments().len(),
            metadata.len(),
            attachments.len()
        )));
    }
    if back
        .topics()
        .iter()
        .map(|t| &t.schema)
        .ne(src.topics().iter().map(|t| &t.schema))
    {
        return Err(failed("a topic's schema differs after repacking".into()));
    }
    Ok(stats)
}
