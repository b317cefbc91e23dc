//! A small file dialog inside the app (no native dialog is available for this egui version):
//! browse folders, filter by kind, pick a file to open or a path to save to.

use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    OpenRecording,
    OpenSmplModel,
    SaveRecording,
    ExportRerun,
    SaveScreenshot,
    /// A folder of recordings, shown as a table.
    OpenFolder,
    ExportVideo,
}

impl Purpose {
    fn title(self) -> &'static str {
        match self {
            Purpose::OpenRecording => "Open a recording or motion file",
            Purpose::OpenSmplModel => "Open an SMPL model (.npz) to draw the body mesh",
            Purpose::SaveRecording => "Save the annotated recording",
            Purpose::ExportRerun => "Export to a Rerun recording (.rrd)",
            Purpose::SaveScreenshot => "Save a screenshot of the viewport",
            Purpose::OpenFolder => "Open a folder of recordings (its table of metrics)",
            Purpose::ExportVideo => "Export the viewport as a video (.mp4)",
        }
    }

    fn accepts(self, p: &Path) -> bool {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let name = name.trim_end_matches(".gz");
        match self {
            Purpose::OpenRecording => [".mcap", ".bvh", ".amc", ".npz"]
                .iter()
                .any(|e| name.ends_with(e)),
            Purpose::OpenSmplModel => name.ends_with(".npz"),
            Purpose::SaveRecording => name.ends_with(".mcap"),
            Purpose::ExportRerun => name.ends_with(".rrd"),
            Purpose::SaveScreenshot => name.ends_with(".png"),
            Purpose::OpenFolder => name.ends_with(".mcap"),
            Purpose::ExportVideo => name.ends_with(".mp4"),
        }
    }

    fn saves(self) -> bool {
        !matches!(
            self,
            Purpose::OpenRecording | Purpose::OpenSmplModel | Purpose::OpenFolder
        )
    }
}

pub struct FileDialog {
    pub open: Option<Purpose>,
    dir: PathBuf,
    name: String,
    /// Noise model for synthesizing sensors when a motion file is opened.
    pub noise: String,
}

impl Default for FileDialog {
    fn default() -> Self {
        FileDialog {
            open: None,
            dir: std::env::current_dir().unwrap_or_default(),
            name: String::new(),
            noise: "clean".into(),
        }
    }
}

impl FileDialog {
    pub fn show(&mut self, purpose: Purpose, suggested: &str) {
        self.open = Some(purpose);
        self.name = suggested.to_owned();
    }

    /// Draws the dialog; returns the chosen path once.
    pub fn ui(&mut self, ctx: &egui::Context) -> Option<(Purpose, PathBuf)> {
        let purpose = self.open?;
        let mut chosen = None;
        let mut keep_open = true;
        egui::Window::new(purpose.title())
            .open(&mut keep_open)
            .default_size([520.0, 420.0])
            .show(ctx, |ui| {
                ui.horizontal(|ui| {
                    if ui.button("up").clicked()
                        && let Some(p) = self.dir.parent()
                    {
                        self.dir = p.to_owned();
                    }
                    ui.label(self.dir.display().to_string());
                });
                let mut entries: Vec<PathBuf> = std::fs::read_dir(&self.dir)
                    .map(|r| r.flatten().map(|e| e.path()).collect())
                    .unwrap_or_default();
                entries.sort();
                egui::ScrollArea::vertical()
                    .max_height(280.0)
                    .show(ui, |ui| {
                        for e in entries.iter().filter(|e| e.is_dir()) {
                            if ui
                                .selectable_label(
                                    false,
                                    format!(
                                        "[dir] {}",
                                        e.file_name().unwrap_or_default().to_string_lossy()
                                    ),
                                )
                                .clicked()
                            {
                                self.dir = e.clone();
                            }
                        }
                        for e in entries.iter().filter(|e| e.is_file() && purpose.accepts(e)) {
                            let name = e
                                .file_name()
                                .unwrap_or_default()
                                .to_string_lossy()
                                .to_string();
                            let r = ui.selectable_label(self.name == name, &name);
                            if r.clicked() {
                                self.name = name.clone();
                            }
                            if r.double_clicked() && !purpose.saves() {
                                chosen = Some(e.clone());
                            }
                        }
                    });
                ui.horizontal(|ui| {
                    ui.label("file");
                    ui.text_edit_singleline(&mut self.name);
                });
                if purpose == Purpose::OpenRecording {
                    ui.horizontal(|ui| {
                        ui.label("noise model for motion files");
                        ui.text_edit_singleline(&mut self.noise);
                    });
                }
                if purpose == Purpose::OpenFolder {
                    if ui.button("open this folder").clicked() {
                        chosen = Some(self.dir.clone());
                    }
                } else if ui
                    .button(if purpose.saves() { "save" } else { "open" })
                    .clicked()
                    && !self.name.is_empty()
                {
                    chosen = Some(self.dir.join(&self.name));
                }
            });
        if !keep_open {
            self.open = None;
        }
        let p = chosen?;
        self.open = None;
        Some((purpose, p))
    }
}
