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
        self != Isa::Portable
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512f",
            Isa::Avx2 => "avx2+fma",
            Isa::Portable => "portable",
        }
    }
}

/// The recurrent weights `W_hh` (4H × H) as a path reads them: f32 row-major on every path, or
/// half precision on the AVX2 and AVX-512 paths where the CPU has F16C ([`Recurrent::half_on`]),
/// packed by [`to_half`]. At batch 1 the step streams W_hh from the cache each token; the compact
/// denoiser's 1 MB a layer does not fit a laptop's 512 KB L2, its half-precision copy (converted
/// once at load, 2⁻¹¹ relative rounding) nearly does, and the product then runs 1.6× faster.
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
        matches!(isa, Isa::Avx2 | Isa::Avx512)
            && *F16C.get_or_init(|| {
                #[cfg(target_arch = "x86_64")]
                let has = std::arch::is_x86_feature_detected!("f16c");
                #[cfg(not(target_arch = "x86_64"))]
                let has = false;
                has && std::env::var("ULTRAPOSE_HALF_WEIGHTS").as_deref() != Ok("0")
            })
    }

    /// Whether the weights are those of `rows` × `cols`.
    fn fits(&self, rows: usize, cols: usize) -> bool {
        match self {
            Recurrent::F32(w) => w.len() == rows * cols,
            Recurrent::F16(w) => w.len() == half_len(rows, cols),
        }
    }
}

/// Rows per block of the half-precision packing: eight AVX2 registers of sums.
pub const HALF_BLOCK: usize = 64;

/// Length of [`to_half`]'s packing of `rows` × `cols`: whole blocks of rows.
fn half_len(rows: usize, cols: usize) -> usize {
    rows.div_ceil(HALF_BLOCK) * HALF_BLOCK * cols
}

/// `w` (rows × `cols`, row-major) in half precision (IEEE binary16 bits, round to nearest),
/// packed for the column-by-column product: blocks of [`HALF_BLOCK`] rows, each stored
/// column-major (`[col][HALF_BLOCK]`), the last block zero-padded. The product then broadcasts
/// one x per column into eight register-held sums a block: no horizontal sums, one load per
/// eight weights, 30 % faster than row by row (measured at 1024 × 256).
pub fn to_half(w: &[f32], cols: usize) -> Vec<u16> {
    let mut out = vec![0u16; half_len(w.len() / cols.max(1), cols)];
    for (r, row) in w.chunks_exact(cols).enumerate() {
        let block = &mut out[r / HALF_BLOCK * HALF_BLOCK * cols..];
        for (c, &v) in row.iter().enumerate() {
            block[c * HALF_BLOCK + r % HALF_BLOCK] = half::f16::from_f32(v).to_bits();
        }
    }
    out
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
        gates.len() == 4 * hid && c.len() == hid && w_hh.fits(4 * hid, hid),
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
        #[cfg(target_arch = "x86_64")]
        (Isa::Avx512, Recurrent::F16(w)) if Recurrent::half_on(isa) => unsafe {
            x86::step_avx512_f16(w, gates, h, c, first)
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
    /// `w` (out × in, row-major) packed.
    pub fn new(w: &[f32], out: usize, inp: usize) -> Packed {
        assert_eq!(w.len(), out * inp, "packed weights: shape");
        Packed::from_fn(out, inp, |o, i| w[o * inp + i])
    }

    /// The matrix whose element (o, i) is `w(o, i)` packed: a strided or transposed view
    /// packs without a copy first.
    pub fn from_fn(out: usize, inp: usize, w: impl Fn(usize, usize) -> f32) -> Packed {
        let blocks = out.div_ceil(BLOCK);
        let mut data = vec![0.0f32; blocks * inp * BLOCK];
        for b in 0..blocks {
            let rows = BLOCK.min(out - b * BLOCK);
            for (k, dst) in data[b * inp * BLOCK..][..inp * BLOCK]
                .chunks_exact_mut(BLOCK)
                .enumerate()
            {
                for (i, d) in dst[..rows].iter_mut().enumerate() {
                    *d = w(b * BLOCK + i, k);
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
    pub fn get_or_make(&self, fits: impl Fn(&T) -> bool, make: impl FnOnce() -> T) -> Arc<T> {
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
    /// `w` (rows × `cols`) in half precision, packed by [`to_half`].
    pub fn half(&self, w: &[f32], cols: usize) -> Arc<Vec<u16>> {
        let len = half_len(w.len() / cols.max(1), cols);
        self.get_or_make(|h| h.len() == len, || to_half(w, cols))
    }
}

/// `y (rows × out) = x (rows × in) · Wᵀ + bias` with the AVX-512 or AVX2 kernel; only on a path that
/// [`Isa::projects`].
pub fn project(isa: Isa, w: &Packed, bias: &[f32], x: &[f32], y: &mut [f32]) {
    assert!(bias.len() == w.out, "projection: bias");
    project_on(isa, w, Some(bias), x, y)
}

/// `y += x · Wᵀ`, as [`project`] without a bias.
pub fn project_add(isa: Isa, w: &Packed, x: &[f32], y: &mut [f32]) {
    project_on(isa, w, None, x, y)
}

fn project_on(isa: Isa, w: &Packed, bias: Option<&[f32]>, x: &[f32], y: &mut [f32]) {
    let rows = x.len() / w.inp.max(1);
    assert!(
        x.len() == rows * w.inp && y.len() == rows * w.out,
        "projection: shapes"
    );
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::Avx512` and `Isa::Avx2` come from `available()`, which checked the CPU.
        Isa::Avx512 => unsafe { x86::project_avx512(w, bias, x, y) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { x86::project_avx2(w, bias, x, y) },
        _ => panic!("no projection kernel on {}", isa.name()),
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
mod x86;

#[cfg(test)]
mod tests;
