//! File work off the UI thread: opening a recording (or importing a motion file), loading an SMPL
//! model, saving and exporting. Each job runs on a thread of its own and hands its outcome back
//! through a channel the UI polls every frame, so the window keeps drawing while a long recording
//! opens, and the status bar shows what is in flight and for how long.

use super::body_mesh::BodyMesh;
use super::state::Opened;
use crate::record::Recording;
use crossbeam_channel::{Receiver, Sender, unbounded};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What a finished job hands back.
pub enum Outcome {
    /// A recording ready to show, with a line on what a damaged file lost.
    Opened {
        result: Result<(Box<Opened>, Option<String>), super::AppError>,
    },
    SmplModel {
        path: PathBuf,
        result: Result<BodyMesh, super::AppError>,
    },
    /// A folder's recordings read and scored.
    Folder {
        dir: PathBuf,
        result: Result<Vec<super::panels::folder::FolderRow>, super::AppError>,
    },
    /// A file written (a saved recording, a Rerun export, a video).
    Written {
        path: PathBuf,
        result: Result<(), super::AppError>,
    },
}

pub struct FileJobs {
    done_tx: Sender<(u64, Outcome)>,
    done: Receiver<(u64, Outcome)>,
    /// The jobs in flight: id, what the status bar says, when it started.
    running: Vec<(u64, String, Instant)>,
    next_id: u64,
    notify: Arc<dyn Fn() + Send + Sync>,
}

impl FileJobs {
    /// `notify` is called when a job finishes (e.g. to repaint).
    pub fn new(notify: impl Fn() + Send + Sync + 'static) -> Self {
        let (done_tx, done) = unbounded();
        FileJobs {
            done_tx,
            done,
            running: Vec::new(),
            next_id: 0,
            notify: Arc::new(notify),
        }
    }

    /// Runs `job` on a thread of its own; `label` (e.g. "opening demo.mcap") shows until it ends.
    pub fn start(&mut self, label: String, job: impl FnOnce() -> Outcome + Send + 'static) {
        let id = self.next_id;
        self.next_id += 1;
        let (tx, notify) = (self.done_tx.clone(), self.notify.clone());
        let spawned = std::thread::Builder::new()
            .name("file job".into())
            .spawn(move || {
                let _ = tx.send((id, job()));
                notify();
            });
        if spawned.is_ok() {
            self.running.push((id, label, Instant::now()));
        }
    }

    /// The jobs that finished since the last call, in the order they finished.
    pub fn poll(&mut self) -> Vec<Outcome> {
        let finished: Vec<(u64, Outcome)> = self.done.try_iter().collect();
        self.running
            .retain(|(id, ..)| !finished.iter().any(|(done, _)| done == id));
        finished.into_iter().map(|(_, o)| o).collect()
    }

    /// What is in flight, and for how long, for the status bar.
    pub fn running(&self) -> impl Iterator<Item = (&str, Duration)> {
        self.running
            .iter()
            .map(|(_, label, start)| (label.as_str(), start.elapsed()))
    }

    pub fn idle(&self) -> bool {
        self.running.is_empty()
    }
}

/// A job's label: what it does and to which file.
pub fn label(doing: &str, path: &std::path::Path) -> String {
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    format!("{doing} {name}")
}

/// Reads a recording or imports a motion file and synthesizes its sensors; with a line on what
/// a damaged recording lost.
pub fn load_any(path: &Path, noise: &str) -> Result<(Recording, Option<String>), super::AppError> {
    let is_mcap = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if is_mcap {
        let (rec, report) = crate::record::read_recording(path)?;
        let damage = report.damage().map(|d| format!("{}: {d}", path.display()));
        return Ok((rec, damage));
    }
    let noise: crate::signals::NoiseModel = noise.parse()?;
    let clip = crate::motion_io::import(path, &Default::default())?;
    let rec = Recording::synthesized(
        &clip.motion,
        &noise,
        0,
        &[("source_file", path.display().to_string())],
    );
    Ok((rec, None))
}
