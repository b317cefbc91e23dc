//! `ultrapose export`: a recording to Rerun, BVH, AMASS-style npz or CSV, streamed a block at a time.

use std::path::PathBuf;
use ultrapose::record::export_stream::{self, ExportTargets};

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

impl ExportArgs {
    fn targets(&self) -> ExportTargets {
        ExportTargets {
            rrd: self.rrd.clone(),
            rerun: self.rerun.map(|v| match v {
                RerunViewer::Spawn => export_stream::RerunViewer::Spawn,
                RerunViewer::Connect => export_stream::RerunViewer::Connect,
            }),
            bvh: self.bvh.clone(),
            npz: self.npz.clone(),
            y_up: self.y_up,
            csv: self.csv.clone(),
            motion: self.motion.map(|m| match m {
                WhichMotion::Pred => export_stream::WhichMotion::Prediction,
                WhichMotion::Gt => export_stream::WhichMotion::GroundTruth,
            }),
        }
    }
}

pub(super) fn export(args: ExportArgs) -> anyhow::Result<()> {
    for line in export_stream::export_recording(&args.file, &args.targets())? {
        println!("{line}");
    }
    Ok(())
}
