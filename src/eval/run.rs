//! Running the poser for evaluation: pose a recording's frames, and the paper's protocol over many
//! clips (synthesize the sensors with a noise model, pose, score each clip, report the mean).

use super::{EvalError, EvalReport, SequenceMetrics, evaluate_sequence};
use crate::body::{Motion, SensorSites, Skeleton};
use crate::poser::drive::frame_driver::{Driver, FrameDriver};
use crate::poser::drive::offline::Poser;
use crate::record::{Prediction, Recording};
use crate::settings::SampleSettings;
use crate::signals::{NoiseModel, SensorFrame};

/// Runs the offline or the online driver over a recording's frames.
pub fn predict(
    poser: &Poser,
    frames: &[SensorFrame],
    settings: &SampleSettings,
    driver: Driver,
) -> Result<Prediction, EvalError> {
    let kind = driver.kind();
    let mut driver = FrameDriver::new(poser, settings, driver)?;
    let mut posed = Vec::with_capacity(frames.len());
    for f in frames {
        posed.extend(driver.push(f)?);
    }
    posed.extend(driver.finish()?);
    let (rots, roots) = posed
        .iter()
        .map(|p| (p.pose.local_rot, p.pose.root))
        .unzip();
    Ok(Prediction {
        motion: Motion::new(crate::body::motion::MODEL_FPS, rots, roots),
        contacts: posed.iter().map(|p| p.pose.contacts).collect(),
        model: poser.model.info.name.clone(),
        settings: settings.clone(),
        driver: kind,
        inference_ms: posed.iter().map(|p| p.pose.inference_ms).collect(),
    })
}

/// One evaluation pass: which clips, which sensor noise, which driver.
pub struct EvalPass<'a> {
    pub clips: &'a [(String, Motion)],
    pub noise: &'a NoiseModel,
    /// Clip i is synthesized with seed `noise_seed + i`, so every model sees the same signals.
    pub noise_seed: u64,
    pub driver: Driver,
    pub progress: bool,
}

/// Scores every clip of the pass; `settings` describes the run in the report.
pub fn evaluate_clips(
    poser: &Poser,
    sample: &SampleSettings,
    pass: &EvalPass,
    settings: serde_json::Value,
) -> Result<EvalReport, EvalError> {
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let bar = if pass.progress {
        indicatif::ProgressBar::new(pass.clips.len() as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "evaluating [{bar:40}] {pos}/{len} clips ({eta})",
            )
            .expect("valid template"),
        )
    } else {
        indicatif::ProgressBar::hidden()
    };
    // one clip per core, each on one thread: a batch-1 window gains nothing from a second
    // thread (the pool's hand-offs cost more than they share), and the clips are independent
    let score = |i: usize| -> Result<(SequenceMetrics, f64, usize), EvalError> {
        let (name, motion) = &pass.clips[i];
        let rec = Recording::synthesized(
            motion,
            pass.noise,
            pass.noise_seed.wrapping_add(i as u64),
            &[],
        );
        let start = std::time::Instant::now();
        let pred = predict(poser, &rec.frames, sample, pass.driver)?;
        let secs = start.elapsed().as_secs_f64();
        let row = evaluate_sequence(name, &pred.motion, motion, Some(&rec.frames), skel, &sites);
        bar.inc(1);
        Ok((row, secs, rec.frames.len()))
    };
    let scored = on_each_core(pass.clips.len(), score)?;
    let secs: f64 = scored.iter().map(|s| s.1).sum();
    let frames: usize = scored.iter().map(|s| s.2).sum();
    let rows: Vec<SequenceMetrics> = scored.into_iter().map(|s| s.0).collect();
    bar.finish_and_clear();
    Ok(EvalReport::new(
        settings,
        rows,
        Some(secs * 1000.0 / frames.max(1) as f64),
    ))
}

/// `f(0..n)` in order, the items shared out over one worker a core, each worker on a rayon pool
/// of its own thread (so the work inside runs on one thread); the first error wins.
fn on_each_core<T: Send>(
    n: usize,
    f: impl Fn(usize) -> Result<T, EvalError> + Sync,
) -> Result<Vec<T>, EvalError> {
    let workers = rayon::current_num_threads().clamp(1, n.max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::Mutex::new(Vec::with_capacity(n));
    std::thread::scope(|scope| -> Result<(), EvalError> {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| -> Result<(), EvalError> {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .build()
                        .map_err(|e| EvalError::Workers(e.to_string()))?;
                    pool.install(|| {
                        loop {
                            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            if i >= n {
                                return Ok(());
                            }
                            let item = f(i);
                            let failed = item.is_err();
                            done.lock().expect("results").push((i, item));
                            if failed {
                                next.store(n, std::sync::atomic::Ordering::Relaxed);
                            }
                        }
                    })
                })
            })
            .collect();
        for h in handles {
            h.join()
                .map_err(|_| EvalError::Workers("a worker panicked".into()))??;
        }
        Ok(())
    })?;
    let mut done = done.into_inner().expect("results");
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, item)| item).collect()
}

/// Every `len / limit`-th clip, so a limited pass still spans the whole list.
pub fn spread<T: Clone>(items: &[T], limit: Option<usize>) -> Vec<T> {
    match limit.filter(|&l| l < items.len()) {
        Some(l) => (0..l).map(|i| items[i * items.len() / l].clone()).collect(),
        None => items.to_vec(),
    }
}

/// The clips a training run scores each checkpoint on: a spread of 16 of the validation motions.
pub fn checkpoint_clips(motions: &[crate::body::Motion]) -> Vec<(String, crate::body::Motion)> {
    let all: Vec<usize> = (0..motions.len()).collect();
    spread(&all, Some(16))
        .into_iter()
        .map(|i| (i.to_string(), motions[i].clone()))
        .collect()
}

/// Scores the checkpoint in `dir` on `clips` as `ultrapose eval` would: clean synthesized
/// sensors, the offline driver, the model's own sampling settings; then its network alone.
pub fn score_checkpoint(
    dir: &std::path::Path,
    clips: &[(String, crate::body::Motion)],
) -> Result<(EvalReport, EvalReport), EvalError> {
    let model = crate::poser::model::LoadedModel::load(dir)?;
    let guided = model.info.sampling.clone();
    let poser = Poser::new(model);
    let pass = EvalPass {
        clips,
        noise: &crate::signals::NoiseModel::clean(),
        noise_seed: 0,
        driver: crate::poser::drive::frame_driver::Driver::Offline,
        progress: false,
    };
    let score = |s: &SampleSettings| evaluate_clips(&poser, s, &pass, serde_json::Value::Null);
    Ok((score(&guided)?, score(&guided.network_alone())?))
}
