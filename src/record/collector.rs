//! Streamed frames gathered into [`Recording`]s: a whole file (`read_recording`), or a block at a
//! time for the exports, each block continuing the poses held from the last.

use super::frame_stream::{StreamedFrame, stream_frames_from};
use super::mcap_io::RecordError;
use super::mcap_read::{ReadReport, open};
use super::recording::{FrameMetrics, PoseSource, Prediction, Recording};
use crate::body::motion::FramePose;
use crate::body::motion::{MODEL_FPS, Motion};
use crate::body::skeleton::NUM_JOINTS;
use crate::signals::{SampleOrigins, SensorFrame};
use glam::{Quat, Vec3};
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

/// A motion gathered frame by frame; frames without a pose hold the previous one (identity
/// before the first).
#[derive(Default)]
struct HeldPoses {
    last: FramePose,
    any: bool,
    rots: Vec<[Quat; NUM_JOINTS]>,
    roots: Vec<Vec3>,
    contacts: Vec<[f32; 4]>,
    ms: Vec<f32>,
}

impl HeldPoses {
    fn push(&mut self, pose: Option<FramePose>) {
        let fresh = pose.is_some();
        if let Some(p) = pose {
            self.last = p;
            self.any = true;
        }
        self.rots.push(self.last.local_rot);
        self.roots.push(self.last.root);
        self.contacts.push(self.last.contacts);
        self.ms
            .push(if fresh { self.last.inference_ms } else { 0.0 });
    }

    /// The motion so far (`None` before the first pose); what is held carries on.
    fn take(&mut self) -> Option<(Motion, Vec<[f32; 4]>, Vec<f32>)> {
        let rots = std::mem::take(&mut self.rots);
        let roots = std::mem::take(&mut self.roots);
        let contacts = std::mem::take(&mut self.contacts);
        let ms = std::mem::take(&mut self.ms);
        self.any
            .then(|| (Motion::new(MODEL_FPS, rots, roots), contacts, ms))
    }
}

/// Gathers streamed frames into [`Recording`]s: all of them (`read_recording`), or a block at a
/// time (exports), each block continuing the poses held from the last.
#[derive(Default)]
pub struct Collector {
    frames: Vec<SensorFrame>,
    receive_ns: Vec<u64>,
    origins: Vec<SampleOrigins>,
    any_origin: bool,
    ground_truth: HeldPoses,
    prediction: HeldPoses,
    scores: Vec<FrameMetrics>,
    any_score: bool,
    settings: Option<PoseSource>,
}

impl Collector {
    pub fn push(&mut self, f: StreamedFrame) {
        self.frames.push(f.sensor);
        self.receive_ns.push(f.receive_ns);
        self.any_origin |= f.origins.is_some();
        self.origins.push(f.origins.unwrap_or_default());
        self.ground_truth.push(f.ground_truth);
        self.prediction.push(f.prediction);
        self.any_score |= f.score.is_some();
        self.scores.push(f.score.unwrap_or_default());
        if f.prediction_settings.is_some() {
            self.settings = f.prediction_settings;
        }
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The frames gathered since the last `take`, as a recording without metadata or gaps.
    pub fn take(&mut self) -> Recording {
        let prediction = self.prediction.take().map(|(motion, contacts, ms)| {
            let s = self.settings.clone().unwrap_or_default();
            Prediction {
                motion,
                contacts,
                settings: s.settings,
                model: s.model,
                driver: s.driver,
                inference_ms: ms,
            }
        });
        let scores = std::mem::take(&mut self.scores);
        let origins = std::mem::take(&mut self.origins);
        Recording {
            frames: std::mem::take(&mut self.frames),
            receive_ns: std::mem::take(&mut self.receive_ns),
            origins: if self.any_origin { origins } else { Vec::new() },
            ground_truth: self.ground_truth.take().map(|m| m.0),
            prediction,
            scores: if self.any_score { scores } else { Vec::new() },
            ..Default::default()
        }
    }
}

/// Each recording's ground truth and sensor frames, what fine-tuning learns from; a recording
/// without ground truth is an error naming it.
pub fn read_training_pairs(
    files: &[PathBuf],
) -> Result<Vec<(crate::body::Motion, Vec<SensorFrame>)>, RecordError> {
    files
        .iter()
        .map(|f| {
            let (rec, _) = read_recording(f)?;
            let gt = rec.ground_truth.ok_or_else(|| RecordError::Lacks {
                file: f.clone(),
                msg: "no ground truth to fine-tune on".into(),
            })?;
            Ok((gt, rec.frames))
        })
        .collect()
}

/// Reads a whole recording into memory. Frames are indexed densely by their frame number; frame
/// numbers that never arrived become empty (invalid) frames with a gap mark.
pub fn read_recording(path: &Path) -> Result<(Recording, ReadReport), RecordError> {
    read_recording_from(std::io::BufReader::new(open(path)?), path)
}

/// As [`read_recording`], from any byte source; `path` names it in errors.
pub fn read_recording_from(
    source: impl Read + Seek,
    path: &Path,
) -> Result<(Recording, ReadReport), RecordError> {
    let mut all = Collector::default();
    let summary = stream_frames_from(source, path, |f| {
        all.push(f);
        Ok(())
    })?;
    if all.is_empty() {
        return Err(RecordError::Corrupt {
            file: path.to_owned(),
            msg: if summary.report.truncated {
                "cut off before its first complete frame".into()
            } else {
                "holds no sensor frames".into()
            },
        });
    }
    let mut rec = all.take();
    rec.metadata = summary.metadata;
    rec.gaps = summary.gaps;
    rec.settings_changes = summary.settings_changes;
    rec.estimates = summary.estimates;
    Ok((rec, summary.report))
}
