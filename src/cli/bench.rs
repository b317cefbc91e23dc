//! Measuring: `bench` (kernels and drivers) and `results` (docs/results.md).

use super::DEMO_RECORDING;
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub(super) struct BenchArgs {
    #[arg(default_value = DEMO_RECORDING)]
    pub(super) recording: PathBuf,
    #[arg(long, default_value = ultrapose::poser::model::DEFAULT_MODEL)]
    pub(super) model: PathBuf,
    /// Also replay the recording at 60 Hz over loopback into a live session and time it.
    #[arg(long)]
    pub(super) live: bool,
    /// Also time the Rerun export of a recording this many minutes long.
    #[arg(long)]
    pub(super) export_minutes: Option<f64>,
    #[arg(long)]
    pub(super) json: Option<PathBuf>,
    /// The PyTorch twin's `--json` reports (`../shared/bench/torch_poser_bench.py`): the
    /// one with this run's thread count gives a ratio column.
    #[arg(long, num_args = 1..)]
    pub(super) torch: Vec<PathBuf>,
}

#[derive(clap::Args)]
pub(super) struct ResultsArgs {
    #[arg(long, default_value = ultrapose::poser::model::DEFAULT_MODEL)]
    pub(super) model: PathBuf,
    /// Validation corpus (from `ultrapose corpus build --split validation`).
    #[arg(long, required_unless_present = "from_json")]
    pub(super) corpus: Option<PathBuf>,
    /// Write the report from a previous run's `--json` instead of evaluating again (e.g. with
    /// new `--bench` files).
    #[arg(long, conflicts_with = "corpus")]
    pub(super) from_json: Option<PathBuf>,
    /// Ablation models trained with the same budget (`ultrapose train --ablation …`), and the
    /// regressor baseline (`--objective regression`).
    #[arg(long, num_args = 1..)]
    pub(super) ablations: Vec<PathBuf>,
    /// `ultrapose bench --json` files to include.
    #[arg(long, num_args = 1..)]
    pub(super) bench: Vec<PathBuf>,
    /// Clips for the validation and ablation tables (default: all).
    #[arg(long)]
    pub(super) limit: Option<usize>,
    /// Clips for the sampler and λ sweeps (default: all).
    #[arg(long)]
    pub(super) sweep_limit: Option<usize>,
    #[arg(long, num_args = 1.., default_values_t = [0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 500.0])]
    pub(super) lambdas: Vec<f32>,
    /// The Markdown report.
    #[arg(short, long, default_value = "docs/results.md")]
    pub(super) out: PathBuf,
    /// Everything, per clip, as JSON.
    #[arg(long)]
    pub(super) json: Option<PathBuf>,
}

pub(super) fn bench(args: BenchArgs) -> anyhow::Result<()> {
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
    let (rec, _) = ultrapose::record::read_recording(&recording)?;
    let m = ultrapose::poser::model::LoadedModel::load(&model)?;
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

pub(super) fn results(a: ResultsArgs) -> anyhow::Result<()> {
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
    std::fs::write(&a.out, crate::results::markdown(&r, &benches))
        .with_context(|| format!("writing {}", a.out.display()))?;
    if let Some(j) = &a.json {
        std::fs::write(j, serde_json::to_string_pretty(&r)? + "\n")
            .with_context(|| format!("writing {}", j.display()))?;
    }
    println!("wrote {}", a.out.display());
    Ok(())
}
