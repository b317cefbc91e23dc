//! A recording exported a block at a time to every target asked for (Rerun file or viewer,
//! BVH, AMASS-style npz, CSV): memory does not grow with its length (except for the npz, whose
//! arrays are written whole).

use super::collector::Collector;
pub use super::export::ExportError;
use super::frame_stream::stream_frames;
use std::path::{Path, PathBuf};

/// A Rerun viewer to stream to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RerunViewer {
    /// Start a new one.
    Spawn,
    /// The one already running.
    Connect,
}

/// Which motion the BVH, npz and CSV exports take.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WhichMotion {
    Prediction,
    GroundTruth,
}

/// What to export to; each target is optional.
#[derive(Clone, Debug, Default)]
pub struct ExportTargets {
    pub rrd: Option<PathBuf>,
    pub rerun: Option<RerunViewer>,
    pub bvh: Option<PathBuf>,
    pub npz: Option<PathBuf>,
    /// The npz in Y up instead of AMASS's Z up.
    pub y_up: bool,
    /// `<PREFIX>_joints.csv` and `<PREFIX>_sensors.csv`.
    pub csv: Option<PathBuf>,
    /// The prediction or the ground truth; by default the prediction where there is one.
    pub motion: Option<WhichMotion>,
}

/// Frames per block of a streamed export (a minute at 60 Hz).
const EXPORT_BLOCK_FRAMES: usize = 3600;

/// Where the Rerun export goes: a file, a new viewer, the running viewer.
#[cfg(feature = "rerun")]
fn rerun_targets(
    rrd: Option<&std::path::Path>,
    viewer: Option<RerunViewer>,
) -> Result<Vec<(RerunSink, String)>, ExportError> {
    use crate::record::rerun_log::Target;
    let mut targets = Vec::new();
    if let Some(p) = rrd {
        targets.push(RerunSink::new(Target::File(p.to_owned()))?);
    }
    match viewer {
        Some(RerunViewer::Spawn) => targets.push(RerunSink::new(Target::Spawn)?),
        Some(RerunViewer::Connect) => targets.push(RerunSink::new(Target::Connect(None))?),
        None => {}
    }
    Ok(targets)
}

#[cfg(not(feature = "rerun"))]
fn rerun_targets(
    rrd: Option<&std::path::Path>,
    viewer: Option<RerunViewer>,
) -> Result<Vec<(RerunSink, String)>, ExportError> {
    if rrd.is_some() || viewer.is_some() {
        return Err(ExportError::NoRerun);
    }
    Ok(Vec::new())
}

/// One Rerun destination of an export, fed a block of frames at a time.
#[cfg(feature = "rerun")]
struct RerunSink {
    pub(crate) logger: crate::record::rerun_log::RerunLogger,
    pub(crate) state: crate::record::rerun_log::BlockState,
}

#[cfg(feature = "rerun")]
impl RerunSink {
    fn new(target: crate::record::rerun_log::Target) -> Result<(Self, String), ExportError> {
        use crate::record::rerun_log::Target;
        let what = match &target {
            Target::File(p) => p.display().to_string(),
            Target::Spawn => "a new Rerun viewer".into(),
            Target::Connect(_) => "the running Rerun viewer".into(),
        };
        let sink = RerunSink {
            logger: crate::record::rerun_log::RerunLogger::new(target)?,
            state: Default::default(),
        };
        Ok((sink, what))
    }

    fn block(&mut self, rec: &crate::record::Recording) -> Result<(), ExportError> {
        Ok(self
            .logger
            .log_block(rec, 0..rec.frames.len(), &mut self.state)?)
    }

    fn finish(
        self,
        summary: &crate::record::frame_stream::StreamSummary,
    ) -> Result<(), ExportError> {
        self.logger
            .log_events(&self.state, &summary.gaps, &summary.settings_changes)?;
        for e in &summary.estimates {
            self.logger.log_estimates(e)?;
        }
        Ok(self.logger.finish()?)
    }
}

/// Without Rerun there are no sinks.
#[cfg(not(feature = "rerun"))]
enum RerunSink {}

#[cfg(not(feature = "rerun"))]
impl RerunSink {
    fn block(&mut self, _: &crate::record::Recording) -> Result<(), ExportError> {
        match *self {}
    }
    fn finish(self, _: &crate::record::frame_stream::StreamSummary) -> Result<(), ExportError> {
        match self {}
    }
}

/// Exports `file` to `targets` a block of frames at a time. Returns a line for each file or
/// viewer written, saying what went there.
pub fn export_recording(file: &Path, targets: &ExportTargets) -> Result<Vec<String>, ExportError> {
    let start = std::time::Instant::now();
    // a first pass learns the frame count (a BVH header states it) and which motions there are
    let scan = crate::record::scan_frames(file)?;
    if scan.frames == 0 {
        return Err(ExportError::lacks(file, "holds no sensor frames"));
    }
    let use_prediction = match targets.motion {
        Some(WhichMotion::Prediction) if !scan.has_prediction => {
            return Err(ExportError::lacks(file, "no prediction in this recording"));
        }
        Some(WhichMotion::GroundTruth) if !scan.has_ground_truth => {
            return Err(ExportError::lacks(
                file,
                "no ground truth in this recording",
            ));
        }
        Some(which) => which == WhichMotion::Prediction,
        None => scan.has_prediction,
    };
    let wants_motion = targets.bvh.is_some() || targets.npz.is_some() || targets.csv.is_some();
    if wants_motion && !scan.has_prediction && !scan.has_ground_truth {
        return Err(ExportError::lacks(file, "holds no motion to export"));
    }
    let frames = scan.frames as usize;
    let mut rerun = rerun_targets(targets.rrd.as_deref(), targets.rerun)?;
    let mut motion_files = MotionFiles::create(targets, frames)?;
    let mut write_block = |rec: crate::record::Recording| -> Result<(), ExportError> {
        for (sink, _) in rerun.iter_mut() {
            sink.block(&rec)?;
        }
        let motion = if use_prediction {
            rec.prediction.as_ref().map(|p| &p.motion)
        } else {
            rec.ground_truth.as_ref()
        };
        motion_files.write(motion, &rec.frames)
    };
    let mut block = Collector::default();
    let summary = stream_frames(file, |f| {
        block.push(f);
        if block.len() == EXPORT_BLOCK_FRAMES {
            write_block(block.take())?;
        }
        Ok::<(), ExportError>(())
    })?;
    if !block.is_empty() {
        write_block(block.take())?;
    }
    let mut done = Vec::new();
    for (sink, what) in rerun {
        sink.finish(&summary)?;
        done.push(format!(
            "logged {frames} frames to {what} in {:.2} s",
            start.elapsed().as_secs_f64()
        ));
    }
    let which = if use_prediction {
        "prediction"
    } else {
        "ground truth"
    };
    done.extend(motion_files.finish(which)?);
    Ok(done)
}

/// The motion exports being written: BVH and CSV as the blocks come, the npz gathered whole.
struct MotionFiles<'a> {
    targets: &'a ExportTargets,
    bvh: Option<super::export::BvhWriter<crate::staged::StagedFile>>,
    csv: Option<(
        (PathBuf, super::export::JointsCsv<crate::staged::StagedFile>),
        (
            PathBuf,
            super::export::SensorsCsv<crate::staged::StagedFile>,
        ),
    )>,
    npz: Option<crate::body::Motion>,
    frames: usize,
}

impl<'a> MotionFiles<'a> {
    fn create(targets: &'a ExportTargets, frames: usize) -> Result<Self, ExportError> {
        use super::export::{BvhWriter, JointsCsv, SensorsCsv, create};
        let fps = crate::body::motion::MODEL_FPS;
        let skel = crate::body::Skeleton::smpl_male();
        let bvh = match &targets.bvh {
            Some(p) => Some(
                BvhWriter::new(create(p)?, skel, frames, fps)
                    .map_err(|e| ExportError::write(p, e))?,
            ),
            None => None,
        };
        let csv = match &targets.csv {
            Some(prefix) => {
                let base = prefix.display().to_string();
                let (j, s) = (
                    PathBuf::from(format!("{base}_joints.csv")),
                    PathBuf::from(format!("{base}_sensors.csv")),
                );
                let jw = JointsCsv::new(create(&j)?).map_err(|e| ExportError::write(&j, e))?;
                let sw = SensorsCsv::new(create(&s)?).map_err(|e| ExportError::write(&s, e))?;
                Some(((j, jw), (s, sw)))
            }
            None => None,
        };
        let npz = targets
            .npz
            .as_ref()
            .map(|_| crate::body::Motion::new(fps, Vec::new(), Vec::new()));
        Ok(MotionFiles {
            targets,
            bvh,
            csv,
            npz,
            frames,
        })
    }

    /// One block's motion (frames before the first pose export as the rest pose) and sensors.
    fn write(
        &mut self,
        motion: Option<&crate::body::Motion>,
        sensors: &[crate::signals::SensorFrame],
    ) -> Result<(), ExportError> {
        let rest;
        let motion = match motion {
            Some(m) => m,
            None => {
                rest = crate::body::Motion::new(
                    crate::body::motion::MODEL_FPS,
                    vec![[glam::Quat::IDENTITY; crate::body::NUM_JOINTS]; sensors.len()],
                    vec![glam::Vec3::ZERO; sensors.len()],
                );
                &rest
            }
        };
        if let (Some(w), Some(p)) = (self.bvh.as_mut(), &self.targets.bvh) {
            w.write(motion).map_err(|e| ExportError::write(p, e))?;
        }
        if let Some(((jp, j), (sp, s))) = self.csv.as_mut() {
            j.write(motion, crate::body::Skeleton::smpl_male())
                .map_err(|e| ExportError::write(jp, e))?;
            s.write(sensors).map_err(|e| ExportError::write(sp, e))?;
        }
        if let Some(all) = self.npz.as_mut() {
            all.local_rot.extend_from_slice(&motion.local_rot);
            all.root.extend_from_slice(&motion.root);
        }
        Ok(())
    }

    /// Finishes every file; a line for each, saying which motion (`which`) it holds.
    fn finish(self, which: &str) -> Result<Vec<String>, ExportError> {
        let mut done = Vec::new();
        let frames = self.frames;
        if let (Some(w), Some(p)) = (self.bvh, &self.targets.bvh) {
            w.finish()
                .and_then(|f| f.commit())
                .map_err(|e| ExportError::write(p, e))?;
            done.push(format!("{}: {frames} frames of BVH ({which})", p.display()));
        }
        if let (Some(m), Some(p)) = (self.npz, &self.targets.npz) {
            let y_up = self.targets.y_up;
            super::export::write_amass_npz(p, &m, y_up).map_err(|e| ExportError::write(p, e))?;
            done.push(format!(
                "{}: {} frames, AMASS layout, {} ({which})",
                p.display(),
                m.len(),
                if y_up { "Y up" } else { "Z up" }
            ));
        }
        if let Some(((jp, j), (sp, s))) = self.csv {
            j.finish()
                .and_then(|f| f.commit())
                .map_err(|e| ExportError::write(&jp, e))?;
            s.finish()
                .and_then(|f| f.commit())
                .map_err(|e| ExportError::write(&sp, e))?;
            done.push(format!("{}, {}", jp.display(), sp.display()));
        }
        Ok(done)
    }
}
