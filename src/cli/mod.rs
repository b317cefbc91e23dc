//! The `ultrapose` command line: each subcommand wires the library stages together.

mod bench;
mod export;
mod import;
mod infer;
mod inspect;
mod live;
mod train;
mod view;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use ultrapose::settings::{Named, SETTINGS, SampleSettings, SettingError};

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
    View(view::ViewArgs),
    /// Render a posed recording's viewport to an H.264 MP4 without a display.
    Render(view::RenderArgs),
    /// Import a motion file (BVH, ASF/AMC, AMASS npz) and print what was read.
    Import(import::ImportArgs),
    /// Import a research dataset file (real IMU + SMPL ground truth) as a recording; UWB
    /// distances are synthesized from the ground-truth body.
    ImportDataset {
        file: PathBuf,
        #[arg(long, value_parser = named::<ultrapose::record::research::ResearchFormat>())]
        format: ultrapose::record::research::ResearchFormat,
        /// Stored index of each of lw, rw, lk, rk, head, root (default: the format's).
        /// `-o` names the recording, or for `processed-pt` the folder for its takes.
        #[arg(long, value_parser = ultrapose::record::research::parse_order)]
        sensor_order: Option<[usize; 6]>,
        /// Unit of the stored accelerations.
        #[arg(long, value_parser = named::<ultrapose::record::research::AccUnit>(), default_value = "metres-per-second2")]
        acc_unit: ultrapose::record::research::AccUnit,
        /// Import a whole split as the reference splits the dataset: FILE is then the dataset's
        /// folder (DIP_IMU/, TotalCapture_Real_60FPS/, UIP-DB's subjects, or the folder of a
        /// processed split: `<split>.pt`, or GIP-DB's `<split>/person{1,2}/<split>.pt`) and `-o`
        /// the folder for its takes.
        #[arg(long, value_parser = named::<ultrapose::record::research_splits::Split>())]
        split: Option<ultrapose::record::research_splits::Split>,
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Import IMU files (Xsens DOT CSV, MT Manager MTw export) recorded together as one
    /// recording at 60 Hz: aligned on their clock, converted to ultrapose's frames, the sites
    /// without a file marked missing.
    ImportSensors(import::ImportSensorsArgs),
    /// Synthesize sensor data (IMU + UWB) for a motion file and write a recording with it and the
    /// motion as ground truth.
    Synth(import::SynthArgs),
    /// Print what a recording holds: channels, frames, duration, metadata, gaps.
    Info { file: PathBuf },
    /// Write a clean, indexed copy of a damaged or cut-off recording from what is intact.
    Recover {
        file: PathBuf,
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Fuse a live recording again from the datagrams it kept, with other fuser settings.
    Refuse(live::RefuseArgs),
    /// Run the poser on a recording's sensor data and write the recording with predictions.
    Infer(infer::InferArgs),
    /// Export a recording: to Rerun (.rrd or a viewer), BVH, AMASS-style npz, CSV.
    Export(export::ExportArgs),
    /// Score a recording's prediction against its ground truth, and say what physics says of
    /// it (the feet on one floor, floating, sinking, sliding), with or without ground truth.
    Metrics {
        /// One or more posed recordings: a row each, then the mean over them (e.g. a dataset's
        /// test split imported with `import-dataset`).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Also write the report as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Also score each live recording over only the frames whose IMU samples were all
        /// measured (none interpolated or held by the receiver).
        #[arg(long)]
        measured_only: bool,
    },
    /// Compare the UWB noise models with real ranging logs (DWM1001 CSV; the true distance in
    /// the name, `_<d>m.csv`, the condition the folder): bias and σ by condition and distance.
    UwbNoise {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Also write the comparison as Markdown (e.g. docs/uwb-noise.md).
        #[arg(long)]
        markdown: Option<PathBuf>,
    },
    /// Synthesize sensors for motion clips, run the poser and report the metrics.
    Eval(infer::EvalArgs),
    /// Receive live sensor streams, pose them online, and record.
    Live(live::LiveArgs),
    /// Stream a recording's sensor data over UDP (for testing the live path without hardware).
    Replay(live::ReplayArgs),
    /// Time the kernels and drivers on this machine (table and JSON).
    Bench(bench::BenchArgs),
    /// Train a poser model (or continue training one).
    Train(train::TrainArgs),
    /// Evaluate the model, its samplers, λ and its ablations and write docs/results.md.
    Results(bench::ResultsArgs),
    /// Build and inspect training corpora.
    Corpus {
        #[command(subcommand)]
        command: import::CorpusCommand,
    },
}

/// The model and the sampling settings given on the command line: one flag per entry of
/// [`SETTINGS`] (`--guided-max-step` for `guided_max_step`), made from that table, so a new
/// setting gets its flag without a line here.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SamplingArgs {
    /// Model directory.
    pub model: PathBuf,
    /// The settings given, by name, as typed (each checked when parsed).
    pub given: Vec<(&'static str, String)>,
}

impl clap::FromArgMatches for SamplingArgs {
    fn from_arg_matches(matches: &clap::ArgMatches) -> Result<Self, clap::Error> {
        let mut args = SamplingArgs::default();
        args.update_from_arg_matches(matches)?;
        Ok(args)
    }

    fn update_from_arg_matches(&mut self, matches: &clap::ArgMatches) -> Result<(), clap::Error> {
        if let Some(model) = matches.get_one::<PathBuf>("model") {
            self.model = model.clone();
        }
        for setting in SETTINGS {
            if let Some(value) = matches.get_one::<String>(setting.name) {
                self.given.retain(|(name, _)| *name != setting.name);
                self.given.push((setting.name, value.clone()));
            }
        }
        Ok(())
    }
}

impl clap::Args for SamplingArgs {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        let model = clap::Arg::new("model")
            .long("model")
            .value_name("MODEL")
            .value_parser(clap::value_parser!(PathBuf))
            .default_value(ultrapose::poser::model::DEFAULT_MODEL)
            .help(
                "Model directory (a live SlimeVR session, or a recording without UWB, is posed \
                 by the shipped IMU-only model unless one is given)",
            );
        SETTINGS.iter().fold(cmd.arg(model), |cmd, setting| {
            let name = setting.name;
            let arg = clap::Arg::new(name)
                .long(name.replace('_', "-"))
                .value_name(name.to_uppercase())
                .allow_negative_numbers(true)
                .help(setting.text())
                .value_parser(move |text: &str| {
                    SampleSettings::default()
                        .set(name, text)
                        .map(|()| text.to_owned())
                });
            let choices = (setting.choices)();
            cmd.arg(match choices.is_empty() {
                true => arg,
                false => arg.value_parser(clap::builder::PossibleValuesParser::new(choices)),
            })
        })
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

impl SamplingArgs {
    /// Whether any sampling setting was given (the model directory aside).
    #[cfg(feature = "app")]
    pub fn overrides_any(&self) -> bool {
        !self.given.is_empty()
    }

    /// The model's validated defaults, overridden by what was given.
    pub fn settings(&self, defaults: &SampleSettings) -> Result<SampleSettings, SettingError> {
        let mut s = defaults.clone();
        for (name, value) in &self.given {
            s.set(name, value)?;
        }
        Ok(s)
    }
}

/// The command line's parser of a library enum's words ([`Named`]), its choices and their help
/// listed as clap lists a value enum's.
pub fn named<T: Named + Clone + Send + Sync>() -> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(
        T::NAMES
            .iter()
            .map(|(_, w, h)| PossibleValue::new(*w).help(*h)),
    )
    .try_map(|word: String| T::from_word(&word).ok_or("not one of the choices"))
}

/// The demo recording the app opens by default.
pub const DEMO_RECORDING: &str = "recordings/demo.mcap";

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // Posing is batch 1: candle's pool for elementwise ops hands small tensors between threads
    // and costs more than it shares (docs/experiments.md, "The batch-1 recurrence"), and the
    // evaluations run a clip per core besides. Training's large tensors keep the pool.
    let keeps_pool = matches!(cli.command, Some(Command::Train(_) | Command::Bench(_)));
    if !keeps_pool && std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // SAFETY: no other thread has started yet.
        unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
    }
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
        ultrapose::assets::set_data_dir(d);
    }
    match cli
        .command
        .unwrap_or(Command::View(view::ViewArgs::default()))
    {
        Command::View(args) => view::view(args),
        Command::ImportDataset {
            file,
            format,
            sensor_order,
            acc_unit,
            split,
            out,
        } => {
            let opts = ultrapose::record::research::ResearchOptions {
                format,
                sensor_order,
                acc_unit,
            };
            match split {
                Some(split) => import::import_dataset_split(&file, &opts, split, &out),
                None => import::import_dataset(&file, &opts, &out),
            }
        }
        Command::Import(args) => import::import(args),
        Command::Train(args) => train::train(args),
        Command::ImportSensors(args) => import::import_sensors(args),
        Command::Synth(args) => import::synth(args),
        Command::Render(args) => view::render(args),
        Command::Info { file } => inspect::info(&file),
        Command::Recover { file, out } => inspect::recover(&file, &out),
        Command::Refuse(a) => live::refuse(a),
        Command::Infer(args) => infer::infer(args),
        Command::Metrics {
            files,
            json,
            measured_only,
        } => inspect::metrics(&files, json.as_deref(), measured_only),
        Command::Export(args) => export::export(args),
        Command::UwbNoise { files, markdown } => inspect::uwb_noise(&files, markdown.as_deref()),
        Command::Live(args) => live::live(args),
        Command::Bench(args) => bench::bench(args),
        Command::Results(a) => bench::results(a),
        Command::Replay(a) => live::replay(a),
        Command::Eval(args) => infer::eval(args),
        Command::Corpus {
            command:
                import::CorpusCommand::Build {
                    manifest,
                    split,
                    out,
                },
        } => import::corpus_build(&manifest, &split, &out),
    }
}

/// Loads the poser for the sampling arguments, over the model's defaults or, for the online
/// driver, the online policy's.
pub fn load_poser(
    args: &SamplingArgs,
    online: bool,
) -> anyhow::Result<(
    ultrapose::poser::drive::offline::Poser,
    ultrapose::settings::SampleSettings,
)> {
    let model = ultrapose::poser::model::LoadedModel::load(&args.model)?;
    let base = if online {
        ultrapose::poser::drive::online::OnlineSettings::for_model(&model.info.sampling).sample
    } else {
        model.info.sampling.clone()
    };
    let settings = args.settings(&base)?;
    Ok((
        ultrapose::poser::drive::offline::Poser::new(model),
        settings,
    ))
}
