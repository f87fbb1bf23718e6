//! Rewriting a recording with other [`RecorderOptions`] (tighter compression, no message
//! indexes): the same topics, schemas, sequence numbers, log and publish times and payloads,
//! in the same order. Lossless by construction and checked by reading the result back.

use crate::reader::{RecordedMessage, Recording};
use crate::recorder::{Recorder, RecorderError, RecorderOptions};
use crate::stats::RecorderStats;
use std::path::Path;

/// Writes the messages of `src` that `keep` keeps (all: `|_| true`) to a new file `dst`
/// with `options`, then reads `dst` back and checks it holds exactly those messages (an
/// error names the first one that differs). Returns the new file's stats.
pub fn repack(
    src: &Recording,
    dst: impl AsRef<Path>,
    options: RecorderOptions,
    keep: impl Fn(&RecordedMessage) -> bool,
) -> Result<RecorderStats, RecorderError> {
    let dst = dst.as_ref();
    let mut out = Recorder::create(dst, options)?;
    let mut ids = Vec::with_capacity(src.topics().len());
    for t in src.topics() {
        let (name, text) = t
            .schema
            .as_ref()
            .map_or(("", ""), |s| (s.name.as_str(), s.text.as_str()));
        let id = out.add_topic(&t.name, name, text, &t.message_encoding)?;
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
            return Err(RecorderError::Repack {
                path: dst.to_path_buf(),
                reason: format!("topic `{}` has no channel", m.topic),
            });
        };
        out.record(*id, m.seq, m.log_time_ns, m.publish_time_ns, &m.payload)?;
    }
    let stats = out.finish()?;
    let back = crate::open(dst).map_err(|e| RecorderError::Repack {
        path: dst.to_path_buf(),
        reason: e.to_string(),
    })?;
    let b = back.messages();
    if let Some(i) = (0..kept.len().max(b.len())).find(|&i| kept.get(i).copied() != b.get(i)) {
        return Err(RecorderError::Repack {
            path: dst.to_path_buf(),
            reason: format!(
                "message {i} differs after repacking ({} read back of {})",
                b.len(),
                kept.len()
            ),
        });
    }
    Ok(stats)
}
