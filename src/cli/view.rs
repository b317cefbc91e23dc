//! `ultrapose view` (and no command): the desktop app.

use super::SamplingArgs;
use std::path::PathBuf;

#[derive(clap::Args, Default)]
pub(super) struct ViewArgs {
    /// Recording (.mcap) or motion file (.bvh, .amc, .npz) to open.
    pub(super) file: Option<PathBuf>,
    #[command(flatten)]
    pub(super) sampling: SamplingArgs,
    /// Save a PNG of the window once the poser has run, then quit.
    #[arg(long)]
    pub(super) screenshot: Option<PathBuf>,
    /// Start on this frame.
    #[arg(long)]
    pub(super) frame: Option<usize>,
    /// Show the spatial layout panel.
    #[arg(long)]
    pub(super) layout: bool,
    /// Measure the redraw rate for this many seconds while the poser re-runs, then quit.
    #[arg(long)]
    pub(super) measure_fps: Option<f32>,
    /// Start a live session listening on this address (the app's "Live" source).
    #[arg(long)]
    pub(super) live: Option<std::net::SocketAddr>,
    /// Record that live session to this file (.mcap).
    #[arg(long, requires = "live")]
    pub(super) live_record: Option<PathBuf>,
    /// SMPL model file (.npz, converted once from the official .pkl) to draw the skinned body.
    #[arg(long)]
    pub(super) smpl_model: Option<PathBuf>,
    /// Plot this UWB pair's distances over the recording (e.g. lw-head).
    #[arg(long, value_parser = parse_pair)]
    pub(super) pair: Option<usize>,
    /// Show the run before the current one beside it (with sampling settings given here, the
    /// recording's stored prediction is that run).
    #[arg(long)]
    pub(super) both_runs: bool,
    /// Show each joint's error over the recording.
    #[arg(long)]
    pub(super) joint_heatmap: bool,
}

/// `lw-head` (or `lw–head`): the index of that pair.
fn parse_pair(s: &str) -> Result<usize, String> {
    use crate::body::sensors::{SENSOR_NAMES, pair_index};
    let bad =
        || format!("'{s}' is not a pair of sites (e.g. lw-head; sites lw rw lk rk head root)");
    let (a, b) = s.split_once(['-', '–']).ok_or_else(bad)?;
    let site = |x: &str| SENSOR_NAMES.iter().position(|n| *n == x).ok_or_else(bad);
    let (i, j) = (site(a)?, site(b)?);
    (i != j).then(|| pair_index(i, j)).ok_or_else(bad)
}

#[cfg(not(feature = "app"))]
pub(super) fn view(_: ViewArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this build has no app (built without the `app` feature); use the headless commands"
    )
}

#[cfg(feature = "app")]
pub(super) fn view(args: ViewArgs) -> anyhow::Result<()> {
    let model = if args.sampling.model.as_os_str().is_empty() {
        PathBuf::from(crate::poser::model::DEFAULT_MODEL)
    } else {
        args.sampling.model.clone()
    };
    let settings = args
        .sampling
        .overrides_any()
        .then(|| {
            crate::poser::model::LoadedModel::load(&model)
                .ok()
                .map(|m| args.sampling.settings(&m.info.sampling))
        })
        .flatten();
    crate::app::run(crate::app::AppOptions {
        recording: Some(
            args.file
                .unwrap_or_else(|| PathBuf::from(super::DEMO_RECORDING)),
        ),
        model,
        settings,
        screenshot: args.screenshot,
        frame: args.frame,
        layout_panel: args.layout,
        measure_fps: args.measure_fps,
        smpl_model: args.smpl_model,
        live: args.live,
        live_record: args.live_record,
        pair: args.pair,
        both_runs: args.both_runs,
        joint_heatmap: args.joint_heatmap,
    })
}
