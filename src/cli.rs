//! The `ultrapose` command line: each subcommand wires the library stages together.

use crate::motion_io::{self, ImportOptions};
use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ultrapose",
    version,
    about = "Full-body motion capture from six IMUs and UWB ranging"
)]
pub struct Cli {
    /// Without a command: open the app on the bundled demo recording with the bundled model.
    #[command(subcommand)]
    command: Option<Command>,
    /// Where the shipped model and demo recording lie, when not in the working directory, beside
    /// the executable or in the source tree it was built from (also ULTRAPOSE_DATA).
    #[arg(long, global = true)]
    data_dir: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Open the desktop app (the default command).
    View(ViewArgs),
    /// Import a motion file (BVH, ASF/AMC, AMASS npz) and print what was read.
    Import(ImportArgs),
    /// Import a research dataset file (real IMU + SMPL ground truth) as a recording; UWB
    /// distances are synthesized from the ground-truth body.
    ImportDataset {
        file: PathBuf,
        #[arg(long, value_enum)]
        format: crate::record::research::ResearchFormat,
        /// Stored index of each of lw, rw, lk, rk, head, root (default: the format's).
        /// `-o` names the recording, or for `processed-pt` the folder for its takes.
        #[arg(long, value_parser = crate::record::research::parse_order)]
        sensor_order: Option<[usize; 6]>,
        /// Unit of the stored accelerations.
        #[arg(long, value_enum, default_value_t)]
        acc_unit: crate::record::research::AccUnit,
        /// Import a whole split as the reference splits the dataset: FILE is then the dataset's
        /// folder (DIP_IMU/, TotalCapture_Real_60FPS/, UIP-DB's subjects, or the folder of a
        /// processed split: `<split>.pt`, or GIP-DB's `<split>/person{1,2}/<split>.pt`) and `-o`
        /// the folder for its takes.
        #[arg(long, value_enum)]
        split: Option<crate::record::research_splits::Split>,
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Synthesize sensor data (IMU + UWB) for a motion file and write a recording with it and the
    /// motion as ground truth.
    Synth(SynthArgs),
    /// Print what a recording holds: channels, frames, duration, metadata, gaps.
    Info { file: PathBuf },
    /// Write a clean, indexed copy of a damaged or cut-off recording from what is intact.
    Recover {
        file: PathBuf,
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Run the poser on a recording's sensor data and write the recording with predictions.
    Infer(InferArgs),
    /// Export a recording: to Rerun (.rrd or a viewer), BVH, AMASS-style npz, CSV.
    Export(ExportArgs),
    /// Score a recording's prediction against its ground truth.
    Metrics {
        /// One or more posed recordings: a row each, then the mean over them (e.g. a dataset's
        /// test split imported with `import-dataset`).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Also write the report as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Synthesize sensors for motion clips, run the poser and report the metrics.
    Eval(EvalArgs),
    /// Receive live sensor streams, pose them online, and record.
    Live(LiveArgs),
    /// Stream a recording's sensor data over UDP (for testing the live path without hardware).
    Replay(ReplayArgs),
    /// Time the kernels and drivers on this machine (table and JSON).
    Bench(BenchArgs),
    /// Train a poser model (or continue training one).
    Train(TrainArgs),
    /// Evaluate the model, its samplers, λ and its ablations and write docs/results.md.
    Results(ResultsArgs),
    /// Build and inspect training corpora.
    Corpus {
        #[command(subcommand)]
        command: CorpusCommand,
    },
}

#[derive(clap::Args, Clone, Default)]
pub struct SamplingArgs {
    /// Model directory.
    #[arg(long, default_value = crate::poser::model::DEFAULT_MODEL)]
    pub model: PathBuf,
    #[arg(long, value_enum)]
    pub sampler: Option<crate::poser::sampler::Sampler>,
    #[arg(long)]
    pub steps: Option<usize>,
    /// Guidance weight λ (0 turns UWB guidance off).
    #[arg(long = "lambda")]
    pub lambda: Option<f32>,
    /// Guidance acts on schedule steps up to this one.
    #[arg(long)]
    pub guided_max_step: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Steps of guided refinement of the final sample.
    #[arg(long)]
    pub refine_steps: Option<usize>,
    /// Temporal smoothing of the guidance gradient, frames.
    #[arg(long)]
    pub guidance_sigma: Option<f32>,
    /// Weight of the IMU-orientation term of the guidance (0: UWB distances only).
    #[arg(long)]
    pub orientation_weight: Option<f32>,
}

impl SamplingArgs {
    /// The model's validated defaults, overridden by what was given.
    pub fn settings(
        &self,
        defaults: &crate::poser::sampler::SampleSettings,
    ) -> crate::poser::sampler::SampleSettings {
        let mut s = defaults.clone();
        if let Some(v) = self.sampler {
            s.sampler = v;
        }
        if let Some(v) = self.steps {
            s.steps = v;
        }
        if let Some(v) = self.lambda {
            s.lambda = v;
        }
        if let Some(v) = self.guided_max_step {
            s.guided_max_step = v;
        }
        if let Some(v) = self.seed {
            s.seed = v;
        }
        if let Some(v) = self.refine_steps {
            s.refine_steps = v;
        }
        if let Some(v) = self.guidance_sigma {
            s.guidance_sigma = v;
        }
        if let Some(v) = self.orientation_weight {
            s.orientation_weight = v;
        }
        s
    }
}

/// The demo recording the app opens by default.
pub const DEMO_RECORDING: &str = "recordings/demo.mcap";

#[derive(clap::Args, Default)]
struct ViewArgs {
    /// Recording (.mcap) or motion file (.bvh, .amc, .npz) to open.
    file: Option<PathBuf>,
    #[command(flatten)]
    sampling: SamplingArgs,
    /// Save a PNG of the window once the poser has run, then quit.
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// Start on this frame.
    #[arg(long)]
    frame: Option<usize>,
    /// Show the spatial layout panel.
    #[arg(long)]
    layout: bool,
    /// Measure the redraw rate for this many seconds while the poser re-runs, then quit.
    #[arg(long)]
    measure_fps: Option<f32>,
    /// Start a live session listening on this address (the app's "Live" source).
    #[arg(long)]
    live: Option<std::net::SocketAddr>,
    /// Record that live session to this file (.mcap).
    #[arg(long, requires = "live")]
    live_record: Option<PathBuf>,
    /// SMPL model file (.npz, converted once from the official .pkl) to draw the skinned body.
    #[arg(long)]
    smpl_model: Option<PathBuf>,
}

#[derive(clap::Args)]
struct InferArgs {
    file: PathBuf,
    #[arg(short, long)]
    out: PathBuf,
    #[command(flatten)]
    sampling: SamplingArgs,
    /// Use the online driver (one pose per frame) instead of the offline one.
    #[arg(long)]
    online: bool,
    /// Frames the online driver's poses wait for the frames after them (each costs 1/60 s of
    /// latency and smooths the pose over both sides).
    #[arg(long, default_value_t = 0, requires = "online")]
    lookahead: usize,
    /// Also log the result to Rerun: spawn a viewer, or connect to one already running.
    #[arg(long, value_enum)]
    rerun: Option<RerunViewer>,
    /// Also write the result as a Rerun recording.
    #[arg(long)]
    rrd: Option<PathBuf>,
}

#[derive(clap::Args)]
struct LiveArgs {
    /// Address to receive datagrams on (loopback unless given).
    #[arg(long, default_value = "127.0.0.1:9870")]
    listen: std::net::SocketAddr,
    /// Write the session as a recording, flushed every second.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Stop when no packet arrived for this many seconds.
    #[arg(long, default_value_t = 2.0)]
    idle_timeout: f64,
    /// Calibrate on the first second of still data in this pose.
    #[arg(long, value_enum)]
    calibrate: Option<crate::live::calibration::CalibrationPose>,
    /// Weight of each new pose in each of the online smoother's two stages (1 = none; its lag is
    /// 2(1 − w)/w frames).
    #[arg(long, default_value_t = crate::poser::online::ONLINE_SMOOTHING)]
    smoothing: f32,
    /// Frames each pose waits for the frames after it (each adds 1/60 s of latency and smooths
    /// the pose over both sides instead).
    #[arg(long, default_value_t = 0)]
    lookahead: usize,
    #[command(flatten)]
    sampling: SamplingArgs,
}

#[derive(clap::Args)]
struct ImportArgs {
    file: PathBuf,
    /// Skeleton for an AMC file (default: <subject>.asf next to it or one folder up).
    #[arg(long)]
    asf: Option<PathBuf>,
    /// Frame rate to use instead of the file's.
    #[arg(long)]
    fps: Option<f32>,
}

#[derive(clap::Args)]
struct SynthArgs {
    file: PathBuf,
    /// Noise model: clean, uip, nlos, dropout, or a '+' combination.
    #[arg(long, default_value = "clean")]
    noise: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(short, long)]
    out: PathBuf,
    #[arg(long)]
    asf: Option<PathBuf>,
    #[arg(long)]
    fps: Option<f32>,
    /// Keep only this many seconds from the start.
    #[arg(long)]
    seconds: Option<f32>,
    /// Repeat the motion (each repeat continuing where the last one ended) to this length,
    /// for long test recordings.
    #[arg(long)]
    loop_to_seconds: Option<f32>,
}

#[derive(clap::Args)]
struct BenchArgs {
    #[arg(default_value = DEMO_RECORDING)]
    recording: PathBuf,
    #[arg(long, default_value = crate::poser::model::DEFAULT_MODEL)]
    model: PathBuf,
    /// Also replay the recording at 60 Hz over loopback into a live session and time it.
    #[arg(long)]
    live: bool,
    /// Also time the Rerun export of a recording this many minutes long.
    #[arg(long)]
    export_minutes: Option<f64>,
    #[arg(long)]
    json: Option<PathBuf>,
    /// The PyTorch twin's `--json` reports (`../shared/bench/torch_poser_bench.py`): the
    /// one with this run's thread count gives a ratio column.
    #[arg(long, num_args = 1..)]
    torch: Vec<PathBuf>,
}

#[derive(clap::Args)]
struct ReplayArgs {
    file: PathBuf,
    #[arg(long, default_value = "127.0.0.1:9870")]
    to: std::net::SocketAddr,
    /// Playback speed (2 = twice real time).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Share of datagrams dropped.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Random extra delay per datagram, σ in ms.
    #[arg(long, default_value_t = 0.0)]
    jitter_ms: f64,
    /// Share of datagrams delayed behind their successor.
    #[arg(long, default_value_t = 0.0)]
    reorder: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Send UWB every this many frames (3 = 20 Hz).
    #[arg(long, default_value_t = 3)]
    uwb_every: usize,
}

#[derive(clap::Args)]
struct ExportArgs {
    file: PathBuf,
    /// Write a Rerun recording.
    #[arg(long)]
    rrd: Option<PathBuf>,
    /// Stream to a Rerun viewer: spawn one, or connect to one already running.
    #[arg(long, value_enum)]
    rerun: Option<RerunViewer>,
    /// Write the motion as BVH (centimetres, Y up).
    #[arg(long)]
    bvh: Option<PathBuf>,
    /// Write the motion as an AMASS-style npz (Z up unless --y-up).
    #[arg(long)]
    npz: Option<PathBuf>,
    #[arg(long)]
    y_up: bool,
    /// Write `<PREFIX>_joints.csv` and `<PREFIX>_sensors.csv`.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Which motion BVH/npz/CSV export: the prediction (default when there is one) or the ground truth.
    #[arg(long, value_enum)]
    motion: Option<WhichMotion>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RerunViewer {
    Spawn,
    Connect,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum WhichMotion {
    Pred,
    Gt,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// A corpus file (from `ultrapose corpus build`).
    #[arg(long, conflicts_with = "clips")]
    corpus: Option<PathBuf>,
    /// Motion files (BVH, AMC, npz).
    #[arg(long, num_args = 1..)]
    clips: Vec<PathBuf>,
    #[arg(long, default_value = "clean")]
    noise: String,
    /// Seed of the noise model.
    #[arg(long, default_value_t = 0)]
    noise_seed: u64,
    #[command(flatten)]
    sampling: SamplingArgs,
    /// Use the online driver.
    #[arg(long)]
    online: bool,
    /// Frames the online driver's poses wait for the frames after them (each costs 1/60 s of
    /// latency and smooths the pose over both sides).
    #[arg(long, default_value_t = 0, requires = "online")]
    lookahead: usize,
    /// Evaluate at most this many clips (spread evenly over the list).
    #[arg(long)]
    limit: Option<usize>,
    /// Print every sequence, not just the mean.
    #[arg(long)]
    rows: bool,
    /// Write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Record the mean metrics in the model's config.json (its validation record).
    #[arg(long)]
    record_in_model: bool,
}

#[derive(clap::Args)]
struct ResultsArgs {
    #[arg(long, default_value = crate::poser::model::DEFAULT_MODEL)]
    model: PathBuf,
    /// Validation corpus (from `ultrapose corpus build --split validation`).
    #[arg(long, required_unless_present = "from_json")]
    corpus: Option<PathBuf>,
    /// Write the report from a previous run's `--json` instead of evaluating again (e.g. with
    /// new `--bench` files).
    #[arg(long, conflicts_with = "corpus")]
    from_json: Option<PathBuf>,
    /// Ablation models trained with the same budget (`ultrapose train --ablation …`).
    #[arg(long, num_args = 1..)]
    ablations: Vec<PathBuf>,
    /// `ultrapose bench --json` files to include.
    #[arg(long, num_args = 1..)]
    bench: Vec<PathBuf>,
    /// Clips for the validation and ablation tables (default: all).
    #[arg(long)]
    limit: Option<usize>,
    /// Clips for the sampler and λ sweeps (default: all).
    #[arg(long)]
    sweep_limit: Option<usize>,
    #[arg(long, num_args = 1.., default_values_t = [0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 500.0])]
    lambdas: Vec<f32>,
    /// The Markdown report.
    #[arg(short, long, default_value = "docs/results.md")]
    out: PathBuf,
    /// Everything, per clip, as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Size preset (compact, paper, tiny) for a new model.
    #[arg(long, default_value = "compact")]
    config: String,
    /// Training corpus (from `ultrapose corpus build`).
    #[arg(long, required_unless_present = "recordings")]
    corpus: Option<PathBuf>,
    /// Fine-tune on recordings with measured sensors and ground truth (e.g. from
    /// `import-dataset`) instead of a corpus; needs --resume. Uses the paper's settings for real
    /// data: `uip` noise on the measured signals, weight decay 4e-5 (λ stays the base model's).
    #[arg(long, num_args = 1.., conflicts_with = "corpus", requires = "resume")]
    recordings: Vec<PathBuf>,
    /// Recordings for the validation loss when fine-tuning.
    #[arg(long, num_args = 1..)]
    validation_recordings: Vec<PathBuf>,
    /// Validation corpus: validation loss every epoch.
    #[arg(long)]
    validation: Option<PathBuf>,
    /// Model directory to write (checkpointed every epoch).
    #[arg(short, long)]
    out: PathBuf,
    /// Continue from this model directory (its weights; its optimizer state too when it is --out).
    #[arg(long)]
    resume: Option<PathBuf>,
    #[arg(long)]
    epochs: Option<usize>,
    #[arg(long)]
    batch: Option<usize>,
    #[arg(long)]
    lr: Option<f64>,
    #[arg(long)]
    steps_per_epoch: Option<usize>,
    /// Train an ablation of the paper's model: without the layouts (no-spl), without the
    /// Rotation Estimator, or without UWB at all (imu-only).
    #[arg(long, value_enum, default_value = "full")]
    ablation: crate::poser::Ablation,
    #[arg(long)]
    seed: Option<u64>,
}

#[derive(Subcommand)]
enum CorpusCommand {
    /// Import every clip of a manifest split into one corpus file.
    Build {
        #[arg(long, default_value = "../shared/motion/manifest.csv")]
        manifest: PathBuf,
        #[arg(long, default_value = "train")]
        split: String,
        #[arg(short, long)]
        out: PathBuf,
    },
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    if let Some(d) = cli.data_dir {
        crate::assets::set_data_dir(d);
    }
    match cli.command.unwrap_or(Command::View(ViewArgs::default())) {
        Command::View(args) => view(args),
        Command::ImportDataset {
            file,
            format,
            sensor_order,
            acc_unit,
            split,
            out,
        } => {
            let opts = crate::record::research::ResearchOptions {
                format,
                sensor_order,
                acc_unit,
            };
            match split {
                Some(split) => import_dataset_split(&file, &opts, split, &out),
                None => import_dataset(&file, &opts, &out),
            }
        }
        Command::Import(args) => import(args),
        Command::Train(args) => train(args),
        Command::Synth(args) => synth(args),
        Command::Info { file } => info(&file),
        Command::Recover { file, out } => recover(&file, &out),
        Command::Infer(args) => infer(args),
        Command::Metrics { files, json } => metrics(&files, json.as_deref()),
        Command::Export(args) => export(args),
        Command::Live(args) => live(args),
        Command::Bench(args) => bench(args),
        Command::Results(a) => results(a),
        Command::Replay(a) => replay(a),
        Command::Eval(args) => eval(args),
        Command::Corpus {
            command:
                CorpusCommand::Build {
                    manifest,
                    split,
                    out,
                },
        } => corpus_build(&manifest, &split, &out),
    }
}

fn import(args: ImportArgs) -> anyhow::Result<()> {
    let ImportArgs { file, asf, fps } = args;
    let clip = motion_io::import(&file, &ImportOptions { fps, asf })?;
    println!("file        {}", file.display());
    println!(
        "format      {} ({} joints, rig: {})",
        clip.format, clip.source_joints, clip.rig
    );
    println!(
        "source      {} frames at {:.2} fps ({:.2} s)",
        clip.source_frames,
        clip.source_fps,
        clip.source_frames as f32 / clip.source_fps
    );
    println!(
        "imported    {} frames at {} fps ({:.2} s)",
        clip.motion.len(),
        clip.motion.fps,
        clip.motion.duration_s()
    );
    match &clip.quality {
        Some(q) => println!(
            "retarget    mean bone-direction error {:.1}° (worst {} {:.1}°; clips above {:.0}° are rejected from corpora)",
            q.mean_deg,
            q.worst_bone,
            q.worst_deg,
            motion_io::corpus::MAX_RETARGET_ERROR_DEG
        ),
        None => println!("retarget    none needed (SMPL motion)"),
    }
    Ok(())
}

fn synth(args: SynthArgs) -> anyhow::Result<()> {
    let SynthArgs {
        file,
        noise,
        seed,
        out,
        asf,
        fps,
        seconds,
        loop_to_seconds,
    } = args;
    let noise: crate::signals::NoiseModel = noise.parse().map_err(anyhow::Error::msg)?;
    let clip = motion_io::import(&file, &ImportOptions { fps, asf })?;
    let mut motion = clip.motion;
    if let Some(s) = seconds {
        let n = ((s * motion.fps) as usize).clamp(1, motion.len());
        motion = motion.slice(0..n);
    }
    if let Some(total) = loop_to_seconds {
        motion = motion.looped((total * motion.fps) as usize);
    }
    let rec = crate::record::Recording::synthesized(
        &motion,
        &noise,
        seed,
        &[
            ("source_file", file.display().to_string()),
            ("source_format", clip.format.into()),
            ("rig", clip.rig.clone()),
        ],
    );
    crate::record::mcap_io::write_recording(&out, &rec)?;
    println!(
        "{}: {} frames ({:.2} s), noise {noise}, seed {seed}",
        out.display(),
        rec.frames.len(),
        rec.duration_s()
    );
    Ok(())
}

fn bench(args: BenchArgs) -> anyhow::Result<()> {
    let BenchArgs {
        recording,
        model,
        live,
        export_minutes,
        json,
        torch,
    } = args;
    let twins = torch
        .iter()
        .map(|p| crate::bench::TorchTwin::read(p))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (rec, _) = crate::record::read_recording(&recording)?;
    let m = crate::poser::model::LoadedModel::load(&model)?;
    println!(
        "ultrapose bench on {} ({} cores, {} threads), model {}",
        recording.display(),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        rayon::current_num_threads(),
        m.info.name
    );
    let mut report = crate::bench::run(
        m,
        &rec,
        &recording.display().to_string(),
        &crate::bench::BenchOptions {
            live,
            export_minutes,
        },
    )?;
    report.compare(&twins);
    if let Some(j) = json {
        std::fs::write(&j, serde_json::to_string_pretty(&report)? + "\n")?;
    }
    Ok(())
}

fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    let imp = crate::live::replay::Impairments {
        loss: a.loss,
        jitter_ms: a.jitter_ms,
        reorder: a.reorder,
        seed: a.seed,
    };
    let sending = |e: std::io::Error| anyhow::anyhow!("sending to {}: {e}", a.to);
    // frames are sent as they are read: a recording of any length replays in bounded memory
    let mut sender =
        crate::live::replay::Replayer::new(a.to, a.rate, a.uwb_every, &imp).map_err(sending)?;
    crate::record::stream_frames(&a.file, |f| sender.push(&f.sensor).map_err(sending))?;
    let stats = sender.finish().map_err(sending)?;
    println!(
        "sent {} datagrams to {} ({} dropped, {} reordered)",
        stats.sent, a.to, stats.dropped, stats.reordered
    );
    Ok(())
}

fn corpus_build(
    manifest: &std::path::Path,
    split: &str,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} clips ({eta})")
            .unwrap(),
    );
    bar.set_message(format!("importing {split}"));
    let corpus = motion_io::corpus::build(&manifest, &split, &bar)?;
    bar.finish_and_clear();
    corpus
        .save(&out)
        .with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{}: {} clips, {:.1} min at 60 fps, {} rejected",
        out.display(),
        corpus.info.clips.len(),
        corpus.minutes(),
        corpus.info.rejects.len()
    );
    for (lic, mins) in corpus.licences() {
        println!("  {mins:7.1} min  {lic}");
    }
    for r in &corpus.info.rejects {
        println!("  rejected {}: {}", r.file, r.reason);
    }
    Ok(())
}

fn sha256_file(path: &std::path::Path) -> anyhow::Result<String> {
    use sha2::Digest;
    let data = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(format!("{:x}", sha2::Sha256::digest(&data)))
}

fn train(args: TrainArgs) -> anyhow::Result<()> {
    use crate::motion_io::corpus::Corpus;
    use crate::poser::model::LoadedModel;
    use crate::poser::train::{TrainSettings, WindowSource, train};
    if !args.recordings.is_empty() {
        return fine_tune(args);
    }
    let corpus_path = args.corpus.clone().expect("clap requires --corpus");
    let corpus = Corpus::load(&corpus_path)?;
    let validation = match &args.validation {
        Some(p) => Some(Corpus::load(p)?),
        None => None,
    };
    let mut settings = TrainSettings::default();
    apply_train_args(&args, &mut settings);
    let name = args
        .out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "model".into());
    let mut model = match &args.resume {
        Some(dir) => LoadedModel::load(dir)?,
        None => {
            let cfg = crate::poser::PoserConfig::preset(&args.config)
                .with_context(|| {
                    format!(
                        "unknown --config '{}' (expected compact, paper or tiny)",
                        args.config
                    )
                })?
                .with_ablation(args.ablation);
            LoadedModel::init(&name, cfg, crate::poser::sampler::SampleSettings::default())?
        }
    };
    if args.resume.as_deref() != Some(args.out.as_path()) {
        // a new run in a new directory: its own state and log
        std::fs::create_dir_all(&args.out)?;
        for f in [
            crate::poser::train::STATE_FILE,
            crate::poser::train::OPTIMIZER_FILE,
        ] {
            let _ = std::fs::remove_file(args.out.join(f));
        }
    }
    model.info.name = name;
    let rec = &mut model.info.training;
    rec.corpus = corpus_path.display().to_string();
    rec.corpus_sha256 = sha256_file(&corpus_path)?;
    rec.corpus_minutes = corpus.minutes();
    rec.licences = corpus.licences();
    rec.weights_licence = if corpus.licences().iter().any(|(l, _)| l.contains("NC")) {
        "CC BY-NC 4.0: trained on Bandai-Namco Research Motion data (CC BY-NC 4.0), so these weights are for non-commercial use only".into()
    } else {
        "same terms as the training data".into()
    };
    rec.sampling = "windows drawn with square-root balancing of the datasets (cmu, bandai)".into();
    rec.noise = format!(
        "{:.0}% clean, {:.0}% uip (+nlos, +dropout each with p = 0.5), {:.0}% of windows without UWB",
        settings.clean_fraction * 100.0,
        (1.0 - settings.clean_fraction) * 100.0,
        settings.uwb_outage_fraction * 100.0
    );
    rec.git_commit = crate::provenance::git_commit();
    println!(
        "training {} ({} preset, {} parameters) on {} clips ({:.1} min) for {} epochs",
        model.info.name,
        model.info.config.preset,
        crate::poser::networks::parameter_count(&model.info.config)?,
        corpus.info.clips.len(),
        corpus.minutes(),
        settings.epochs
    );
    let val_motions = validation
        .as_ref()
        .map(|v| v.motions.clone())
        .unwrap_or_default();
    let groups: Vec<String> = corpus
        .info
        .clips
        .iter()
        .map(|c| {
            c.dataset
                .split('_')
                .next()
                .unwrap_or("")
                .trim_end_matches(char::is_numeric)
                .to_owned()
        })
        .collect();
    let frames: Vec<usize> = corpus.motions.iter().map(|m| m.len()).collect();
    let weights = crate::poser::train::dataset_weights(&groups, &frames);
    // each epoch: the checkpoint samples a spread of validation clips, as `ultrapose eval` would
    let all: Vec<usize> = (0..val_motions.len()).collect();
    let clips: Vec<(String, crate::body::Motion)> = crate::eval::run::spread(&all, Some(16))
        .into_iter()
        .map(|i| (i.to_string(), val_motions[i].clone()))
        .collect();
    let on_epoch = |dir: &std::path::Path,
                    _: &crate::poser::train::EpochLog|
     -> anyhow::Result<Option<serde_json::Value>> {
        if clips.is_empty() {
            return Ok(None);
        }
        let (poser, settings) = load_poser(
            &SamplingArgs {
                model: dir.to_owned(),
                ..Default::default()
            },
            false,
        )?;
        let pass = crate::eval::EvalPass {
            clips: &clips,
            noise: &crate::signals::NoiseModel::clean(),
            noise_seed: 0,
            driver: crate::poser::frame_driver::Driver::Offline,
            progress: false,
        };
        let r = crate::eval::evaluate_clips(&poser, &settings, &pass, serde_json::Value::Null)?;
        println!(
            "          validation sample: JPE {:.2} cm, SIP {:.2}°, UWB violation {:.2} cm",
            r.mean.jpe_cm,
            r.mean.sip_deg,
            r.mean.uwb_violation_mean_cm.unwrap_or(0.0)
        );
        Ok(Some(serde_json::to_value(&r.mean)?))
    };
    let source = WindowSource::new(&corpus.motions, Some(&weights), &model, &settings)?;
    let val_source = (!val_motions.is_empty())
        .then(|| WindowSource::new(&val_motions, None, &model, &settings).ok())
        .flatten();
    let state = train(
        &mut model, source, val_source, &settings, &args.out, on_epoch,
    )?;
    println!(
        "{}: {} epochs, {} steps, {:.0} s",
        args.out.display(),
        state.epoch,
        state.step,
        state.seconds
    );
    Ok(())
}

fn recover(file: &std::path::Path, out: &std::path::Path) -> anyhow::Result<()> {
    let (rec, report) = crate::record::read_recording(file)?;
    crate::poser::model::replace_file(out, |tmp| {
        Ok(crate::record::mcap_io::write_recording(tmp, &rec)?)
    })?;
    let what = match (report.damage(), report.truncated) {
        (Some(d), _) => d,
        (None, true) => "the file was cut off; every complete chunk was kept".into(),
        (None, false) => "nothing was damaged".into(),
    };
    println!(
        "{}: {} frames recovered into {} ({what})",
        file.display(),
        rec.frames.len(),
        out.display()
    );
    Ok(())
}

fn info(file: &std::path::Path) -> anyhow::Result<()> {
    // one streaming pass: the recording is never held in memory
    let (mut frames, mut first_time, mut last_time) = (0usize, None, 0.0);
    let (mut gt, mut pred, mut scores, mut invalid_imu, mut no_uwb) = (false, false, false, 0, 0);
    let summary = crate::record::stream_frames(file, |f| {
        frames += 1;
        first_time.get_or_insert(f.sensor.time);
        last_time = f.sensor.time;
        gt |= f.ground_truth.is_some();
        pred |= f.prediction.is_some();
        scores |= f.score.is_some();
        invalid_imu += f.sensor.imu_valid.iter().any(|v| !v) as usize;
        no_uwb += (f.sensor.valid_pairs() == 0) as usize;
        Ok::<_, crate::record::mcap_io::RecordError>(())
    })?;
    let report = &summary.report;
    if frames == 0 {
        anyhow::bail!("{}: holds no sensor frames", file.display());
    }
    println!("file        {} ({} bytes)", file.display(), report.bytes);
    if report.truncated {
        println!(
            "warning     the file ends without its footer (the writer was stopped early); every complete chunk was read"
        );
    }
    if summary.late_messages > 0 {
        println!(
            "warning     {} messages arrived more than {} frames out of order and were skipped",
            summary.late_messages,
            crate::record::frame_stream::REORDER_FRAMES
        );
    }
    let fps = crate::body::motion::MODEL_FPS;
    println!(
        "frames      {frames} ({:.2} s at {fps} fps)",
        last_time - first_time.unwrap_or(0.0) + 1.0 / fps as f64
    );
    println!(
        "content     sensors{}{}{}",
        if gt { ", ground truth" } else { "" },
        if pred { ", prediction" } else { "" },
        if scores { ", per-frame scores" } else { "" }
    );
    if let Some(p) = &summary.prediction_settings {
        println!(
            "prediction  model {}, {} driver, {} {} steps, λ {}, seed {}",
            p.model, p.driver, p.sampler, p.steps, p.lambda, p.seed
        );
    }
    println!("channels");
    for c in &report.channels {
        println!(
            "  {:<22} {:<34} {:>7} messages",
            c.topic, c.schema, c.messages
        );
    }
    println!("metadata");
    for (name, map) in &summary.metadata {
        for (k, v) in map {
            let v: String = v.chars().take(100).collect();
            println!("  {name}.{k} = {v}");
        }
    }
    println!(
        "gaps        {} marked; {} frames with a missing IMU, {} frames without UWB",
        summary.gaps.len(),
        invalid_imu,
        no_uwb
    );
    for g in summary.gaps.iter().take(20) {
        println!(
            "  frame {} (t = {:.3} s): {} frames, {}",
            g.frame, g.sensor_time, g.frames, g.what
        );
    }
    if !summary.settings_changes.is_empty() {
        println!(
            "settings    changed {} times while posing",
            summary.settings_changes.len()
        );
    }
    for c in summary.settings_changes.iter().take(20) {
        println!(
            "  frame {} (t = {:.3} s): {}",
            c.frame,
            c.sensor_time,
            c.settings.summary()
        );
    }
    Ok(())
}

/// Training settings from the command line over `settings`.
fn apply_train_args(args: &TrainArgs, settings: &mut crate::poser::train::TrainSettings) {
    if let Some(e) = args.epochs {
        settings.epochs = e;
        // keep the decay points at the same share of the run
        settings.lr_decay_epochs = vec![e * 6 / 10, e * 87 / 100];
    }
    if let Some(b) = args.batch {
        settings.batch = b;
    }
    if let Some(lr) = args.lr {
        settings.learning_rate = lr;
    }
    if let Some(s) = args.steps_per_epoch {
        settings.steps_per_epoch = s;
    }
    if let Some(s) = args.seed {
        settings.seed = s;
    }
}

/// Fine-tuning a trained model on recordings with measured sensors (the paper's step for UIP-DB
/// and GIP-DB): a new model directory whose record names the recordings it learned from.
fn fine_tune(args: TrainArgs) -> anyhow::Result<()> {
    use crate::poser::train::{TrainSettings, WindowSource, train};
    use sha2::Digest;
    let load = |files: &[PathBuf]| -> anyhow::Result<Vec<(crate::body::Motion, Vec<crate::signals::SensorFrame>)>> {
        files
            .iter()
            .map(|f| {
                let (rec, _) = crate::record::read_recording(f)?;
                let gt = rec
                    .ground_truth
                    .with_context(|| format!("{}: no ground truth to fine-tune on", f.display()))?;
                Ok((gt, rec.frames))
            })
            .collect()
    };
    let train_recs = load(&args.recordings)?;
    let val_recs = load(&args.validation_recordings)?;
    let resume = args.resume.clone().expect("clap requires --resume");
    let mut model = crate::poser::model::LoadedModel::load(&resume)?;
    let mut settings = TrainSettings {
        // the paper's noisy real-data configuration
        weight_decay: 4e-5,
        epochs: 10,
        ..Default::default()
    };
    apply_train_args(&args, &mut settings);
    if resume != args.out {
        std::fs::create_dir_all(&args.out)?;
        for f in [
            crate::poser::train::STATE_FILE,
            crate::poser::train::OPTIMIZER_FILE,
        ] {
            let _ = std::fs::remove_file(args.out.join(f));
        }
    }
    let source = WindowSource::from_recordings(&train_recs, &model, &settings)?;
    let val_source = (!val_recs.is_empty())
        .then(|| WindowSource::from_recordings(&val_recs, &model, &settings))
        .transpose()?;
    let mut hash = sha2::Sha256::new();
    for f in &args.recordings {
        hash.update(sha256_file(f)?.as_bytes());
    }
    let frames: usize = train_recs.iter().map(|(m, _)| m.len()).sum();
    model.info.name = args
        .out
        .file_name()
        .map_or("fine-tuned".into(), |n| n.to_string_lossy().to_string());
    // λ stays the base model's: the paper's 50 for noisy data is on the reference's scale; on
    // ours the `uip` sweep in docs/results.md is best near 5 and diverges at 50
    let rec = &mut model.info.training;
    rec.corpus = format!(
        "fine-tuned from {} on {} recordings: {}",
        resume.display(),
        args.recordings.len(),
        args.recordings
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    rec.corpus_sha256 = format!("{:x}", hash.finalize());
    rec.corpus_minutes = frames as f32 / 3600.0;
    rec.noise = "measured sensors with uip noise on top (the paper's real-data configuration), rotated about the vertical".into();
    rec.git_commit = crate::provenance::git_commit();
    println!(
        "fine-tuning {} on {} recordings ({:.1} min) for {} epochs",
        resume.display(),
        args.recordings.len(),
        rec.corpus_minutes,
        settings.epochs
    );
    let state = train(
        &mut model,
        source,
        val_source,
        &settings,
        &args.out,
        |_, _| Ok(None),
    )?;
    println!(
        "{}: {} epochs, {} steps, {:.0} s",
        args.out.display(),
        state.epoch,
        state.step,
        state.seconds
    );
    Ok(())
}

/// A research dataset's takes as recordings: `out` is the recording, or for a processed split
/// (many takes) the folder that receives `<take>.mcap` for each.
fn import_dataset(
    file: &std::path::Path,
    opts: &crate::record::research::ResearchOptions,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let takes = crate::record::research::import_research(file, opts)?;
    let split = opts.format == crate::record::research::ResearchFormat::ProcessedPt;
    if split {
        std::fs::create_dir_all(out)
            .with_context(|| format!("{}: cannot create", out.display()))?;
    }
    for take in &takes {
        let path = if split {
            out.join(format!("{}.mcap", take.name))
        } else {
            out.to_owned()
        };
        write_take(&path, take, file)?;
    }
    Ok(())
}

/// Imports every file of a dataset's split into `out`. A file that cannot be imported is named
/// and skipped; the others are written, and the command then fails saying how many were skipped.
fn import_dataset_split(
    root: &std::path::Path,
    opts: &crate::record::research::ResearchOptions,
    split: crate::record::research_splits::Split,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    use crate::record::research_splits::{split_files, take_name};
    let files = split_files(opts.format, root, split).map_err(|e| anyhow::anyhow!(e))?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let (mut takes, mut skipped) = (0, 0);
    for file in &files {
        match crate::record::research::import_research(file, opts) {
            Ok(imported) => {
                for mut take in imported {
                    let name = take_name(root, file, &take.name);
                    take.recording.set_meta("provenance", "split", split.name());
                    write_take(&out.join(format!("{name}.mcap")), &take, file)?;
                    takes += 1;
                }
            }
            Err(e) => {
                eprintln!("skipped: {e}");
                skipped += 1;
            }
        }
    }
    println!(
        "{} split of {}: {takes} takes from {} files into {}",
        split.name(),
        root.display(),
        files.len() - skipped,
        out.display()
    );
    if skipped > 0 {
        anyhow::bail!(
            "{skipped} of {} files of the {} split could not be imported (named above); the others were",
            files.len(),
            split.name()
        );
    }
    Ok(())
}

/// Writes one imported take and prints what its checks found.
fn write_take(
    path: &std::path::Path,
    take: &crate::record::research::ResearchImport,
    source: &std::path::Path,
) -> anyhow::Result<()> {
    let r = &take.report;
    crate::record::mcap_io::write_recording(path, &take.recording)?;
    println!(
        "{}: {} frames ({:.1} s) from {}",
        path.display(),
        r.frames,
        r.frames as f32 / crate::body::motion::MODEL_FPS,
        source.display()
    );
    println!(
        "  sensors   stored {:?} as lw, rw, lk, rk, head, root; rotation speed follows the bones with correlation {}",
        r.sensor_order,
        r.order_correlation.map(|c| format!("{c:.2}")).join(" ")
    );
    println!(
        "  checks    accelerations {:.2}× what the ground truth implies; {} missing IMU values filled, {} sensor frames left invalid, {} frames trimmed",
        r.acc_ratio, r.filled_values, r.invalid_sensor_frames, r.trimmed_frames
    );
    Ok(())
}

/// Loads the poser for the sampling arguments, over the model's defaults or, for the online
/// driver, the online policy's.
pub fn load_poser(
    args: &SamplingArgs,
    online: bool,
) -> anyhow::Result<(
    crate::poser::driver::Poser,
    crate::poser::sampler::SampleSettings,
)> {
    let model = crate::poser::model::LoadedModel::load(&args.model)?;
    let base = if online {
        crate::poser::online::OnlineSettings::for_model(&model.info.sampling).sample
    } else {
        model.info.sampling.clone()
    };
    let settings = args.settings(&base);
    Ok((crate::poser::driver::Poser::new(model), settings))
}

fn results(a: ResultsArgs) -> anyhow::Result<()> {
    let benches = a
        .bench
        .iter()
        .map(|p| {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str(&text)
                .with_context(|| format!("{}: not an `ultrapose bench --json` report", p.display()))
        })
        .collect::<anyhow::Result<Vec<crate::bench::BenchReport>>>()?;
    let r = match (&a.from_json, a.corpus) {
        (Some(j), _) => {
            let text =
                std::fs::read_to_string(j).with_context(|| format!("reading {}", j.display()))?;
            serde_json::from_str(&text).with_context(|| {
                format!("{}: not an `ultrapose results --json` file", j.display())
            })?
        }
        (None, corpus) => crate::results::run(&crate::results::ResultsOptions {
            model: a.model.clone(),
            corpus: corpus.expect("clap requires --corpus"),
            ablations: a.ablations,
            limit: a.limit,
            sweep_limit: a.sweep_limit,
            lambdas: a.lambdas,
            command: std::iter::once("ultrapose".to_string())
                .chain(std::env::args().skip(1))
                .collect::<Vec<_>>()
                .join(" "),
        })?,
    };
    let model = crate::poser::model::LoadedModel::load(&a.model)?;
    std::fs::write(&a.out, crate::results::markdown(&r, &model, &benches))
        .with_context(|| format!("writing {}", a.out.display()))?;
    if let Some(j) = &a.json {
        std::fs::write(j, serde_json::to_string_pretty(&r)? + "\n")
            .with_context(|| format!("writing {}", j.display()))?;
    }
    println!("wrote {}", a.out.display());
    Ok(())
}

/// Poses a recording as a stream: frames are read, posed and written as they come, so memory does
/// not grow with the recording's length. The output goes to a temporary file moved over `-o` at
/// the end, so `-o` may name the input and a failed run leaves no half-written recording.
fn infer(args: InferArgs) -> anyhow::Result<()> {
    use crate::poser::driver::PosedFrame;
    use crate::record::frame_stream::StreamedFrame;
    use crate::record::mcap_io::{RecordError, ns, pose_settings};
    // a first pass gathers what the output's header holds: the metadata and the gap marks
    let scan = crate::record::scan_frames(&args.file)?;
    if scan.frames == 0 {
        anyhow::bail!("{}: holds no sensor frames", args.file.display());
    }
    let (poser, settings) = load_poser(&args.sampling, args.online)?;
    let kind = crate::poser::frame_driver::Driver::pick(args.online, args.lookahead);
    let mut driver = crate::poser::frame_driver::FrameDriver::new(&poser, &settings, kind)?;
    let mut metadata = scan.metadata.clone();
    let model_meta = metadata.entry("model".into()).or_default();
    model_meta.insert("name".into(), poser.model.info.name.clone());
    model_meta.insert("dir".into(), args.sampling.model.display().to_string());
    model_meta.insert("settings".into(), serde_json::to_string(&settings)?);
    let pose = pose_settings(&poser.model.info.name, kind.name(), &settings);
    let start = std::time::Instant::now();
    crate::poser::model::replace_file(&args.out, |tmp| {
        let mut w = crate::record::RecordingWriter::create(tmp, &metadata)?;
        let mut gaps = scan.gaps.iter().peekable();
        let mut write = |w: &mut crate::record::RecordingWriter<_>,
                         f: StreamedFrame,
                         p: PosedFrame|
         -> Result<(), RecordError> {
            let (i, t, recv) = (f.index, f.sensor.time, f.receive_ns);
            while let Some(g) = gaps.next_if(|g| g.frame <= i) {
                w.write_gap(g, recv)?;
            }
            w.write_frame(i, &f.sensor, recv)?;
            let gt = f.ground_truth.as_ref().map(|g| (&g.local_rot, g.root));
            if let Some((rot, root)) = gt {
                w.write_ground_truth(i, t, recv, rot, root)?;
            }
            w.write_prediction(
                i,
                t,
                recv,
                &p.local_rot,
                p.root,
                p.contacts,
                &pose,
                p.inference_ms,
            )?;
            let score = crate::eval::frame_score(
                (&p.local_rot, p.root),
                gt,
                Some(&f.sensor),
                &poser.skeleton,
                &poser.sites,
            );
            w.write_score(i, t, recv, &score)
        };
        // frames wait here until the driver has posed them (at most a window and a little)
        let mut waiting = std::collections::VecDeque::new();
        crate::record::stream_frames(&args.file, |f| {
            let posed = driver.push(&f.sensor)?;
            waiting.push_back(f);
            for p in posed {
                write(&mut w, waiting.pop_front().expect("a frame per pose"), p)?;
            }
            anyhow::Ok(())
        })?;
        for p in driver.finish()? {
            write(&mut w, waiting.pop_front().expect("a frame per pose"), p)?;
        }
        for g in gaps {
            w.write_gap(g, ns(g.sensor_time))?;
        }
        w.finish()?;
        Ok(())
    })?;
    let secs = start.elapsed().as_secs_f64();
    let n = scan.frames as f64;
    println!(
        "{}: {} frames posed by {} ({} {} steps, λ {}) in {:.2} s ({:.2} ms/frame, {:.1}× real time)",
        args.out.display(),
        scan.frames,
        poser.model.info.name,
        settings.sampler,
        settings.steps,
        settings.lambda,
        secs,
        secs * 1000.0 / n,
        n / crate::body::motion::MODEL_FPS as f64 / secs
    );
    if args.rrd.is_some() || args.rerun.is_some() {
        // the Rerun log streams from the recording just written, as `export` does
        export(ExportArgs {
            file: args.out.clone(),
            rrd: args.rrd,
            rerun: args.rerun,
            bvh: None,
            npz: None,
            y_up: false,
            csv: None,
            motion: None,
        })?;
    }
    Ok(())
}

fn metrics(files: &[PathBuf], json: Option<&std::path::Path>) -> anyhow::Result<()> {
    let skel = crate::body::Skeleton::smpl_male();
    let sites = crate::body::SensorSites::from_offsets(skel);
    let (mut rows, mut ms, mut frames) = (Vec::new(), 0.0, 0usize);
    let mut settings = Vec::new();
    for file in files {
        let (rec, _) = crate::record::read_recording(file)?;
        let gt = rec
            .ground_truth
            .as_ref()
            .with_context(|| format!("{}: no ground truth to score against", file.display()))?;
        let pred = rec.prediction.as_ref().with_context(|| {
            format!(
                "{}: no prediction (run `ultrapose infer` first)",
                file.display()
            )
        })?;
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        rows.push(crate::eval::evaluate_sequence(
            &name,
            &pred.motion,
            gt,
            Some(&rec.frames),
            skel,
            &sites,
        ));
        ms += pred.inference_ms.iter().map(|&m| m as f64).sum::<f64>();
        frames += pred.inference_ms.len();
        settings.push(serde_json::json!({"file": file.display().to_string(), "model": pred.model, "settings": pred.settings, "driver": pred.driver}));
    }
    let settings = match settings.len() {
        1 => settings.remove(0),
        _ => serde_json::Value::Array(settings),
    };
    let report = crate::eval::EvalReport::new(settings, rows, Some(ms / frames.max(1) as f64));
    print!("{}", report.table(true));
    if let Some(j) = json {
        std::fs::write(j, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", j.display()))?;
    }
    Ok(())
}

fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let noise: crate::signals::NoiseModel = args.noise.parse().map_err(anyhow::Error::msg)?;
    let clips: Vec<(String, crate::body::Motion)> = match &args.corpus {
        Some(c) => {
            let corpus = crate::motion_io::corpus::Corpus::load(c)?;
            corpus
                .info
                .clips
                .iter()
                .map(|c| c.name.clone())
                .zip(corpus.motions)
                .collect()
        }
        None => args
            .clips
            .iter()
            .map(|p| {
                Ok((
                    p.display().to_string(),
                    motion_io::import(p, &ImportOptions::default())?.motion,
                ))
            })
            .collect::<anyhow::Result<_>>()?,
    };
    if clips.is_empty() {
        anyhow::bail!("nothing to evaluate: give --corpus FILE or --clips FILES");
    }
    let clips = crate::eval::run::spread(&clips, args.limit);
    let (poser, settings) = load_poser(&args.sampling, args.online)?;
    let pass = crate::eval::EvalPass {
        clips: &clips,
        noise: &noise,
        noise_seed: args.noise_seed,
        driver: crate::poser::frame_driver::Driver::pick(args.online, args.lookahead),
        progress: true,
    };
    let described = serde_json::json!({
        "model": poser.model.info.name,
        "model_dir": args.sampling.model.display().to_string(),
        "settings": settings,
        "driver": if args.online { "online" } else { "offline" },
        "lookahead": args.lookahead,
        "noise": noise.to_string(),
        "noise_seed": args.noise_seed,
        "clips": clips.len(),
        "source": args.corpus.as_ref().map(|c| c.display().to_string()).unwrap_or_else(|| "clips".into()),
        "threads": rayon::current_num_threads(),
        "git_commit": crate::provenance::git_commit(),
    });
    let report = crate::eval::evaluate_clips(&poser, &settings, &pass, described)?;
    if args.record_in_model {
        let mut model = crate::poser::model::LoadedModel::load(&args.sampling.model)?;
        model.info.training.validation = Some(serde_json::json!({
            "settings": report.settings,
            "units": report.units,
            "mean": report.mean,
            "ms_per_frame": report.ms_per_frame,
        }));
        model.save_config(&args.sampling.model)?;
    }
    print!("{}", report.table(args.rows));
    if let Some(j) = &args.json {
        std::fs::write(j, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", j.display()))?;
    }
    Ok(())
}

#[cfg(not(feature = "app"))]
fn view(_: ViewArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this build has no app (built without the `app` feature); use the headless commands"
    )
}

#[cfg(feature = "app")]
fn view(args: ViewArgs) -> anyhow::Result<()> {
    let model = if args.sampling.model.as_os_str().is_empty() {
        PathBuf::from(crate::poser::model::DEFAULT_MODEL)
    } else {
        args.sampling.model.clone()
    };
    let s = &args.sampling;
    let overridden = s.sampler.is_some()
        || s.steps.is_some()
        || s.lambda.is_some()
        || s.seed.is_some()
        || s.guided_max_step.is_some()
        || s.refine_steps.is_some()
        || s.guidance_sigma.is_some()
        || s.orientation_weight.is_some();
    let settings = overridden
        .then(|| {
            crate::poser::model::LoadedModel::load(&model)
                .ok()
                .map(|m| args.sampling.settings(&m.info.sampling))
        })
        .flatten();
    crate::app::run(crate::app::AppOptions {
        recording: Some(args.file.unwrap_or_else(|| PathBuf::from(DEMO_RECORDING))),
        model,
        settings,
        screenshot: args.screenshot,
        frame: args.frame,
        layout_panel: args.layout,
        measure_fps: args.measure_fps,
        smpl_model: args.smpl_model,
        live: args.live,
        live_record: args.live_record,
    })
}

/// Frames per block of a streamed export (a minute at 60 Hz).
const EXPORT_BLOCK_FRAMES: usize = 3600;

/// Where the Rerun export goes: a file, a new viewer, the running viewer.
#[cfg(feature = "rerun")]
fn rerun_targets(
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
fn rerun_targets(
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
struct RerunSink {
    logger: crate::record::rerun_log::RerunLogger,
    state: crate::record::rerun_log::BlockState,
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
enum RerunSink {}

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
fn export(args: ExportArgs) -> anyhow::Result<()> {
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

fn live(args: LiveArgs) -> anyhow::Result<()> {
    use crate::live::session::{LiveOptions, LiveReport, run};
    let model = crate::poser::model::LoadedModel::load(&args.sampling.model)?;
    let base = crate::poser::online::OnlineSettings::for_model(&model.info.sampling).sample;
    let settings = args.sampling.settings(&base);
    let poser = crate::poser::driver::Poser::new(model);
    let opts = LiveOptions {
        listen: args.listen,
        record: args.record.clone(),
        duration_s: args.duration,
        idle_timeout_s: args.idle_timeout,
        online: crate::poser::online::OnlineSettings {
            sample: settings.clone(),
            smoothing: args.smoothing,
            lookahead: args.lookahead,
        },
        calibrate: args.calibrate,
        fuser: Default::default(),
        status_every_s: 1.0,
    };
    let mut meta = crate::record::recording::Metadata::new();
    meta.entry("model".into())
        .or_default()
        .insert("name".into(), poser.model.info.name.clone());
    meta.entry("model".into())
        .or_default()
        .insert("settings".into(), serde_json::to_string(&settings)?);
    println!(
        "listening on {} (online driver, {} {} steps, λ {}, lookahead {} frames: +{:.0} ms latency)",
        args.listen,
        settings.sampler,
        settings.steps,
        settings.lambda,
        args.lookahead,
        args.lookahead as f64 * 1000.0 / 60.0
    );
    let stop = std::sync::atomic::AtomicBool::new(false);
    let r = run(&poser, &opts, meta, &stop)?;
    println!(
        "{} frames: {} posed, {} taken while the poser was behind ({} recorded with the next shown frame), {} gaps; {} packets lost, {} malformed, {} dropped from the queue",
        r.frames,
        r.posed,
        r.behind,
        r.posed_late,
        r.gaps,
        r.lost_packets,
        r.malformed,
        r.queue_dropped
    );
    println!(
        "end-to-end latency (capture → pose) median {:.1} ms, p99 {:.1} ms; inference median {:.1} ms, p99 {:.1} ms; CPU {:.0} % of one core over {:.1} s",
        LiveReport::percentile(&r.latency_ms, 0.5),
        LiveReport::percentile(&r.latency_ms, 0.99),
        LiveReport::percentile(&r.inference_ms, 0.5),
        LiveReport::percentile(&r.inference_ms, 0.99),
        100.0 * r.cpu_seconds / r.wall_seconds.max(1e-9),
        r.wall_seconds
    );
    if let Some(p) = &args.record {
        println!("recorded {}", p.display());
    }
    Ok(())
}
