//! What the app does with files, each as a file job off the UI thread: open a recording (or a
//! motion file) or an SMPL model, save the annotated recording, export it to Rerun or to video,
//! and take what the jobs finished.

use super::jobs::{self, Outcome};
use super::{UltraposeApp, state};
use std::path::Path;

impl UltraposeApp {
    /// Loads an SMPL model file for the body mesh, off the UI thread; a bad file shows why and
    /// changes nothing.
    pub fn open_smpl_model(&mut self, path: &Path) {
        let path = path.to_owned();
        self.jobs.start(jobs::label("loading", &path), move || {
            let result = super::body_mesh::BodyMesh::load(&path);
            Outcome::SmplModel { path, result }
        });
    }

    /// Opens a recording (`.mcap`) or a motion file (sensors synthesized with the dialog's noise
    /// model), off the UI thread. A file that cannot be read leaves everything as it was and
    /// shows why.
    pub fn open(&mut self, path: &Path) {
        let (path, noise) = (path.to_owned(), self.files.noise.clone());
        self.jobs.start(jobs::label("opening", &path), move || {
            let result = jobs::load_any(&path, &noise)
                .map(|(rec, damage)| (Box::new(state::Opened::prepare(&path, rec)), damage));
            Outcome::Opened { result }
        });
    }

    /// Takes what the file jobs finished.
    pub(super) fn poll_jobs(&mut self) {
        for outcome in self.jobs.poll() {
            match outcome {
                Outcome::Opened { result } => {
                    let startup = std::mem::take(&mut self.startup_open);
                    self.opened(result, startup);
                }
                Outcome::SmplModel { path, result } => match result {
                    Ok(m) => {
                        self.state.status = format!("SMPL model {}", path.display());
                        self.state.body_mesh = Some(m);
                        self.state.view.show_mesh = true;
                    }
                    Err(e) => self.state.error = Some(e.to_string()),
                },
                Outcome::Folder { dir, result } => match result {
                    Ok(rows) => self.folder.show(dir, rows),
                    Err(e) => self.state.error = Some(e.to_string()),
                },
                Outcome::Written { path, result } => match result {
                    Ok(()) => self.state.status = format!("saved {}", path.display()),
                    Err(e) => self.state.error = Some(e.to_string()),
                },
            }
        }
    }

    /// Saves the annotated recording, off the UI thread.
    pub(super) fn save_recording(&mut self, path: &Path) {
        let Some(rec) = self.annotated_recording() else {
            return;
        };
        let path = path.to_owned();
        self.jobs.start(jobs::label("saving", &path), move || {
            let result = crate::record::write_recording(&path, &rec).map_err(Into::into);
            Outcome::Written { path, result }
        });
    }

    /// Writes what the app shows to a Rerun `.rrd` file (as `ultrapose export --rrd` does), off
    /// the UI thread.
    pub fn export_rerun(&mut self, path: &Path) {
        let Some(rec) = self.annotated_recording() else {
            return;
        };
        let path = path.to_owned();
        self.jobs.start(jobs::label("exporting", &path), move || {
            let result = crate::record::rerun_log::RerunLogger::new(
                crate::record::rerun_log::Target::File(path.clone()),
            )
            .and_then(|r| {
                r.log_recording(&rec)?;
                r.finish()
            })
            .map_err(Into::into);
            Outcome::Written { path, result }
        });
    }

    /// Reads and scores every recording in `dir` for the folder table, off the UI thread.
    pub fn open_folder(&mut self, dir: &Path) {
        let dir = dir.to_owned();
        self.jobs.start(jobs::label("reading", &dir), move || {
            let result = super::panels::folder::scan_folder(&dir);
            Outcome::Folder { dir, result }
        });
    }

    /// Renders what the app shows (the current run as the prediction) to an MP4, off the UI
    /// thread, as `ultrapose render` does.
    pub fn export_video(&mut self, path: &Path) {
        let (Some(rec), Some(l)) = (self.annotated_recording(), self.state.loaded.as_ref()) else {
            return;
        };
        let opts = super::video::VideoOptions {
            size: [1280, 720],
            arrangement: self.state.view.arrangement,
            runs: super::state::RunsShown::A,
            frames: None,
            compare: None,
        };
        let (source, path) = (l.path.clone(), path.to_owned());
        self.jobs.start(jobs::label("rendering", &path), move || {
            let result = super::video::render_recording(&source, rec, &path, &opts, |_, _| {})
                .map(|_| ())
                .map_err(Into::into);
            Outcome::Written { path, result }
        });
    }
}
