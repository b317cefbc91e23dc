//! A multi-layer LSTM (PyTorch semantics and weight names) whose recurrence is one fused candle
//! op with a hand-written backward pass.
//!
//! In training, per layer, the input projection `x·W_ihᵀ` for all time steps is a single large
//! matmul (autograd through ordinary candle ops); the biases and the recurrence then run as one
//! op with its own backward pass ([`recurrence`]). Gate order is PyTorch's: i, f, g, o.
//!
//! Out of training, small batches take the inference path instead: the same input projection,
//! then per step and batch row the [`super::kernels`] step (SIMD `W_hh·h` and the gates in one
//! pass), with no autograd graph and nothing kept for a backward pass.

mod recurrence;

use super::kernels::{Cached, Isa, PackCache, Recurrent, lstm_step, project};
use candle_core::{CpuStorage, Layout, Module, Result, Tensor};
use candle_nn::VarBuilder;
use recurrence::Recurrence;

pub struct LstmLayer {
    pub w_ih: Tensor,
    pub w_hh: Tensor,
    pub b_ih: Tensor,
    pub b_hh: Tensor,
    hidden: usize,
    /// `W_ih` packed for the inference kernel.
    packed_ih: PackCache,
    /// `W_hh` in half precision, for the path that reads it so.
    half_hh: Cached<Vec<u16>>,
}

pub struct Lstm {
    pub layers: Vec<LstmLayer>,
    dropout: f32,
}

impl Lstm {
    /// Loads (or initialises, as PyTorch does: U(−1/√H, 1/√H)) `weight_ih_l{k}`, `weight_hh_l{k}`,
    /// `bias_ih_l{k}`, `bias_hh_l{k}`.
    pub fn new(
        vb: VarBuilder,
        input: usize,
        hidden: usize,
        layers: usize,
        dropout: f32,
    ) -> Result<Self> {
        let k = 1.0 / (hidden as f64).sqrt();
        let init = candle_nn::Init::Uniform { lo: -k, up: k };
        let layers = (0..layers)
            .map(|l| {
                let inp = if l == 0 { input } else { hidden };
                Ok(LstmLayer {
                    w_ih: vb.get_with_hints((4 * hidden, inp), &format!("weight_ih_l{l}"), init)?,
                    w_hh: vb.get_with_hints(
                        (4 * hidden, hidden),
                        &format!("weight_hh_l{l}"),
                        init,
                    )?,
                    b_ih: vb.get_with_hints(4 * hidden, &format!("bias_ih_l{l}"), init)?,
                    b_hh: vb.get_with_hints(4 * hidden, &format!("bias_hh_l{l}"), init)?,
                    hidden,
                    packed_ih: PackCache::default(),
                    half_hh: Cached::default(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Lstm { layers, dropout })
    }

    /// `x`: (T, B, input), time-major, zero initial state. Returns the last layer's h: (T, B, H).
    /// Out of training (`train` false) the result carries no gradient.
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_from(0, x, train)
    }

    /// [`Self::forward`] from layer `first` on, `x` being its input.
    pub fn forward_from(&self, first: usize, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut h = x.clone();
        for (l, layer) in self.layers.iter().enumerate().skip(first) {
            if l > 0 && train && self.dropout > 0.0 {
                h = candle_nn::ops::dropout(&h, self.dropout)?;
            }
            h = if !train && h.dim(1)? <= INFERENCE_MAX_BATCH {
                layer.infer(&h, Isa::best())?
            } else {
                layer.forward(&h)?
            };
        }
        Ok(h)
    }
}

/// Up to this batch the inference path's per-row steps beat one GEMM per step.
const INFERENCE_MAX_BATCH: usize = 4;

/// `x·Wᵀ + bias` over the last dimension of `x` on the projection kernel, `W` packed through
/// `cache`; `None` where the CPU has no such kernel (the caller's candle GEMM runs instead).
pub(crate) fn project_tensor(
    isa: Isa,
    cache: &PackCache,
    w: &Tensor,
    bias: &Tensor,
    x: &Tensor,
) -> Result<Option<Tensor>> {
    if !isa.projects() {
        return Ok(None);
    }
    let (out, inp) = w.dims2()?;
    let x = x.detach().contiguous()?;
    let mut y = vec![0.0f32; x.elem_count() / inp.max(1) * out];
    with_data(w, |w| {
        with_data(bias, |b| {
            with_data(&x, |xv| {
                Ok(project(isa, &cache.get(w, out, inp), b, xv, &mut y))
            })
        })
    })?;
    let mut dims = x.dims().to_vec();
    *dims.last_mut().expect("rank ≥ 1") = out;
    Tensor::from_vec(y, dims, x.device()).map(Some)
}

impl LstmLayer {
    /// `x·W_ihᵀ + b_ih + b_hh` for every step at once: (T, B, in) → (T, B, 4H).
    fn input_projection(&self, x: &Tensor) -> Result<Tensor> {
        let (t, b, inp) = x.dims3()?;
        x.reshape((t * b, inp))?
            .matmul(&self.w_ih.t()?)?
            .broadcast_add(&(&self.b_ih + &self.b_hh)?)?
            .reshape((t, b, 4 * self.hidden))
    }

    /// The training path: the whole layer as one fused op ([`recurrence`]), which projects the
    /// input itself, adds the biases itself and takes `W_hh` and their sum as one `[W_hh | b]`
    /// matrix: the (T·B, 4H) pre-activations are no node of the graph, each of which would cost
    /// the backward pass a zeroed gradient of that size and an add.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.train_forward(x, Isa::best())
    }

    /// [`Self::forward`] with the gate math on `isa`.
    fn train_forward(&self, x: &Tensor, isa: Isa) -> Result<Tensor> {
        let (t, b, inp) = x.dims3()?;
        let x = x.contiguous()?.reshape((t * b, inp))?;
        let bias = (&self.b_ih + &self.b_hh)?.unsqueeze(1)?;
        let w_and_bias = Tensor::cat(&[&self.w_hh, &bias], 1)?;
        x.apply_op3(
            &self.w_ih,
            &w_and_bias,
            Recurrence::new(self.hidden, b, isa),
        )
    }

    /// The inference path on the `isa` kernel: no graph, nothing saved.
    pub fn infer(&self, x: &Tensor, isa: Isa) -> Result<Tensor> {
        self.recur(&self.project(x, isa)?, isa)
    }

    /// The inference path's input projection `x·W_ihᵀ + b_ih + b_hh`: (T, B, in) → (T, B, 4H).
    pub fn project(&self, x: &Tensor, isa: Isa) -> Result<Tensor> {
        let bias = (&self.b_ih + &self.b_hh)?;
        match project_tensor(isa, &self.packed_ih, &self.w_ih, &bias, x)? {
            Some(xp) => Ok(xp),
            None => self.input_projection(x),
        }
    }

    /// The inference path's recurrence over pre-activations `xp` (T, B, 4H) from
    /// [`Self::project`] (or made otherwise): h (T, B, H).
    pub fn recur(&self, xp: &Tensor, isa: Isa) -> Result<Tensor> {
        let (t_len, b, _) = xp.dims3()?;
        let hid = self.hidden;
        let mut out = vec![0.0f32; t_len * b * hid];
        with_data(&xp, |xp| {
            with_data(&self.w_hh, |w| {
                let half = Recurrent::half_on(isa).then(|| self.half_hh.half(w, hid));
                let w = half
                    .as_deref()
                    .map_or(Recurrent::F32(w), |h| Recurrent::F16(h));
                let mut gates = vec![0.0f32; 4 * hid];
                let mut h = vec![0.0f32; b * hid];
                let mut c = vec![0.0f32; b * hid];
                for t in 0..t_len {
                    for i in 0..b {
                        gates.copy_from_slice(&xp[(t * b + i) * 4 * hid..][..4 * hid]);
                        let (hr, cr) = (&mut h[i * hid..][..hid], &mut c[i * hid..][..hid]);
                        lstm_step(isa, w, &mut gates, hr, cr, t == 0);
                        out[(t * b + i) * hid..][..hid].copy_from_slice(hr);
                    }
                }
                Ok(())
            })
        })?;
        Tensor::from_vec(out, (t_len, b, hid), xp.device())
    }
}

impl Module for Lstm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Lstm::forward(self, x, false)
    }
}

pub(super) fn contiguous<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("lstm recurrence: {what} must be contiguous"),
    }
}

/// Runs `f` on a tensor's contiguous f32 data without copying it.
pub(super) fn with_data<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        candle_core::Storage::Cpu(cpu) => f(contiguous(cpu, layout, "tensor")?),
        _ => candle_core::bail!("lstm recurrence runs on the CPU only"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use candle_nn::VarMap;

    /// The same LSTM written with plain candle ops, step by step.
    fn reference(layer: &LstmLayer, x: &Tensor) -> Result<Tensor> {
        let (t, b, _) = x.dims3()?;
        let hid = layer.hidden;
        let mut h = Tensor::zeros((b, hid), DType::F32, &Device::Cpu)?;
        let mut c = h.clone();
        let mut outs = Vec::new();
        for s in 0..t {
            let xs = x.get(s)?;
            let g = (xs.matmul(&layer.w_ih.t()?)? + h.matmul(&layer.w_hh.t()?)?)?
                .broadcast_add(&layer.b_ih)?
                .broadcast_add(&layer.b_hh)?;
            let i = candle_nn::ops::sigmoid(&g.narrow(1, 0, hid)?)?;
            let f = candle_nn::ops::sigmoid(&g.narrow(1, hid, hid)?)?;
            let gg = g.narrow(1, 2 * hid, hid)?.tanh()?;
            let o = candle_nn::ops::sigmoid(&g.narrow(1, 3 * hid, hid)?)?;
            c = ((f * &c)? + (i * gg)?)?;
            h = (o * c.tanh()?)?;
            outs.push(h.clone());
        }
        Tensor::stack(&outs, 0)
    }

    #[test]
    fn inference_path_matches_plain_ops_on_every_kernel() -> Result<()> {
        let dev = Device::Cpu;
        // 19 hidden units: rows and columns that do not fill a SIMD register
        for (b, hid) in [(1usize, 32usize), (2, 19)] {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let lstm = Lstm::new(vb, 5, hid, 2, 0.0)?;
            let x = Tensor::randn(0f32, 1.0, (7, b, 5), &dev)?;
            let plain = reference(&lstm.layers[1], &reference(&lstm.layers[0], &x)?)?;
            // f32 kernels to rounding; half-precision W_hh to its 2⁻¹¹ of each weight
            let tolerance = |isa| if Recurrent::half_on(isa) { 2e-4 } else { 1e-5 };
            for isa in Isa::available() {
                let h = lstm.layers[1].infer(&lstm.layers[0].infer(&x, isa)?, isa)?;
                let diff = (&h - &plain)?.abs()?.max_all()?.to_scalar::<f32>()?;
                assert!(
                    diff < tolerance(isa),
                    "{isa:?}, batch {b}: differs by {diff}"
                );
            }
            let default = lstm.forward(&x, false)?;
            let diff = (&default - &plain)?.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(
                diff < tolerance(Isa::best()),
                "inference forward differs by {diff}"
            );
        }
        Ok(())
    }

    #[test]
    fn fused_forward_and_backward_match_plain_ops() -> Result<()> {
        // three threads: 20 rows run as three parts of the batch, 9 as two, 3 as one
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .expect("a pool");
        pool.install(fused_matches_plain)
    }

    fn fused_matches_plain() -> Result<()> {
        let dev = Device::Cpu;
        for (b, isa) in [3usize, 9, 20]
            .into_iter()
            .flat_map(|b| Isa::available().into_iter().map(move |isa| (b, isa)))
        {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let lstm = Lstm::new(vb, 5, 7, 1, 0.0)?;
            let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (6, b, 5), &dev)?)?;
            let probe = Tensor::randn(0f32, 1.0, (6, b, 7), &dev)?;
            let fused = lstm.layers[0].train_forward(x.as_tensor(), isa)?;
            let plain = reference(&lstm.layers[0], x.as_tensor())?;
            let diff = (&fused - &plain)?.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(diff < 1e-5, "{isa:?}: forward differs by {diff}");
            let g1 = (fused * &probe)?.sum_all()?.backward()?;
            let g2 = (plain * &probe)?.sum_all()?.backward()?;
            let layer = &lstm.layers[0];
            for (name, t) in [
                ("x", x.as_tensor()),
                ("w_ih", &layer.w_ih),
                ("w_hh", &layer.w_hh),
                ("b_ih", &layer.b_ih),
                ("b_hh", &layer.b_hh),
            ] {
                let (a, r) = (g1.get(t).unwrap(), g2.get(t).unwrap());
                let d = (a - r)?.abs()?.max_all()?.to_scalar::<f32>()?;
                let scale = r.abs()?.max_all()?.to_scalar::<f32>()?;
                assert!(
                    d < 1e-4 * scale.max(1.0),
                    "{isa:?}: grad {name} differs by {d}"
                );
            }
        }
        Ok(())
    }
}
