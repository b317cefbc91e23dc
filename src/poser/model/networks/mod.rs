//! The two networks of the poser: the Rotation Estimator of the Spatial Layout Module and the LSTM
//! denoiser. Weight names follow the reference's state dict (`model.*`, `init_rot_err_estimator.*`)
//! so exported reference checkpoints load by name. All tensors are time-major: (T, B, features).

use super::config::{
    Ablation, COND_DIM, ESTIMATOR_OUT, IMU_DIM, JointRotations, MOTION_DIM, PoserConfig,
};
pub use super::config::{BETA_DIM, LAYOUT_DIM};
use super::features::measured_rows_map;
use super::kernels::{Cached, Isa, PackCache};
use super::lstm::{Lstm, project_tensor};
use super::rotations::rot6d_to_matrix;
use candle_core::{D, DType, Device, Module, Result, Tensor};
use candle_nn::VarBuilder;

/// A linear layer applied to the last dimension as one 2-D matmul over all leading dimensions
/// (candle-nn's `Linear` runs one small matmul per leading index, which is slow for (T, B, F)).
/// Out of training it runs on the projection kernel where the CPU has one.
pub struct Linear(pub(super) candle_nn::Linear, PackCache);

pub fn linear(inp: usize, out: usize, vb: VarBuilder) -> Result<Linear> {
    Ok(Linear(
        candle_nn::linear(inp, out, vb)?,
        PackCache::default(),
    ))
}

impl Linear {
    /// `forward` in training, the inference kernel (no graph) otherwise.
    pub fn apply(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        if let (false, Some(bias)) = (train, self.0.bias())
            && let Some(y) = project_tensor(Isa::best(), &self.1, self.0.weight(), bias, x)?
        {
            return Ok(y);
        }
        self.forward(x)
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims().to_vec();
        let inp = *dims.last().expect("rank ≥ 1");
        let rows: usize = dims[..dims.len() - 1].iter().product();
        let w = self.0.weight();
        let mut y = x.reshape((rows, inp))?.matmul(&w.t()?)?;
        if let Some(b) = self.0.bias() {
            y = y.broadcast_add(b)?;
        }
        let mut out_dims = dims;
        *out_dims.last_mut().unwrap() = w.dim(0)?;
        y.reshape(out_dims)
    }
}

/// `Linear → ReLU → Dropout → LSTM → Linear`: a rotation (6D) and per-sensor residuals that
/// orient the canonical MDS layout and its mirror.
pub struct RotationEstimator {
    pub(super) linear1: Linear,
    pub(super) rnn: Lstm,
    pub(super) linear2: Linear,
    dropout: f32,
}

impl RotationEstimator {
    pub fn new(vb: VarBuilder, cfg: &PoserConfig) -> Result<Self> {
        let h = cfg.estimator_hidden;
        Ok(RotationEstimator {
            linear1: linear(COND_DIM, h, vb.pp("linear1"))?,
            rnn: Lstm::new(
                vb.pp("rnn"),
                h,
                h,
                cfg.estimator_layers,
                cfg.estimator_dropout,
            )?,
            linear2: linear(h, ESTIMATOR_OUT, vb.pp("linear2"))?,
            dropout: cfg.estimator_dropout,
        })
    }

    /// `input`: (T, B, 178) = [x_imu | layout, mirror point-major | β] → (T, B, 24).
    pub fn forward(&self, input: &Tensor, train: bool) -> Result<Tensor> {
        let mut x = self.linear1.apply(input, train)?.relu()?;
        if train && self.dropout > 0.0 {
            x = candle_nn::ops::dropout(&x, self.dropout)?;
        }
        self.linear2.apply(&self.rnn.forward(&x, train)?, train)
    }

    /// Orients both layouts: `P = R·Xᵀ + E`, `P̄ = R·X̄ᵀ + E` → (T, B, 36) as [P | P̄] (3×12) flattened
    /// row by row (coordinate-major).
    pub fn orient(out: &Tensor, layout: &Tensor) -> Result<Tensor> {
        let (t, b, _) = out.dims3()?;
        let r = rot6d_to_matrix(&out.narrow(D::Minus1, 0, 6)?)?; // (T, B, 3, 3)
        let e = out.narrow(D::Minus1, 6, 18)?.reshape((t, b, 3, 6))?;
        let pts = layout.reshape((t, b, 12, 3))?;
        let x = pts.narrow(2, 0, 6)?.transpose(2, 3)?.contiguous()?; // (T, B, 3, 6)
        let xm = pts.narrow(2, 6, 6)?.transpose(2, 3)?.contiguous()?;
        let p = (r.matmul(&x)? + &e)?;
        let pm = (r.matmul(&xm)? + &e)?;
        Tensor::cat(&[p, pm], D::Minus1)?.reshape((t, b, LAYOUT_DIM))
    }
}

/// Sinusoidal table `pe[p, 2i] = sin(p·ω_i)`, `pe[p, 2i+1] = cos(p·ω_i)`, `ω_i = 10000^(−2i/d)`.
pub fn sinusoidal_table(len: usize, d: usize) -> Vec<f32> {
    let mut pe = vec![0.0f32; len * d];
    for p in 0..len {
        for i in 0..d / 2 {
            let w = (10000f64).powf(-2.0 * i as f64 / d as f64);
            pe[p * d + 2 * i] = (p as f64 * w).sin() as f32;
            pe[p * d + 2 * i + 1] = (p as f64 * w).cos() as f32;
        }
    }
    pe
}

/// The denoiser: embeds the noisy motion plus the condition, the history and the diffusion step,
/// runs a causal LSTM over `[e_t, history…, frames…]` and predicts the clean motion x̂₀.
pub struct Denoiser {
    pub(super) pose_embedding: Linear,
    pub(super) cond_embedding: Linear,
    pub(super) history_embedding: Linear,
    time_embed: (Linear, Linear),
    pub(super) lstm: Lstm,
    pub(super) pose_final: Linear,
    pub(super) history_token: Tensor,
    timestep_table: Tensor,
    /// `W_ih·W_pose` of the LSTM's first layer and the pose embedding (no bias), for
    /// [`WindowPrefix`].
    pose_into_lstm: Cached<Linear>,
    /// A regressor's one step token ([`PoserConfig::regression_step`]): it then sees that token
    /// and x_t = 0 whatever the sampler or the training step asks, so every chain gives its one
    /// answer.
    pub(super) regression_step: Option<u32>,
    /// [`PoserConfig::sensor_skip`]'s fixed map from a condition row to the measured rows it
    /// adds to x̂₀ (178 × 151).
    sensor_skip: Option<Tensor>,
}

/// What all the sampling steps of one window share in the denoiser: the condition's and the
/// history's parts of the first LSTM layer's pre-activations. Everything between those inputs and
/// that layer is linear, and only `x_t` and the step token e_t change from step to step, so a
/// step then needs only `(W_ih·W_pose)·x_t` and `W_ih·e_t` before the recurrence: of a 201-token
/// step's embeddings and first input projection (67 M multiply-adds), 26 M remain.
pub struct WindowPrefix {
    /// `W_ih·(W_cond·c + b_cond + b_pose) + b_ih + b_hh`: (T, B, 4H).
    frames: Tensor,
    /// `W_ih·(W_hist·h + b_hist + history_token) + b_ih + b_hh`: (H, B, 4H).
    history: Tensor,
    /// The measured rows the sensor skip adds to every step's x̂₀: (T, B, 151).
    skip: Option<Tensor>,
}

impl Denoiser {
    pub fn new(vb: VarBuilder, cfg: &PoserConfig) -> Result<Self> {
        let d = cfg.latent;
        let table = sinusoidal_table(cfg.diffusion_steps.max(1), d);
        Ok(Denoiser {
            pose_embedding: linear(MOTION_DIM, d, vb.pp("input_process.poseEmbedding"))?,
            cond_embedding: linear(COND_DIM, d, vb.pp("input_process_cond.poseEmbedding"))?,
            history_embedding: linear(MOTION_DIM, d, vb.pp("input_process_history.poseEmbedding"))?,
            time_embed: (
                linear(d, d, vb.pp("embed_timestep.time_embed.0"))?,
                linear(d, d, vb.pp("embed_timestep.time_embed.2"))?,
            ),
            lstm: Lstm::new(
                vb.pp("lstm"),
                d,
                d,
                cfg.denoiser_layers,
                cfg.denoiser_dropout,
            )?,
            pose_final: linear(d, MOTION_DIM, vb.pp("output_process.poseFinal"))?,
            history_token: vb.get_with_hints(
                (1, d),
                "history_token",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.5,
                },
            )?,
            timestep_table: Tensor::from_vec(table, (cfg.diffusion_steps.max(1), d), vb.device())?,
            pose_into_lstm: Cached::default(),
            regression_step: cfg.regression_step().map(|s| s as u32),
            sensor_skip: sensor_skip_map(cfg, vb.device())?,
        })
    }

    /// What the sensor skip adds to x̂₀ for the condition `cond` (T, B, 178): its measured rows
    /// (T, B, 151); `None` without the skip.
    fn measured_rows(&self, cond: &Tensor) -> Result<Option<Tensor>> {
        self.sensor_skip
            .as_ref()
            .map(|s| cond.broadcast_matmul(s))
            .transpose()
    }

    /// The window's shared part of every sampling step ([`WindowPrefix`]): `cond` (T, B, 178),
    /// `history` (H, B, 151). Inference only.
    pub fn window_prefix(&self, cond: &Tensor, history: &Tensor) -> Result<WindowPrefix> {
        let first = &self.lstm.layers[0];
        let isa = Isa::best();
        let hist = self
            .history_embedding
            .apply(history, false)?
            .broadcast_add(&self.history_token)?;
        let pose_bias = self
            .pose_embedding
            .0
            .bias()
            .expect("linear layers have biases");
        let frames = self
            .cond_embedding
            .apply(cond, false)?
            .broadcast_add(pose_bias)?;
        Ok(WindowPrefix {
            frames: first.project(&frames, isa)?,
            history: first.project(&hist, isa)?,
            skip: self.measured_rows(cond)?,
        })
    }

    /// [`Self::forward`] (out of training) from the window's [`WindowPrefix`].
    pub fn forward_with_prefix(
        &self,
        prefix: &WindowPrefix,
        x_t: &Tensor,
        steps: &Tensor,
    ) -> Result<Tensor> {
        let t_len = x_t.dim(0)?;
        let first = &self.lstm.layers[0];
        let isa = Isa::best();
        let x_t = &self.chain_input(x_t)?;
        let e_t = self.step_embedding(steps, false)?.unsqueeze(0)?;
        // W_ih·e_t, which every token's pre-activation adds; with the biases, the step token's
        let w_e = e_t.squeeze(0)?.matmul(&first.w_ih.t()?)?.unsqueeze(0)?;
        let step_token = w_e.broadcast_add(&(&first.b_ih + &first.b_hh)?)?;
        let fused = self.pose_into_lstm.get_or_make(
            |_| true,
            || {
                let w = first
                    .w_ih
                    .matmul(self.pose_embedding.0.weight())
                    .expect("W_ih·W_pose: the layers' shapes fit");
                // its bias is in the prefix (b_pose) and the step token (b_ih + b_hh)
                let rows = w.dim(0).expect("a matrix");
                let zero = Tensor::zeros(rows, w.dtype(), w.device()).expect("a bias of zeros");
                Linear(candle_nn::Linear::new(w, Some(zero)), PackCache::default())
            },
        );
        let pose = fused.apply(x_t, false)?;
        let pre = Tensor::cat(
            &[
                step_token,
                prefix.history.broadcast_add(&w_e)?,
                (&prefix.frames + pose)?.broadcast_add(&w_e)?,
            ],
            0,
        )?;
        let out = self.lstm.forward_from(1, &first.recur(&pre, isa)?, false)?;
        let n = out.dim(0)?;
        let x0 = self
            .pose_final
            .apply(&out.narrow(0, n - t_len, t_len)?, false)?;
        with_rows(x0, prefix.skip.as_ref())
    }

    /// What the network sees of the chain's `x_t`: itself, or zero for a regressor.
    fn chain_input(&self, x_t: &Tensor) -> Result<Tensor> {
        match self.regression_step {
            Some(_) => x_t.zeros_like(),
            None => Ok(x_t.clone()),
        }
    }

    /// The diffusion-step token e_t of each of `steps` (B,) u32 → (B, d) (a regressor's one
    /// token for every step).
    pub fn step_embedding(&self, steps: &Tensor, train: bool) -> Result<Tensor> {
        let steps = match self.regression_step {
            Some(s) => &Tensor::full(s, steps.dims(), steps.device())?,
            None => steps,
        };
        let pe = self.timestep_table.index_select(steps, 0)?;
        self.time_embed.1.apply(
            &candle_nn::ops::silu(&self.time_embed.0.apply(&pe, train)?)?,
            train,
        )
    }

    /// `x_t` (T, B, 151), `cond` (T, B, 178), `history` (H, B, 151), `steps` (B,) u32 → x̂₀ (T, B, 151).
    pub fn forward(
        &self,
        x_t: &Tensor,
        cond: &Tensor,
        history: &Tensor,
        steps: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        let t_len = x_t.dim(0)?;
        let x_t = &self.chain_input(x_t)?;
        let e_t = self.step_embedding(steps, train)?.unsqueeze(0)?;
        let hist = self
            .history_embedding
            .apply(history, train)?
            .broadcast_add(&self.history_token)?
            .broadcast_add(&e_t)?;
        let frames = (self.pose_embedding.apply(x_t, train)?
            + self.cond_embedding.apply(cond, train)?)?
        .broadcast_add(&e_t)?;
        let tokens = Tensor::cat(&[e_t, hist, frames], 0)?;
        let out = self.lstm.forward(&tokens, train)?;
        let n = out.dim(0)?;
        let x0 = self
            .pose_final
            .apply(&out.narrow(0, n - t_len, t_len)?, train)?;
        with_rows(x0, self.measured_rows(cond)?.as_ref())
    }
}

/// The network's x̂₀ plus the sensor skip's measured rows, where it has them.
fn with_rows(x0: Tensor, measured: Option<&Tensor>) -> Result<Tensor> {
    match measured {
        Some(m) => x0 + m,
        None => Ok(x0),
    }
}

/// The sensor skip's map (178 × 151), or `None` without it; an error for local rotations,
/// whose rows are not what the sensors measure.
fn sensor_skip_map(cfg: &PoserConfig, dev: &Device) -> Result<Option<Tensor>> {
    if !cfg.sensor_skip {
        if cfg.limb_fit_skip {
            candle_core::bail!("limb_fit_skip needs sensor_skip");
        }
        return Ok(None);
    }
    if cfg.joint_rotations != JointRotations::RootRelative {
        candle_core::bail!("sensor_skip needs root-relative joint rotations");
    }
    let map = measured_rows_map();
    Ok(Some(Tensor::from_vec(map, (COND_DIM, MOTION_DIM), dev)?))
}

/// Both networks of one model.
pub struct PoserNet {
    pub config: PoserConfig,
    pub estimator: Option<RotationEstimator>,
    pub denoiser: Denoiser,
}

impl PoserNet {
    pub fn new(vb: VarBuilder, cfg: &PoserConfig) -> Result<Self> {
        Ok(PoserNet {
            config: cfg.clone(),
            estimator: if cfg.ablation == Ablation::Full {
                Some(RotationEstimator::new(
                    vb.pp("init_rot_err_estimator"),
                    cfg,
                )?)
            } else {
                None
            },
            denoiser: Denoiser::new(vb.pp("model"), cfg)?,
        })
    }

    /// The 178-d condition `[x_imu | P, P̄ | β]` from `x_imu` (T, B, 132), the canonical layouts
    /// (T, B, 36, point-major X then X̄) and β (T, B, 10). Without the Rotation Estimator the
    /// layouts enter as they are; without UWB or SPL the layout part is zero.
    pub fn condition(
        &self,
        x_imu: &Tensor,
        layout: &Tensor,
        betas: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        let oriented = match &self.estimator {
            Some(est) => {
                let input = Tensor::cat(&[x_imu, layout, betas], D::Minus1)?;
                RotationEstimator::orient(&est.forward(&input, train)?, layout)?
            }
            None if self.config.ablation == Ablation::NoRotationEstimator => layout.clone(),
            None => layout.zeros_like()?,
        };
        Tensor::cat(&[x_imu, &oriented, betas], D::Minus1)
    }

    pub fn device(&self) -> &Device {
        self.denoiser.history_token.device()
    }
}

/// Number of scalar parameters of a model with this configuration.
pub fn parameter_count(cfg: &PoserConfig) -> Result<usize> {
    let vm = candle_nn::VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    PoserNet::new(vb, cfg)?;
    Ok(vm.all_vars().iter().map(|v| v.elem_count()).sum())
}

const _: () = assert!(IMU_DIM + LAYOUT_DIM + BETA_DIM == COND_DIM);

#[cfg(test)]
mod tests;
