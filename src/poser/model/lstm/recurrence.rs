//! The training path's LSTM layer as one candle op: the input projection `x·W_ihᵀ` as one GEMM
//! straight into the gates, then per step one `h·W_hhᵀ` GEMM and the gate math in place, keeping
//! the gates and cell states for the backward pass (BPTT), which runs one GEMM per step for `∂h`,
//! a single GEMM over all steps for `∂W_hh`, and one each for `∂x` and `∂W_ih`. The (T·B, 4H)
//! pre-activations are never a tensor of the graph: their gradient is not zero-filled, summed
//! into, nor copied, which for the compact denoiser is 52 MB a layer each way.

use super::{contiguous, with_data};
use crate::poser::model::kernels::{Isa, Packed, project_add, sigmoid, tanh};
use candle_core::{CpuStorage, CustomOp3, Device, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// The rows of the batch each thread takes through every step of the recurrence: the sequences
/// are independent, so the threads never wait for one another inside a layer (a GEMM per step
/// split across them, then the gate math, waited twice a step, 200 steps a window).
fn batch_parts(batch: usize) -> Vec<std::ops::Range<usize>> {
    let n = rayon::current_num_threads()
        .min(batch.div_ceil(ROWS_PER_JOB))
        .max(1);
    (0..n).map(|p| p * batch / n..(p + 1) * batch / n).collect()
}

/// A (T, B, `width`) array as each part's rows, step by step: `out[part][t]`.
fn per_part<'a>(
    data: &'a mut [f32],
    width: usize,
    batch: usize,
    parts: &[std::ops::Range<usize>],
) -> Vec<Vec<&'a mut [f32]>> {
    let mut out: Vec<Vec<&mut [f32]>> = parts.iter().map(|_| Vec::new()).collect();
    for step in data.chunks_exact_mut(batch * width) {
        let mut rest = step;
        for (part, rows) in out.iter_mut().zip(parts) {
            let (mine, tail) = rest.split_at_mut(rows.len() * width);
            part.push(mine);
            rest = tail;
        }
    }
    out
}

/// Row-major view of a matrix for [`gemm_into`]: element (r, c) at `ptr[r·rs + c·cs]`.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    rs: isize,
    cs: isize,
}

impl<'a> Mat<'a> {
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            rs: cols as isize,
            cs: 1,
        }
    }
    fn at(&self, r: usize, c: usize) -> f32 {
        self.data[r * self.rs as usize + c * self.cs as usize]
    }
    fn t(self) -> Self {
        Mat {
            data: self.data,
            rs: self.cs,
            cs: self.rs,
        }
    }
}

/// Whether a GEMM runs on the pool's threads (one over every row of a layer, where it is worth
/// it) or on the calling one (inside one thread's part of the batch).
#[derive(Clone, Copy, PartialEq)]
enum Threads {
    Pool,
    Caller,
}

/// `dst (m×n, row-major) = [dst +] a (m×k) · b (k×n)`.
fn gemm_into(
    dst: &mut [f32],
    a: Mat,
    b: Mat,
    (m, n, k): (usize, usize, usize),
    accumulate: bool,
    threads: Threads,
) {
    let pool = rayon::current_num_threads();
    let par = if threads == Threads::Pool && pool > 1 && m * n * k > 1 << 20 {
        gemm::Parallelism::Rayon(pool)
    } else {
        gemm::Parallelism::None
    };
    assert!(dst.len() >= m * n);
    let reach = |x: Mat, r: usize, c: usize| {
        (r.saturating_sub(1) as isize * x.rs + c.saturating_sub(1) as isize * x.cs) as usize
    };
    assert!(reach(a, m, k) < a.data.len() && reach(b, k, n) < b.data.len());
    // SAFETY: the asserts above bound every element the dimensions and strides address.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs,
            a.rs,
            b.data.as_ptr(),
            b.cs,
            b.rs,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        )
    }
}

/// A step's product with the recurrent weights, `y (rows × out) [+]= x (rows × in) · Mᵀ` for a
/// view `M` (out × in) of `[W_hh | b]`: on the projection kernel with `M` packed once a pass where
/// the path has one (a GEMM call packs it again every step), else a GEMM on the calling thread.
struct StepProduct<'a> {
    m: Mat<'a>,
    out: usize,
    inp: usize,
    isa: Isa,
    packed: Option<Packed>,
}

impl<'a> StepProduct<'a> {
    fn new(isa: Isa, m: Mat<'a>, out: usize, inp: usize) -> Self {
        let packed = isa
            .projects()
            .then(|| Packed::from_fn(out, inp, |o, i| m.at(o, i)));
        StepProduct {
            m,
            out,
            inp,
            isa,
            packed,
        }
    }

    fn apply(&self, x: &[f32], y: &mut [f32], accumulate: bool) {
        match &self.packed {
            Some(p) => {
                if !accumulate {
                    y.fill(0.0);
                }
                project_add(self.isa, p, x, y)
            }
            None => {
                let shape = (x.len() / self.inp, self.out, self.inp);
                let x = Mat::rows(x, self.inp);
                gemm_into(y, x, self.m.t(), shape, accumulate, Threads::Caller)
            }
        }
    }
}

/// What the forward pass keeps for the backward pass: cell states (T, B, H) and gate
/// activations (T, B, 4H).
#[derive(Default)]
struct Saved {
    c: Vec<f32>,
    gates: Vec<f32>,
}

/// The fused layer: input x (T·B, in) and `W_ih` (4H, in) contiguous, `[W_hh | b]` (4H, H + 1)
/// with `b = b_ih + b_hh`; output h (T, B, H).
pub(super) struct Recurrence {
    hidden: usize,
    batch: usize,
    /// The instruction set the gate math is compiled for.
    isa: Isa,
    saved: std::sync::Mutex<Saved>,
}

impl Recurrence {
    /// The op for `hidden` units and `batch` sequences, its gate math on `isa`.
    pub(super) fn new(hidden: usize, batch: usize, isa: Isa) -> Recurrence {
        Recurrence {
            hidden,
            batch,
            isa,
            saved: Default::default(),
        }
    }
}

/// One row's gate activations (i, f, g, o: 4H), its cell state and the previous one, at a step.
struct CellState<'a> {
    gates: &'a [f32],
    c: &'a [f32],
    c_prev: Option<&'a [f32]>,
}

/// The forward gate math of one row at one step, in place: `g` (4H) from pre-activations to
/// activations, then `c = f·c_prev + i·g` and `h = o·tanh(c)`.
#[inline(always)]
fn cell_forward_lanes(g: &mut [f32], c_prev: Option<&[f32]>, c: &mut [f32], h: &mut [f32]) {
    let hid = h.len();
    let (gi, rest) = g.split_at_mut(hid);
    let (gf, rest) = rest.split_at_mut(hid);
    let (gg, go) = rest.split_at_mut(hid);
    for j in 0..hid {
        gi[j] = sigmoid(gi[j]);
        gf[j] = sigmoid(gf[j]);
        gg[j] = tanh(gg[j]);
        go[j] = sigmoid(go[j]);
    }
    match c_prev {
        Some(p) => {
            for j in 0..hid {
                c[j] = gf[j] * p[j] + gi[j] * gg[j];
            }
        }
        None => {
            for j in 0..hid {
                c[j] = gi[j] * gg[j];
            }
        }
    }
    for j in 0..hid {
        h[j] = go[j] * tanh(c[j]);
    }
}

/// The backward gate math of one row at one step: from `∂h` (the output's and the next step's
/// `dh_next`) and the next step's `dc_next`, the gates' gradient `dg` (4H); `dc_next` becomes
/// this step's.
#[inline(always)]
fn cell_backward_lanes(
    cell: &CellState,
    dh_out: &[f32],
    dh_next: &[f32],
    dc_next: &mut [f32],
    dg: &mut [f32],
) {
    let hid = cell.c.len();
    // four gate slices and no branch in the loop, so that it vectorises
    let (gi, rest) = cell.gates.split_at(hid);
    let (gf, rest) = rest.split_at(hid);
    let (gg, go) = rest.split_at(hid);
    let (dgi, rest) = dg.split_at_mut(hid);
    let (dgf, rest) = rest.split_at_mut(hid);
    let (dgg, dgo) = rest.split_at_mut(hid);
    // the first step has no previous cell: its forget gate's gradient is zero
    let (c_prev, has_prev) = match cell.c_prev {
        Some(p) => (p, 1.0),
        None => (cell.c, 0.0),
    };
    let (c, c_prev) = (&cell.c[..hid], &c_prev[..hid]);
    let (dh_out, dh_next, dc_next) = (&dh_out[..hid], &dh_next[..hid], &mut dc_next[..hid]);
    for j in 0..hid {
        let (ig, fg, g, og) = (gi[j], gf[j], gg[j], go[j]);
        let dh = dh_out[j] + dh_next[j];
        let tc = tanh(c[j]);
        let dc = dh * og * (1.0 - tc * tc) + dc_next[j];
        dgi[j] = dc * g * ig * (1.0 - ig);
        dgf[j] = dc * c_prev[j] * has_prev * fg * (1.0 - fg);
        dgg[j] = dc * ig * (1.0 - g * g);
        dgo[j] = dh * tc * og * (1.0 - og);
        dc_next[j] = dc * fg;
    }
}

/// [`cell_forward_lanes`] on `isa`: compiled for AVX2 + FMA where the CPU has it.
fn cell_forward(isa: Isa, g: &mut [f32], c_prev: Option<&[f32]>, c: &mut [f32], h: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if isa != Isa::Portable {
        // SAFETY: a path other than the portable one means the CPU has AVX2 and FMA.
        return unsafe { x86::cell_forward(g, c_prev, c, h) };
    }
    let _ = isa;
    cell_forward_lanes(g, c_prev, c, h)
}

/// [`cell_backward_lanes`] on `isa`.
fn cell_backward(
    isa: Isa,
    cell: &CellState,
    dh_out: &[f32],
    dh_next: &[f32],
    dc_next: &mut [f32],
    dg: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if isa != Isa::Portable {
        // SAFETY: as above.
        return unsafe { x86::cell_backward(cell, dh_out, dh_next, dc_next, dg) };
    }
    let _ = isa;
    cell_backward_lanes(cell, dh_out, dh_next, dc_next, dg)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::CellState;

    #[target_feature(enable = "avx2,fma")]
    pub fn cell_forward(g: &mut [f32], c_prev: Option<&[f32]>, c: &mut [f32], h: &mut [f32]) {
        super::cell_forward_lanes(g, c_prev, c, h)
    }

    #[target_feature(enable = "avx2,fma")]
    pub fn cell_backward(
        cell: &CellState,
        dh_out: &[f32],
        dh_next: &[f32],
        dc_next: &mut [f32],
        dg: &mut [f32],
    ) {
        super::cell_backward_lanes(cell, dh_out, dh_next, dc_next, dg)
    }
}

/// The fewest batch rows a thread takes through the time loop: fewer are not worth a thread.
const ROWS_PER_JOB: usize = 8;

impl Recurrence {
    /// BPTT through the time loop: `∂L/∂gates` (T, B, 4H) and its sum over all rows (the
    /// bias's gradient) from the output's gradient `grad`
    /// (T, B, H), `[W_hh | b]` as `wb` and the forward pass's `saved` state; each thread takes
    /// its rows of the batch through every step, as forward.
    fn gates_backward(
        &self,
        saved: &Saved,
        wb: &[f32],
        grad: &[f32],
        t_len: usize,
    ) -> (Vec<f32>, Vec<f32>) {
        let (hid, b) = (self.hidden, self.batch);
        let g4 = 4 * hid;
        let (c, gates) = (&saved.c, &saved.gates);
        let w = Mat {
            data: wb,
            rs: hid as isize + 1,
            cs: 1,
        };
        // ∂h_{t−1} = ∂gates_t · W_hh: the product with M = W_hhᵀ
        let product = StepProduct::new(self.isa, w.t(), hid, g4);
        let mut dgates = vec![0.0f32; t_len * b * g4];
        let parts = batch_parts(b);
        let dgates_of = per_part(&mut dgates, g4, b, &parts);
        let db = dgates_of
            .into_par_iter()
            .zip(parts.par_iter())
            .map(|(mut dgates, rows)| {
                let mut db = vec![0.0f32; g4];
                let mut dh_next = vec![0.0f32; rows.len() * hid];
                let mut dc_next = vec![0.0f32; rows.len() * hid];
                for t in (0..t_len).rev() {
                    let dg = &mut *dgates[t];
                    let next = dh_next
                        .chunks_exact_mut(hid)
                        .zip(dc_next.chunks_exact_mut(hid));
                    for ((i, dgi), (dh_n, dc_n)) in
                        rows.clone().zip(dg.chunks_exact_mut(g4)).zip(next)
                    {
                        let base = (t * b + i) * hid;
                        let cell = CellState {
                            gates: &gates[(t * b + i) * g4..][..g4],
                            c: &c[base..][..hid],
                            c_prev: (t > 0).then(|| &c[base - b * hid..][..hid]),
                        };
                        cell_backward(self.isa, &cell, &grad[base..][..hid], dh_n, dc_n, dgi);
                        db.iter_mut().zip(&*dgi).for_each(|(s, d)| *s += d);
                    }
                    product.apply(dg, &mut dh_next, false);
                }
                db
            })
            .reduce(
                || vec![0.0f32; g4],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                    a
                },
            );
        (dgates, db)
    }
}

impl CustomOp3 for Recurrence {
    fn name(&self) -> &'static str {
        "lstm-recurrence"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (rows, inp) = l1.shape().dims2()?;
        let (hid, b) = (self.hidden, self.batch);
        let g4 = 4 * hid;
        if l2.shape().dims2()? != (g4, inp) || l3.shape().dims2()? != (g4, hid + 1) || rows % b != 0
        {
            candle_core::bail!(
                "lstm recurrence: shapes {:?}, {:?} and {:?} for hidden {hid}, batch {b}",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let t_len = rows / b;
        let x = contiguous(s1, l1, "input")?;
        let w_ih = contiguous(s2, l2, "w_ih")?;
        let wb = contiguous(s3, l3, "[w_hh | b]")?;
        // W_hh as the first H columns of each row of [W_hh | b]
        let w_hh = Mat {
            data: wb,
            rs: hid as isize + 1,
            cs: 1,
        };
        let mut h = vec![0.0f32; t_len * b * hid];
        let mut c = vec![0.0f32; t_len * b * hid];
        // pre-activations x·W_ihᵀ + b, turned into activations in place
        let mut gates = vec![0.0f32; rows * g4];
        let w_ih = Mat::rows(w_ih, inp).t();
        let all = (rows, g4, inp);
        gemm_into(
            &mut gates,
            Mat::rows(x, inp),
            w_ih,
            all,
            false,
            Threads::Pool,
        );
        let bias: Vec<f32> = wb.chunks_exact(hid + 1).map(|w| w[hid]).collect();
        let product = StepProduct::new(self.isa, w_hh, g4, hid);
        let parts = batch_parts(b);
        let gates_of = per_part(&mut gates, g4, b, &parts);
        let h_of = per_part(&mut h, hid, b, &parts);
        let c_of = per_part(&mut c, hid, b, &parts);
        let isa = self.isa;
        gates_of
            .into_par_iter()
            .zip(h_of)
            .zip(c_of)
            .for_each(|((mut gates, mut h), mut c)| {
                for t in 0..t_len {
                    let (h_done, h_rest) = h.split_at_mut(t);
                    let (c_done, c_rest) = c.split_at_mut(t);
                    let (g, h_now, c_now) = (&mut *gates[t], &mut *h_rest[0], &mut *c_rest[0]);
                    let c_prev = c_done.last().map(|p| &**p);
                    // the bias here, on each thread's rows while they are in cache
                    for row in g.chunks_exact_mut(g4) {
                        row.iter_mut().zip(&bias).for_each(|(g, b)| *g += b);
                    }
                    if let Some(h_prev) = h_done.last() {
                        product.apply(h_prev, g, true);
                    }
                    for (i, ((gr, hr), cr)) in g
                        .chunks_exact_mut(g4)
                        .zip(h_now.chunks_exact_mut(hid))
                        .zip(c_now.chunks_exact_mut(hid))
                        .enumerate()
                    {
                        cell_forward(isa, gr, c_prev.map(|p| &p[i * hid..][..hid]), cr, hr);
                    }
                }
            });
        *self.saved.lock().expect("lstm state") = Saved { c, gates };
        Ok((CpuStorage::F32(h), Shape::from((t_len, b, hid))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w_ih: &Tensor,
        w_and_bias: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (t_len, b, hid) = res.dims3()?;
        let g4 = 4 * hid;
        let saved = self.saved.lock().expect("lstm state");
        if saved.c.len() != t_len * b * hid {
            candle_core::bail!("lstm recurrence: backward without a saved forward pass");
        }
        let (dgates, db) = with_data(w_and_bias, |wb| {
            with_data(grad_res, |grad| {
                Ok(self.gates_backward(&saved, wb, grad, t_len))
            })
        })?;
        let mut dw = vec![0.0f32; g4 * hid];
        // ∂W_hh = Σ_t ∂gates_tᵀ · h_{t−1}: one (4H × (T−1)B) · ((T−1)B × H) GEMM
        if t_len > 1 {
            let n = (t_len - 1) * b;
            with_data(res, |h| {
                gemm_into(
                    &mut dw,
                    Mat::rows(&dgates[b * g4..], g4).t(),
                    Mat::rows(&h[..n * hid], hid),
                    (g4, hid, n),
                    false,
                    Threads::Pool,
                );
                Ok(())
            })?;
        }
        // [∂W_hh | ∂b]
        let mut dwb = vec![0.0f32; g4 * (hid + 1)];
        for ((out, dw_row), d) in dwb
            .chunks_exact_mut(hid + 1)
            .zip(dw.chunks_exact(hid))
            .zip(db)
        {
            out[..hid].copy_from_slice(dw_row);
            out[hid] = d;
        }
        // ∂x = ∂gates · W_ih and ∂W_ih = ∂gatesᵀ · x, over every row at once
        let (rows, inp) = x.dims2()?;
        let mut dx = vec![0.0f32; rows * inp];
        let mut dw_ih = vec![0.0f32; g4 * inp];
        let dg = Mat::rows(&dgates, g4);
        with_data(w_ih, |w| {
            let shape = (rows, inp, g4);
            gemm_into(&mut dx, dg, Mat::rows(w, inp), shape, false, Threads::Pool);
            Ok(())
        })?;
        with_data(x, |xv| {
            let shape = (g4, inp, rows);
            gemm_into(
                &mut dw_ih,
                dg.t(),
                Mat::rows(xv, inp),
                shape,
                false,
                Threads::Pool,
            );
            Ok(())
        })?;
        let dev = Device::Cpu;
        Ok((
            Some(Tensor::from_vec(dx, (rows, inp), &dev)?),
            Some(Tensor::from_vec(dw_ih, (g4, inp), &dev)?),
            Some(Tensor::from_vec(dwb, (g4, hid + 1), &dev)?),
        ))
    }
}
