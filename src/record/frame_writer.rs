//! A recording written frame by frame in frame order: before each frame the gap marks and
//! settings changes due by it, then its sensor data and what there is of its poses and score.
//! The one writer behind `write_recording` (a recording held whole), `recover` (frames as the
//! damaged file still holds them) and `infer` (frames with their new poses).

use super::frame_stream::StreamedFrame;
use super::mcap_io::{RecordError, RecordingWriter, ns};
use super::pose_settings::{pose_settings, with_settings};
use super::proto;
use super::recording::{GapMark, PoseSource, Recording, SensorEstimates, SettingsChange};
use crate::body::motion::FramePose;
use std::io::{Seek, Write};
use std::iter::Peekable;
use std::path::Path;
use std::slice::Iter;

pub struct FrameWriter<'a, W: Write + Seek> {
    w: RecordingWriter<W>,
    gaps: Peekable<Iter<'a, GapMark>>,
    changes: Peekable<Iter<'a, SettingsChange>>,
    estimates: Peekable<Iter<'a, SensorEstimates>>,
    /// What the predictions were made with (model, driver, sampling), as the file writes it.
    pose: proto::PoseSettings,
}

impl<'a, W: Write + Seek> FrameWriter<'a, W> {
    pub fn new(
        w: RecordingWriter<W>,
        gaps: &'a [GapMark],
        changes: &'a [SettingsChange],
        source: PoseSource,
    ) -> Self {
        FrameWriter {
            w,
            gaps: gaps.iter().peekable(),
            changes: changes.iter().peekable(),
            estimates: [].iter().peekable(),
            pose: pose_settings(&source.model, source.driver, &source.settings),
        }
    }

    /// The estimates a live session made of its sensors, written with the frames they were
    /// made at (a posing pass of its own makes none: it is not given them).
    pub fn with_estimates(mut self, estimates: &'a [SensorEstimates]) -> Self {
        self.estimates = estimates.iter().peekable();
        self
    }

    pub fn write(&mut self, f: &StreamedFrame) -> Result<(), RecordError> {
        let (i, t, recv) = (f.index, f.sensor.time, f.receive_ns);
        let w = &mut self.w;
        while let Some(g) = self.gaps.next_if(|g| g.frame <= i) {
            w.write_gap(g, recv)?;
        }
        while let Some(c) = self.changes.next_if(|c| c.frame <= i) {
            let s = proto::PoseSettings {
                model: c.model.clone(),
                ..with_settings(&self.pose, &c.settings)
            };
            w.write_settings_change(c.frame, c.sensor_time, recv, &s)?;
        }
        w.write_frame(i, &f.sensor, f.origins.as_ref(), recv)?;
        while let Some(e) = self.estimates.next_if(|e| e.frame <= i) {
            w.write_estimates(e, recv)?;
        }
        if let Some(g) = &f.ground_truth {
            w.write_ground_truth(i, t, recv, &g.local_rot, g.root)?;
        }
        if let Some(p) = &f.prediction {
            w.write_prediction(i, t, recv, p, &self.pose)?;
        }
        if let Some(s) = &f.score {
            w.write_score(i, t, recv, s)?;
        }
        Ok(())
    }

    /// The gap marks after the last frame, and the file's summary.
    pub fn finish(self) -> Result<W, RecordError> {
        let FrameWriter { mut w, gaps, .. } = self;
        for g in gaps {
            w.write_gap(g, ns(g.sensor_time))?;
        }
        w.finish()
    }
}

/// Writes a whole recording to `path`.
pub fn write_recording(path: &Path, rec: &Recording) -> Result<(), RecordError> {
    write_staged(path, |tmp| write_whole(tmp, rec))
}

/// Writes the recording `path` through its temporary, whole or not at all
/// ([`crate::staged::replace_file`]); an I/O error names `path`, not the temporary.
pub fn write_staged(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), RecordError>,
) -> Result<(), RecordError> {
    crate::staged::replace_file(path, write).map_err(|e| match e {
        RecordError::Io { msg, .. } => RecordError::Io {
            file: path.to_owned(),
            msg,
        },
        other => other,
    })
}

fn write_whole(path: &Path, rec: &Recording) -> Result<(), RecordError> {
    let pose = rec
        .prediction
        .as_ref()
        .map_or_else(Default::default, |p| p.source());
    let w = RecordingWriter::create(path, &rec.metadata)?;
    let mut w =
        FrameWriter::new(w, &rec.gaps, &rec.settings_changes, pose).with_estimates(&rec.estimates);
    for (i, sensor) in rec.frames.iter().enumerate() {
        let gt = rec.ground_truth.as_ref().filter(|m| i < m.len());
        let pred = rec.prediction.as_ref().filter(|p| i < p.motion.len());
        w.write(&StreamedFrame {
            index: i as u64,
            sensor: *sensor,
            receive_ns: rec.receive_ns.get(i).copied().unwrap_or(ns(sensor.time)),
            ground_truth: gt.map(|g| FramePose {
                local_rot: g.local_rot[i],
                root: g.root[i],
                ..Default::default()
            }),
            prediction: pred.map(|p| FramePose {
                local_rot: p.motion.local_rot[i],
                root: p.motion.root[i],
                contacts: p.contacts.get(i).copied().unwrap_or_default(),
                inference_ms: p.inference_ms.get(i).copied().unwrap_or(0.0),
            }),
            score: rec.scores.get(i).copied(),
            prediction_settings: None,
            origins: rec.origins.get(i).copied(),
        })?;
    }
    w.finish()?;
    Ok(())
}
