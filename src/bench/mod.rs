//! `ultrapose bench`: time the kernels and the drivers on this machine and print a table (and
//! JSON), so figures can be compared run to run. `RAYON_NUM_THREADS=1` measures one core.

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};
use std::time::Instant;
use ultrapose::body::{SensorSites, Skeleton, forward_kinematics};
use ultrapose::layout::{canonicalize, mds};
use ultrapose::poser::drive::offline::{Hooks, Poser};
use ultrapose::poser::drive::online::{OnlinePoser, OnlineSettings};
use ultrapose::poser::model::LoadedModel;
use ultrapose::poser::model::config::MOTION_DIM;
use ultrapose::poser::sampling::guidance::{Guidance, WHOLE_TRUST};
use ultrapose::record::Recording;
use ultrapose::settings::{SampleSettings, Sampler};

mod live;
use live::live_latency;

#[derive(Serialize, Deserialize)]
pub struct Row {
    pub what: String,
    pub value: f64,
    pub unit: String,
    pub note: String,
    /// The PyTorch twin's figure for the same work, in `unit` (`bench --torch`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torch: Option<f64>,
}

impl Row {
    /// ultrapose's time over PyTorch's for the same work (< 1: ultrapose is faster).
    pub fn torch_ratio(&self) -> Option<f64> {
        let t = self.torch?;
        Some(if self.unit == "tokens/s" {
            t / self.value
        } else {
            self.value / t
        })
    }
}

/// What `../shared/bench/torch_poser_bench.py --json` writes: the PyTorch twin of the compact
/// preset timed on this machine.
#[derive(Clone, Debug, Deserialize)]
pub struct TorchTwin {
    pub torch: String,
    pub threads: usize,
    pub denoiser_step_201_ms: f64,
    pub denoiser_step_61_ms: f64,
    pub estimator_170_ms: f64,
    pub train_step_b64_ms: f64,
    pub train_tokens_per_s: f64,
}

impl TorchTwin {
    pub fn read(path: &std::path::Path) -> anyhow::Result<Self> {
        use anyhow::Context;
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| {
            format!(
                "{}: not a torch_poser_bench.py --json report",
                path.display()
            )
        })
    }

    /// The twin's figure for a bench row, in the row's unit.
    fn figure(&self, what: &str) -> Option<f64> {
        Some(match what {
            ROW_DENOISER_FULL => self.denoiser_step_201_ms,
            ROW_DENOISER_ONLINE => self.denoiser_step_61_ms,
            ROW_ESTIMATOR => self.estimator_170_ms,
            ROW_TRAIN_STEP => self.train_step_b64_ms / 1e3,
            ROW_TRAIN_THROUGHPUT => self.train_tokens_per_s,
            _ => return None,
        })
    }
}

const ROW_DENOISER_FULL: &str = "denoiser step (one window)";
const ROW_DENOISER_ONLINE: &str = "denoiser step (online window)";
/// Frames of the PyTorch twin's online-window step (61 tokens with the step token and the
/// 30-frame history).
const ONLINE_TOKENS: usize = 30;
const ROW_ESTIMATOR: &str = "rotation estimator (one window)";
const ROW_TRAIN_STEP: &str = "training step (fwd + bwd + Adam)";
const ROW_TRAIN_THROUGHPUT: &str = "training throughput";

impl BenchReport {
    /// Sets each row's PyTorch figure from the twin run with this report's thread count, and
    /// prints the side-by-side table (ratio > 1: ultrapose is slower).
    pub fn compare(&mut self, twins: &[TorchTwin]) {
        let Some(twin) = twins.iter().find(|t| t.threads == self.threads) else {
            if !twins.is_empty() {
                println!(
                    "no PyTorch figures for {} threads (have: {:?})",
                    self.threads,
                    twins.iter().map(|t| t.threads).collect::<Vec<_>>()
                );
            }
            return;
        };
        println!(
            "\nagainst PyTorch {} ({} threads; ratio = ultrapose / PyTorch time, < 1 is faster)",
            twin.torch, twin.threads
        );
        for row in &mut self.rows {
            row.torch = twin.figure(&row.what);
            if let (Some(t), Some(ratio)) = (row.torch, row.torch_ratio()) {
                println!(
                    "{:<44} {:>10.3} {:>10.3} {:<10} ratio {ratio:.2}",
                    row.what, row.value, t, row.unit
                );
            }
        }
    }
}

#[derive(Serialize, Deserialize)]
pub struct BenchReport {
    pub cores: usize,
    pub threads: usize,
    pub model: String,
    pub recording: String,
    pub git_commit: String,
    pub rows: Vec<Row>,
    pub peak_rss_mb: f64,
}

/// Peak resident memory of this process (VmHWM), MB.
pub fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Seconds per call of `f`: one call to warm up (weights packed, pages touched), then the median
/// of `n`, as the PyTorch twin times its figures.
fn time<R>(n: usize, mut f: impl FnMut() -> R) -> f64 {
    std::hint::black_box(f());
    let mut times: Vec<f64> = (0..n)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(f());
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

pub struct BenchOptions {
    pub live: bool,
    pub export_minutes: Option<f64>,
}

pub fn run(
    model: LoadedModel,
    rec: &Recording,
    recording: &str,
    opts: &BenchOptions,
) -> anyhow::Result<BenchReport> {
    let mut rows = Vec::new();
    let mut push = |what: &str, value: f64, unit: &str, note: String| {
        println!("{what:<44} {value:>10.3} {unit:<10} {note}");
        rows.push(Row {
            what: what.into(),
            value,
            unit: unit.into(),
            note,
            torch: None,
        });
    };
    let name = model.info.name.clone();
    let frames = &rec.frames;
    let n = frames.len();
    let gt = rec.ground_truth.clone().unwrap_or_else(|| {
        ultrapose::body::Motion::new(
            60.0,
            vec![[glam::Quat::IDENTITY; 24]; n],
            vec![glam::Vec3::ZERO; n],
        )
    });
    let cfg = model.info.config.clone();
    kernels(&model, frames, &gt, &mut push)?;
    let poser = Poser::new(model);
    offline_drivers(&poser, frames, &mut push)?;
    let online = online_driver(&poser, frames, &mut push)?;
    if gt.len() >= cfg.history + cfg.window + 8 {
        training_step(&cfg, &gt, &mut push)?;
    }
    if opts.live {
        live_latency(&poser, rec, &online, &mut push)?;
    }
    #[cfg(feature = "rerun")]
    if let Some(minutes) = opts.export_minutes {
        rerun_export(rec, minutes, &mut push)?;
    }
    #[cfg(not(feature = "rerun"))]
    if opts.export_minutes.is_some() {
        anyhow::bail!("--export-minutes: this build has no Rerun support (built without `rerun`)");
    }
    let peak = peak_rss_mb();
    push("peak resident memory", peak, "MB", String::new());
    Ok(BenchReport {
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        threads: rayon::current_num_threads(),
        model: name,
        recording: recording.into(),
        git_commit: ultrapose::provenance::git_commit(),
        rows,
        peak_rss_mb: peak,
    })
}

/// Push a row: what, value, unit, note.
type Push<'a> = dyn FnMut(&str, f64, &str, String) + 'a;

/// The kernels: MDS, FK, the denoiser over a window and an online window, the Rotation
/// Estimator, the guidance gradient.
fn kernels(
    model: &LoadedModel,
    frames: &[ultrapose::signals::SensorFrame],
    gt: &ultrapose::body::Motion,
    push: &mut Push,
) -> anyhow::Result<()> {
    let n = frames.len();
    let skel = Skeleton::smpl_male().clone();
    let sites = SensorSites::from_offsets(&skel);
    let mats: Vec<_> = frames.iter().map(|f| f.distance_matrix()).collect();
    let t = time(5, || {
        mats.iter().map(|m| canonicalize(&mds(m))[0].x).sum::<f32>()
    }) / n as f64;
    push(
        "MDS + canonical frame",
        t * 1e6,
        "µs/frame",
        format!("{n} frames"),
    );
    let t = time(20, || {
        (0..n)
            .map(|f| forward_kinematics(&skel, &gt.local_rot[f], gt.root[f]).joints[20].x)
            .sum::<f32>()
    }) / n as f64;
    push(
        "forward kinematics (24 joints)",
        t * 1e6,
        "µs/frame",
        String::new(),
    );

    let cfg = model.info.config.clone();
    let dev = Device::Cpu;
    let w = cfg.window.min(n);
    let x = Tensor::randn(0f32, 1.0, (w, 1, MOTION_DIM), &dev)?;
    let cond = Tensor::randn(
        0f32,
        1.0,
        (w, 1, ultrapose::poser::model::config::COND_DIM),
        &dev,
    )?;
    let hist = Tensor::zeros((cfg.history, 1, MOTION_DIM), DType::F32, &dev)?;
    let steps = Tensor::new(&[10u32], &dev)?;
    let isa = ultrapose::poser::model::kernels::Isa::best();
    let kernel = match ultrapose::poser::model::kernels::Recurrent::half_on(isa) {
        true => format!("{}, W_hh in f16", isa.name()),
        false => isa.name().to_owned(),
    };
    for (what, frames) in [
        (ROW_DENOISER_FULL, w),
        (ROW_DENOISER_ONLINE, ONLINE_TOKENS.min(w)),
    ] {
        let (x, cond) = (x.narrow(0, 0, frames)?, cond.narrow(0, 0, frames)?);
        let t = time(20, || {
            model
                .net
                .denoiser
                .forward(&x, &cond, &hist, &steps, false)
                .unwrap()
        });
        push(
            what,
            t * 1e3,
            "ms",
            format!(
                "{} tokens, batch 1, {kernel} kernel",
                1 + cfg.history + frames
            ),
        );
    }
    let layout = Tensor::randn(
        0f32,
        1.0,
        (w, 1, ultrapose::poser::model::networks::LAYOUT_DIM),
        &dev,
    )?;
    let x_imu = Tensor::randn(
        0f32,
        1.0,
        (w, 1, ultrapose::poser::model::config::IMU_DIM),
        &dev,
    )?;
    let betas = Tensor::zeros(
        (w, 1, ultrapose::poser::model::networks::BETA_DIM),
        DType::F32,
        &dev,
    )?;
    let t = time(20, || {
        model.net.condition(&x_imu, &layout, &betas, false).unwrap()
    });
    push(
        ROW_ESTIMATOR,
        t * 1e3,
        "ms",
        format!("{w} frames, batch 1, with the layout's orientation"),
    );
    let rotations = model.net.config.joint_rotations;
    if let Some(g) = Guidance::new(
        &skel,
        &sites,
        &frames[..w],
        Some(&WHOLE_TRUST),
        &model.info.sampling,
        w,
        rotations,
    ) {
        let xv = x.flatten_all()?.to_vec1::<f32>()?;
        let mut out = vec![0.0f32; xv.len()];
        let t = time(200, || g.gradient(&xv, &mut out));
        push(
            "guidance gradient (FK + reverse pass)",
            t * 1e3,
            "ms",
            format!("{w} frames"),
        );
    }
    Ok(())
}

/// The offline driver over the whole recording, for each sampler, step count and λ.
fn offline_drivers(
    poser: &Poser,
    frames: &[ultrapose::signals::SensorFrame],
    push: &mut Push,
) -> anyhow::Result<()> {
    let n = frames.len();
    let secs = n as f64 / 60.0;
    let mut configs: Vec<(Sampler, usize, f32)> = Vec::new();
    for steps in [5, 10, 25] {
        configs.push((Sampler::Ddim, steps, 0.0));
        configs.push((
            Sampler::Ddim,
            steps,
            poser.model.info.sampling.lambda.max(1.0),
        ));
    }
    configs.push((Sampler::Ddpm, 50, 0.0));
    configs.push((Sampler::Ddpm, 50, poser.model.info.sampling.lambda.max(1.0)));
    for (sampler, steps, lambda) in configs {
        let s = SampleSettings {
            sampler,
            steps,
            lambda,
            ..poser.model.info.sampling.clone()
        };
        // a warm-up and the median of three: one pass over the demo is under a second, and a
        // single pass swung by a third from run to run on a shared machine
        let mut failed = None;
        let el = time(3, || {
            if let Err(e) = poser.pose_sequence(frames, &s, Hooks::default()) {
                failed = Some(e);
            }
        });
        if let Some(e) = failed {
            return Err(e.into());
        }
        push(
            &format!(
                "offline {sampler}-{steps} {}",
                if lambda > 0.0 {
                    format!("guided (λ {lambda})")
                } else {
                    "unguided".into()
                }
            ),
            el * 1e3 / n as f64,
            "ms/frame",
            format!("{:.1}× real time", secs / el),
        );
    }
    Ok(())
}

/// The online driver frame by frame: median, p99 and worst frame. Returns its settings.
fn online_driver(
    poser: &Poser,
    frames: &[ultrapose::signals::SensorFrame],
    push: &mut Push,
) -> anyhow::Result<OnlineSettings> {
    let cfg = &poser.model.info.config;
    // the online policy, over more than two windows so that window starts are timed too
    let online = OnlineSettings::for_model(&poser.model.info.sampling);
    let mut op = OnlinePoser::new(&poser, online.clone())?;
    let mut per: Vec<f64> = frames
        .iter()
        .take(2 * cfg.window + 60)
        .map(|f| {
            op.push(f)
                .map(|p| p.map_or(0.0, |p| p.pose.inference_ms as f64))
        })
        .collect::<candle_core::Result<_>>()?;
    per.sort_by(f64::total_cmp);
    push(
        "online driver, median",
        per[per.len() / 2],
        "ms/frame",
        format!(
            "{} {} steps, refine {}, one token per step",
            online.sample.sampler, online.sample.steps, online.sample.refine_steps
        ),
    );
    push(
        "online driver, p99",
        per[(per.len() - 1) * 99 / 100],
        "ms/frame",
        format!("{} frames", per.len()),
    );
    push(
        "online driver, worst",
        per[per.len() - 1],
        "ms/frame",
        "a window's first frame: the history through every step's state".into(),
    );

    Ok(online)
}

/// One training step at the default batch on windows of the recording's motion.
fn training_step(
    cfg: &ultrapose::poser::model::config::PoserConfig,
    gt: &ultrapose::body::Motion,
    push: &mut Push,
) -> anyhow::Result<()> {
    use rand::SeedableRng;
    use ultrapose::poser::train::{Adam, LaterTerms, TrainSettings, WindowSource, batch_loss};
    let ts = TrainSettings::default();
    let train_model = LoadedModel::init("bench", cfg.clone(), Default::default())?;
    let src = WindowSource::new(std::slice::from_ref(&gt), None, &train_model, &ts)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let sched = ultrapose::poser::sampling::schedule::Schedule::sqrt(cfg.diffusion_steps);
    let mut adam = Adam::new(&train_model, 1e-4, 0.0)?;
    let batch = src.batch(ts.batch, &mut rng, true);
    let mut step = || -> anyhow::Result<()> {
        let terms = LaterTerms {
            velocity: true,
            position_weight: ts.position_weight,
            layout_weight: ts.layout_weight,
        };
        let (loss, _) = batch_loss(&train_model, &sched, &batch, true, terms)?;
        adam.update(&loss.backward()?, 5.0)?;
        Ok(())
    };
    let mut failed = None;
    let el = time(5, || {
        if let Err(e) = step() {
            failed.get_or_insert(e);
        }
    });
    if let Some(e) = failed {
        return Err(e.context("timing a training step"));
    }
    let tokens = ts.batch * (1 + cfg.history + cfg.window);
    push(
        ROW_TRAIN_STEP,
        el,
        "s",
        format!("batch {}, {} tokens", ts.batch, tokens),
    );
    push(
        ROW_TRAIN_THROUGHPUT,
        tokens as f64 / el,
        "tokens/s",
        String::new(),
    );
    Ok(())
}

/// A recording looped to `minutes` and logged to an `.rrd` file.
#[cfg(feature = "rerun")]
fn rerun_export(
    rec: &Recording,
    minutes: f64,
    push: &mut impl FnMut(&str, f64, &str, String),
) -> anyhow::Result<()> {
    let n = rec.frames.len();

    let frames_needed = (minutes * 3600.0) as usize;
    let mut long = rec.clone();
    while long.frames.len() < frames_needed {
        let k = long.frames.len();
        let mut f = rec.frames[k % n];
        f.time = k as f64 / 60.0;
        long.frames.push(f);
        if let (Some(l), Some(g)) = (long.ground_truth.as_mut(), rec.ground_truth.as_ref()) {
            l.local_rot.push(g.local_rot[k % n]);
            l.root.push(g.root[k % n]);
        }
    }
    long.prediction = None;
    long.scores.clear();
    let dir = std::env::temp_dir().join(format!("ultrapose-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("long.rrd");
    let start = Instant::now();
    let logger = ultrapose::record::rerun_log::RerunLogger::new(
        ultrapose::record::rerun_log::Target::File(path.clone()),
    )?;
    logger.log_recording(&long)?;
    logger.finish()?;
    let el = start.elapsed().as_secs_f64();
    push(
        &format!("Rerun export of a {minutes:.0}-minute recording"),
        el,
        "s",
        format!(
            "{} frames, {:.1} MB",
            long.frames.len(),
            std::fs::metadata(&path).map_or(0.0, |m| m.len() as f64 / 1e6)
        ),
    );
    std::fs::remove_dir_all(&dir).ok();
    Ok(())
}
