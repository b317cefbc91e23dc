//! Training: random 200-frame windows of the train corpus (30 history + 170 predicted frames),
//! mirror and yaw augmentation, sensor synthesis with a mix of the noise models, and the paper's
//! losses (diffusion 5, translation 5, 6D L1 1, foot contact 0.1, velocity 0.3 from epoch 10)
//! and, where a run asks for it, ours on joint positions; Adam with L2 weight decay, global
//! gradient clipping at 5 and step decay of the learning rate.
//!
//! Each window is either autoregressive (p = ½: the first 30 frames, as ground truth, condition
//! the rest) or not (zero history), matching the offline driver's first and later windows.
//! The data of the next batch is built on a background thread while the current step runs.

mod data;
mod joint_positions;
mod loss;
mod optim;

pub use data::{Batch, WindowSource, dataset_weights};
pub use loss::{
    LaterTerms, Losses, W_CONTACT, W_DIFFUSION, W_ROT6D, W_TRANSLATION, W_VELOCITY, batch_loss,
    validation_batches, validation_loss,
};
pub use optim::Adam;

/// What a run's caller makes of each saved epoch (its scores, for the log and the model's
/// config), or why it could not.
pub type EpochScores = Result<Option<serde_json::Value>, Box<dyn std::error::Error + Send + Sync>>;

/// Why a training run stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{}: cannot read: {error}", file.display())]
    Read {
        file: std::path::PathBuf,
        error: std::io::Error,
    },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("training: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("the training log: {0}")]
    Log(#[from] std::io::Error),
    #[error("the run's state: {0}")]
    State(#[from] serde_json::Error),
    #[error("no clip has the {need} frames a training window needs")]
    ClipsTooShort { need: usize },
    #[error("the threads that make the windows stopped")]
    Windows(#[from] crossbeam_channel::RecvError),
    #[error("scoring the checkpoint: {0}")]
    Scoring(Box<dyn std::error::Error + Send + Sync>),
}

use super::model::{LoadedModel, ModelError, TrainingRecord};
use crate::poser::sampling::schedule::Schedule;
use rand::{SeedableRng, rngs::StdRng};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainSettings {
    pub epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
    /// Learning rate × `lr_decay` at each of these epochs.
    pub lr_decay_epochs: Vec<usize>,
    pub lr_decay: f64,
    pub grad_clip: f64,
    pub velocity_loss_from_epoch: usize,
    /// Weight of the joint-position loss (mean joint distance in metres, root frame); 0 leaves
    /// the paper's losses alone.
    #[serde(default)]
    pub position_weight: f64,
    /// Weight of the Rotation Estimator's layout loss (mean distance in metres of its oriented
    /// layout from the true sensor positions, root frame); 0: trained through the denoiser only.
    #[serde(default)]
    pub layout_weight: f64,
    /// Share of windows synthesized without noise; the rest get `uip`, plus `nlos` and
    /// `dropout` each with probability ½, or the errors of real sensors.
    pub clean_fraction: f64,
    /// Share of the noisy windows that get the errors of real sensors instead of `uip`: each of
    /// `real`'s kinds with probability ¾, drift as it stands at a random minute of a session.
    #[serde(default)]
    pub real_sensor_fraction: f64,
    /// Share of windows whose UWB is entirely missing, so the model learns to pose from the IMUs
    /// alone when ranging fails.
    pub uwb_outage_fraction: f64,
    /// Share of synthesized windows with one sensor other than the pelvis not worn (its IMU
    /// and its pairs missing), so a partial set still poses that bone from the others (with the
    /// sensor skip there is no measurement to correct).
    #[serde(default)]
    pub missing_sensor_fraction: f64,
    pub seed: u64,
    /// Steps per epoch; 0 = corpus frames / (window × batch).
    pub steps_per_epoch: usize,
}

impl TrainSettings {
    /// The learning rate of `epoch`: step decay by `lr_decay` at each of `lr_decay_epochs`.
    pub fn learning_rate_at(&self, epoch: usize) -> f64 {
        let decays = self.lr_decay_epochs.iter().filter(|&&e| epoch >= e).count();
        self.learning_rate * self.lr_decay.powi(decays as i32)
    }
}

impl TrainingRecord {
    /// Records the corpus at `path` that the model is about to train on: the file and its
    /// digest, its minutes and licences, the licence that follows for the weights, how windows are
    /// drawn and made noisy under `settings`, and the commit. The rest (epochs, validation) stays.
    pub fn record_corpus(
        &mut self,
        path: &std::path::Path,
        corpus: &crate::motion_io::corpus::Corpus,
        settings: &TrainSettings,
    ) -> Result<(), TrainError> {
        self.corpus = path.display().to_string();
        self.corpus_sha256 =
            crate::provenance::sha256_file(path).map_err(|error| TrainError::Read {
                file: path.to_owned(),
                error,
            })?;
        self.corpus_minutes = corpus.minutes();
        self.licences = corpus.licences();
        self.weights_licence = if self.licences.iter().any(|(l, _)| l.contains("NC")) {
            "CC BY-NC 4.0: trained on Bandai-Namco Research Motion data (CC BY-NC 4.0), so these weights are for non-commercial use only".into()
        } else {
            "same terms as the training data".into()
        };
        self.sampling = format!(
            "windows drawn with square-root balancing of the datasets (cmu, bandai); {:.0}% of the synthesized ones played 1/{f}–{f}× as fast",
            data::TIME_WARP_SHARE * 100.0,
            f = data::TIME_WARP_MAX
        );
        if settings.position_weight > 0.0 {
            self.sampling += &format!(
                "; the joint-position loss at weight {}",
                settings.position_weight
            );
        }
        if settings.layout_weight > 0.0 {
            self.sampling += &format!(
                "; the Rotation Estimator's layout loss at weight {}",
                settings.layout_weight
            );
        }
        let noisy = 1.0 - settings.clean_fraction;
        self.noise = format!(
            "{:.0}% clean, {:.0}% uip (+nlos, +dropout each with p = 0.5), {:.0}% real sensor errors (each of {} with p = 0.75, drift from a random minute of 10), {:.0}% of windows without UWB, {:.0}% without one sensor",
            settings.clean_fraction * 100.0,
            noisy * (1.0 - settings.real_sensor_fraction) * 100.0,
            noisy * settings.real_sensor_fraction * 100.0,
            crate::signals::NoiseModel {
                kinds: crate::signals::REAL.to_vec()
            },
            settings.uwb_outage_fraction * 100.0,
            settings.missing_sensor_fraction * 100.0
        );
        self.git_commit = crate::provenance::git_commit();
        Ok(())
    }

    /// Records the fine-tune of the model in `base` on `files` (`frames` frames in all): the
    /// files and one digest over theirs, the minutes, the paper's real-data noise, the commit.
    pub fn record_recordings(
        &mut self,
        base: &std::path::Path,
        files: &[std::path::PathBuf],
        frames: usize,
    ) -> Result<(), TrainError> {
        use sha2::Digest;
        let mut hash = sha2::Sha256::new();
        for f in files {
            let digest = crate::provenance::sha256_file(f).map_err(|error| TrainError::Read {
                file: f.clone(),
                error,
            })?;
            hash.update(digest.as_bytes());
        }
        let names: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
        self.corpus = format!(
            "fine-tuned from {} on {} recordings: {}",
            base.display(),
            files.len(),
            names.join(", ")
        );
        self.corpus_sha256 = format!("{:x}", hash.finalize());
        self.corpus_minutes = frames as f32 / 3600.0;
        self.noise = "measured sensors with uip noise on top (the paper's real-data configuration), rotated about the vertical".into();
        self.git_commit = crate::provenance::git_commit();
        Ok(())
    }
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            epochs: 60,
            batch: 64,
            learning_rate: 3e-4,
            weight_decay: 1e-5,
            lr_decay_epochs: vec![36, 52],
            lr_decay: 0.33,
            grad_clip: 5.0,
            velocity_loss_from_epoch: 10,
            position_weight: 0.0,
            layout_weight: 0.0,
            clean_fraction: 0.6,
            real_sensor_fraction: 0.0,
            uwb_outage_fraction: 0.05,
            missing_sensor_fraction: 0.1,
            seed: 17,
            steps_per_epoch: 0,
        }
    }
}

/// Where a run stands, saved beside the checkpoint so training resumes where it stopped.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TrainState {
    pub epoch: usize,
    pub step: usize,
    pub seconds: f64,
    pub best_validation: Option<f32>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub step: usize,
    pub lr: f64,
    pub train: Losses,
    pub validation: Option<Losses>,
    /// Metrics of a sampling pass over validation clips (what `on_epoch` returns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<serde_json::Value>,
    pub tokens_per_second: f64,
    pub seconds: f64,
}

pub const STATE_FILE: &str = "train_state.json";
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";

/// Makes `out` ready for a run: created, and unless the run resumes `out` itself, without a
/// previous run's training state and optimiser (a new run has its own).
pub fn prepare_run_dir(
    out: &std::path::Path,
    resume: Option<&std::path::Path>,
) -> std::io::Result<()> {
    if resume != Some(out) {
        std::fs::create_dir_all(out)?;
        for f in [STATE_FILE, OPTIMIZER_FILE] {
            let _ = std::fs::remove_file(out.join(f));
        }
    }
    Ok(())
}
pub const LOG_FILE: &str = "train_log.jsonl";

/// Trains `model` on `train` for the epochs `settings` asks for (continuing from `out`'s saved
/// state if it has one), checkpointing into `out` after every epoch. After each checkpoint
/// `on_epoch` may score the saved model; what it returns goes into the log and the model's
/// config.
pub fn train(
    model: &mut LoadedModel,
    source: WindowSource,
    val_source: Option<WindowSource>,
    settings: &TrainSettings,
    out: &std::path::Path,
    mut on_epoch: impl FnMut(&std::path::Path, &EpochLog) -> EpochScores,
) -> Result<TrainState, TrainError> {
    use std::io::Write;
    let source = std::sync::Arc::new(source);
    let val_batches = val_source
        .as_ref()
        .map(|s| validation_batches(s, 8, settings.batch))
        .unwrap_or_default();
    let cfg = model.info.config.clone();
    let schedule = Schedule::sqrt(cfg.diffusion_steps);
    let steps_per_epoch = if settings.steps_per_epoch > 0 {
        settings.steps_per_epoch
    } else {
        (source.frames() / (cfg.window * settings.batch)).max(1)
    };
    let mut adam = Adam::new(model, settings.learning_rate, settings.weight_decay)?;
    let mut state: TrainState = std::fs::read_to_string(out.join(STATE_FILE))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_default();
    if state.epoch > 0 && out.join(OPTIMIZER_FILE).exists() {
        adam.load(&out.join(OPTIMIZER_FILE))?;
    }
    let tokens_per_step = settings.batch * (1 + cfg.history + cfg.window);
    tracing::info!(
        "{} clips, {} frames usable; {steps_per_epoch} steps per epoch of {} windows",
        source.clips(),
        source.frames(),
        settings.batch
    );

    let (tx, rx) = crossbeam_channel::bounded::<Batch>(2);
    let producer = {
        let source = source.clone();
        let (b, seed) = (
            settings.batch,
            settings.seed.wrapping_add(state.step as u64 * 7919),
        );
        std::thread::spawn(move || {
            let mut rng = StdRng::seed_from_u64(seed);
            while tx.send(source.batch(b, &mut rng, true)).is_ok() {}
        })
    };
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join(LOG_FILE))?;
    while state.epoch < settings.epochs {
        let epoch = state.epoch;
        adam.lr = settings.learning_rate_at(epoch);
        let started = std::time::Instant::now();
        let terms = LaterTerms {
            velocity: epoch >= settings.velocity_loss_from_epoch,
            position_weight: settings.position_weight,
            layout_weight: settings.layout_weight,
        };
        let epoch_steps = EpochSteps {
            schedule: &schedule,
            steps: steps_per_epoch,
            tokens_per_step,
            terms,
            grad_clip: settings.grad_clip,
            label: format!("{}/{}", epoch + 1, settings.epochs),
        };
        let train_avg = epoch_steps.run(model, &mut adam, &rx, &mut state)?;
        let secs = started.elapsed().as_secs_f64();
        let val = validation_loss(model, &schedule, &val_batches, terms)?;
        state.epoch += 1;
        state.seconds += secs;
        if let Some(v) = &val {
            state.best_validation = Some(state.best_validation.map_or(v.total, |b| b.min(v.total)));
        }
        let mut entry = EpochLog {
            epoch: state.epoch,
            step: state.step,
            lr: adam.lr,
            train: train_avg,
            validation: val,
            metrics: None,
            tokens_per_second: steps_per_epoch as f64 * tokens_per_step as f64 / secs,
            seconds: state.seconds,
        };
        model.info.training.epochs = state.epoch;
        model.info.training.steps = state.step;
        model.info.training.batch = settings.batch;
        model.info.training.seconds = state.seconds;
        model.info.training.tokens_per_second = entry.tokens_per_second;
        checkpoint(model, &adam, &state, out)?;
        entry.metrics = on_epoch(out, &entry).map_err(TrainError::Scoring)?;
        if entry.metrics.is_some() {
            model.info.training.validation = entry.metrics.clone();
            model.save(out)?;
        }
        writeln!(log, "{}", serde_json::to_string(&entry)?)?;
        println!(
            "epoch {:3}  train {:.4}  val {}  {:.0} tokens/s  {:.0} s",
            entry.epoch,
            entry.train.total,
            entry
                .validation
                .map_or("-".into(), |v| format!("{:.4}", v.total)),
            entry.tokens_per_second,
            secs
        );
    }
    drop(rx);
    producer.join().ok();
    Ok(state)
}

/// The steps of one epoch, on batches from the producer thread, with a progress bar.
struct EpochSteps<'a> {
    schedule: &'a Schedule,
    steps: usize,
    tokens_per_step: usize,
    terms: LaterTerms,
    grad_clip: f64,
    label: String,
}

impl EpochSteps<'_> {
    /// Runs the steps, counting them in `state`; returns the epoch's mean losses.
    fn run(
        &self,
        model: &LoadedModel,
        adam: &mut Adam,
        batches: &crossbeam_channel::Receiver<Batch>,
        state: &mut TrainState,
    ) -> Result<Losses, TrainError> {
        let bar = indicatif::ProgressBar::new(self.steps as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "epoch {prefix} [{bar:30}] {pos}/{len} {msg} ({eta})",
            )
            .unwrap(),
        );
        bar.set_prefix(self.label.clone());
        let started = std::time::Instant::now();
        let mut sum = Losses::default();
        for i in 0..self.steps {
            let batch = batches.recv()?;
            let (loss, l) = batch_loss(model, self.schedule, &batch, true, self.terms)?;
            adam.update(&loss.backward()?, self.grad_clip)?;
            sum += l;
            state.step += 1;
            let done = (i + 1) as f64;
            let tps = done * self.tokens_per_step as f64 / started.elapsed().as_secs_f64();
            bar.set_message(format!(
                "loss {:.3} ({tps:.0} tokens/s)",
                sum.total / done as f32
            ));
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(sum / self.steps as f32)
    }
}

/// Saves the model, the optimiser and where the run stands into `out`.
fn checkpoint(
    model: &LoadedModel,
    adam: &Adam,
    state: &TrainState,
    out: &std::path::Path,
) -> Result<(), TrainError> {
    model.save(out)?;
    adam.save(&out.join(OPTIMIZER_FILE))?;
    let json = serde_json::to_string_pretty(state)?;
    super::model::replace_file(&out.join(STATE_FILE), |tmp| std::fs::write(tmp, &json))?;
    Ok(())
}
