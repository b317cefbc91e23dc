//! The x86-64 kernels: AVX-512F and AVX2 + FMA (with F16C for half-precision weights).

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

/// Rows `r..r + n` of x as one register tile of `n` rows (`$tile::<n>`), stored by `$store`:
/// the rows past the last whole tile too, since one row at a time keeps two accumulators, a
/// quarter of what hides the FMA's latency.
macro_rules! tile_rows {
    ($tile:ident, $wb:expr, $x:expr, $k:expr, $r:expr, $n:expr, $store:ident; $($count:literal)*) => {
        match $n {
            $($count => {
                // SAFETY (caller): rows r..r + n of x exist and the block holds what the tile reads.
                let acc = unsafe { $tile::<$count>($wb, $x.as_ptr().add($r * $k), $k) };
                for (t, a) in acc.iter().enumerate() {
                    $store($r + t, a);
                }
            })*
            _ => unreachable!("at most a tile of rows"),
        }
    };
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

/// `y = x·Wᵀ + bias`, or `y += x·Wᵀ` without one, for [`super::project`].
#[target_feature(enable = "avx512f")]
pub fn project_avx512(w: &super::Packed, bias: Option<&[f32]>, x: &[f32], y: &mut [f32]) {
    let (k, out) = (w.inp, w.out);
    let rows = x.len() / k.max(1);
    for b in 0..out.div_ceil(super::BLOCK) {
        let wb = w.data[b * k * super::BLOCK..][..k * super::BLOCK].as_ptr();
        let cols = super::BLOCK.min(out - b * super::BLOCK);
        let bb = bias.map(|bias| &bias[b * super::BLOCK..][..cols]);
        let mut store = |r: usize, acc: &[__m512; 2]| {
            let mut v = [0.0f32; super::BLOCK];
            // SAFETY: two 16-float stores into a 32-float array.
            unsafe {
                for (q, a) in acc.iter().enumerate() {
                    _mm512_storeu_ps(v.as_mut_ptr().add(16 * q), *a);
                }
            }
            store_row(&mut y[r * out + b * super::BLOCK..][..cols], &v, bb);
        };
        // SAFETY: rows r..r+n of x exist (r + n ≤ rows) and the block holds k·32 floats.
        let mut r = 0;
        while r < rows {
            let n = TILE.min(rows - r);
            tile_rows!(tile, wb, x, k, r, n, store; 1 2 3 4 5 6 7 8 9 10 11 12);
            r += n;
        }
    }
}

/// One row of a block's results into `dst`: plus the bias, or added to what is there.
#[inline(always)]
fn store_row(dst: &mut [f32], v: &[f32], bias: Option<&[f32]>) {
    match bias {
        Some(bias) => {
            for ((d, v), b) in dst.iter_mut().zip(v).zip(bias) {
                *d = v + b;
            }
        }
        None => {
            for (d, v) in dst.iter_mut().zip(v) {
                *d += v;
            }
        }
    }
}

/// Rows of `x` per register tile of [`project_avx2`]: 6 × 2 accumulators over half a packed
/// block (16 outputs), the shape of a GEMM micro-kernel at this register width.
const TILE_AVX2: usize = 6;

// the projections' `tile_rows!` name each row count up to these
const _: () = assert!(TILE == 12 && TILE_AVX2 == 6);

/// `N` rows of x (starting at `x`, `k` apart) against half a packed block (`wb`: its first of
/// 16 outputs, rows of the block `BLOCK` floats apart): the 16 results of each row, without bias.
#[inline(always)]
unsafe fn tile_avx2<const N: usize>(wb: *const f32, x: *const f32, k: usize) -> [[__m256; 2]; N] {
    // SAFETY (caller): wb + kk·BLOCK holds 16 floats for kk < k and x holds N rows of k floats.
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); 2]; N];
        for kk in 0..k {
            let p = wb.add(kk * super::BLOCK);
            let wv = [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))];
            for (t, row) in acc.iter_mut().enumerate() {
                let xv = _mm256_set1_ps(*x.add(t * k + kk));
                for (a, wv) in row.iter_mut().zip(&wv) {
                    *a = _mm256_fmadd_ps(*wv, xv, *a);
                }
            }
        }
        acc
    }
}

/// [`project_avx512`] at AVX2 width: each packed block as two halves of 16 outputs. The weights
/// were packed once at load, where candle's GEMM packs them again on every call (a sixth of a
/// 61-token denoiser step).
#[target_feature(enable = "avx2,fma")]
pub fn project_avx2(w: &super::Packed, bias: Option<&[f32]>, x: &[f32], y: &mut [f32]) {
    const HALF: usize = super::BLOCK / 2;
    let (k, out) = (w.inp, w.out);
    let rows = x.len() / k.max(1);
    for b in 0..out.div_ceil(super::BLOCK) {
        for half in 0..2 {
            let first = b * super::BLOCK + half * HALF;
            if first >= out {
                break;
            }
            let cols = HALF.min(out - first);
            let wb = w.data[b * k * super::BLOCK + half * HALF..].as_ptr();
            let bb = bias.map(|bias| &bias[first..][..cols]);
            let mut store = |r: usize, acc: &[__m256; 2]| {
                let mut v = [0.0f32; HALF];
                // SAFETY: two 8-float stores into a 16-float array.
                unsafe {
                    for (q, a) in acc.iter().enumerate() {
                        _mm256_storeu_ps(v.as_mut_ptr().add(8 * q), *a);
                    }
                }
                store_row(&mut y[r * out + first..][..cols], &v, bb);
            };
            // SAFETY: rows r..r+n of x exist (r + n ≤ rows); the block holds k·BLOCK floats,
            // so each of its k rows has 16 floats from the half's start.
            let mut r = 0;
            while r < rows {
                let n = TILE_AVX2.min(rows - r);
                tile_rows!(tile_avx2, wb, x, k, r, n, store; 1 2 3 4 5 6);
                r += n;
            }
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

/// `y += W·x` with AVX2 + FMA: four rows of W against the same loads of x, two accumulators a
/// row (even and odd blocks of eight columns), so that eight FMA chains hide the FMA's latency;
/// the columns past the last block and the last rows (fewer than four) through scalar code.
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
                let h = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
                let pair = _mm_add_ps(h, _mm_movehl_ps(h, h));
                let sum = _mm_cvtss_f32(_mm_add_ss(pair, _mm_shuffle_ps(pair, pair, 1)));
                let tail: f32 = (body..k).map(|c| *row(i).add(c) * x[c]).sum();
                y[r + i] += sum + tail;
            }
            r += 4;
        }
    }
    super::matvec_portable(&w[r * k..], x, &mut y[r..]);
}

/// `y += W·x` over half-precision `W` packed by [`super::to_half`], column by column: per block
/// of 64 rows, each x broadcast against the block's column (F16C widens eight weights a load)
/// into eight register-held sums.
#[target_feature(enable = "avx2,fma,f16c")]
pub fn matvec_avx2_f16(w: &[u16], x: &[f32], y: &mut [f32]) {
    const B: usize = super::HALF_BLOCK;
    let k = x.len();
    for (b, yb) in y.chunks_mut(B).enumerate() {
        let block = &w[b * B * k..][..B * k];
        let mut acc = [_mm256_setzero_ps(); B / 8];
        for (c, &xc) in x.iter().enumerate() {
            let xv = _mm256_set1_ps(xc);
            let col = block[c * B..][..B].as_ptr();
            for (j, a) in acc.iter_mut().enumerate() {
                // SAFETY: eight weights at 8·j < B inside the block's column
                let wv = unsafe { _mm256_cvtph_ps(_mm_loadu_si128(col.add(8 * j).cast())) };
                *a = _mm256_fmadd_ps(wv, xv, *a);
            }
        }
        let mut sums = [0.0f32; B];
        for (j, a) in acc.iter().enumerate() {
            // SAFETY: eight floats at 8·j < B
            unsafe { _mm256_storeu_ps(sums.as_mut_ptr().add(8 * j), *a) };
        }
        for (yi, s) in yb.iter_mut().zip(&sums) {
            *yi += s;
        }
    }
}

/// [`matvec_avx2_f16`] at AVX-512 width over the same packing: a block's 64 rows are four
/// registers of sums, kept twice (even and odd columns) so that eight FMA chains hide the FMA's
/// latency.
#[target_feature(enable = "avx512f")]
pub fn matvec_avx512_f16(w: &[u16], x: &[f32], y: &mut [f32]) {
    const B: usize = super::HALF_BLOCK;
    const R: usize = B / 16;
    let k = x.len();
    for (b, yb) in y.chunks_mut(B).enumerate() {
        let block = &w[b * B * k..][..B * k];
        let (mut even, mut odd) = ([_mm512_setzero_ps(); R], [_mm512_setzero_ps(); R]);
        let column = |c: usize, j: usize| {
            // SAFETY: sixteen weights at 16·j < B inside column c of the block
            unsafe { _mm512_cvtph_ps(_mm256_loadu_si256(block[c * B + 16 * j..].as_ptr().cast())) }
        };
        let mut c = 0;
        while c + 2 <= k {
            let (x0, x1) = (_mm512_set1_ps(x[c]), _mm512_set1_ps(x[c + 1]));
            for j in 0..R {
                even[j] = _mm512_fmadd_ps(column(c, j), x0, even[j]);
                odd[j] = _mm512_fmadd_ps(column(c + 1, j), x1, odd[j]);
            }
            c += 2;
        }
        if c < k {
            let x0 = _mm512_set1_ps(x[c]);
            for j in 0..R {
                even[j] = _mm512_fmadd_ps(column(c, j), x0, even[j]);
            }
        }
        let mut sums = [0.0f32; B];
        for j in 0..R {
            // SAFETY: sixteen floats at 16·j < B
            unsafe {
                _mm512_storeu_ps(
                    sums.as_mut_ptr().add(16 * j),
                    _mm512_add_ps(even[j], odd[j]),
                )
            };
        }
        for (yi, s) in yb.iter_mut().zip(&sums) {
            *yi += s;
        }
    }
}

/// The AVX-512 step over half-precision weights.
#[target_feature(enable = "avx512f")]
pub fn step_avx512_f16(w: &[u16], gates: &mut [f32], h: &mut [f32], c: &mut [f32], first: bool) {
    if !first {
        matvec_avx512_f16(w, h, gates);
    }
    cell(gates, h, c, first);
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
