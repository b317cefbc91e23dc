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

    fn fail<T>(&mut self, e: std::io::Error, ok: T) -> std::io::Result<T> {
        self.failed = true;
        self.failure.lock().expect("not poisoned").get_or_insert(e);
        Ok(ok)
    }
}

impl<W: Write + Seek> Write for Latched<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if !self.failed {
            match self.inner.write(buf) {
                Ok(n) => {
                    self.pos += n as u64;
                    self.end = self.end.max(self.pos);
                    return Ok(n);
                }
                Err(e) => self.fail(e, ())?,
            }
        }
        self.pos += buf.len() as u64;
        self.end = self.end.max(self.pos);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self.failed {
            false => match self.inner.flush() {
                Ok(()) => Ok(()),
                Err(e) => self.fail(e, ()),
            },
            true => Ok(()),
        }
    }
}

impl<W: Write + Seek> Seek for Latched<W> {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        if !self.failed {
            match self.inner.seek(to) {
                Ok(p) => {
                    self.pos = p;
                    self.end = self.end.max(p);
                    return Ok(p);
                }
                Err(e) => self.fail(e, ())?,
            }
        }
        let from = |base: u64, d: i64| base.saturating_add_signed(d);
        self.pos = match to {
            std::io::SeekFrom::Start(p) => p,
            std::io::SeekFrom::Current(d) => from(self.pos, d),
            std::io::SeekFrom::End(d) => from(self.end, d),
        };
        Ok(self.pos)
    }
}
