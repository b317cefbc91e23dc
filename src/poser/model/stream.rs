//! The poser's networks one frame at a time, for the online driver. Both networks are causal
//! LSTMs, so a window's output for frame i depends only on its inputs up to i: carrying each
//! LSTM's state from frame to frame gives, for one new frame, exactly the row a whole-window
//! pass gives it, at the cost of one token instead of the window's.
//!
//! The weights are copied once into plain rows that the batch-1 kernels read in place
//! ([`kernels::matvec`], [`kernels::lstm_step`]); the tests check every output against the
//! candle forward passes of [`super::networks`].

use super::config::{Ablation, COND_DIM, ESTIMATOR_OUT, IMU_DIM, MOTION_DIM};
use super::features::add_measured_rows;
use super::kernels::{self, Isa};
use super::lstm::Lstm;
use super::networks::{BETA_DIM, LAYOUT_DIM, Linear, PoserNet};
use crate::body::rotation::rot6d_to_mat3;
use crate::body::sensors::NUM_SENSORS;
use candle_core::{Result, Tensor};
use glam::Vec3;

fn values(t: &Tensor) -> Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

/// A dense layer as plain rows: `y = W·x + b`.
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Dense {
    fn new(l: &Linear) -> Result<Dense> {
        let b = match l.0.bias() {
            Some(b) => values(b)?,
            None => vec![0.0; l.0.weight().dim(0)?],
        };
        Ok(Dense {
            w: values(l.0.weight())?,
            b,
        })
    }

    fn apply(&self, isa: Isa, x: &[f32], y: &mut [f32]) {
        y.copy_from_slice(&self.b);
        kernels::matvec(isa, &self.w, x, y);
    }
}

/// A multi-layer LSTM's weights as plain rows (biases summed, as the projection adds them).
struct LstmRows {
    /// Per layer: W_ih, W_hh, b_ih + b_hh.
    layers: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)>,
    /// Per layer, W_hh in half precision where the best path reads it so.
    half: Option<Vec<Vec<u16>>>,
    hidden: usize,
}

/// The carried state of a [`LstmRows`] at batch 1: h and c of every layer, and the buffers a
/// step works in (a step allocates nothing).
#[derive(Clone, Debug)]
pub struct LstmState {
    h: Vec<f32>,
    c: Vec<f32>,
    started: bool,
    /// The next token (the caller writes it, see [`LstmState::input`]), then each layer's input.
    input: Vec<f32>,
    gates: Vec<f32>,
}

impl LstmState {
    /// The next token's buffer, `n` wide, for the caller to fill before a step.
    fn input(&mut self, n: usize) -> &mut [f32] {
        self.input.resize(n, 0.0);
        &mut self.input
    }
}

impl LstmRows {
    fn new(lstm: &Lstm) -> Result<LstmRows> {
        let layers = lstm
            .layers
            .iter()
            .map(|l| {
                Ok((
                    values(&l.w_ih)?,
                    values(&l.w_hh)?,
                    values(&(&l.b_ih + &l.b_hh)?)?,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        let hidden = lstm.layers.first().map_or(0, |l| l.w_hh.dims()[1]);
        let half = kernels::Recurrent::half_on(Isa::best()).then(|| {
            layers
                .iter()
                .map(|(_, w_hh, _)| kernels::to_half(w_hh, hidden))
                .collect()
        });
        Ok(LstmRows {
            layers,
            half,
            hidden,
        })
    }

    fn state(&self) -> LstmState {
        let n = self.layers.len() * self.hidden;
        LstmState {
            h: vec![0.0; n],
            c: vec![0.0; n],
            started: false,
            input: Vec::with_capacity(self.hidden),
            gates: vec![0.0; 4 * self.hidden],
        }
    }

    /// The token in `st.input` through every layer; returns the last layer's h.
    fn step<'s>(&self, isa: Isa, st: &'s mut LstmState) -> &'s [f32] {
        let hid = self.hidden;
        for (l, (w_ih, w_hh, b)) in self.layers.iter().enumerate() {
            st.gates.copy_from_slice(b);
            kernels::matvec(isa, w_ih, &st.input, &mut st.gates);
            let (h, c) = (&mut st.h[l * hid..][..hid], &mut st.c[l * hid..][..hid]);
            let w_hh = match &self.half {
                Some(half) if kernels::Recurrent::half_on(isa) => kernels::Recurrent::F16(&half[l]),
                _ => kernels::Recurrent::F32(w_hh),
            };
            kernels::lstm_step(isa, w_hh, &mut st.gates, h, c, !st.started);
            st.input.clear();
            st.input.extend_from_slice(h);
        }
        st.started = true;
        &st.h[(self.layers.len() - 1) * hid..]
    }
}

/// The condition of one frame: the Rotation Estimator carried from frame to frame.
struct EstimatorRows {
    linear1: Dense,
    rnn: LstmRows,
    linear2: Dense,
}

/// The denoiser one token at a time.
struct DenoiserRows {
    pose_embedding: Dense,
    cond_embedding: Dense,
    history_embedding: Dense,
    lstm: LstmRows,
    pose_final: Dense,
    history_token: Vec<f32>,
    latent: usize,
    /// A regressor's: x_t enters as zero ([`super::networks::Denoiser`]'s `regression_step`).
    regression: bool,
    /// [`super::PoserConfig::sensor_skip`]: the measured rows are added to x̂₀.
    sensor_skip: bool,
}

/// Both networks of a model, one frame at a time.
pub struct FrameNet {
    estimator: Option<EstimatorRows>,
    /// Without the Rotation Estimator: whether the layouts enter as they are (else as zeros).
    raw_layout: bool,
    denoiser: DenoiserRows,
    isa: Isa,
}

/// One frame's condition, kept with its embedding for every diffusion step.
pub struct FrameCondition {
    /// `[x_imu | P, P̄ | β]` (178).
    pub cond: Vec<f32>,
    embedded: Vec<f32>,
}

impl FrameCondition {
    /// The Rotation Estimator's oriented layout P (pelvis-relative, world axes).
    pub fn oriented(&self) -> [Vec3; NUM_SENSORS] {
        let p = &self.cond[IMU_DIM..];
        std::array::from_fn(|s| Vec3::new(p[s], p[12 + s], p[24 + s]))
    }
}

impl FrameNet {
    pub fn new(net: &PoserNet) -> Result<FrameNet> {
        let d = &net.denoiser;
        Ok(FrameNet {
            estimator: match &net.estimator {
                Some(e) => Some(EstimatorRows {
                    linear1: Dense::new(&e.linear1)?,
                    rnn: LstmRows::new(&e.rnn)?,
                    linear2: Dense::new(&e.linear2)?,
                }),
                None => None,
            },
            raw_layout: net.config.ablation == Ablation::NoRotationEstimator,
            denoiser: DenoiserRows {
                pose_embedding: Dense::new(&d.pose_embedding)?,
                cond_embedding: Dense::new(&d.cond_embedding)?,
                history_embedding: Dense::new(&d.history_embedding)?,
                lstm: LstmRows::new(&d.lstm)?,
                pose_final: Dense::new(&d.pose_final)?,
                history_token: values(&d.history_token)?,
                latent: net.config.latent,
                regression: d.regression_step.is_some(),
                sensor_skip: net.config.sensor_skip,
            },
            isa: Isa::best(),
        })
    }

    /// A fresh Rotation Estimator state (a window's first frame).
    pub fn estimator_state(&self) -> Option<LstmState> {
        self.estimator.as_ref().map(|e| e.rnn.state())
    }

    /// The condition of the next frame of a window (`PoserNet::condition`'s row for it), from
    /// its IMU features (132) and canonical layouts (36), advancing the estimator's `state`.
    pub fn condition(
        &self,
        x_imu: &[f32],
        layout: &[f32],
        state: Option<&mut LstmState>,
    ) -> FrameCondition {
        let mut cond = vec![0.0f32; COND_DIM];
        cond[..IMU_DIM].copy_from_slice(x_imu);
        match (&self.estimator, state) {
            (Some(e), Some(st)) => {
                let mut input = cond.clone();
                input[IMU_DIM..IMU_DIM + LAYOUT_DIM].copy_from_slice(layout);
                let hidden = st.input(e.linear1.b.len());
                e.linear1.apply(self.isa, &input, hidden);
                hidden.iter_mut().for_each(|v| *v = v.max(0.0));
                let h = e.rnn.step(self.isa, st);
                let mut out = [0.0f32; ESTIMATOR_OUT];
                e.linear2.apply(self.isa, h, &mut out);
                orient(&out, layout, &mut cond[IMU_DIM..IMU_DIM + LAYOUT_DIM]);
            }
            _ if self.raw_layout => cond[IMU_DIM..IMU_DIM + LAYOUT_DIM].copy_from_slice(layout),
            _ => {}
        }
        let mut embedded = vec![0.0f32; self.denoiser.latent];
        self.denoiser
            .cond_embedding
            .apply(self.isa, &cond, &mut embedded);
        FrameCondition { cond, embedded }
    }

    /// The denoiser's state at diffusion-step token `e_t` (`step_embedding`'s row) after the
    /// history (H × 151, anchored as the window's): the state a window's first frame starts from.
    pub fn start(&self, e_t: &[f32], history: &[f32]) -> LstmState {
        let d = &self.denoiser;
        let mut st = d.lstm.state();
        st.input(d.latent).copy_from_slice(e_t);
        d.lstm.step(self.isa, &mut st);
        for row in history.chunks_exact(MOTION_DIM) {
            let token = st.input(d.latent);
            d.history_embedding.apply(self.isa, row, token);
            for ((t, h), e) in token.iter_mut().zip(&d.history_token).zip(e_t) {
                *t += h + e;
            }
            d.lstm.step(self.isa, &mut st);
        }
        st
    }

    /// x̂₀ of the next frame from its noisy row `x_t` at the step whose token is `e_t`,
    /// advancing that step's `state` by the frame.
    pub fn predict_x0(
        &self,
        state: &mut LstmState,
        e_t: &[f32],
        x_t: &[f32],
        cond: &FrameCondition,
        x0: &mut [f32],
    ) {
        let d = &self.denoiser;
        let token = state.input(d.latent);
        let x_t = if d.regression {
            &[0.0; MOTION_DIM][..]
        } else {
            x_t
        };
        d.pose_embedding.apply(self.isa, x_t, token);
        for ((t, c), e) in token.iter_mut().zip(&cond.embedded).zip(e_t) {
            *t += c + e;
        }
        let h = d.lstm.step(self.isa, state);
        d.pose_final.apply(self.isa, h, x0);
        if d.sensor_skip {
            add_measured_rows(&cond.cond, x0);
        }
    }
}

/// `RotationEstimator::orient` for one frame: `P = R·Xᵀ + E`, `P̄ = R·X̄ᵀ + E` from the
/// estimator's output (6D rotation, 3 × 6 residuals) and the canonical layouts (12 points),
/// written coordinate-major (3 × 12).
fn orient(out: &[f32; ESTIMATOR_OUT], layout: &[f32], dst: &mut [f32]) {
    let r = rot6d_to_mat3(&out[..6]);
    for (p, point) in layout.chunks_exact(3).enumerate() {
        let v = r * Vec3::new(point[0], point[1], point[2]);
        let s = p % NUM_SENSORS;
        for (c, value) in v.to_array().into_iter().enumerate() {
            dst[c * 12 + p] = value + out[6 + c * NUM_SENSORS + s];
        }
    }
}

const _: () = assert!(IMU_DIM + LAYOUT_DIM + BETA_DIM == COND_DIM);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poser::model::config::PoserConfig;
    use candle_core::{D, DType, Device};
    use candle_nn::VarBuilder;

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    fn net(ablation: Ablation) -> Result<PoserNet> {
        net_of(PoserConfig::tiny().with_ablation(ablation))
    }

    fn net_of(cfg: PoserConfig) -> Result<PoserNet> {
        let vm = candle_nn::VarMap::new();
        PoserNet::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), &cfg)
    }

    /// A window's inputs: x_imu (T, 1, 132), layouts (T, 1, 36).
    fn inputs(t: usize) -> Result<(Tensor, Tensor)> {
        let dev = Device::Cpu;
        Ok((
            Tensor::randn(0f32, 1.0, (t, 1, IMU_DIM), &dev)?,
            Tensor::randn(0f32, 0.3, (t, 1, LAYOUT_DIM), &dev)?,
        ))
    }

    #[test]
    fn frame_by_frame_conditions_match_the_window_pass() -> Result<()> {
        let t = 9;
        for ablation in [
            Ablation::Full,
            Ablation::NoRotationEstimator,
            Ablation::NoSpl,
        ] {
            let net = net(ablation)?;
            let (x_imu, layout) = inputs(t)?;
            let betas = Tensor::zeros((t, 1, BETA_DIM), DType::F32, &Device::Cpu)?;
            let want = net
                .condition(&x_imu, &layout, &betas, false)?
                .flatten_to(1)?
                .to_vec2::<f32>()?;
            let frames = FrameNet::new(&net)?;
            let mut st = frames.estimator_state();
            let (xi, la) = (
                x_imu.flatten_to(1)?.to_vec2::<f32>()?,
                layout.flatten_to(1)?.to_vec2::<f32>()?,
            );
            for f in 0..t {
                let got = frames.condition(&xi[f], &la[f], st.as_mut());
                assert!(
                    max_diff(&got.cond, &want[f]) < 1e-4,
                    "{ablation:?} frame {f}"
                );
            }
        }
        Ok(())
    }

    #[test]
    fn frame_by_frame_denoising_matches_the_window_pass() -> Result<()> {
        frame_by_frame_denoising_matches_the_window_pass_of(net(Ablation::Full)?)?;
        // with the sensor skip, both paths add the same measured rows
        frame_by_frame_denoising_matches_the_window_pass_of(net_of(PoserConfig {
            joint_rotations: crate::poser::model::config::JointRotations::RootRelative,
            sensor_skip: true,
            ..PoserConfig::tiny()
        })?)
    }

    fn frame_by_frame_denoising_matches_the_window_pass_of(net: PoserNet) -> Result<()> {
        let dev = Device::Cpu;
        let cfg = &net.config;
        let t = 7;
        let (x_imu, layout) = inputs(t)?;
        let betas = Tensor::zeros((t, 1, BETA_DIM), DType::F32, &dev)?;
        let cond = net.condition(&x_imu, &layout, &betas, false)?;
        let x_t = Tensor::randn(0f32, 1.0, (t, 1, MOTION_DIM), &dev)?;
        let history = Tensor::randn(0f32, 0.5, (cfg.history, 1, MOTION_DIM), &dev)?;
        let frames = FrameNet::new(&net)?;
        let (xi, la) = (
            x_imu.flatten_to(1)?.to_vec2::<f32>()?,
            layout.flatten_to(1)?.to_vec2::<f32>()?,
        );
        let rows = x_t.flatten_to(1)?.to_vec2::<f32>()?;
        for step in [0u32, 3, 9] {
            let steps = Tensor::new(&[step], &dev)?;
            let want = net.denoiser.forward(&x_t, &cond, &history, &steps, false)?;
            let want = want.flatten_to(1)?.to_vec2::<f32>()?;
            let e_t = values(&net.denoiser.step_embedding(&steps, false)?)?;
            let mut state = frames.start(&e_t, &values(&history)?);
            let mut est = frames.estimator_state();
            for f in 0..t {
                let c = frames.condition(&xi[f], &la[f], est.as_mut());
                let mut x0 = vec![0.0f32; MOTION_DIM];
                frames.predict_x0(&mut state, &e_t, &rows[f], &c, &mut x0);
                assert!(max_diff(&x0, &want[f]) < 1e-4, "step {step} frame {f}");
            }
        }
        // the oriented layout is the condition's layout part
        let c = frames.condition(&xi[0], &la[0], frames.estimator_state().as_mut());
        let p = cond
            .narrow(D::Minus1, IMU_DIM, LAYOUT_DIM)?
            .flatten_to(1)?
            .to_vec2::<f32>()?;
        assert!((c.oriented()[2].y - p[0][12 + 2]).abs() < 1e-5);
        Ok(())
    }
}
