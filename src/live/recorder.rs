//! The live session's recording. When a write fails (the disk is full, the file grew past the
//! process's size limit) the recording stops and the session goes on posing without it: the
//! error is said once, with the path, and every chunk flushed before stays readable. Every
//! [`RESUME_EVERY_S`] (or when the user asks) it tries to go on in a new file beside it,
//! `NAME.part2.mcap`, … whose frame 0 is the session's frame it resumed at (its metadata says so);
//! once that file takes its header, the recording goes on there and says where.

use crate::record::RecordingWriter;
use crate::record::mcap_io::RecordError;
use crate::record::recording::Metadata;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

type Writer = RecordingWriter<BufWriter<std::fs::File>>;

/// Seconds between attempts to resume a stopped recording in a new file.
pub const RESUME_EVERY_S: f64 = 2.0;

/// The recording of a session, or none.
#[derive(Default)]
pub struct Recorder {
    writer: Option<Writer>,
    /// The file being written (the last one, once stopped).
    path: Option<PathBuf>,
    /// The file asked for, and the metadata it was opened with (for the parts after it).
    first_path: Option<PathBuf>,
    metadata: Metadata,
    /// The files written so far, the first one first.
    pub parts: Vec<PathBuf>,
    /// When the recording stopped (the next resume is due [`RESUME_EVERY_S`] after).
    stopped_at: Option<std::time::Instant>,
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
            first_path: Some(path.to_owned()),
            metadata: metadata.clone(),
            parts: vec![path.to_owned()],
            flushed: Some(std::time::Instant::now()),
            ..Default::default()
        })
    }

    /// A stopped recording goes on in a new file from the session's frame `next_frame`, when
    /// [`RESUME_EVERY_S`] have passed since it stopped or `now` says so; where it does, what to
    /// tell the user. A file that cannot take its header yet is removed and tried again later.
    pub fn resume_if_due(&mut self, next_frame: u64, now: bool) -> Option<String> {
        let stopped = self.stopped_at?;
        if self.writer.is_some() || !(now || stopped.elapsed().as_secs_f64() >= RESUME_EVERY_S) {
            return None;
        }
        self.stopped_at = Some(std::time::Instant::now());
        let first = self.first_path.clone()?;
        let path = part_path(&first, self.parts.len() + 1);
        let mut metadata = self.metadata.clone();
        let capture = metadata.entry("capture".into()).or_default();
        capture.insert("continues".into(), first.display().to_string());
        capture.insert("first_frame".into(), next_frame.to_string());
        let opened = RecordingWriter::create(&path, &metadata).and_then(|w| {
            let mut w = w.continuing_from(next_frame);
            w.flush()?;
            Ok(w)
        });
        match opened {
            Ok(w) => {
                self.writer = Some(w);
                self.path = Some(path.clone());
                self.parts.push(path.clone());
                self.stopped_at = None;
                self.flushed = Some(std::time::Instant::now());
                Some(format!(
                    "{}: recording resumed from the session's frame {next_frame}",
                    path.display()
                ))
            }
            Err(_) => {
                let _ = std::fs::remove_file(&path);
                None
            }
        }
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
        self.stopped_at = Some(std::time::Instant::now());
    }
}

/// `NAME.partK.mcap` beside `first` (`NAME.mcap`).
fn part_path(first: &Path, k: usize) -> PathBuf {
    let stem = first
        .file_stem()
        .map_or("recording".into(), |s| s.to_string_lossy());
    first.with_file_name(format!("{stem}.part{k}.mcap"))
}
