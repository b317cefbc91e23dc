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
    /// That live session is the SlimeVR trackers' server (docs/trackers.md).
    #[arg(long, requires = "live")]
    pub(super) live_slimevr: bool,
    /// Stream that live session's poses to a VMC receiver at HOST:PORT.
    #[arg(long, requires = "live")]
    pub(super) live_vmc: Option<std::net::SocketAddr>,
    /// Stream the poses shown (the recording's prediction, as it plays) to a VMC receiver at
    /// HOST:PORT (VSeeFace, VMagicMirror, Unity, Unreal, Blender; docs/trackers.md).
    #[arg(long)]
    pub(super) vmc: Option<std::net::SocketAddr>,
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
    /// Also show the table of the recordings in this folder, with their metrics.
    #[arg(long)]
    pub(super) folder: Option<PathBuf>,
}

/// `lw-head` (or `lw–head`): the index of that pair.
fn parse_pair(s: &str) -> Result<usize, String> {
    use ultrapose::body::sensors::{SENSOR_NAMES, pair_index};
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
        PathBuf::from(ultrapose::poser::model::DEFAULT_MODEL)
    } else {
        args.sampling.model.clone()
    };
    let settings = args
        .sampling
        .overrides_any()
        .then(|| {
            ultrapose::poser::model::LoadedModel::load(&model)
                .ok()
                .and_then(|m| args.sampling.settings(&m.info.sampling).ok())
        })
        .flatten();
    Ok(ultrapose::app::run(ultrapose::app::AppOptions {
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
        live_slimevr: args.live_slimevr,
        live_vmc: args.live_vmc,
        vmc: args.vmc,
        pair: args.pair,
        both_runs: args.both_runs,
        joint_heatmap: args.joint_heatmap,
        folder: args.folder,
    })?)
}

/// How the rendered viewport arranges the bodies.
#[derive(Clone, Copy, Debug, Default, clap::ValueEnum)]
pub(super) enum VideoView {
    /// Ground truth beside the prediction (as the app opens).
    #[default]
    SideBySide,
    Overlaid,
}

#[derive(clap::Args)]
pub(super) struct RenderArgs {
    /// A posed recording (one that holds a prediction: `ultrapose infer` writes one).
    pub(super) file: PathBuf,
    #[arg(short, long)]
    pub(super) out: PathBuf,
    #[arg(long, value_enum, default_value_t)]
    pub(super) view: VideoView,
    /// WIDTHxHEIGHT in pixels (even numbers).
    #[arg(long, default_value = "1280x720", value_parser = parse_size)]
    pub(super) size: [u32; 2],
    /// Only frames FROM..TO (TO not included).
    #[arg(long, value_parser = parse_frames)]
    pub(super) frames: Option<(usize, usize)>,
    /// A second posed recording of the same frames (another λ, another model): its prediction
    /// drawn in blue over the first, as the app's "A and B".
    #[arg(long)]
    pub(super) compare: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let bad = || format!("'{s}' is not WIDTHxHEIGHT (e.g. 1280x720)");
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    Ok([w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?])
}

fn parse_frames(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("'{s}' is not FROM..TO (e.g. 0..600)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    Ok((a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?))
}

#[cfg(not(feature = "app"))]
pub(super) fn render(_: RenderArgs) -> anyhow::Result<()> {
    anyhow::bail!("this build has no renderer (built without the `app` feature)")
}

/// Renders the viewport of every frame offscreen and encodes an MP4, with a progress bar.
#[cfg(feature = "app")]
pub(super) fn render(args: RenderArgs) -> anyhow::Result<()> {
    use ultrapose::app::state::{Arrangement, RunsShown};
    let opts = ultrapose::app::video::VideoOptions {
        size: args.size,
        arrangement: match args.view {
            VideoView::SideBySide => Arrangement::SideBySide,
            VideoView::Overlaid => Arrangement::Overlaid,
        },
        runs: RunsShown::A,
        frames: args.frames,
        compare: args.compare,
    };
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {per_sec} eta {eta}")
            .expect("a valid template"),
    );
    let done = ultrapose::app::video::render_video(&args.file, &args.out, &opts, |k, n| {
        bar.set_length(n as u64);
        bar.set_position(k as u64);
    })?;
    bar.finish_and_clear();
    println!(
        "{}: {} frames, {}x{} H.264, {:.2} s ({:.1} ms/frame)",
        args.out.display(),
        done.frames,
        args.size[0],
        args.size[1],
        done.seconds,
        done.seconds * 1000.0 / done.frames as f64
    );
    Ok(())
}
