//! Posing: `infer` (one recording, streamed) and `eval` (synthesized sensors for motion clips).

use super::export::{ExportArgs, RerunViewer, export};
use super::{SamplingArgs, load_poser};
use anyhow::Context;
use std::path::PathBuf;
use ultrapose::motion_io::{self, ImportOptions};
use ultrapose::poser::drive::frame_driver::Driver;

/// The sampling settings and which driver poses.
#[derive(clap::Args)]
pub(super) struct DriverArgs {
    #[command(flatten)]
    pub(super) sampling: SamplingArgs,
    /// Use the online driver (one pose per frame) instead of the offline one.
    #[arg(long)]
    pub(super) online: bool,
    /// Frames the online driver's poses wait for the frames after them (each costs 1/60 s of
    /// latency and smooths the pose over both sides).
    #[arg(long, default_value_t = 0, requires = "online")]
    pub(super) lookahead: usize,
}

impl DriverArgs {
    /// The poser, its settings and the driver these arguments ask for.
    fn load(
        &self,
    ) -> anyhow::Result<(
        ultrapose::poser::drive::offline::Poser,
        ultrapose::settings::SampleSettings,
        Driver,
    )> {
        let (poser, settings) = load_poser(&self.sampling, self.online)?;
        Ok((poser, settings, Driver::pick(self.online, self.lookahead)))
    }
}

#[derive(clap::Args)]
pub(super) struct InferArgs {
    pub(super) file: PathBuf,
    #[arg(short, long)]
    pub(super) out: PathBuf,
    #[command(flatten)]
    pub(super) driver: DriverArgs,
    /// Also log the result to Rerun: spawn a viewer, or connect to one already running.
    #[arg(long, value_enum)]
    pub(super) rerun: Option<RerunViewer>,
    /// Also write the result as a Rerun recording.
    #[arg(long)]
    pub(super) rrd: Option<PathBuf>,
}

#[derive(clap::Args)]
pub(super) struct EvalArgs {
    /// A corpus file (from `ultrapose corpus build`).
    #[arg(long, conflicts_with = "clips")]
    pub(super) corpus: Option<PathBuf>,
    /// Motion files (BVH, AMC, npz).
    #[arg(long, num_args = 1..)]
    pub(super) clips: Vec<PathBuf>,
    #[arg(long, default_value = "clean")]
    pub(super) noise: String,
    /// Seed of the noise model.
    #[arg(long, default_value_t = 0)]
    pub(super) noise_seed: u64,
    #[command(flatten)]
    pub(super) driver: DriverArgs,
    /// Evaluate at most this many clips (spread evenly over the list).
    #[arg(long)]
    pub(super) limit: Option<usize>,
    /// Print every sequence, not just the mean.
    #[arg(long)]
    pub(super) rows: bool,
    /// Also print the mean's errors joint by joint (where the error sits).
    #[arg(long)]
    pub(super) per_joint: bool,
    /// Write the report as JSON.
    #[arg(long)]
    pub(super) json: Option<PathBuf>,
    /// Record the mean metrics in the model's config.json (its validation record).
    #[arg(long)]
    pub(super) record_in_model: bool,
}

/// Poses a recording as a stream (`eval::infer_recording`) and says how fast.
pub(super) fn infer(mut args: InferArgs) -> anyhow::Result<()> {
    if !has_uwb(&args.file)? {
        let model = ultrapose::poser::model::model_without_uwb(&args.driver.sampling.model);
        if model != args.driver.sampling.model {
            println!(
                "{}: no UWB in it: posed by the IMU-only model",
                args.file.display()
            );
            args.driver.sampling.model = model;
        }
    }
    let (poser, settings, kind) = args.driver.load()?;
    let done = ultrapose::eval::infer_recording(
        &args.file,
        &args.out,
        &poser,
        &settings,
        kind,
        &args.driver.sampling.model,
    )?;
    let (secs, n) = (done.seconds, done.frames as f64);
    println!(
        "{}: {} frames posed by {} ({} {} steps, λ {}) in {:.2} s ({:.2} ms/frame, {:.1}× real time)",
        args.out.display(),
        done.frames,
        poser.model.info.name,
        settings.sampler,
        settings.steps,
        settings.lambda,
        secs,
        secs * 1000.0 / n,
        n / ultrapose::body::motion::MODEL_FPS as f64 / secs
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

/// Whether any frame of the recording at `path` has a valid UWB distance (read up to the first).
fn has_uwb(path: &std::path::Path) -> anyhow::Result<bool> {
    /// What stops the pass at the first frame with UWB.
    #[derive(Debug)]
    enum Scan {
        Found,
        Failed(ultrapose::record::mcap_io::RecordError),
    }
    impl From<ultrapose::record::mcap_io::RecordError> for Scan {
        fn from(e: ultrapose::record::mcap_io::RecordError) -> Self {
            Scan::Failed(e)
        }
    }
    let scan =
        ultrapose::record::stream_frames(path, |f| match f.sensor.uwb_valid.iter().any(|v| *v) {
            true => Err(Scan::Found),
            false => Ok(()),
        });
    match scan {
        Ok(_) => Ok(false),
        Err(Scan::Found) => Ok(true),
        Err(Scan::Failed(e)) => Err(e.into()),
    }
}

pub(super) fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let noise: ultrapose::signals::NoiseModel = args.noise.parse().map_err(anyhow::Error::msg)?;
    let clips: Vec<(String, ultrapose::body::Motion)> = match &args.corpus {
        Some(c) => {
            let corpus = ultrapose::motion_io::corpus::Corpus::load(c)?;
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
    let clips = ultrapose::eval::run::spread(&clips, args.limit);
    let (poser, settings, driver) = args.driver.load()?;
    let pass = ultrapose::eval::EvalPass {
        clips: &clips,
        noise: &noise,
        noise_seed: args.noise_seed,
        driver,
        progress: true,
    };
    let described = serde_json::json!({
        "model": poser.model.info.name,
        "model_dir": args.driver.sampling.model.display().to_string(),
        "settings": settings,
        "driver": if args.driver.online { "online" } else { "offline" },
        "lookahead": args.driver.lookahead,
        "noise": noise.to_string(),
        "noise_seed": args.noise_seed,
        "clips": clips.len(),
        "source": args.corpus.as_ref().map(|c| c.display().to_string()).unwrap_or_else(|| "clips".into()),
        "threads": rayon::current_num_threads(),
        "git_commit": ultrapose::provenance::git_commit(),
    });
    let report = ultrapose::eval::evaluate_clips(&poser, &settings, &pass, described)?;
    if args.record_in_model {
        let mut model = ultrapose::poser::model::LoadedModel::load(&args.driver.sampling.model)?;
        model.info.training.validation = Some(serde_json::json!({
            "settings": report.settings,
            "units": report.units,
            "mean": report.mean,
            "ms_per_frame": report.ms_per_frame,
        }));
        model.save_config(&args.driver.sampling.model)?;
    }
    print!("{}{}", report.table(args.rows), report.minute_lines());
    if args.per_joint {
        print!("\n{}", report.joint_table());
    }
    if let Some(j) = &args.json {
        std::fs::write(j, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", j.display()))?;
    }
    Ok(())
}
