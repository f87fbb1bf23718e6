//! Checkpoint files: where a service keeps its node's memory for the process that replaces
//! it (warm restarts, `aerobat_nodes::checkpoint`).
//!
//! One file per service and stack, `<shm>/<prefix>checkpoint_<service>` (`/dev/shm` when
//! it exists: memory, not disk), mapped shared and written in place after every step: a
//! kill -9 loses nothing written before it (the pages belong to the file, not to the
//! process). The state is serialised with `postcard` (compact, every float exact)
//! straight into the mapping, so a save allocates nothing.
//!
//! **Torn writes.** Two slots, written in turn. A save first marks its slot invalid
//! (sequence 0), then writes the bytes, their length, stamp and hash, and only then the
//! new sequence number. A process killed in the middle leaves that slot invalid and the
//! other one whole; [`load`] takes the valid slot with the higher sequence number whose
//! hash matches its bytes.
//!
//! **Which start is warm.** The supervisor sets [`WARM_ENV`] when it restarts a service;
//! only then does [`Warm::start`] resume from the file. A first start truncates it, so a
//! file left by an earlier stack on the same prefix is never taken for this one. The
//! supervisor removes the files when the stack stops (`aerobat_bus::remove_checkpoints`).

use aerobat_nodes::Checkpointed;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::fs::OpenOptions;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{compiler_fence, AtomicU64, Ordering};
use std::time::Instant;

/// Set (to `1`) by the supervisor in the environment of a restarted service: resume from
/// the checkpoint of the process it replaces.
pub const WARM_ENV: &str = "AEROBAT_WARM_RESTART";

/// Bytes a saved state may take: the estimator's holds its IMU history (about 2 kB per
/// step of `estimator.history_len`, 50 by default), the controller's up to two plans of
/// 32 segments (about 10 kB each). A larger state is not saved (logged and counted).
pub const CAPACITY: usize = 512 * 1024;

const MAGIC: u64 = u64::from_le_bytes(*b"AEROCKP1");
/// File header: the magic, the hash of the state's format name, then reserved space
/// (keeps the slots 64-byte aligned).
const HEADER: usize = 64;
/// Slot header: sequence, stamp, length, hash (u64 each).
const SLOT_HEADER: usize = 32;
const SLOT: usize = SLOT_HEADER + CAPACITY;
/// The size of a checkpoint file, bytes.
pub const FILE_LEN: usize = HEADER + 2 * SLOT;

/// The checkpoint file of `service` in the stack on `prefix` (the bus's
/// `checkpoint_path`: a private prefix's owner removes them too).
pub fn path(prefix: &str, service: &str) -> PathBuf {
    aerobat_bus::checkpoint_path(prefix, service)
}

/// 64-bit hash of `bytes` (FNV-1a over 8-byte words, then a final mix): detects a slot
/// whose bytes are not the ones its header describes.
fn hash(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ bytes.len() as u64;
    let mut words = bytes.chunks_exact(8);
    for w in &mut words {
        let mut a = [0u8; 8];
        a.copy_from_slice(w);
        h = (h ^ u64::from_le_bytes(a)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    for &b in words.remainder() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^ (h >> 33)
}

/// Why a checkpoint could not be saved or loaded.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be made, mapped or read.
    #[error("checkpoint `{path}`: {why}")]
    File {
        /// The file.
        path: PathBuf,
        /// What failed.
        why: String,
    },
    /// The state does not fit in a slot, or does not serialise.
    #[error("checkpoint: the state does not serialise into {CAPACITY} bytes: {0}")]
    Encode(postcard::Error),
    /// No slot holds a whole state, or the newest one is not a state of this node.
    #[error("checkpoint `{path}`: {why}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

/// The writing side: a mapped checkpoint file.
pub struct CheckpointWriter {
    base: *mut u8,
    path: PathBuf,
    seq: u64,
}

// SAFETY: the mapping is owned by the writer alone; nothing in it is shared in-process.
unsafe impl Send for CheckpointWriter {}

impl CheckpointWriter {
    /// Creates (or truncates) the file at `path` for states of `format` (a name that
    /// changes with the state's type, [`format_of`]) and maps it; the next save gets
    /// sequence number `after + 1` (a resumed writer continues above the state it
    /// resumed).
    pub fn create(path: &Path, format: &str, after: u64) -> Result<Self, CheckpointError> {
        let err = |why: String| CheckpointError::File {
            path: path.to_path_buf(),
            why,
        };
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .map_err(|e| err(format!("cannot create it: {e}")))?;
        f.set_len(FILE_LEN as u64)
            .map_err(|e| err(format!("cannot size it: {e}")))?;
        // SAFETY: a fresh shared mapping of a file this process just sized; the file
        // stays mapped after `f` closes; the pointer is checked below.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                FILE_LEN,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                f.as_raw_fd(),
                0,
            )
        };
        if base == libc::MAP_FAILED {
            return Err(err(format!("cannot map it: {}", std::io::Error::last_os_error())));
        }
        let w = Self {
            base: base.cast(),
            path: path.to_path_buf(),
            seq: after,
        };
        // SAFETY: the mapping is FILE_LEN bytes, page aligned.
        unsafe {
            w.word(8).store(hash(format.as_bytes()), Ordering::Relaxed);
            w.word(0).store(MAGIC, Ordering::Release);
        }
        Ok(w)
    }

    /// The u64 at byte `offset` (a multiple of 8 inside the mapping).
    ///
    /// # Safety
    /// `offset + 8 <= FILE_LEN` and `offset % 8 == 0`.
    unsafe fn word(&self, offset: usize) -> &AtomicU64 {
        &*(self.base.add(offset) as *const AtomicU64)
    }

    /// Saves `state` (anything serde serialises: a node's checkpoint view) with its stamp
    /// (ns) into the older slot; returns the bytes it took. Allocates nothing.
    pub fn save(&mut self, stamp_ns: u64, state: &impl Serialize) -> Result<usize, CheckpointError> {
        let seq = self.seq + 1;
        let slot = HEADER + (seq % 2) as usize * SLOT;
        // SAFETY: every offset is a multiple of 8 inside the mapping; the data region
        // [slot + SLOT_HEADER, slot + SLOT) is written by this process only.
        unsafe {
            self.word(slot).store(0, Ordering::Release);
            compiler_fence(Ordering::SeqCst);
            let data = std::slice::from_raw_parts_mut(self.base.add(slot + SLOT_HEADER), CAPACITY);
            let n = postcard::to_slice(state, data)
                .map_err(CheckpointError::Encode)?
                .len();
            let h = hash(&data[..n]);
            self.word(slot + 8).store(stamp_ns, Ordering::Relaxed);
            self.word(slot + 16).store(n as u64, Ordering::Relaxed);
            self.word(slot + 24).store(h, Ordering::Relaxed);
            compiler_fence(Ordering::SeqCst);
            self.word(slot).store(seq, Ordering::Release);
            self.seq = seq;
            Ok(n)
        }
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for CheckpointWriter {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `create`, unmapped once.
        unsafe {
            libc::munmap(self.base.cast(), FILE_LEN);
        }
    }
}

/// A state read back from a checkpoint file.
#[derive(Clone, Debug, PartialEq)]
pub struct Loaded<T> {
    /// Its sequence number (saves since the file was made, from 1).
    pub seq: u64,
    /// The stamp it was saved with, ns.
    pub stamp_ns: u64,
    /// The state.
    pub state: T,
}

fn u64_at(bytes: &[u8], offset: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&bytes[offset..offset + 8]);
    u64::from_le_bytes(a)
}

/// The format name of checkpoints of `T`: its type name and the crate version (postcard
/// is not self-describing: a file of another type or build must not be decoded).
pub fn format_of<T>() -> String {
    format!("{}@{}", std::any::type_name::<T>(), env!("CARGO_PKG_VERSION"))
}

/// The newest whole state of `format` in the checkpoint file at `path`.
pub fn load<T: DeserializeOwned>(path: &Path, format: &str) -> Result<Loaded<T>, CheckpointError> {
    use std::os::unix::fs::FileExt;
    let unreadable = |e: std::io::Error| CheckpointError::File {
        path: path.to_path_buf(),
        why: format!("cannot read it: {e}"),
    };
    let invalid = |why: String| CheckpointError::Invalid {
        path: path.to_path_buf(),
        why,
    };
    // only the headers and the saved bytes are read, not the whole 1 MB: a restart
    // waits for this
    let f = std::fs::File::open(path).map_err(unreadable)?;
    let file_len = f.metadata().map_err(unreadable)?.len();
    let read = |at: usize, n: usize| -> Option<Vec<u8>> {
        let mut b = vec![0; n];
        f.read_exact_at(&mut b, at as u64).ok().map(|()| b)
    };
    let head = read(0, HEADER).unwrap_or_default();
    if file_len != FILE_LEN as u64 || head.len() != HEADER || u64_at(&head, 0) != MAGIC {
        return Err(invalid(format!(
            "not a checkpoint file ({file_len} bytes, want {FILE_LEN} starting with the magic)"
        )));
    }
    if u64_at(&head, 8) != hash(format.as_bytes()) {
        return Err(invalid(format!(
            "it holds states of another type or build, not `{format}`"
        )));
    }
    let whole = |slot: usize| {
        let at = HEADER + slot * SLOT;
        let h = read(at, SLOT_HEADER)?;
        let (seq, stamp, len, sum) = (
            u64_at(&h, 0),
            u64_at(&h, 8),
            u64_at(&h, 16) as usize,
            u64_at(&h, 24),
        );
        if seq == 0 || len > CAPACITY {
            return None;
        }
        let data = read(at + SLOT_HEADER, len)?;
        (hash(&data) == sum).then_some((seq, stamp, data))
    };
    let newest = [whole(0), whole(1)]
        .into_iter()
        .flatten()
        .max_by_key(|(seq, ..)| *seq)
        .ok_or_else(|| invalid("no slot holds a whole state (none saved yet)".into()))?;
    let (seq, stamp_ns, data) = newest;
    let state = postcard::from_bytes(&data)
        .map_err(|e| invalid(format!("save {seq} is not a state of this node: {e}")))?;
    Ok(Loaded { seq, stamp_ns, state })
}

/// A service's warm-restart side: resumes its node at start when the supervisor restarted
/// it, and saves the node after each step.
pub struct Warm {
    writer: Option<CheckpointWriter>,
    service: &'static str,
    failures: u64,
}

impl Warm {
    /// Opens the checkpoint of `service` on `prefix`. When [`WARM_ENV`] is set, first
    /// resumes `node` from the file's newest state and returns its stamp (ns); a missing
    /// or refused checkpoint is logged and the node starts cold (a flight goes on without
    /// its memory rather than not at all). A file that cannot be made is logged too: the
    /// service then runs without checkpoints.
    pub fn start<N: Checkpointed>(service: &'static str, prefix: &str, node: &mut N) -> (Self, Option<u64>) {
        let p = path(prefix, service);
        let format = format_of::<N::State>();
        let t0 = Instant::now();
        let mut resumed = None;
        let mut after = 0;
        if std::env::var_os(WARM_ENV).is_some_and(|v| !v.is_empty()) {
            match load::<N::State>(&p, &format).map(|l| (l.seq, l.stamp_ns, node.resume(l.state))) {
                Ok((seq, stamp, Ok(()))) => {
                    tracing::info!(
                        service,
                        seq,
                        stamp_ns = stamp,
                        restore_ms = t0.elapsed().as_secs_f64() * 1e3,
                        "warm restart: resumed from the checkpoint"
                    );
                    (resumed, after) = (Some(stamp), seq);
                }
                Ok((seq, _, Err(e))) => {
                    tracing::warn!(
                        "warm restart: save {seq} of `{}` refused ({e}): cold start",
                        p.display()
                    )
                }
                Err(e) => tracing::warn!("warm restart: {e}: cold start"),
            }
        }
        let writer = match CheckpointWriter::create(&p, &format, after) {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!("{e}: no checkpoints (a restart will start cold)");
                None
            }
        };
        let mut warm = Self {
            writer,
            service,
            failures: 0,
        };
        if let Some(stamp) = resumed {
            // saved again at once: a second kill before the first step loses nothing
            warm.save(stamp, node);
        }
        (warm, resumed)
    }

    /// Saves `node` with `stamp_ns` (the stamp of the input it just handled); a failure is
    /// logged (sparsely) and counted, never fatal.
    pub fn save<N: Checkpointed>(&mut self, stamp_ns: u64, node: &N) {
        let Some(w) = &mut self.writer else { return };
        if let Err(e) = w.save(stamp_ns, &node.checkpoint()) {
            crate::hot::fault();
            self.failures += 1;
            if self.failures.is_power_of_two() {
                tracing::warn!(
                    service = self.service,
                    count = self.failures,
                    "checkpoint not saved: {e}"
                );
            }
        }
    }

    /// Saves that failed so far.
    pub fn failures(&self) -> u64 {
        self.failures
    }
}
