//! The file under a recording's MCAP writer. mcap 0.25 loses its file when the write that
//! starts a chunk fails, and its writer then panics when it is dropped (finishing a chunk it no
//! longer has), so the first I/O error stops here instead: it is kept for the recording's writer
//! to return after the call that hit it, and every later write and seek succeeds without
//! touching the file. The file keeps what reached it before.

use std::io::{Seek, Write};

/// The first I/O error under a writer, until it is reported.
pub(super) type Failure = std::sync::Arc<std::sync::Mutex<Option<std::io::Error>>>;

pub(super) struct Latched<W> {
    pub(super) inner: W,
    failure: Failure,
    failed: bool,
    /// Where the writer believes it is, and the furthest it went, once failed.
    pos: u64,
    end: u64,
}

impl<W: Write + Seek> Latched<W> {
    pub(super) fn new(inner: W, failure: Failure) -> Self {
        Latched {
            inner,
            failure,
            failed: false,
            pos: 0,
            end: 0,
        }
    }

    /// `op` on the file, or, once the file has failed (now or before), `None`: the first
    /// error is kept for the recording's writer.
    fn attempt<T>(&mut self, op: impl FnOnce(&mut W) -> std::io::Result<T>) -> Option<T> {
        if self.failed {
            return None;
        }
        op(&mut self.inner)
            .map_err(|e| {
                self.failed = true;
                self.failure.lock().expect("not poisoned").get_or_insert(e);
            })
            .ok()
    }

    fn moved_to(&mut self, pos: u64) -> u64 {
        self.pos = pos;
        self.end = self.end.max(pos);
        pos
    }
}

impl<W: Write + Seek> Write for Latched<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.attempt(|w| w.write(buf)).unwrap_or(buf.len());
        self.moved_to(self.pos + n as u64);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.attempt(|w| w.flush());
        Ok(())
    }
}

impl<W: Write + Seek> Seek for Latched<W> {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        let pos = self.attempt(|w| w.seek(to)).unwrap_or_else(|| {
            let from = |base: u64, d: i64| base.saturating_add_signed(d);
            match to {
                std::io::SeekFrom::Start(p) => p,
                std::io::SeekFrom::Current(d) => from(self.pos, d),
                std::io::SeekFrom::End(d) => from(self.end, d),
            }
        });
        Ok(self.moved_to(pos))
    }
}
