//! DDPM and DDIM sampling, generic over anything that predicts x̂₀ (the network, or a toy model in
//! tests), with UWB guidance as an optional mean shift and a guided refinement of the final sample.

use super::schedule::Schedule;
use super::smoothing::smooth_channels;
use crate::settings::{SampleSettings, Sampler};
use candle_core::{Device, Result, Tensor};
use rand::{SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, StandardNormal};

/// Momentum of the refinement's heavy-ball steps: 100 of them get as far as 400 plain ones.
pub const REFINE_MOMENTUM: f32 = 0.9;

/// Predicts the clean sample from a noisy one at a training-schedule step.
pub trait X0Model {
    fn predict_x0(&self, x_t: &Tensor, step: usize) -> Result<Tensor>;
}

/// Direction that lowers the guidance loss, evaluated on x̂₀ (already masked and smoothed):
/// flat slices in x̂₀'s layout, so the refinement loop runs without allocating.
pub trait Guide {
    fn direction(&self, x0: &[f32], out: &mut [f32]);
}

/// Seeded standard-normal noise (candle's own generator cannot be seeded per call).
pub fn gaussian(rng: &mut StdRng, shape: &[usize], dev: &Device) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| StandardNormal.sample(rng)).collect();
    Tensor::from_vec(v, shape, dev)
}

/// The Σ_t that scales the guidance shift `λ·Σ_t·g` (Algorithm 1) at training-schedule step t: the
/// posterior variance, clipped at step 0 to step 1's as its log-variance is. The reference uses the
/// unclipped value, which is 0 at the last step, so guidance never touches the returned sample
/// directly; a network that leans on its condition more than on x_t then ignores the guidance.
pub fn guidance_scale(training: &Schedule, t: usize) -> f64 {
    training.posterior_log_variance[t].exp()
}

/// One DDPM step at schedule index k: `μ = coef1·x̂₀ + coef2·x_t (+ shift)`, plus noise for k > 0.
pub fn ddpm_step(
    s: &Schedule,
    k: usize,
    x_t: &Tensor,
    x0: &Tensor,
    shift: Option<&Tensor>,
    z: &Tensor,
) -> Result<Tensor> {
    let mut mu = ((x0 * s.coef1[k])? + (x_t * s.coef2[k])?)?;
    if let Some(d) = shift {
        mu = (mu + d)?;
    }
    if k == 0 {
        Ok(mu)
    } else {
        mu + (z * (0.5 * s.posterior_log_variance[k]).exp())?
    }
}

/// One deterministic DDIM step (η = 0) at index k, plus the optional guidance shift.
pub fn ddim_step(
    s: &Schedule,
    k: usize,
    x_t: &Tensor,
    x0: &Tensor,
    shift: Option<&Tensor>,
) -> Result<Tensor> {
    let ab = s.alpha_bar[k];
    let ab_prev = if k == 0 { 1.0 } else { s.alpha_bar[k - 1] };
    let eps = ((x_t / ab.sqrt())? - x0)?.affine(1.0 / (1.0 / ab - 1.0).sqrt(), 0.0)?;
    let mut next = ((x0 * ab_prev.sqrt())? + (eps * (1.0 - ab_prev).sqrt())?)?;
    if let Some(d) = shift {
        next = (next + d)?;
    }
    Ok(next)
}

/// The sampling schedule `settings` run on a model trained with `training_steps`.
pub fn schedule(settings: &SampleSettings, training_steps: usize) -> Schedule {
    match settings.sampler {
        Sampler::Ddpm if settings.steps >= training_steps => Schedule::sqrt(training_steps),
        _ => Schedule::respaced(training_steps, settings.steps),
    }
}

/// Runs the reverse chain from pure noise of `shape` and returns the final sample.
pub fn sample(
    model: &impl X0Model,
    guide: Option<&dyn Guide>,
    shape: &[usize],
    training_steps: usize,
    settings: &SampleSettings,
    dev: &Device,
) -> Result<Tensor> {
    let sched = schedule(settings, training_steps);
    // the shift is scaled by the training schedule at the original step, so λ means the same per
    // guided step whichever sampler runs
    let training = Schedule::sqrt(training_steps);
    let mut rng = StdRng::seed_from_u64(settings.seed);
    let mut x = gaussian(&mut rng, shape, dev)?;
    let mut direction = vec![0.0f32; x.elem_count()];
    for k in (0..sched.len()).rev() {
        let step = sched.timesteps[k];
        let x0 = model.predict_x0(&x, step)?;
        let shift = match guide {
            Some(g) if settings.lambda != 0.0 && step <= settings.guided_max_step => {
                g.direction(&x0.flatten_all()?.to_vec1::<f32>()?, &mut direction);
                let scale = settings.lambda * guidance_scale(&training, step) as f32;
                let d: Vec<f32> = direction.iter().map(|v| v * scale).collect();
                Some(Tensor::from_vec(d, shape, dev)?)
            }
            _ => None,
        };
        x = match settings.sampler {
            Sampler::Ddpm => {
                let z = gaussian(&mut rng, shape, dev)?;
                ddpm_step(&sched, k, &x, &x0, shift.as_ref(), &z)?
            }
            Sampler::Ddim => ddim_step(&sched, k, &x, &x0, shift.as_ref())?,
        };
    }
    match guide.filter(|_| settings.lambda != 0.0 && settings.refine_steps > 0) {
        Some(g) => {
            let mut v = x.flatten_all()?.to_vec1::<f32>()?;
            refine(g, &mut v, shape[0], settings, training_steps);
            Tensor::from_vec(v, shape, dev)
        }
        None => Ok(x),
    }
}

/// The refinement of a final sample `x` (`frames` rows) that `sample` ends with: heavy-ball
/// descent on the guidance loss at step size λ·Σ₀; the total correction is then smoothed over
/// time.
pub fn refine(
    g: &dyn Guide,
    x: &mut [f32],
    frames: usize,
    settings: &SampleSettings,
    training_steps: usize,
) {
    let step = settings.lambda * guidance_scale(&Schedule::sqrt(training_steps), 0) as f32;
    let mut dir = vec![0.0f32; x.len()];
    let start = x.to_vec();
    let mut velocity = vec![0.0f32; x.len()];
    for _ in 0..settings.refine_steps {
        g.direction(x, &mut dir);
        for ((xi, vi), di) in x.iter_mut().zip(velocity.iter_mut()).zip(dir.iter()) {
            *vi = *vi * REFINE_MOMENTUM + di * step;
            *xi += *vi;
        }
    }
    for (xi, s) in x.iter_mut().zip(&start) {
        *xi -= s;
    }
    let width = x.len() / frames.max(1);
    smooth_channels(x, width, 0..width, settings.correction_sigma);
    for (xi, s) in x.iter_mut().zip(&start) {
        *xi += s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::DType;

    /// Always predicts the same clean sample.
    struct Fixed(Tensor);
    impl X0Model for Fixed {
        fn predict_x0(&self, _: &Tensor, _: usize) -> Result<Tensor> {
            Ok(self.0.clone())
        }
    }

    fn scalar(t: &Tensor) -> f32 {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0]
    }

    #[test]
    fn ddpm_step_is_the_posterior_mean_plus_scaled_noise() -> Result<()> {
        let dev = Device::Cpu;
        let s = Schedule::sqrt(50);
        let (x, x0, z) = (
            Tensor::new(&[0.7f32], &dev)?,
            Tensor::new(&[0.2f32], &dev)?,
            Tensor::new(&[1.5f32], &dev)?,
        );
        let got = scalar(&ddpm_step(&s, 20, &x, &x0, None, &z)?);
        let want =
            0.06147265 * 0.2 + 0.93637771 * 0.7 + (0.5 * s.posterior_log_variance[20]).exp() * 1.5;
        assert!((got as f64 - want).abs() < 1e-6);
        // guidance shifts the mean by λ·Σ_t·g (15.86878 per unit g at t = 20, λ = 500)
        let shift = Tensor::new(&[(500.0 * guidance_scale(&s, 20)) as f32], &dev)?;
        let shifted = scalar(&ddpm_step(&s, 20, &x, &x0, Some(&shift), &z)?);
        assert!(((shifted - got) as f64 - 15.86878).abs() < 1e-4);
        // at the last step Σ is clipped to step 1's, so the guidance reaches the sample
        assert!((500.0 * guidance_scale(&s, 0) - 5.10121).abs() < 1e-4);
        // the last step returns x̂₀ exactly
        assert!((scalar(&ddpm_step(&s, 0, &x, &x0, None, &z)?) - 0.2).abs() < 1e-7);
        Ok(())
    }

    /// Pulls every value toward its target.
    struct Toward(Vec<f32>);
    impl Guide for Toward {
        fn direction(&self, x0: &[f32], out: &mut [f32]) {
            for ((o, t), x) in out.iter_mut().zip(&self.0).zip(x0) {
                *o = t - x;
            }
        }
    }

    #[test]
    fn refinement_descends_the_guidance_loss_and_smooths_its_correction() -> Result<()> {
        let dev = Device::Cpu;
        // the target: 0.5 everywhere, plus a frame-to-frame alternation the smoothing removes
        // (away from the ends, where reflection keeps some of it)
        let target: Vec<f32> = (0..80).map(|n| 0.5 + [0.2, -0.2][n % 2]).collect();
        let guide = Toward(target);
        let settings = SampleSettings {
            lambda: 5.0,
            guided_max_step: 0,
            ..Default::default()
        };
        let x0 = Tensor::zeros((80, 1), DType::F32, &dev)?;
        let out = sample(&Fixed(x0), Some(&guide), &[80, 1], 50, &settings, &dev)?;
        // what stays of the alternation is the last sampling step's guided shift, λ·Σ₀ of it
        let kept = 0.2 * 5.0 * guidance_scale(&Schedule::sqrt(50), 0) as f32;
        for v in out.flatten_all()?.to_vec1::<f32>()?[20..60].iter() {
            assert!((v - 0.5).abs() < kept + 1e-3, "{v}");
        }
        Ok(())
    }

    #[test]
    fn ddim_with_a_perfect_model_recovers_x0_and_inverts_q_sample() -> Result<()> {
        let dev = Device::Cpu;
        let s = Schedule::respaced(50, 5);
        let x0 = Tensor::new(&[0.3f32, -1.0], &dev)?;
        let eps = Tensor::new(&[0.5f32, 2.0], &dev)?;
        // x_k = √ᾱ_k x0 + √(1−ᾱ_k) ε; one DDIM step lands on x_{k−1} with the same ε
        let k = 3;
        let xk = ((&x0 * s.alpha_bar[k].sqrt())? + (&eps * (1.0 - s.alpha_bar[k]).sqrt())?)?;
        let next = ddim_step(&s, k, &xk, &x0, None)?.to_vec1::<f32>()?;
        let want: Vec<f32> = [0.3f64, -1.0]
            .iter()
            .zip([0.5f64, 2.0])
            .map(|(a, e)| {
                (a * s.alpha_bar[k - 1].sqrt() + e * (1.0 - s.alpha_bar[k - 1]).sqrt()) as f32
            })
            .collect();
        for (a, b) in next.iter().zip(&want) {
            assert!((a - b).abs() < 1e-5);
        }
        let settings = SampleSettings {
            sampler: Sampler::Ddim,
            steps: 5,
            lambda: 0.0,
            ..Default::default()
        };
        let out = sample(&Fixed(x0.clone()), None, &[2], 50, &settings, &dev)?.to_vec1::<f32>()?;
        assert!((out[0] - 0.3).abs() < 1e-6 && (out[1] + 1.0).abs() < 1e-6);
        let settings = SampleSettings {
            sampler: Sampler::Ddpm,
            steps: 50,
            lambda: 0.0,
            ..Default::default()
        };
        let out = sample(&Fixed(x0), None, &[2], 50, &settings, &dev)?.to_vec1::<f32>()?;
        assert!((out[0] - 0.3).abs() < 1e-6);
        Ok(())
    }
}
