//! The hand-written inference kernels of the LSTMs, at the speed of the CPU's SIMD units:
//!
//! * [`lstm_step`]: one batch-1 recurrence step, `W_hh·h` and the fused gate math. Candle's
//!   matmul hands a 1-row product to a GEMM that repacks W every step; here W is read in place,
//!   row by row, four rows against the same `h` at once, and the gates are computed in the same
//!   pass over cache-hot data. At batch 1 this step is bound by streaming W_hh from L2.
//! * [`project`]: the input projection `x·W_ihᵀ + b` of every step of a window at once, a GEMM
//!   whose W is packed (32 outputs × k, k-major: an L1-sized block) so a 12-row × 32-column
//!   tile of results stays in registers (AVX-512). The gemm crate that candle uses has no
//!   AVX-512 kernel on stable Rust; on other paths candle's GEMM runs instead.
//!
//! The instruction set is chosen once at run time: AVX-512F (intrinsics), else AVX2 + FMA
//! (intrinsics for the products, the portable gate math compiled for it), else the portable path (plain Rust in fixed-width lanes,
//! which the compiler turns into SSE or NEON code). Set
//! `ULTRAPOSE_KERNEL=portable` (or `avx2`) to force a lower path; the tests run every path the
//! machine has against plain candle ops.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// An instruction-set path of the kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
    Portable,
}

impl Isa {
    /// Every path this CPU can run, fastest first.
    pub fn available() -> Vec<Isa> {
        let mut out = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                out.push(Isa::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                out.push(Isa::Avx2);
            }
        }
        out.push(Isa::Portable);
        out
    }

    /// The fastest available path, or the one `ULTRAPOSE_KERNEL` asks for when this CPU has it.
    pub fn best() -> Isa {
        static BEST: OnceLock<Isa> = OnceLock::new();
        *BEST.get_or_init(|| {
            let available = Isa::available();
            let asked = std::env::var("ULTRAPOSE_KERNEL").ok();
            let wanted = match asked.as_deref() {
                Some("portable") => Some(Isa::Portable),
                Some("avx2") => Some(Isa::Avx2),
                Some("avx512") => Some(Isa::Avx512),
                _ => None,
            };
            match wanted {
                Some(w) if available.contains(&w) => w,
                _ => available[0],
            }
        })
    }

    /// Whether [`project`] has a kernel on this path (elsewhere candle's GEMM runs).
    pub fn projects(self) -> bool {
        self == Isa::Avx512
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512f",
            Isa::Avx2 => "avx2+fma",
            Isa::Portable => "portable",
        }
    }
}

/// The recurrent weights `W_hh` (4H × H, row-major) as a path reads them: f32 on every path, or
/// half precision on the AVX2 path where the CPU has F16C ([`Recurrent::half_on`]). At batch 1
/// the step streams W_hh from the cache each token; the compact denoiser's 1 MB a layer does not
/// fit a laptop's 512 KB L2, its half-precision copy (converted once at load, 2⁻¹¹ relative
/// rounding) nearly does, and the product then runs 1.6× faster.
#[derive(Clone, Copy)]
pub enum Recurrent<'a> {
    F32(&'a [f32]),
    F16(&'a [u16]),
}

impl Recurrent<'_> {
    /// Whether `isa` reads the recurrent weights in half precision on this CPU
    /// (`ULTRAPOSE_HALF_WEIGHTS=0` keeps them f32).
    pub fn half_on(isa: Isa) -> bool {
        static F16C: OnceLock<bool> = OnceLock::new();
        isa == Isa::Avx2
            && *F16C.get_or_init(|| {
                #[cfg(target_arch = "x86_64")]
                let has = std::arch::is_x86_feature_detected!("f16c");
                #[cfg(not(target_arch = "x86_64"))]
                let has = false;
                has && std::env::var("ULTRAPOSE_HALF_WEIGHTS").as_deref() != Ok("0")
            })
    }

    fn len(&self) -> usize {
        match self {
            Recurrent::F32(w) => w.len(),
            Recurrent::F16(w) => w.len(),
        }
    }
}

/// `w` in half precision (IEEE binary16 bits, round to nearest).
pub fn to_half(w: &[f32]) -> Vec<u16> {
    w.iter()
        .map(|&v| half::f16::from_f32(v).to_bits())
        .collect()
}

/// One LSTM step at batch 1 (PyTorch gate order i, f, g, o), in place:
/// `gates` (4H) holds `W_ih·x + b` on entry, `h`/`c` (H) hold the previous state (`first`: none).
/// On return `h` and `c` are the new state; `gates` is scratch.
pub fn lstm_step(
    isa: Isa,
    w_hh: Recurrent,
    gates: &mut [f32],
    h: &mut [f32],
    c: &mut [f32],
    first: bool,
) {
    let hid = h.len();
    assert!(
        gates.len() == 4 * hid && c.len() == hid && w_hh.len() == 4 * hid * hid,
        "lstm step: shapes"
    );
    match (isa, w_hh) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::Avx512` and `Isa::Avx2` come from `available()`, which checked the CPU;
        // half weights are made only where `half_on` found F16C.
        (Isa::Avx512, Recurrent::F32(w)) => unsafe { x86::step_avx512(w, gates, h, c, first) },
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, Recurrent::F32(w)) => unsafe { x86::step_avx2(w, gates, h, c, first) },
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx2, Recurrent::F16(w)) if Recurrent::half_on(isa) => unsafe {
            x86::step_avx2_f16(w, gates, h, c, first)
        },
        (_, Recurrent::F32(w)) => portable_step(w, gates, h, c, first),
        (_, Recurrent::F16(_)) => panic!("half-precision weights on the {} path", isa.name()),
    }
}

/// `y += W·x` for row-major `W` (`y.len()` × `x.len()`) on the `isa` path: the batch-1 layers of
/// the streaming networks (one frame at a time), read in place like the recurrence's `W_hh`.
pub fn matvec(isa: Isa, w: &[f32], x: &[f32], y: &mut [f32]) {
    assert_eq!(w.len(), x.len() * y.len(), "matvec: shapes");
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::Avx512` and `Isa::Avx2` come from `available()`, which checked the CPU.
        Isa::Avx512 => unsafe { x86::matvec_avx512(w, x, y) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { x86::matvec_avx2(w, x, y) },
        _ => matvec_portable(w, x, y),
    }
}

/// A weight matrix (out × in, row-major) packed for [`project`]: blocks of [`BLOCK`] outputs,
/// each stored k-major (`[k][BLOCK]`), the last block zero-padded.
pub struct Packed {
    out: usize,
    inp: usize,
    data: Vec<f32>,
}

/// Outputs per packed block: two AVX-512 registers. A block of 32 × k weights (32 KB for
/// k = 256) stays in L1 while every tile of rows of x passes over it.
pub const BLOCK: usize = 32;

impl Packed {
    pub fn new(w: &[f32], out: usize, inp: usize) -> Packed {
        assert_eq!(w.len(), out * inp, "packed weights: shape");
        let blocks = out.div_ceil(BLOCK);
        let mut data = vec![0.0f32; blocks * inp * BLOCK];
        for b in 0..blocks {
            let rows = BLOCK.min(out - b * BLOCK);
            let src = &w[b * BLOCK * inp..][..rows * inp];
            for (k, dst) in data[b * inp * BLOCK..][..inp * BLOCK]
                .chunks_exact_mut(BLOCK)
                .enumerate()
            {
                for (i, d) in dst[..rows].iter_mut().enumerate() {
                    *d = src[i * inp + k];
                }
            }
        }
        Packed { out, inp, data }
    }
}

/// Bumped whenever weights change in place (the optimiser's step), so that packed copies made
/// before are made again.
static WEIGHTS_GENERATION: AtomicU64 = AtomicU64::new(0);

/// Says that some model's weights were changed in place: every [`PackCache`] repacks.
pub fn weights_changed() {
    WEIGHTS_GENERATION.fetch_add(1, Ordering::SeqCst);
}

/// A copy of a layer's weights in the layout a kernel reads, made on first use and again after
/// [`weights_changed`].
pub struct Cached<T>(Mutex<Option<(u64, Arc<T>)>>);

impl<T> Default for Cached<T> {
    fn default() -> Self {
        Cached(Mutex::new(None))
    }
}

impl<T> Cached<T> {
    /// The copy, made by `make` when there is none of the current weights or `fits` refuses it.
    fn get_or_make(&self, fits: impl Fn(&T) -> bool, make: impl FnOnce() -> T) -> Arc<T> {
        let generation = WEIGHTS_GENERATION.load(Ordering::SeqCst);
        let mut cached = self.0.lock().expect("weight cache");
        match &*cached {
            Some((g, p)) if *g == generation && fits(p) => p.clone(),
            _ => {
                let p = Arc::new(make());
                *cached = Some((generation, p.clone()));
                p
            }
        }
    }
}

/// A layer's weights packed for [`project`].
pub type PackCache = Cached<Packed>;

impl Cached<Packed> {
    pub fn get(&self, w: &[f32], out: usize, inp: usize) -> Arc<Packed> {
        self.get_or_make(
            |p| p.out == out && p.inp == inp,
            || Packed::new(w, out, inp),
        )
    }
}

impl Cached<Vec<u16>> {
    /// `w` in half precision ([`to_half`]).
    pub fn half(&self, w: &[f32]) -> Arc<Vec<u16>> {
        self.get_or_make(|h| h.len() == w.len(), || to_half(w))
    }
}

/// `y (rows × out) = x (rows × in) · Wᵀ + bias` with the AVX-512 kernel; only on a path that
/// [`Isa::projects`].
pub fn project(isa: Isa, w: &Packed, bias: &[f32], x: &[f32], y: &mut [f32]) {
    let rows = x.len() / w.inp.max(1);
    assert!(
        x.len() == rows * w.inp && y.len() == rows * w.out && bias.len() == w.out,
        "projection: shapes"
    );
    assert!(isa.projects(), "no projection kernel on {}", isa.name());
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `Isa::Avx512` comes from `available()`, which checked the CPU.
    unsafe {
        x86::project_avx512(w, bias, x, y)
    }
}

/// `y += W·x` for row-major `W` (y.len() × x.len()), the portable path.
#[inline(always)]
fn matvec_portable(w: &[f32], x: &[f32], y: &mut [f32]) {
    const L: usize = 8;
    let k = x.len();
    let body = k / L * L;
    for (r, out) in y.iter_mut().enumerate() {
        let row = &w[r * k..][..k];
        let mut acc = [0.0f32; L];
        for (wc, xc) in row[..body].chunks_exact(L).zip(x[..body].chunks_exact(L)) {
            for l in 0..L {
                acc[l] += wc[l] * xc[l];
            }
        }
        let tail: f32 = row[body..].iter().zip(&x[body..]).map(|(a, b)| a * b).sum();
        *out += acc.iter().sum::<f32>() + tail;
    }
}

#[inline(always)]
fn portable_step(w: &[f32], gates: &mut [f32], h: &mut [f32], c: &mut [f32], first: bool) {
    if !first {
        matvec_portable(w, h, gates);
    }
    cell(gates, h, c, first);
}

/// The gate math of one step, branch-free so it vectorises in whichever instruction set the
/// caller was compiled for.
#[inline(always)]
fn cell(gates: &mut [f32], h: &mut [f32], c: &mut [f32], first: bool) {
    let hid = h.len();
    let (gi, rest) = gates.split_at_mut(hid);
    let (gf, rest) = rest.split_at_mut(hid);
    let (gg, go) = rest.split_at_mut(hid);
    let keep = if first { 0.0 } else { 1.0 };
    for j in 0..hid {
        let i = sigmoid(gi[j]);
        let f = sigmoid(gf[j]) * keep;
        let g = tanh(gg[j]);
        let o = sigmoid(go[j]);
        c[j] = f * c[j] + i * g;
        h[j] = o * tanh(c[j]);
    }
}

/// Logistic function through the vectorisable [`fast_exp`].
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + fast_exp(-x))
}

#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (fast_exp(2.0 * x) + 1.0)
}

/// `exp` by range reduction `x = n·ln2 + r` and a degree-6 polynomial in r (relative error
/// ≈ 2e-7 near 0, growing to 4e-6 at |x| = 80 with the one-constant reduction; gates saturate
/// long before): branch-free, so gate loops vectorise; `f32::exp` is a libm call.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const SHIFTER: f32 = 12_582_912.0; // 1.5·2²³: adding it rounds to an integer, kept in the bits
    let x = x.clamp(-87.0, 88.0);
    // round to nearest with the shifter (vectorises, unlike `round`); n ∈ [−126, 127]
    let shifted = x * std::f32::consts::LOG2_E + SHIFTER;
    let n = shifted - SHIFTER;
    let r = x - n * std::f32::consts::LN_2;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // 2ⁿ from n's bits in the shifted value, in integer lanes (a float-to-int cast would not
    // vectorise: Rust's saturates)
    let n_bits = shifted.to_bits().wrapping_sub(SHIFTER.to_bits());
    f32::from_bits(n_bits.wrapping_add(127) << 23) * p
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::cell;
    use std::arch::x86_64::*;

    /// `y += W·x`, four rows of W against the same loads of x; a tail of rows or columns that
    /// does not fill a register goes through scalar code.
    #[target_feature(enable = "avx512f")]
    pub fn matvec_avx512(w: &[f32], x: &[f32], y: &mut [f32]) {
        let (k, rows) = (x.len(), y.len());
        let body = k / 16 * 16;
        let mut r = 0;
        // SAFETY: every load reads 16 floats at offset < body ≤ k inside a row of `w` or `x`.
        unsafe {
            while r + 4 <= rows {
                let row = |i: usize| w.as_ptr().add((r + i) * k);
                let (w0, w1, w2, w3) = (row(0), row(1), row(2), row(3));
                let mut a = [_mm512_setzero_ps(); 4];
                let mut c = 0;
                while c < body {
                    let xv = _mm512_loadu_ps(x.as_ptr().add(c));
                    a[0] = _mm512_fmadd_ps(_mm512_loadu_ps(w0.add(c)), xv, a[0]);
                    a[1] = _mm512_fmadd_ps(_mm512_loadu_ps(w1.add(c)), xv, a[1]);
                    a[2] = _mm512_fmadd_ps(_mm512_loadu_ps(w2.add(c)), xv, a[2]);
                    a[3] = _mm512_fmadd_ps(_mm512_loadu_ps(w3.add(c)), xv, a[3]);
                    c += 16;
                }
                for (i, acc) in a.iter().enumerate() {
                    let tail: f32 = (body..k).map(|c| *row(i).add(c) * x[c]).sum();
                    y[r + i] += _mm512_reduce_add_ps(*acc) + tail;
                }
                r += 4;
            }
        }
        super::matvec_portable(&w[r * k..], x, &mut y[r..]);
    }

    /// Rows of `x` per register tile of [`project_avx512`]: 12 × 2 accumulators.
    const TILE: usize = 12;

    /// `N` rows of x (starting at `x`, `k` apart) against one packed block (`k` × 32): the
    /// 32 results of each row, without bias. Constant trip counts keep the accumulators in
    /// registers.
    #[inline(always)]
    unsafe fn tile<const N: usize>(wb: *const f32, x: *const f32, k: usize) -> [[__m512; 2]; N] {
        // SAFETY (caller): wb holds k·32 floats and x holds N rows of k floats.
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); 2]; N];
            for kk in 0..k {
                let p = wb.add(kk * super::BLOCK);
                let wv = [_mm512_loadu_ps(p), _mm512_loadu_ps(p.add(16))];
                for (t, row) in acc.iter_mut().enumerate() {
                    let xv = _mm512_set1_ps(*x.add(t * k + kk));
                    for (a, wv) in row.iter_mut().zip(&wv) {
                        *a = _mm512_fmadd_ps(*wv, xv, *a);
                    }
                }
            }
            acc
        }
    }

    #[target_feature(enable = "avx512f")]
    pub fn project_avx512(w: &super::Packed, bias: &[f32], x: &[f32], y: &mut [f32]) {
        let (k, out) = (w.inp, w.out);
        let rows = x.len() / k.max(1);
        for b in 0..out.div_ceil(super::BLOCK) {
            let wb = w.data[b * k * super::BLOCK..][..k * super::BLOCK].as_ptr();
            let cols = super::BLOCK.min(out - b * super::BLOCK);
            let bb = &bias[b * super::BLOCK..][..cols];
            let mut store = |r: usize, acc: &[__m512; 2]| {
                let mut v = [0.0f32; super::BLOCK];
                // SAFETY: two 16-float stores into a 32-float array.
                unsafe {
                    for (q, a) in acc.iter().enumerate() {
                        _mm512_storeu_ps(v.as_mut_ptr().add(16 * q), *a);
                    }
                }
                let dst = &mut y[r * out + b * super::BLOCK..][..cols];
                for ((d, v), bv) in dst.iter_mut().zip(&v).zip(bb) {
                    *d = v + bv;
                }
            };
            let mut r = 0;
            // SAFETY: rows r..r+N of x exist (r + N ≤ rows) and the block holds k·32 floats.
            while r + TILE <= rows {
                let acc = unsafe { tile::<TILE>(wb, x.as_ptr().add(r * k), k) };
                for (t, a) in acc.iter().enumerate() {
                    store(r + t, a);
                }
                r += TILE;
            }
            while r < rows {
                let acc = unsafe { tile::<1>(wb, x.as_ptr().add(r * k), k) };
                store(r, &acc[0]);
                r += 1;
            }
        }
    }

    #[target_feature(enable = "avx512f")]
    pub fn step_avx512(w: &[f32], gates: &mut [f32], h: &mut [f32], c: &mut [f32], first: bool) {
        if !first {
            matvec_avx512(w, h, gates);
        }
        cell(gates, h, c, first);
    }

    /// `y += W·x` with AVX2 + FMA: four rows of W against the same loads of x, two accumulators
    /// a row (even and odd blocks of eight columns), so that eight FMA chains hide the FMA's
    /// latency; a tail of rows or columns goes through scalar code.
    #[target_feature(enable = "avx2,fma")]
    pub fn matvec_avx2(w: &[f32], x: &[f32], y: &mut [f32]) {
        let (k, rows) = (x.len(), y.len());
        let body = k / 16 * 16;
        let mut r = 0;
        // SAFETY: every load reads 8 floats at offset < body ≤ k inside a row of `w` or `x`.
        unsafe {
            while r + 4 <= rows {
                let row = |i: usize| w.as_ptr().add((r + i) * k);
                let rows4 = [row(0), row(1), row(2), row(3)];
                let mut a = [[_mm256_setzero_ps(); 2]; 4];
                let mut c = 0;
                while c < body {
                    let x0 = _mm256_loadu_ps(x.as_ptr().add(c));
                    let x1 = _mm256_loadu_ps(x.as_ptr().add(c + 8));
                    for (acc, p) in a.iter_mut().zip(&rows4) {
                        acc[0] = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(c)), x0, acc[0]);
                        acc[1] = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(c + 8)), x1, acc[1]);
                    }
                    c += 16;
                }
                for (i, acc) in a.iter().enumerate() {
                    let v = _mm256_add_ps(acc[0], acc[1]);
                    let half = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
                    let pair = _mm_add_ps(half, _mm_movehl_ps(half, half));
                    let sum = _mm_cvtss_f32(_mm_add_ss(pair, _mm_shuffle_ps(pair, pair, 1)));
                    let tail: f32 = (body..k).map(|c| *row(i).add(c) * x[c]).sum();
                    y[r + i] += sum + tail;
                }
                r += 4;
            }
        }
        super::matvec_portable(&w[r * k..], x, &mut y[r..]);
    }

    /// [`matvec_avx2`] over half-precision `W` (F16C widens eight weights a load): half the
    /// bytes streamed from the cache.
    #[target_feature(enable = "avx2,fma,f16c")]
    pub fn matvec_avx2_f16(w: &[u16], x: &[f32], y: &mut [f32]) {
        let (k, rows) = (x.len(), y.len());
        let body = k / 16 * 16;
        let half = |v: u16| half::f16::from_bits(v).to_f32();
        let mut r = 0;
        // SAFETY: every load reads 8 halves or floats at offset < body ≤ k inside a row of `w`
        // or `x`.
        unsafe {
            let load = |p: *const u16| _mm256_cvtph_ps(_mm_loadu_si128(p as *const __m128i));
            while r + 4 <= rows {
                let row = |i: usize| w.as_ptr().add((r + i) * k);
                let rows4 = [row(0), row(1), row(2), row(3)];
                let mut a = [[_mm256_setzero_ps(); 2]; 4];
                let mut c = 0;
                while c < body {
                    let x0 = _mm256_loadu_ps(x.as_ptr().add(c));
                    let x1 = _mm256_loadu_ps(x.as_ptr().add(c + 8));
                    for (acc, p) in a.iter_mut().zip(&rows4) {
                        acc[0] = _mm256_fmadd_ps(load(p.add(c)), x0, acc[0]);
                        acc[1] = _mm256_fmadd_ps(load(p.add(c + 8)), x1, acc[1]);
                    }
                    c += 16;
                }
                for (i, acc) in a.iter().enumerate() {
                    let v = _mm256_add_ps(acc[0], acc[1]);
                    let h = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
                    let pair = _mm_add_ps(h, _mm_movehl_ps(h, h));
                    let sum = _mm_cvtss_f32(_mm_add_ss(pair, _mm_shuffle_ps(pair, pair, 1)));
                    let tail: f32 = (body..k).map(|c| half(*row(i).add(c)) * x[c]).sum();
                    y[r + i] += sum + tail;
                }
                r += 4;
            }
        }
        for (yr, wr) in y[r..].iter_mut().zip(w[r * k..].chunks_exact(k)) {
            *yr += wr.iter().zip(x).map(|(&w, &x)| half(w) * x).sum::<f32>();
        }
    }

    /// The AVX2 step over half-precision weights.
    #[target_feature(enable = "avx2,fma,f16c")]
    pub fn step_avx2_f16(w: &[u16], gates: &mut [f32], h: &mut [f32], c: &mut [f32], first: bool) {
        if !first {
            matvec_avx2_f16(w, h, gates);
        }
        cell(gates, h, c, first);
    }

    /// The AVX2 step: the product above, then the portable gate math compiled for AVX2 + FMA
    /// (its fixed-width lanes become ymm code).
    #[target_feature(enable = "avx2,fma")]
    pub fn step_avx2(w: &[f32], gates: &mut [f32], h: &mut [f32], c: &mut [f32], first: bool) {
        if !first {
            matvec_avx2(w, h, gates);
        }
        cell(gates, h, c, first);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_projection_kernel_matches_a_plain_product() {
        // 70 outputs (a padded block), 9 inputs, 13 rows (a partial tile)
        let (out, inp, rows) = (70usize, 9usize, 13usize);
        let w: Vec<f32> = (0..out * inp)
            .map(|i| ((i * 31 % 97) as f32 - 48.0) / 50.0)
            .collect();
        let x: Vec<f32> = (0..rows * inp)
            .map(|i| ((i * 17 % 23) as f32 - 11.0) / 7.0)
            .collect();
        let bias: Vec<f32> = (0..out).map(|i| i as f32 / 10.0).collect();
        let packed = Packed::new(&w, out, inp);
        for isa in Isa::available() {
            if !isa.projects() {
                continue;
            }
            let mut y = vec![f32::NAN; rows * out];
            project(isa, &packed, &bias, &x, &mut y);
            for r in 0..rows {
                for o in 0..out {
                    let want: f32 = bias[o]
                        + (0..inp)
                            .map(|k| x[r * inp + k] * w[o * inp + k])
                            .sum::<f32>();
                    assert!((y[r * out + o] - want).abs() < 1e-5, "{isa:?} ({r}, {o})");
                }
            }
        }
    }

    #[test]
    fn every_path_computes_the_same_matrix_vector_product() {
        // 7 rows (a tail of rows) × 37 columns (a tail of columns)
        let (rows, cols) = (7usize, 37usize);
        let w: Vec<f32> = (0..rows * cols)
            .map(|i| ((i * 29 % 83) as f32 - 41.0) / 40.0)
            .collect();
        let x: Vec<f32> = (0..cols).map(|i| (i as f32 - 18.0) / 9.0).collect();
        for isa in Isa::available() {
            let mut y: Vec<f32> = (0..rows).map(|r| r as f32).collect();
            matvec(isa, &w, &x, &mut y);
            for (r, got) in y.iter().enumerate() {
                let want = r as f32 + (0..cols).map(|c| w[r * cols + c] * x[c]).sum::<f32>();
                assert!(
                    (got - want).abs() < 1e-4,
                    "{isa:?} row {r}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn fast_exp_is_exp_to_single_precision() {
        // over the range the gates see (|x| ≤ 80; below, results approach the subnormals)
        for i in -1830..=1830 {
            let x = i as f32 * 0.0437;
            let (got, want) = (fast_exp(x) as f64, (x as f64).exp());
            assert!(
                (got - want).abs() <= 5e-6 * want,
                "exp({x}): {got} vs {want}"
            );
        }
    }

    #[test]
    fn half_precision_weights_give_the_step_to_their_rounding() {
        if !Recurrent::half_on(Isa::Avx2) {
            eprintln!("skipped: this CPU has no F16C (or ULTRAPOSE_HALF_WEIGHTS=0)");
            return;
        }
        // 256 columns as the compact model's (with a tail of rows and columns besides)
        for hid in [256, 13] {
            let w: Vec<f32> = (0..4 * hid * hid)
                .map(|i| ((i * 37 % 101) as f32 - 50.0) / 800.0)
                .collect();
            let h0: Vec<f32> = (0..hid)
                .map(|i| ((i * 7 % 23) as f32 - 11.0) / 11.0)
                .collect();
            let g0: Vec<f32> = (0..4 * hid)
                .map(|i| ((i * 13 % 29) as f32 - 14.0) / 9.0)
                .collect();
            let c0: Vec<f32> = (0..hid).map(|i| (i as f32 - 3.0) / (hid as f32)).collect();
            let run = |w: Recurrent| {
                let (mut g, mut h, mut c) = (g0.clone(), h0.clone(), c0.clone());
                lstm_step(Isa::Avx2, w, &mut g, &mut h, &mut c, false);
                (h, c)
            };
            let (want_h, want_c) = run(Recurrent::F32(&w));
            let half = to_half(&w);
            let (h, c) = run(Recurrent::F16(&half));
            // each weight rounds by at most 2⁻¹¹ of itself: the pre-activations move by at most
            // 2⁻¹¹ Σ|w·h|, and the gates pass that on at slope ≤ 1
            let bound = (0..4 * hid)
                .map(|r| {
                    (0..hid)
                        .map(|k| (w[r * hid + k] * h0[k]).abs())
                        .sum::<f32>()
                })
                .fold(0.0f32, f32::max)
                / 2048.0;
            for j in 0..hid {
                assert!(
                    (h[j] - want_h[j]).abs() <= 2.0 * bound,
                    "h[{j}] {} vs {}",
                    h[j],
                    want_h[j]
                );
                assert!(
                    (c[j] - want_c[j]).abs() <= 2.0 * bound,
                    "c[{j}] {} vs {}",
                    c[j],
                    want_c[j]
                );
            }
        }
    }

    #[test]
    fn every_path_computes_the_same_step() {
        // a shape with row and column tails (13 columns, 4·13 rows)
        let hid = 13;
        let w: Vec<f32> = (0..4 * hid * hid)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 80.0)
            .collect();
        let h0: Vec<f32> = (0..hid).map(|i| (i as f32 - 6.0) / 7.0).collect();
        let g0: Vec<f32> = (0..4 * hid)
            .map(|i| ((i * 13 % 29) as f32 - 14.0) / 9.0)
            .collect();
        let c0: Vec<f32> = (0..hid).map(|i| (i as f32 - 3.0) / 5.0).collect();
        // the plain double-precision step
        let mut want_c = vec![0.0f32; hid];
        let mut want_h = vec![0.0f32; hid];
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        let pre: Vec<f64> = (0..4 * hid)
            .map(|r| {
                g0[r] as f64
                    + (0..hid)
                        .map(|k| w[r * hid + k] as f64 * h0[k] as f64)
                        .sum::<f64>()
            })
            .collect();
        for j in 0..hid {
            let (i, f, g, o) = (
                sig(pre[j]),
                sig(pre[hid + j]),
                pre[2 * hid + j].tanh(),
                sig(pre[3 * hid + j]),
            );
            let c = f * c0[j] as f64 + i * g;
            want_c[j] = c as f32;
            want_h[j] = (o * c.tanh()) as f32;
        }
        for isa in Isa::available() {
            let (mut g, mut h, mut c) = (g0.clone(), h0.clone(), c0.clone());
            lstm_step(isa, Recurrent::F32(&w), &mut g, &mut h, &mut c, false);
            for j in 0..hid {
                assert!(
                    (h[j] - want_h[j]).abs() < 1e-5,
                    "{isa:?} h[{j}]: {} vs {}",
                    h[j],
                    want_h[j]
                );
                assert!(
                    (c[j] - want_c[j]).abs() < 1e-5,
                    "{isa:?} c[{j}]: {} vs {}",
                    c[j],
                    want_c[j]
                );
            }
        }
    }
}
