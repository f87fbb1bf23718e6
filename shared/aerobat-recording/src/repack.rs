//! Rewriting a recording with other [`RecorderOptions`] (tighter compression, no message
//! indexes): the same topics, schemas, sequence numbers, log and publish times and payloads,
//! in the same order. Lossless by construction and checked by reading the result back.

use crate::reader::Recording;
use crate::recorder::{Recorder, RecorderError, RecorderOptions};
use crate::stats::RecorderStats;
use std::path::Path;

/// Writes every message of `src` to a new file `dst` with `options`, then reads `dst` back
/// and checks it holds exactly `src`'s messages (an error names the first one that differs).
/// Returns the new file's stats.
pub fn repack(src: &Recording, dst: impl AsRef<Path>, options: RecorderOptions) -> Result<RecorderStats, RecorderError> {
    let dst = dst.as_ref();
    let mut out = Recorder::create(dst, options)?;
    let mut ids = Vec::with_capacity(src.topics().len());
    for t in src.topics() {
        let (name, text) = t.schema.as_ref().map_or(("", ""), |s| (s.name.as_str(), s.text.as_str()));
        ids.push((t.name.clone(), out.add_topic(&t.name, name, text, &t.message_encoding)?));
    }
    for m in src.messages() {
        let Some((_, id)) = ids.iter().find(|(n, _)| *n == *m.topic) else {
            return Err(RecorderError::Repack { path: dst.to_path_buf(), reason: format!("topic `{}` has no channel", m.topic) });
        };
        out.record(*id, m.seq, m.log_time_ns, m.publish_time_ns, &m.payload)?;
    }
    let stats = out.finish()?;
    let back = crate::open(dst).map_err(|e| RecorderError::Repack { path: dst.to_path_buf(), reason: e.to_string() })?;
    let (a, b) = (src.messages(), back.messages());
    if let Some(i) = (0..a.len().max(b.len())).find(|&i| a.get(i) != b.get(i)) {
        return Err(RecorderError::Repack {
            path: dst.to_path_buf(),
            reason: format!("message {i} differs after repacking ({} read back of {})", b.len(), a.len()),
        });
    }
    Ok(stats)
}
