//! The byte sink under the MCAP writer: a write buffer over the file that never seeks, never
//! writes again after its first I/O error, and can `fdatasync` on flush.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Where the recorded bytes go: a file, or in unit tests a writer that simulates a full disk.
pub(crate) trait Output: Write + Send {
    /// Makes the bytes written so far durable (power loss), as `File::sync_data` does.
    fn sync(&mut self) -> io::Result<()>;
}

impl Output for File {
    fn sync(&mut self) -> io::Result<()> {
        self.sync_data()
    }
}

/// Bytes are passed to the output in blocks of about this size.
const BLOCK: usize = 64 * 1024;

/// Byte counts of a [`Sink`], shared with its recorder.
#[derive(Debug, Default)]
pub(crate) struct SinkCounters {
    /// Bytes the output has accepted (the file's length).
    pub(crate) written: AtomicU64,
    /// Bytes the sink has accepted, its buffer included (the file's length once flushed).
    pub(crate) accepted: AtomicU64,
}

/// Buffered, append-only, fail-stop writer.
///
/// The MCAP writer runs with seeking disabled (each chunk is compressed in memory and written
/// whole when it ends), so the file only ever grows by whole records: after a kill it ends at
/// a record boundary or inside the one record being written. `stream_position` is the count
/// of bytes accepted; any other seek is refused.
///
/// After the first error of the output every call fails and nothing more is written, so bytes
/// already in the file (every complete chunk) are never overwritten or followed by more data.
pub(crate) struct Sink {
    out: Box<dyn Output>,
    buf: Vec<u8>,
    position: u64,
    sync_on_flush: bool,
    failed: Option<io::ErrorKind>,
    counters: Arc<SinkCounters>,
}

impl Sink {
    /// A sink over `out`; `counters` count the bytes, for the recorder's statistics and
    /// size limit.
    pub(crate) fn new(out: Box<dyn Output>, sync_on_flush: bool, counters: Arc<SinkCounters>) -> Self {
        Self {
            out,
            buf: Vec::with_capacity(BLOCK),
            position: 0,
            sync_on_flush,
            failed: None,
            counters,
        }
    }

    fn check(&self) -> io::Result<()> {
        match self.failed {
            None => Ok(()),
            Some(kind) => Err(io::Error::new(
                kind,
                "the recording stopped writing after an earlier I/O error",
            )),
        }
    }

    /// Runs one operation on the output and latches its error.
    fn guarded(&mut self, op: impl FnOnce(&mut dyn Output) -> io::Result<()>) -> io::Result<()> {
        self.check()?;
        let result = op(self.out.as_mut());
        if let Err(err) = &result {
            self.failed = Some(err.kind());
        }
        result
    }

    fn write_through(&mut self, data: &[u8]) -> io::Result<()> {
        self.guarded(|out| out.write_all(data))?;
        self.counters
            .written
            .fetch_add(data.len() as u64, Ordering::Relaxed);
        Ok(())
    }

    fn write_buffer(&mut self) -> io::Result<()> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let buf = std::mem::take(&mut self.buf);
        let result = self.write_through(&buf);
        self.buf = buf;
        self.buf.clear();
        result
    }
}

impl Write for Sink {
    fn write(&mut self, data: &[u8]) -> io::Result<usize> {
        self.check()?;
        if self.buf.len() + data.len() > BLOCK {
            self.write_buffer()?;
        }
        if data.len() >= BLOCK {
            self.write_through(data)?;
        } else {
            self.buf.extend_from_slice(data);
        }
        self.position += data.len() as u64;
        self.counters.accepted.store(self.position, Ordering::Relaxed);
        Ok(data.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.write_buffer()?;
        self.guarded(|out| out.flush())?;
        if self.sync_on_flush {
            self.guarded(|out| out.sync())?;
        }
        Ok(())
    }
}

impl Seek for Sink {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        match pos {
            SeekFrom::Current(0) => Ok(self.position),
            _ => Err(io::Error::new(
                io::ErrorKind::Unsupported,
                "the recording sink only appends",
            )),
        }
    }

    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.position)
    }
}
