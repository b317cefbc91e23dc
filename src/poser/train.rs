//! Training: random 200-frame windows of the train corpus (30 history + 170 predicted frames),
//! mirror and yaw augmentation, sensor synthesis with a mix of the noise models, and the paper's
//! losses (diffusion 5, translation 5, 6D L1 1, foot contact 0.1, velocity 0.3 from epoch 10),
//! Adam with L2 weight decay, global gradient clipping at 5 and step decay of the learning rate.
//!
//! Each window is either autoregressive (p = ½: the first 30 frames, as ground truth, condition
//! the rest) or not (zero history), matching the offline driver's first and later windows.
//! The data of the next batch is built on a background thread while the current step runs.

use super::config::{IMU_DIM, MOTION_DIM};
use super::features::{self, CONTACT, TRANSLATION, encode_frame};
use super::model::LoadedModel;
use super::networks::{BETA_DIM, LAYOUT_DIM};
use super::schedule::Schedule;
use crate::body::motion::Motion;
use crate::body::sensors::SensorSites;
use crate::body::skeleton::Skeleton;
use crate::layout::LayoutTracker;
use crate::signals::noise::{NoiseKind, NoiseModel};
use crate::signals::{SensorFrame, synthesize};
use candle_core::{D, DType, Device, Result, Tensor, Var};
use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Frames of context on each side of a window so accelerations use the smoothed stencil.
const ACC_MARGIN: usize = 4;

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
    /// Share of windows synthesized without noise; the rest get `uip`, plus `nlos` and
    /// `dropout` each with probability ½.
    pub clean_fraction: f64,
    /// Share of windows whose UWB is entirely missing, so the model learns to pose from the IMUs
    /// alone when ranging fails.
    pub uwb_outage_fraction: f64,
    pub seed: u64,
    /// Steps per epoch; 0 = corpus frames / (window × batch).
    pub steps_per_epoch: usize,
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
            clean_fraction: 0.6,
            uwb_outage_fraction: 0.05,
            seed: 17,
            steps_per_epoch: 0,
        }
    }
}

/// Loss weights of the paper (and the reference configs).
pub const W_DIFFUSION: f64 = 5.0;
pub const W_TRANSLATION: f64 = 5.0;
pub const W_ROT6D: f64 = 1.0;
pub const W_CONTACT: f64 = 0.1;
pub const W_VELOCITY: f64 = 0.3;

/// One batch, time-major, as plain arrays.
pub struct Batch {
    pub b: usize,
    pub x0: Vec<f32>,
    pub history: Vec<f32>,
    pub x_imu: Vec<f32>,
    pub layout: Vec<f32>,
    pub steps: Vec<u32>,
    pub noise: Vec<f32>,
}

/// Draws training windows from clips.
pub struct WindowSource {
    clips: Vec<Motion>,
    /// Measured sensor frames per clip (fine-tuning on real recordings); `None`: synthesized.
    measured: Vec<Option<Vec<SensorFrame>>>,
    /// Cumulative sampling weight of each clip's window starts.
    cumulative: Vec<f64>,
    skel: Skeleton,
    sites: SensorSites,
    window: usize,
    history: usize,
    diffusion_steps: usize,
    use_uwb: bool,
    clean_fraction: f64,
    uwb_outage_fraction: f64,
}

/// Square-root balancing of datasets: each dataset's share of the windows is proportional to the
/// square root of its size, so a large homogeneous dataset (Bandai-Namco's 3.6 h of walks and waves)
/// does not drown a small varied one (CMU's 22 min of bends, dances, jumps and fights).
pub fn dataset_weights(groups: &[String], frames: &[usize]) -> Vec<f64> {
    let mut total: std::collections::HashMap<&str, usize> = std::collections::HashMap::new();
    for (g, f) in groups.iter().zip(frames) {
        *total.entry(g.as_str()).or_default() += f;
    }
    groups
        .iter()
        .map(|g| 1.0 / (total[g.as_str()] as f64).sqrt())
        .collect()
}

impl WindowSource {
    /// `weights`: relative sampling weight of each window start, per clip (`None`: uniform).
    pub fn new(
        clips: &[Motion],
        weights: Option<&[f64]>,
        model: &LoadedModel,
        settings: &TrainSettings,
    ) -> anyhow::Result<Self> {
        Self::build(clips, vec![None; clips.len()], weights, model, settings)
    }

    /// Windows of recordings with measured sensors (real IMU and UWB) and their ground truth,
    /// for fine-tuning: the condition is what the sensors measured, with the paper's real-data
    /// noise on top; the motion is only rotated about the vertical (mirroring would swap
    /// sensors the hardware did not swap).
    pub fn from_recordings(
        recordings: &[(Motion, Vec<SensorFrame>)],
        model: &LoadedModel,
        settings: &TrainSettings,
    ) -> anyhow::Result<Self> {
        let n = |m: &Motion, f: &[SensorFrame]| m.len().min(f.len());
        let clips: Vec<Motion> = recordings
            .iter()
            .map(|(m, f)| m.slice(0..n(m, f)))
            .collect();
        let measured = recordings
            .iter()
            .map(|(m, f)| Some(f[..n(m, f)].to_vec()))
            .collect();
        Self::build(&clips, measured, None, model, settings)
    }

    fn build(
        clips: &[Motion],
        measured: Vec<Option<Vec<SensorFrame>>>,
        weights: Option<&[f64]>,
        model: &LoadedModel,
        settings: &TrainSettings,
    ) -> anyhow::Result<Self> {
        let cfg = &model.info.config;
        let need = cfg.history + cfg.window + 2 * ACC_MARGIN;
        let keep: Vec<usize> = (0..clips.len())
            .filter(|&i| clips[i].len() >= need)
            .collect();
        if keep.is_empty() {
            anyhow::bail!("no clip has the {need} frames a training window needs");
        }
        let mut cumulative = Vec::with_capacity(keep.len());
        let mut total = 0.0;
        for &i in &keep {
            total += (clips[i].len() - need + 1) as f64 * weights.map_or(1.0, |w| w[i]);
            cumulative.push(total);
        }
        let clips: Vec<Motion> = keep.iter().map(|&i| clips[i].clone()).collect();
        let measured = keep.iter().map(|&i| measured[i].clone()).collect();
        let skel = Skeleton::smpl_male().clone();
        let sites = SensorSites::from_offsets(&skel);
        Ok(WindowSource {
            clips,
            measured,
            cumulative,
            skel,
            sites,
            window: cfg.window,
            history: cfg.history,
            diffusion_steps: cfg.diffusion_steps,
            use_uwb: cfg.use_uwb,
            clean_fraction: settings.clean_fraction,
            uwb_outage_fraction: settings.uwb_outage_fraction,
        })
    }

    pub fn frames(&self) -> usize {
        self.clips.iter().map(|c| c.len()).sum()
    }

    pub fn clips(&self) -> usize {
        self.clips.len()
    }

    fn pick(&self, rng: &mut StdRng) -> (usize, usize) {
        let k = rng.random_range(0.0..*self.cumulative.last().unwrap());
        let c = self
            .cumulative
            .partition_point(|&e| e <= k)
            .min(self.clips.len() - 1);
        let need = self.history + self.window + 2 * ACC_MARGIN;
        (c, rng.random_range(0..=self.clips[c].len() - need))
    }

    /// Builds a batch of `b` windows; `augment = false` gives clean, unaugmented windows (for
    /// validation).
    pub fn batch(&self, b: usize, rng: &mut StdRng, augment: bool) -> Batch {
        let (h, w) = (self.history, self.window);
        let mut batch = Batch {
            b,
            x0: vec![0.0; w * b * MOTION_DIM],
            history: vec![0.0; h * b * MOTION_DIM],
            x_imu: vec![0.0; w * b * IMU_DIM],
            layout: vec![0.0; w * b * LAYOUT_DIM],
            steps: Vec::with_capacity(b),
            noise: (0..w * b * MOTION_DIM)
                .map(|_| StandardNormal.sample(rng))
                .collect(),
        };
        for item in 0..b {
            let (c, start) = self.pick(rng);
            self.fill_item(&mut batch, item, c, start, rng, augment);
            batch
                .steps
                .push(rng.random_range(0..self.diffusion_steps) as u32);
        }
        batch
    }

    fn fill_item(
        &self,
        batch: &mut Batch,
        item: usize,
        clip: usize,
        start: usize,
        rng: &mut StdRng,
        augment: bool,
    ) {
        let (h, w, b) = (self.history, self.window, batch.b);
        let total = h + w;
        let span = start..start + total + 2 * ACC_MARGIN;
        let mut m = self.clips[clip].slice(span.clone());
        let mut measured = self.measured[clip].as_ref().map(|f| f[span].to_vec());
        if augment {
            if measured.is_none() && rng.random_bool(0.5) {
                m = m.mirrored();
            }
            let yaw = Quat::from_rotation_y(rng.random_range(0.0..std::f32::consts::TAU));
            m = m.rotated(yaw);
            for f in measured.iter_mut().flatten() {
                for s in 0..f.ori.len() {
                    f.ori[s] = yaw * f.ori[s];
                    f.acc[s] = yaw * f.acc[s];
                }
            }
        }
        let poses = m.poses(&self.skel);
        let real = measured.is_some();
        let mut frames = measured.unwrap_or_else(|| synthesize(&m, &self.skel, &self.sites));
        if augment && real {
            // the paper's configuration for real data: noise on top of what was measured
            let sites: Vec<_> = poses.iter().map(|p| self.sites.positions(p)).collect();
            NoiseModel {
                kinds: vec![NoiseKind::Uip],
            }
            .apply(&mut frames, &poses, &sites, rng.random());
        } else if augment {
            let noise = if rng.random_bool(self.clean_fraction) {
                NoiseModel::clean()
            } else {
                let mut kinds = vec![NoiseKind::Uip];
                if rng.random_bool(0.5) {
                    kinds.push(NoiseKind::Nlos);
                }
                if rng.random_bool(0.5) {
                    kinds.push(NoiseKind::Dropout);
                }
                NoiseModel { kinds }
            };
            if !noise.is_clean() {
                let sites: Vec<_> = poses.iter().map(|p| self.sites.positions(p)).collect();
                noise.apply(&mut frames, &poses, &sites, rng.random());
            }
            // the reference adds U(−0.1, 0.1) m/s² to every synthesized acceleration
            for f in frames.iter_mut() {
                for a in f.acc.iter_mut() {
                    *a += Vec3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                    );
                }
            }
            if rng.random_bool(self.uwb_outage_fraction) {
                for f in frames.iter_mut() {
                    f.uwb_valid = [false; 15];
                    f.dist = [0.0; 15];
                }
            }
        }
        let frames = &frames[ACC_MARGIN..ACC_MARGIN + total];
        let poses = &poses[ACC_MARGIN..ACC_MARGIN + total];
        let contacts = features::contact_labels(poses);
        let mut tracker = LayoutTracker::default();
        for (n, f) in frames.iter().enumerate() {
            let pair = if self.use_uwb {
                tracker.push(&f.dist, &f.uwb_valid, None).layouts
            } else {
                None
            };
            if n < h {
                continue;
            }
            let t = n - h;
            let xi = features::imu_features(f, self.use_uwb);
            batch.x_imu[(t * b + item) * IMU_DIM..][..IMU_DIM].copy_from_slice(&xi);
            let la = features::layout_features(pair.as_ref());
            batch.layout[(t * b + item) * LAYOUT_DIM..][..LAYOUT_DIM].copy_from_slice(&la);
        }
        let autoregressive = rng.random_bool(0.5);
        let m = m.slice(ACC_MARGIN..ACC_MARGIN + total);
        let anchor = if autoregressive {
            m.root[h - 1]
        } else {
            m.root[h]
        };
        for n in 0..total {
            let row = encode_frame(&m.local_rot[n], m.root[n], anchor, contacts[n]);
            if n < h {
                if autoregressive {
                    batch.history[(n * b + item) * MOTION_DIM..][..MOTION_DIM]
                        .copy_from_slice(&row);
                }
            } else {
                batch.x0[((n - h) * b + item) * MOTION_DIM..][..MOTION_DIM].copy_from_slice(&row);
            }
        }
    }
}

/// Adam with L2 weight decay, with state that can be saved and resumed.
pub struct Adam {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    pub step: usize,
    pub lr: f64,
    pub weight_decay: f64,
}

impl Adam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    pub fn new(model: &LoadedModel, lr: f64, weight_decay: f64) -> Result<Self> {
        let mut vars: Vec<(String, Var)> = model
            .varmap
            .data()
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let m = vars
            .iter()
            .map(|(_, v)| v.as_tensor().detach().zeros_like())
            .collect::<Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Adam {
            vars,
            m,
            v,
            step: 0,
            lr,
            weight_decay,
        })
    }

    /// One update with the gradients clipped to a global norm of `clip`; returns the norm.
    pub fn update(&mut self, grads: &candle_core::backprop::GradStore, clip: f64) -> Result<f64> {
        let mut sq = 0.0f64;
        for (_, var) in &self.vars {
            if let Some(g) = grads.get(var.as_tensor()) {
                sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            }
        }
        let norm = sq.sqrt();
        let scale = if norm > clip { clip / norm } else { 1.0 };
        self.step += 1;
        let t = self.step as i32;
        let (c1, c2) = (1.0 - Self::B1.powi(t), 1.0 - Self::B2.powi(t));
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            // detached: arithmetic on a variable is recorded for autograd, and a moment built
            // from recorded ops would keep every earlier step's graph alive
            let w = var.as_tensor().detach();
            let g = ((g.detach() * scale)? + (&w * self.weight_decay)?)?;
            self.m[i] = ((&self.m[i] * Self::B1)? + (&g * (1.0 - Self::B1))?)?.detach();
            self.v[i] = ((&self.v[i] * Self::B2)? + (g.sqr()? * (1.0 - Self::B2))?)?.detach();
            let mhat = (&self.m[i] / c1)?;
            let denom = ((&self.v[i] / c2)?.sqrt()? + Self::EPS)?;
            var.set(&(w - (mhat / denom)? * self.lr)?.detach())?;
        }
        // the inference kernels' packed copies of these weights are stale now
        crate::poser::kernels::weights_changed();
        Ok(norm)
    }

    pub fn save(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            map.insert(format!("m.{name}"), self.m[i].clone());
            map.insert(format!("v.{name}"), self.v[i].clone());
        }
        map.insert(
            "step".into(),
            Tensor::new(&[self.step as u32], &Device::Cpu)?,
        );
        super::model::replace_file(path, |tmp| Ok(candle_core::safetensors::save(&map, tmp)?))
    }

    pub fn load(&mut self, path: &std::path::Path) -> anyhow::Result<()> {
        let map = candle_core::safetensors::load(path, &Device::Cpu)?;
        for (i, (name, _)) in self.vars.iter().enumerate() {
            if let (Some(m), Some(v)) =
                (map.get(&format!("m.{name}")), map.get(&format!("v.{name}")))
            {
                self.m[i] = m.clone();
                self.v[i] = v.clone();
            }
        }
        if let Some(s) = map.get("step") {
            self.step = s.to_vec1::<u32>()?[0] as usize;
        }
        Ok(())
    }
}

/// Loss terms of one batch.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct Losses {
    pub total: f32,
    pub diffusion: f32,
    pub translation: f32,
    pub rot6d: f32,
    pub contact: f32,
    pub velocity: f32,
}

/// Forward pass and losses of one batch.
pub fn batch_loss(
    model: &LoadedModel,
    schedule: &Schedule,
    batch: &Batch,
    train: bool,
    with_velocity: bool,
) -> Result<(Tensor, Losses)> {
    let cfg = &model.info.config;
    let dev = Device::Cpu;
    let (w, h, b) = (cfg.window, cfg.history, batch.b);
    let x0 = Tensor::from_slice(&batch.x0, (w, b, MOTION_DIM), &dev)?;
    let eps = Tensor::from_slice(&batch.noise, (w, b, MOTION_DIM), &dev)?;
    let hist = Tensor::from_slice(&batch.history, (h, b, MOTION_DIM), &dev)?;
    let x_imu = Tensor::from_slice(&batch.x_imu, (w, b, IMU_DIM), &dev)?;
    let layout = Tensor::from_slice(&batch.layout, (w, b, LAYOUT_DIM), &dev)?;
    let betas = Tensor::zeros((w, b, BETA_DIM), DType::F32, &dev)?;
    let steps = Tensor::from_slice(&batch.steps, b, &dev)?;
    let sa: Vec<f32> = batch
        .steps
        .iter()
        .map(|&t| schedule.alpha_bar[t as usize].sqrt() as f32)
        .collect();
    let sb: Vec<f32> = batch
        .steps
        .iter()
        .map(|&t| (1.0 - schedule.alpha_bar[t as usize]).sqrt() as f32)
        .collect();
    let sa = Tensor::from_vec(sa, (1, b, 1), &dev)?;
    let sb = Tensor::from_vec(sb, (1, b, 1), &dev)?;
    // q(x_t | x₀) = N(√ᾱ_t x₀, (1 − ᾱ_t) I)
    let x_t = (x0.broadcast_mul(&sa)? + eps.broadcast_mul(&sb)?)?;
    let cond = model.net.condition(&x_imu, &layout, &betas, train)?;
    let pred = model
        .net
        .denoiser
        .forward(&x_t, &cond, &hist, &steps, train)?;

    let diffusion = (&pred - &x0)?.sqr()?.mean_all()?;
    let tr_p = pred.narrow(D::Minus1, TRANSLATION, 3)?;
    let tr_g = x0.narrow(D::Minus1, TRANSLATION, 3)?;
    let translation = (&tr_p - &tr_g)?.sqr()?.mean_all()?;
    let rot6d = (pred.narrow(D::Minus1, 0, TRANSLATION)?
        - x0.narrow(D::Minus1, 0, TRANSLATION)?)?
    .abs()?
    .mean_all()?;
    let contact = candle_nn::loss::binary_cross_entropy_with_logit(
        &pred.narrow(D::Minus1, CONTACT, 4)?,
        &x0.narrow(D::Minus1, CONTACT, 4)?,
    )?;
    let speed = |t: &Tensor| -> Result<Tensor> {
        ((t.narrow(0, 1, w - 1)? - t.narrow(0, 0, w - 1)?)?
            .sqr()?
            .sum(D::Minus1)?
            + 1e-10)?
            .sqrt()?
            * 60.0
    };
    let velocity = (speed(&tr_p)? - speed(&tr_g)?)?.sqr()?.mean_all()?;
    let mut total = ((&diffusion * W_DIFFUSION)?
        + (&translation * W_TRANSLATION)?
        + (&rot6d * W_ROT6D)?
        + (&contact * W_CONTACT)?)?;
    if with_velocity {
        total = (total + (&velocity * W_VELOCITY)?)?;
    }
    let s = |t: &Tensor| t.to_scalar::<f32>();
    let losses = Losses {
        total: s(&total)?,
        diffusion: s(&diffusion)?,
        translation: s(&translation)?,
        rot6d: s(&rot6d)?,
        contact: s(&contact)?,
        velocity: s(&velocity)?,
    };
    Ok((total, losses))
}

/// Deterministic validation batches (clean, unaugmented, fixed noise and steps).
pub fn validation_batches(source: &WindowSource, count: usize, batch: usize) -> Vec<Batch> {
    let mut rng = StdRng::seed_from_u64(1234);
    (0..count)
        .map(|_| source.batch(batch, &mut rng, false))
        .collect()
}

pub fn validation_loss(
    model: &LoadedModel,
    schedule: &Schedule,
    batches: &[Batch],
    with_velocity: bool,
) -> Result<Losses> {
    let mut acc = Losses::default();
    for b in batches {
        let (_, l) = batch_loss(model, schedule, b, false, with_velocity)?;
        acc.total += l.total;
        acc.diffusion += l.diffusion;
        acc.translation += l.translation;
        acc.rot6d += l.rot6d;
        acc.contact += l.contact;
        acc.velocity += l.velocity;
    }
    let n = batches.len().max(1) as f32;
    Ok(Losses {
        total: acc.total / n,
        diffusion: acc.diffusion / n,
        translation: acc.translation / n,
        rot6d: acc.rot6d / n,
        contact: acc.contact / n,
        velocity: acc.velocity / n,
    })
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
    mut on_epoch: impl FnMut(&std::path::Path, &EpochLog) -> anyhow::Result<Option<serde_json::Value>>,
) -> anyhow::Result<TrainState> {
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
        adam.lr = settings.learning_rate
            * settings.lr_decay.powi(
                settings
                    .lr_decay_epochs
                    .iter()
                    .filter(|&&e| epoch >= e)
                    .count() as i32,
            );
        let with_velocity = epoch >= settings.velocity_loss_from_epoch;
        let bar = indicatif::ProgressBar::new(steps_per_epoch as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "epoch {prefix} [{bar:30}] {pos}/{len} {msg} ({eta})",
            )
            .unwrap(),
        );
        bar.set_prefix(format!("{}/{}", epoch + 1, settings.epochs));
        let started = std::time::Instant::now();
        let mut sum = Losses::default();
        for i in 0..steps_per_epoch {
            let batch = rx.recv()?;
            let (loss, l) = batch_loss(model, &schedule, &batch, true, with_velocity)?;
            let grads = loss.backward()?;
            adam.update(&grads, settings.grad_clip)?;
            sum.total += l.total;
            sum.diffusion += l.diffusion;
            sum.translation += l.translation;
            sum.rot6d += l.rot6d;
            sum.contact += l.contact;
            sum.velocity += l.velocity;
            state.step += 1;
            let tps = (i + 1) as f64 * tokens_per_step as f64 / started.elapsed().as_secs_f64();
            bar.set_message(format!(
                "loss {:.3} ({:.0} tokens/s)",
                sum.total / (i + 1) as f32,
                tps
            ));
            bar.inc(1);
        }
        bar.finish_and_clear();
        let secs = started.elapsed().as_secs_f64();
        let n = steps_per_epoch as f32;
        let train_avg = Losses {
            total: sum.total / n,
            diffusion: sum.diffusion / n,
            translation: sum.translation / n,
            rot6d: sum.rot6d / n,
            contact: sum.contact / n,
            velocity: sum.velocity / n,
        };
        let val = if val_batches.is_empty() {
            None
        } else {
            Some(validation_loss(model, &schedule, &val_batches, true)?)
        };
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
        model.save(out)?;
        adam.save(&out.join(OPTIMIZER_FILE))?;
        let json = serde_json::to_string_pretty(&state)?;
        super::model::replace_file(&out.join(STATE_FILE), |tmp| Ok(std::fs::write(tmp, &json)?))?;
        entry.metrics = on_epoch(out, &entry)?;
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
