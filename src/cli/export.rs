//! `ultrapose export`: a recording to Rerun, BVH, AMASS-style npz or CSV, streamed a block at a time.

use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub(super) struct ExportArgs {
    pub(super) file: PathBuf,
    /// Write a Rerun recording.
    #[arg(long)]
    pub(super) rrd: Option<PathBuf>,
    /// Stream to a Rerun viewer: spawn one, or connect to one already running.
    #[arg(long, value_enum)]
    pub(super) rerun: Option<RerunViewer>,
    /// Write the motion as BVH (centimetres, Y up).
    #[arg(long)]
    pub(super) bvh: Option<PathBuf>,
    /// Write the motion as an AMASS-style npz (Z up unless --y-up).
    #[arg(long)]
    pub(super) npz: Option<PathBuf>,
    #[arg(long)]
    pub(super) y_up: bool,
    /// Write `<PREFIX>_joints.csv` and `<PREFIX>_sensors.csv`.
    #[arg(long)]
    pub(super) csv: Option<PathBuf>,
    /// Which motion BVH/npz/CSV export: the prediction (default when there is one) or the ground truth.
    #[arg(long, value_enum)]
    pub(super) motion: Option<WhichMotion>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum RerunViewer {
    Spawn,
    Connect,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum WhichMotion {
    Pred,
    Gt,
}

/// Frames per block of a streamed export (a minute at 60 Hz).
pub(super) const EXPORT_BLOCK_FRAMES: usize = 3600;

/// Where the Rerun export goes: a file, a new viewer, the running viewer.
#[cfg(feature = "rerun")]
pub(super) fn rerun_targets(
    rrd: Option<&std::path::Path>,
    viewer: Option<RerunViewer>,
) -> anyhow::Result<Vec<(RerunSink, String)>> {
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
pub(super) fn rerun_targets(
    rrd: Option<&std::path::Path>,
    viewer: Option<RerunViewer>,
) -> anyhow::Result<Vec<(RerunSink, String)>> {
    if rrd.is_some() || viewer.is_some() {
        anyhow::bail!("this build has no Rerun support (built without the `rerun` feature)");
    }
    Ok(Vec::new())
}

/// One Rerun destination of an export, fed a block of frames at a time.
#[cfg(feature = "rerun")]
pub(super) struct RerunSink {
    pub(super) logger: crate::record::rerun_log::RerunLogger,
    pub(super) state: crate::record::rerun_log::BlockState,
}

#[cfg(feature = "rerun")]
impl RerunSink {
    fn new(target: crate::record::rerun_log::Target) -> anyhow::Result<(Self, String)> {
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

    fn block(&mut self, rec: &crate::record::Recording) -> anyhow::Result<()> {
        self.logger
            .log_block(rec, 0..rec.frames.len(), &mut self.state)
    }

    fn finish(self, summary: &crate::record::frame_stream::StreamSummary) -> anyhow::Result<()> {
        self.logger
            .log_events(&self.state, &summary.gaps, &summary.settings_changes)?;
        self.logger.flush()
    }
}

/// Without Rerun there are no sinks.
#[cfg(not(feature = "rerun"))]
pub(super) enum RerunSink {}

#[cfg(not(feature = "rerun"))]
impl RerunSink {
    fn block(&mut self, _: &crate::record::Recording) -> anyhow::Result<()> {
        match *self {}
    }
    fn finish(self, _: &crate::record::frame_stream::StreamSummary) -> anyhow::Result<()> {
        match self {}
    }
}

/// Exports stream the recording a block at a time: memory does not grow with its length
/// (except for the npz, whose arrays are written whole).
pub(super) fn export(args: ExportArgs) -> anyhow::Result<()> {
    use crate::record::export;
    use crate::record::frame_stream::{Collector, stream_frames};
    let file = &args.file;
    let start = std::time::Instant::now();
    // a first pass learns the frame count (a BVH header states it) and which motions there are
    let scan = crate::record::scan_frames(file)?;
    if scan.frames == 0 {
        anyhow::bail!("{}: holds no sensor frames", file.display());
    }
    let use_prediction = match args.motion {
        Some(WhichMotion::Pred) if !scan.has_prediction => {
            anyhow::bail!("{}: no prediction in this recording", file.display())
        }
        Some(WhichMotion::Gt) if !scan.has_ground_truth => {
            anyhow::bail!("{}: no ground truth in this recording", file.display())
        }
        Some(which) => which == WhichMotion::Pred,
        None => scan.has_prediction,
    };
    let wants_motion = args.bvh.is_some() || args.npz.is_some() || args.csv.is_some();
    if wants_motion && !scan.has_prediction && !scan.has_ground_truth {
        anyhow::bail!("{}: holds no motion to export", file.display());
    }
    let skel = crate::body::Skeleton::smpl_male();
    let fps = crate::body::motion::MODEL_FPS;
    let frames = scan.frames as usize;
    let mut rerun = rerun_targets(args.rrd.as_deref(), args.rerun)?;
    let mut bvh = match &args.bvh {
        Some(p) => Some((
            export::BvhWriter::new(export::create(p)?, skel, frames, fps)?,
            p,
        )),
        None => None,
    };
    let csv_paths = args.csv.as_ref().map(|prefix| {
        let base = prefix.display().to_string();
        (
            PathBuf::from(format!("{base}_joints.csv")),
            PathBuf::from(format!("{base}_sensors.csv")),
        )
    });
    let mut csv = match &csv_paths {
        Some((j, s)) => Some((
            export::JointsCsv::new(export::create(j)?)?,
            export::SensorsCsv::new(export::create(s)?)?,
        )),
        None => None,
    };
    let mut npz = args
        .npz
        .as_ref()
        .map(|_| crate::body::Motion::new(fps, Vec::new(), Vec::new()));
    let mut write_block = |rec: crate::record::Recording| -> anyhow::Result<()> {
        for (sink, _) in rerun.iter_mut() {
            sink.block(&rec)?;
        }
        let motion = if use_prediction {
            rec.prediction.as_ref().map(|p| &p.motion)
        } else {
            rec.ground_truth.as_ref()
        };
        // frames before the first pose export as the rest pose
        let rest;
        let motion = match motion {
            Some(m) => m,
            None => {
                rest = crate::body::Motion::new(
                    fps,
                    vec![[glam::Quat::IDENTITY; 24]; rec.frames.len()],
                    vec![glam::Vec3::ZERO; rec.frames.len()],
                );
                &rest
            }
        };
        if let Some((w, p)) = bvh.as_mut() {
            w.write(motion).with_context(|| p.display().to_string())?;
        }
        if let (Some((j, s)), Some((jp, sp))) = (csv.as_mut(), &csv_paths) {
            j.write(motion, skel)
                .with_context(|| jp.display().to_string())?;
            s.write(&rec.frames)
                .with_context(|| sp.display().to_string())?;
        }
        if let Some(all) = npz.as_mut() {
            all.local_rot.extend_from_slice(&motion.local_rot);
            all.root.extend_from_slice(&motion.root);
        }
        Ok(())
    };
    let mut block = Collector::default();
    let summary = stream_frames(file, |f| {
        block.push(f);
        if block.len() == EXPORT_BLOCK_FRAMES {
            write_block(block.take())?;
        }
        anyhow::Ok(())
    })?;
    if !block.is_empty() {
        write_block(block.take())?;
    }
    for (sink, what) in rerun {
        sink.finish(&summary)?;
        println!(
            "logged {frames} frames to {what} in {:.2} s",
            start.elapsed().as_secs_f64()
        );
    }
    let which = if use_prediction {
        "prediction"
    } else {
        "ground truth"
    };
    if let Some((w, p)) = bvh {
        w.finish().with_context(|| p.display().to_string())?;
        println!("{}: {frames} frames of BVH ({which})", p.display());
    }
    if let (Some(m), Some(p)) = (npz, &args.npz) {
        export::write_amass_npz(p, &m, args.y_up)?;
        println!(
            "{}: {} frames, AMASS layout, {} ({which})",
            p.display(),
            m.len(),
            if args.y_up { "Y up" } else { "Z up" }
        );
    }
    if let (Some((j, s)), Some((jp, sp))) = (csv, &csv_paths) {
        j.finish().with_context(|| jp.display().to_string())?;
        s.finish().with_context(|| sp.display().to_string())?;
        println!("{}, {}", jp.display(), sp.display());
    }
    Ok(())
}
