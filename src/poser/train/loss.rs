//! The paper's losses of one batch (diffusion, translation, 6D L1, foot contact, velocity), our
//! joint-position loss, and the validation loss.

use crate::body::sensors::NUM_SENSORS;
use crate::poser::model::LoadedModel;
use crate::poser::model::config::{IMU_DIM, MOTION_DIM};
use crate::poser::model::features::{CONTACT, TRANSLATION};
use crate::poser::model::networks::{BETA_DIM, LAYOUT_DIM};
use crate::poser::sampling::schedule::Schedule;
use candle_core::{D, DType, Device, Result, Tensor};
use rand::{SeedableRng, rngs::StdRng};
use serde::{Deserialize, Serialize};

use super::joint_positions::joint_positions;
use super::{Batch, WindowSource};

/// Loss weights of the paper (and the reference configs).
pub const W_DIFFUSION: f64 = 5.0;
pub const W_TRANSLATION: f64 = 5.0;
pub const W_ROT6D: f64 = 1.0;
pub const W_CONTACT: f64 = 0.1;
pub const W_VELOCITY: f64 = 0.3;

/// Loss terms of one batch.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct Losses {
    pub total: f32,
    pub diffusion: f32,
    pub translation: f32,
    pub rot6d: f32,
    pub contact: f32,
    pub velocity: f32,
    /// Mean distance (m) of x̂₀'s joints from x₀'s, each in the root's frame (0 for training
    /// steps that do not weigh it).
    #[serde(default)]
    pub position: f32,
    /// Mean distance (m) of the Rotation Estimator's oriented layout from the sensors' true
    /// positions in the root's frame (0 without an estimator, and for training steps that do
    /// not weigh it).
    #[serde(default)]
    pub layout: f32,
}

impl std::ops::AddAssign for Losses {
    fn add_assign(&mut self, o: Losses) {
        self.total += o.total;
        self.diffusion += o.diffusion;
        self.translation += o.translation;
        self.rot6d += o.rot6d;
        self.contact += o.contact;
        self.velocity += o.velocity;
        self.position += o.position;
        self.layout += o.layout;
    }
}

impl std::ops::Div<f32> for Losses {
    type Output = Losses;
    fn div(self, n: f32) -> Losses {
        Losses {
            total: self.total / n,
            diffusion: self.diffusion / n,
            translation: self.translation / n,
            rot6d: self.rot6d / n,
            contact: self.contact / n,
            velocity: self.velocity / n,
            position: self.position / n,
            layout: self.layout / n,
        }
    }
}

/// Which of the terms after the paper's first four a run's total adds.
#[derive(Clone, Copy, Debug)]
pub struct LaterTerms {
    pub velocity: bool,
    /// Weight of the joint-position loss (0: the paper's losses only).
    pub position_weight: f64,
    /// Weight of the oriented layout's distance from the true sensor positions (0: the
    /// Rotation Estimator learns only through the denoiser, as in the paper).
    pub layout_weight: f64,
}

/// Forward pass and losses of one batch.
pub fn batch_loss(
    model: &LoadedModel,
    schedule: &Schedule,
    batch: &Batch,
    train: bool,
    terms: LaterTerms,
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
    // (a regressor's denoiser sees neither: `Denoiser::regression_step`)
    let x_t = q_sample(schedule, &x0, &eps, &batch.steps)?;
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
    // what the protocol's JPE measures: a wrong thigh or upper arm moves every joint below it,
    // where the 6D loss counts it as one row of 24
    // (a training step that does not weigh it skips its forward kinematics; validation reports it)
    let position = if terms.position_weight > 0.0 || !train {
        let rotations = cfg.joint_rotations;
        let d = (joint_positions(&pred, rotations)? - joint_positions(&x0, rotations)?)?;
        Some(((d.sqr()?.sum(D::Minus1)? + 1e-10)?.sqrt()?).mean_all()?)
    } else {
        None
    };
    // the paper trains the Rotation Estimator only through the denoiser, and its layout becomes
    // a code (0.98 m from the sensors in the shipped model); weighed, this tells it where they
    // are (validation always reports it)
    let layout = match &model.net.estimator {
        Some(_) if terms.layout_weight > 0.0 || !train => {
            let oriented = cond
                .narrow(D::Minus1, IMU_DIM, LAYOUT_DIM)?
                .reshape((w, b, 3, 2 * NUM_SENSORS))?
                .narrow(3, 0, NUM_SENSORS)?;
            let truth =
                Tensor::from_slice(&batch.sites, (w, b, NUM_SENSORS, 3), &dev)?.transpose(2, 3)?;
            let d = (oriented - truth)?.sqr()?.sum(2)?;
            Some(((d + 1e-10)?.sqrt()?).mean_all()?)
        }
        _ => None,
    };
    let mut total = ((&diffusion * W_DIFFUSION)?
        + (&translation * W_TRANSLATION)?
        + (&rot6d * W_ROT6D)?
        + (&contact * W_CONTACT)?)?;
    if terms.velocity {
        total = (total + (&velocity * W_VELOCITY)?)?;
    }
    if let Some(p) = position.as_ref().filter(|_| terms.position_weight > 0.0) {
        total = (total + (p * terms.position_weight)?)?;
    }
    if let Some(l) = layout.as_ref().filter(|_| terms.layout_weight > 0.0) {
        total = (total + (l * terms.layout_weight)?)?;
    }
    let s = |t: &Tensor| t.to_scalar::<f32>();
    let losses = Losses {
        total: s(&total)?,
        diffusion: s(&diffusion)?,
        translation: s(&translation)?,
        rot6d: s(&rot6d)?,
        contact: s(&contact)?,
        velocity: s(&velocity)?,
        position: position.as_ref().map_or(Ok(0.0), s)?,
        layout: layout.as_ref().map_or(Ok(0.0), s)?,
    };
    Ok((total, losses))
}

/// q(x_t | x₀) = N(√ᾱ_t x₀, (1 − ᾱ_t) I), each batch item at its own step.
fn q_sample(schedule: &Schedule, x0: &Tensor, eps: &Tensor, steps: &[u32]) -> Result<Tensor> {
    let b = steps.len();
    let per_item = |f: &dyn Fn(f64) -> f64| {
        let v: Vec<f32> = steps
            .iter()
            .map(|&t| f(schedule.alpha_bar[t as usize]) as f32)
            .collect();
        Tensor::from_vec(v, (1, b, 1), x0.device())
    };
    let sa = per_item(&|ab| ab.sqrt())?;
    let sb = per_item(&|ab| (1.0 - ab).sqrt())?;
    x0.broadcast_mul(&sa)? + eps.broadcast_mul(&sb)?
}

/// Deterministic validation batches (clean, unaugmented, fixed noise and steps).
pub fn validation_batches(source: &WindowSource, count: usize, batch: usize) -> Vec<Batch> {
    let mut rng = StdRng::seed_from_u64(1234);
    (0..count)
        .map(|_| source.batch(batch, &mut rng, false))
        .collect()
}

/// The mean losses over `batches`, the velocity's included whatever `terms` says, the others at
/// `terms`' weights; `None` without batches.
pub fn validation_loss(
    model: &LoadedModel,
    schedule: &Schedule,
    batches: &[Batch],
    terms: LaterTerms,
) -> Result<Option<Losses>> {
    if batches.is_empty() {
        return Ok(None);
    }
    let terms = LaterTerms {
        velocity: true,
        ..terms
    };
    let mut sum = Losses::default();
    for b in batches {
        sum += batch_loss(model, schedule, b, false, terms)?.1;
    }
    Ok(Some(sum / batches.len() as f32))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poser::model::config::{Objective, PoserConfig};
    use crate::poser::model::features::SITES_DIM;
    use rand::Rng;

    /// A batch of random numbers in the shapes of `cfg`'s windows.
    fn random_batch(cfg: &PoserConfig, b: usize, rng: &mut StdRng) -> Batch {
        let mut v = |n: usize| {
            (0..n)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect::<Vec<f32>>()
        };
        let (w, h) = (cfg.window, cfg.history);
        Batch {
            b,
            x0: v(w * b * MOTION_DIM),
            history: v(h * b * MOTION_DIM),
            x_imu: v(w * b * IMU_DIM),
            layout: v(w * b * LAYOUT_DIM),
            sites: v(w * b * SITES_DIM),
            steps: Vec::new(),
            noise: v(w * b * MOTION_DIM),
        }
    }

    #[test]
    fn a_regressor_learns_from_the_condition_alone_and_a_diffusion_model_from_x_t() -> Result<()> {
        let mut rng = StdRng::seed_from_u64(3);
        for objective in [Objective::Regression, Objective::Diffusion] {
            let cfg = PoserConfig {
                objective,
                ..PoserConfig::tiny()
            };
            let model = LoadedModel::init("t", cfg.clone(), Default::default()).unwrap();
            let schedule = Schedule::sqrt(cfg.diffusion_steps);
            let mut batch = random_batch(&cfg, 2, &mut rng);
            batch.steps = vec![1, 8];
            let terms = LaterTerms {
                velocity: true,
                position_weight: 1.0,
                layout_weight: 1.0,
            };
            let (_, a) = batch_loss(&model, &schedule, &batch, false, terms)?;
            // other noise at other steps: the same regression, another denoising problem
            let mut other = batch.clone();
            other.steps = vec![5, 0];
            other.noise.iter_mut().for_each(|n| *n = -*n * 0.5);
            let (_, b) = batch_loss(&model, &schedule, &other, false, terms)?;
            let same = (a.total - b.total).abs() < 1e-6;
            assert_eq!(
                same,
                objective == Objective::Regression,
                "{objective:?}: {a:?} vs {b:?}"
            );
        }
        Ok(())
    }

    #[test]
    fn the_layout_loss_teaches_the_rotation_estimator_where_the_sensors_are() -> Result<()> {
        use crate::poser::model::config::Ablation;
        use crate::poser::train::Adam;
        let mut rng = StdRng::seed_from_u64(5);
        let cfg = PoserConfig::tiny();
        let model = LoadedModel::init("t", cfg.clone(), Default::default()).unwrap();
        let schedule = Schedule::sqrt(cfg.diffusion_steps);
        let mut batch = random_batch(&cfg, 2, &mut rng);
        batch.steps = vec![1, 3];
        // one body's sensors in every frame, so what it learns is where they are, not noise
        let body: Vec<f32> = batch.sites[..SITES_DIM].to_vec();
        for frame in batch.sites.chunks_exact_mut(SITES_DIM) {
            frame.copy_from_slice(&body);
        }
        let terms = LaterTerms {
            velocity: false,
            position_weight: 0.0,
            layout_weight: 10.0,
        };
        let before = batch_loss(&model, &schedule, &batch, false, terms)?
            .1
            .layout;
        let mut adam = Adam::new(&model, 1e-2, 0.0)?;
        for _ in 0..40 {
            let (loss, _) = batch_loss(&model, &schedule, &batch, true, terms)?;
            adam.update(&loss.backward()?, 5.0)?;
        }
        let after = batch_loss(&model, &schedule, &batch, false, terms)?
            .1
            .layout;
        assert!(after < 0.5 * before, "{before} → {after}");
        // without an estimator nothing orients the layout, and nothing is reported
        let raw = cfg.with_ablation(Ablation::NoRotationEstimator);
        let model = LoadedModel::init("t", raw, Default::default()).unwrap();
        assert_eq!(
            batch_loss(&model, &schedule, &batch, false, terms)?
                .1
                .layout,
            0.0
        );
        Ok(())
    }
}
