//! The live session's recording. When a write fails (the disk is full, the file grew past the
//! process's size limit) the recording stops and the session goes on posing without it: the
//! error is said once, with the path, and every chunk flushed before stays readable.

use crate::record::RecordingWriter;
use crate::record::mcap_io::RecordError;
use crate::record::recording::Metadata;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

type Writer = RecordingWriter<BufWriter<std::fs::File>>;

/// The recording of a session, or none.
#[derive(Default)]
pub struct Recorder {
    writer: Option<Writer>,
    path: Option<PathBuf>,
    /// Why the recording stopped, once it has.
    failed: Option<String>,
    /// `failed`, until the session has reported it.
    unreported: Option<String>,
    /// When the recording was last flushed.
    flushed: Option<std::time::Instant>,
}

impl Recorder {
    /// A recording into `path`; a file that cannot be created is an error now.
    pub fn create(path: &Path, metadata: &Metadata) -> Result<Recorder, RecordError> {
        Ok(Recorder {
            writer: Some(RecordingWriter::create(path, metadata)?),
            path: Some(path.to_owned()),
            flushed: Some(std::time::Instant::now()),
            ..Default::default()
        })
    }

    /// Whether a recording was asked for (it may have stopped since).
    pub fn is_asked(&self) -> bool {
        self.path.is_some()
    }

    /// Runs `write` on the recording while it goes; a failure stops it.
    pub fn write(&mut self, write: impl FnOnce(&mut Writer) -> Result<(), RecordError>) {
        let Some(w) = self.writer.as_mut() else {
            return;
        };
        if let Err(e) = write(w) {
            self.stop(e);
        }
    }

    /// Flushes the recording if `every_s` has passed since the last flush, or if `now` says so.
    pub fn flush_every(&mut self, every_s: f64, now: bool) {
        let due = self
            .flushed
            .is_none_or(|t| t.elapsed().as_secs_f64() >= every_s);
        if now || due {
            self.flushed = Some(std::time::Instant::now());
            self.write(|w| w.flush());
        }
    }

    /// The write error that stopped the recording, the first time it is asked for.
    pub fn take_unreported(&mut self) -> Option<String> {
        self.unreported.take()
    }

    /// Why the recording stopped, if it did.
    pub fn failed(&self) -> Option<&str> {
        self.failed.as_deref()
    }

    /// Ends the recording: the summary and footer where it still goes.
    pub fn finish(&mut self) {
        if let Some(w) = self.writer.take()
            && let Err(e) = w.finish()
        {
            self.stop(e);
        }
    }

    fn stop(&mut self, e: RecordError) {
        // the writer is dropped: what was flushed before stays readable without its summary
        self.writer = None;
        let path = self.path.as_deref().unwrap_or(Path::new("recording"));
        let why = match e {
            RecordError::Io { msg, .. } => msg,
            other => other.to_string(),
        };
        let msg = format!(
            "{}: recording stopped: {why}; posing goes on, and what was written before stays readable",
            path.display()
        );
        self.unreported = Some(msg.clone());
        self.failed.get_or_insert(msg);
    }
}
