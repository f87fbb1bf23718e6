//! The parts of one recording: their names, the size and span limits that end a part,
//! the ring of `recorder.keep_files`, and the free-space floor of `recorder.min_free_mb`.
//!
//! Names: the first part is the recording's own file `<stem>.mcap`; the next ones are
//! `<stem>.1.mcap`, `<stem>.2.mcap`... (part index before the extension, so the parts
//! sort together and each still ends in `.mcap`). A new recording never takes a stem
//! that has a file or a part in the folder already ([`taken`]).

use aerobat_nodes::config::RecorderConfig;
use aerobat_recording::RecorderOptions;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};

/// Bytes in a MB of the `[recorder]` keys (10^6).
pub const MB: f64 = 1e6;

/// Wall time between two free-space checks, ns (statvfs is a system call: not per
/// message).
pub const FREE_CHECK_PERIOD_NS: u64 = 1_000_000_000;

/// A part's chunk is at most this fraction of `max_file_mb`, so that the open chunk
/// (counted uncompressed by [`aerobat_recording::Recorder::size_bytes`]) cuts a part
/// at most about this much early, and the message that passes the limit adds at most
/// one chunk.
const CHUNKS_PER_PART: u64 = 16;

/// `base` split into (stem, extension with its dot; empty when none).
fn split(base: &Path) -> (String, String) {
    let name = base
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    match name.rsplit_once('.') {
        Some((s, e)) if !s.is_empty() => (s.to_string(), format!(".{e}")),
        _ => (name, String::new()),
    }
}

/// The path of part `index` of the recording `base`: `base` itself for 0, else
/// `<stem>.<index><ext>` beside it.
pub fn part_path(base: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return base.to_path_buf();
    }
    let (stem, ext) = split(base);
    base.with_file_name(format!("{stem}.{index}{ext}"))
}

/// Whether `base` names a file, or any part `<stem>.<n><ext>` of it exists beside it: a
/// new recording there could overwrite or be mixed up with an earlier one's parts.
pub fn taken(base: &Path) -> bool {
    if base.is_file() {
        return true;
    }
    let (stem, ext) = split(base);
    let prefix = format!("{stem}.");
    let dir = match base.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return false;
    };
    entries.flatten().any(|e| {
        let name = e.file_name();
        let name = name.to_string_lossy();
        name.strip_prefix(&prefix)
            .and_then(|rest| rest.strip_suffix(&ext))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    })
}

/// Free space of the file system holding `dir` for an unprivileged writer, bytes
/// (statvfs: available blocks times the fragment size).
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "a NUL byte in the path"))?;
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `c` is a NUL-terminated path and `st` a buffer of the struct statvfs fills.
    let rc = unsafe { libc::statvfs(c.as_ptr(), st.as_mut_ptr()) };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: statvfs returned 0, so it filled `st`.
    let st = unsafe { st.assume_init() };
    // fsblkcnt_t and c_ulong are u64 here but narrower on 32-bit targets
    #[allow(clippy::unnecessary_cast)]
    let (blocks, size) = (st.f_bavail as u64, st.f_frsize as u64);
    Ok(blocks.saturating_mul(size))
}

/// Why a part ended (the sidecar's `ended`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ended {
    /// It would have passed `recorder.max_file_mb`.
    MaxFileMb,
    /// Its span would have passed `recorder.max_file_s`.
    MaxFileS,
    /// The free space fell below `recorder.min_free_mb`.
    MinFreeMb,
    /// The recorder was stopped (SIGINT/SIGTERM).
    Stopped,
}

impl Ended {
    /// The name written to the sidecar: the config key that ended the part, or `stopped`.
    pub fn name(self) -> &'static str {
        match self {
            Self::MaxFileMb => "max_file_mb",
            Self::MaxFileS => "max_file_s",
            Self::MinFreeMb => "min_free_mb",
            Self::Stopped => "stopped",
        }
    }
}

/// The limits of `[recorder]` in the units the recorder counts in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Largest part, bytes (none: no limit).
    pub max_bytes: Option<u64>,
    /// Longest stack-time span of a part, ns (none: no limit).
    pub max_span_ns: Option<u64>,
    /// Parts kept, the current one included (0: all).
    pub keep: usize,
    /// Free-space floor, bytes (0: none).
    pub floor_bytes: u64,
}

impl Limits {
    /// The limits of a validated `[recorder]` section.
    pub fn of(cfg: &RecorderConfig) -> Limits {
        let positive = |v: f64, scale: f64| (v > 0.0).then_some((v * scale) as u64);
        Limits {
            max_bytes: positive(cfg.max_file_mb, MB),
            max_span_ns: positive(cfg.max_file_s, 1e9),
            keep: cfg.keep_files as usize,
            floor_bytes: (cfg.min_free_mb.max(0.0) * MB) as u64,
        }
    }

    /// The chunk size for a part: the default, or a sixteenth of the size limit when
    /// that is smaller.
    pub fn chunk_size(&self) -> u64 {
        let d = RecorderOptions::DEFAULT_CHUNK_SIZE;
        self.max_bytes.map_or(d, |m| d.min((m / CHUNKS_PER_PART).max(1)))
    }

    /// Which limit the next message would pass, if any, in a part that holds messages
    /// since log time `first_ns` and `size` bytes so far
    /// ([`aerobat_recording::Recorder::size_bytes`]); the message is logged at
    /// `stamp_ns`. A part without a message never ends here (each holds at least one).
    pub fn reached(&self, first_ns: Option<u64>, size: u64, stamp_ns: u64) -> Option<Ended> {
        let first = first_ns?;
        if self.max_bytes.is_some_and(|m| size >= m) {
            return Some(Ended::MaxFileMb);
        }
        if self
            .max_span_ns
            .is_some_and(|s| stamp_ns.saturating_sub(first) >= s)
        {
            return Some(Ended::MaxFileS);
        }
        None
    }
}

/// The finished parts of this recording that are still on disk, oldest first: only
/// files this recorder wrote are ever deleted.
#[derive(Debug, Default)]
pub struct Ring {
    finished: VecDeque<PathBuf>,
}

impl Ring {
    /// Adds a finished part.
    pub fn push(&mut self, part: PathBuf) {
        self.finished.push_back(part);
    }

    /// Finished parts on disk.
    pub fn len(&self) -> usize {
        self.finished.len()
    }

    /// Whether no finished part is on disk.
    pub fn is_empty(&self) -> bool {
        self.finished.is_empty()
    }

    /// Deletes the oldest finished parts (and their sidecars) until at most `keep` parts
    /// remain counting the one being written (`keep` 0: none is deleted).
    pub fn trim(&mut self, keep: usize) {
        while keep > 0 && self.finished.len() + 1 > keep {
            self.delete_oldest("recorder.keep_files");
        }
    }

    /// Deletes the oldest finished part and its sidecar, logged with `why`; false when
    /// there is none.
    pub fn delete_oldest(&mut self, why: &str) -> bool {
        let Some(part) = self.finished.pop_front() else {
            return false;
        };
        for f in [part.clone(), crate::summary::sidecar_path(&part)] {
            match std::fs::remove_file(&f) {
                Ok(()) => tracing::info!(path = %f.display(), "deleted the oldest part ({why})"),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => tracing::warn!(path = %f.display(), "cannot delete the oldest part ({why}): {e}"),
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_are_numbered_before_the_extension() {
        // GIVEN a recording path WHEN its parts are named THEN part 0 is the file itself
        // and part n puts `.n` before the extension (none when the name has none)
        let base = Path::new("/r/flight-1.mcap");
        assert_eq!(part_path(base, 0), base);
        assert_eq!(part_path(base, 1), Path::new("/r/flight-1.1.mcap"));
        assert_eq!(part_path(base, 12), Path::new("/r/flight-1.12.mcap"));
        assert_eq!(part_path(Path::new("/r/raw"), 2), Path::new("/r/raw.2"));
    }

    #[test]
    fn a_stem_with_parts_on_disk_is_taken_even_without_its_first_file() {
        // GIVEN a folder with part 3 of `a.mcap` only (the ring deleted the rest) and an
        // unrelated `ab.1.mcap` and `a.x.mcap`
        let dir = tempfile::tempdir().unwrap();
        for f in ["a.3.mcap", "ab.1.mcap", "a.x.mcap"] {
            std::fs::write(dir.path().join(f), b"").unwrap();
        }
        // WHEN stems are checked THEN `a` is taken, `ab` is taken by its part, `b` is free
        assert!(taken(&dir.path().join("a.mcap")));
        assert!(taken(&dir.path().join("ab.mcap")));
        assert!(!taken(&dir.path().join("b.mcap")));
        assert!(!taken(&dir.path().join("a.json")));
    }

    #[test]
    fn the_free_space_is_what_df_reports() {
        // GIVEN the temporary folder WHEN its free space is read THEN it matches `df`'s
        // available bytes (a second method) within what other writers may change meanwhile
        let dir = tempfile::tempdir().unwrap();
        let ours = free_bytes(dir.path()).unwrap();
        let out = std::process::Command::new("df")
            .args(["-B1", "--output=avail"])
            .arg(dir.path())
            .output()
            .expect("df runs");
        let text = String::from_utf8_lossy(&out.stdout);
        let df: u64 = text.lines().nth(1).unwrap().trim().parse().unwrap();
        assert!(ours.abs_diff(df) < 64 * 1024 * 1024, "statvfs {ours}, df {df}");
        // AND a folder that does not exist is an error, not 0
        assert!(free_bytes(&dir.path().join("missing")).is_err());
    }

    #[test]
    fn a_part_ends_at_the_first_limit_it_would_pass_and_never_empty() {
        // GIVEN 1 MB parts of at most 2 s
        let l = Limits {
            max_bytes: Some(1_000_000),
            max_span_ns: Some(2_000_000_000),
            keep: 0,
            floor_bytes: 0,
        };
        // THEN an empty part never ends, a full one ends by size, a long one by span
        assert_eq!(l.reached(None, 5_000_000, 9_000_000_000), None);
        assert_eq!(l.reached(Some(0), 999_999, 1_999_999_999), None);
        assert_eq!(l.reached(Some(0), 1_000_000, 0), Some(Ended::MaxFileMb));
        assert_eq!(l.reached(Some(1), 10, 2_000_000_001), Some(Ended::MaxFileS));
        // AND chunks are a sixteenth of the limit, at most the default
        assert_eq!(l.chunk_size(), 62_500);
        let big = Limits {
            max_bytes: Some(512_000_000),
            ..l
        };
        assert_eq!(big.chunk_size(), RecorderOptions::DEFAULT_CHUNK_SIZE);
    }
}
