//! A folder of recordings as a table (a dataset's test split imported with `import-dataset` and
//! posed with `infer`, say): each recording's frames, duration and, where it holds a prediction
//! and a ground truth, the metrics `ultrapose metrics` prints for it. Sortable by any column;
//! a click on a name opens that recording.

use crate::eval::SequenceMetrics;
use std::path::{Path, PathBuf};

pub struct FolderRow {
    pub path: PathBuf,
    pub name: String,
    pub frames: usize,
    pub seconds: f64,
    /// Scored as `ultrapose metrics` scores it (None: no prediction or no ground truth).
    pub metrics: Option<SequenceMetrics>,
    /// Why a file has no metrics, or could not be read.
    pub note: String,
}

/// Reads every `.mcap` in `dir` (a file job: seconds for a large folder).
pub fn scan_folder(dir: &Path) -> Result<Vec<FolderRow>, crate::app::AppError> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|error| crate::app::AppError::File {
            file: dir.to_owned(),
            error,
        })?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
        })
        .collect();
    files.sort();
    Ok(files
        .into_iter()
        .map(|path| {
            let name = path
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            let mut row = FolderRow {
                path: path.clone(),
                name: name.clone(),
                frames: 0,
                seconds: 0.0,
                metrics: None,
                note: String::new(),
            };
            match crate::record::read_recording(&path) {
                Err(e) => row.note = e.to_string(),
                Ok((rec, _)) => {
                    row.frames = rec.frames.len();
                    row.seconds = rec.duration_s();
                    match crate::eval::score_recording(&rec, &name) {
                        Ok(m) => row.metrics = Some(m),
                        Err(why) => row.note = why.into(),
                    }
                }
            }
            row
        })
        .collect())
}

/// How a row sorts by a column (NaN where it has no value there).
type SortKey = fn(&FolderRow) -> f64;

/// The columns, their headers and how a row sorts by them.
const COLUMNS: [(&str, SortKey); 7] = [
    ("frames", |r| r.frames as f64),
    ("s", |r| r.seconds),
    ("JPE cm", |r| {
        r.metrics.as_ref().map_or(f64::NAN, |m| m.jpe_cm)
    }),
    ("SIP °", |r| {
        r.metrics.as_ref().map_or(f64::NAN, |m| m.sip_deg)
    }),
    ("angle °", |r| {
        r.metrics.as_ref().map_or(f64::NAN, |m| m.angle_deg)
    }),
    ("jitter", |r| {
        r.metrics.as_ref().map_or(f64::NAN, |m| m.jitter)
    }),
    ("UWB cm", |r| {
        r.metrics
            .as_ref()
            .and_then(|m| m.uwb_violation_mean_cm)
            .unwrap_or(f64::NAN)
    }),
];

#[derive(Default)]
pub struct FolderTable {
    pub dir: Option<PathBuf>,
    pub rows: Vec<FolderRow>,
    /// The column sorted by (None: by name) and whether descending.
    sort: (Option<usize>, bool),
}

impl FolderTable {
    pub fn show(&mut self, dir: PathBuf, rows: Vec<FolderRow>) {
        self.dir = Some(dir);
        self.rows = rows;
    }

    /// Sorts by column `c` (None: the name); the same column again reverses.
    pub fn sort_by(&mut self, c: Option<usize>) {
        self.sort = (c, self.sort.0 == c && !self.sort.1);
        let key = |r: &FolderRow| c.map_or(0.0, |c| COLUMNS[c].1(r));
        self.rows.sort_by(|a, b| {
            let o = match c {
                None => a.name.cmp(&b.name),
                Some(_) => key(a).total_cmp(&key(b)),
            };
            if self.sort.1 { o.reverse() } else { o }
        });
    }

    /// Draws the table's window; returns a recording to open.
    pub fn ui(&mut self, ctx: &egui::Context) -> Option<PathBuf> {
        let dir = self.dir.clone()?;
        let (mut open, mut chosen) = (true, None);
        egui::Window::new(format!("Recordings in {}", dir.display()))
            .open(&mut open)
            .default_size([720.0, 360.0])
            .default_pos([250.0, 40.0])
            .show(ctx, |ui| {
                egui::ScrollArea::both().show(ui, |ui| {
                    egui::Grid::new("folder").striped(true).show(ui, |ui| {
                        // sorted before the rows are drawn: a row's widgets keep its place
                        if ui.button("recording").clicked() {
                            self.sort_by(None);
                        }
                        for (c, (name, _)) in COLUMNS.iter().enumerate() {
                            if ui.button(*name).clicked() {
                                self.sort_by(Some(c));
                            }
                        }
                        ui.end_row();
                        for r in &self.rows {
                            let link = ui.push_id(&r.name, |ui| ui.link(&r.name)).inner;
                            if link.on_hover_text("open it").clicked() {
                                chosen = Some(r.path.clone());
                            }
                            ui.label(r.frames.to_string());
                            ui.label(format!("{:.1}", r.seconds));
                            match &r.metrics {
                                Some(m) => {
                                    for v in [m.jpe_cm, m.sip_deg, m.angle_deg] {
                                        ui.label(format!("{v:.2}"));
                                    }
                                    ui.label(format!("{:.3}", m.jitter));
                                    ui.label(
                                        m.uwb_violation_mean_cm
                                            .map_or("–".into(), |v| format!("{v:.2}")),
                                    );
                                }
                                None => {
                                    ui.label(&r.note);
                                }
                            }
                            ui.end_row();
                        }
                    });
                });
            });
        if !open {
            self.dir = None;
        }
        chosen
    }
}
