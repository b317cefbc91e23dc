//! The final Gaussian smoothing of a pose sequence (σ = 2 frames, radius ⌊4σ + ½⌋, reflect at
//! the ends: `…c b a | a b c…`), applied channel by channel; the same smoothing serves the
//! guidance's gradient and the refinement's correction.

pub const SMOOTHING_SIGMA: f32 = 2.0;

pub fn gaussian_weights(sigma: f32) -> Vec<f32> {
    let radius = (4.0 * sigma + 0.5) as i32;
    let w: Vec<f64> = (-radius..=radius)
        .map(|x| (-0.5 * (x as f64 / sigma as f64).powi(2)).exp())
        .collect();
    let sum: f64 = w.iter().sum();
    w.iter().map(|v| (v / sum) as f32).collect()
}

/// Index `i` reflected into `0..n` (`…c b a | a b c…`).
pub fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let period = 2 * n;
    let mut k = i.rem_euclid(period);
    if k >= n {
        k = period - 1 - k;
    }
    k as usize
}

/// Smooths channels `channels` of a row-major (frames × width) array in place.
pub fn smooth_channels(
    data: &mut [f32],
    width: usize,
    channels: std::ops::Range<usize>,
    sigma: f32,
) {
    if data.len() / width < 2 {
        return;
    }
    let src = data.to_vec();
    smooth_rows(&gaussian_weights(sigma), &src, data, width, channels);
}

/// Gaussian smoothing with `weights` (odd length, centred) over time of columns `cols` of a
/// row-major (frames × width) array `src`, into the same columns of `dst`; its other columns stay
/// as they are. Row by row, each in blocks of columns whose sums stay in registers over all the
/// taps (no store per tap); only the rows within the radius of an end pay for the reflection.
pub fn smooth_rows(
    weights: &[f32],
    src: &[f32],
    dst: &mut [f32],
    width: usize,
    cols: std::ops::Range<usize>,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::poser::kernels::Isa::best() != crate::poser::kernels::Isa::Portable {
        // SAFETY: a path other than the portable one means the CPU has AVX2 and FMA.
        return unsafe { smooth_rows_avx2(weights, src, dst, width, cols) };
    }
    smooth_rows_lanes(weights, src, dst, width, cols)
}

/// [`smooth_rows`] compiled for AVX2 (the guidance's preconditioner runs it every iteration).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn smooth_rows_avx2(
    weights: &[f32],
    src: &[f32],
    dst: &mut [f32],
    width: usize,
    cols: std::ops::Range<usize>,
) {
    smooth_rows_lanes(weights, src, dst, width, cols)
}

#[inline(always)]
fn smooth_rows_lanes(
    weights: &[f32],
    src: &[f32],
    dst: &mut [f32],
    width: usize,
    cols: std::ops::Range<usize>,
) {
    assert!(
        src.len() == dst.len() && cols.end <= width,
        "smooth rows: shapes"
    );
    let n = src.len() / width.max(1);
    for (f, out) in dst.chunks_exact_mut(width).enumerate() {
        let taps = Taps { f, n, width };
        // blocks of columns whose sums stay in registers over all the taps; the last block of
        // eight ends at the range's end, overlapping the one before (same sums, written twice)
        let mut c = cols.start;
        while c + 64 <= cols.end {
            smooth_block::<64>(weights, taps, src, c, &mut out[c..c + 64]);
            c += 64;
        }
        while c < cols.end && cols.len() >= 8 {
            let b = c.min(cols.end - 8);
            smooth_block::<8>(weights, taps, src, b, &mut out[b..b + 8]);
            c = b + 8;
        }
        for c in c..cols.end {
            smooth_block::<1>(weights, taps, src, c, &mut out[c..c + 1]);
        }
    }
}

/// The rows one output row `f` of `n` reads, `width` floats apart.
#[derive(Clone, Copy)]
struct Taps {
    f: usize,
    n: usize,
    width: usize,
}

/// `N` columns from `col` of one output row: `Σ_k weights[k]·src[row_k·width + col…]`, each
/// sum in tap order; only the rows within the radius of an end reflect.
#[inline(always)]
fn smooth_block<const N: usize>(
    weights: &[f32],
    taps: Taps,
    src: &[f32],
    col: usize,
    out: &mut [f32],
) {
    let Taps { f, n, width } = taps;
    let r = weights.len() / 2;
    let interior = f >= r && f + r < n;
    let mut acc = [0.0f32; N];
    for (k, &w) in weights.iter().enumerate() {
        let row = if interior {
            f + k - r
        } else {
            reflect(f as isize + k as isize - r as isize, n)
        };
        let v = &src[row * width + col..][..N];
        for j in 0..N {
            acc[j] += w * v[j];
        }
    }
    out.copy_from_slice(&acc);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_and_filtered_ramp_match_notes() {
        let w = gaussian_weights(2.0);
        assert_eq!(w.len(), 17);
        let want = [
            6.692e-05,
            4.3635e-04,
            2.21596e-03,
            8.7643e-03,
            2.699596e-02,
            6.475994e-02,
            0.12098749,
            0.17603576,
            0.19947465,
        ];
        for (a, b) in w.iter().zip(want) {
            assert!((a - b).abs() < 1e-6 * b.max(1.0) + 1e-8, "{a} vs {b}");
        }
        let mut ramp: Vec<f32> = (0..10).map(|v| v as f32).collect();
        smooth_channels(&mut ramp, 1, 0..1, 2.0);
        let want = [
            1.161700, 1.537211, 2.209677, 3.067388, 4.014203, 4.985797, 5.932612, 6.790323,
            7.462789, 7.838300,
        ];
        for (a, b) in ramp.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        let mut step: Vec<f32> = (0..20).map(|v| if v < 10 { 0.0 } else { 1.0 }).collect();
        smooth_channels(&mut step, 1, 0..1, 2.0);
        assert!((step[9] - 0.400263).abs() < 1e-5 && (step[10] - 0.599737).abs() < 1e-5);
    }

    #[test]
    fn the_avx2_build_and_the_column_blocks_smooth_exactly_as_the_plain_loop() {
        let (frames, width) = (40usize, 151usize);
        let src: Vec<f32> = (0..frames * width)
            .map(|i| (i as f32 * 0.61).sin())
            .collect();
        let w = gaussian_weights(6.0);
        let mut portable = src.clone();
        smooth_rows_lanes(&w, &src, &mut portable, width, 6..144);
        // the blocks of columns (64, 8, an overlapping 8) sum each value as the plain loop does
        let mut plain = src.clone();
        for f in 0..frames {
            for c in 6..144 {
                let mut sum = 0.0f32;
                for (k, &wk) in w.iter().enumerate() {
                    let row = reflect(f as isize + k as isize - (w.len() / 2) as isize, frames);
                    sum += wk * src[row * width + c];
                }
                plain[f * width + c] = sum;
            }
        }
        assert_eq!(portable, plain, "the plain loop's sums, bit for bit");
        #[cfg(target_arch = "x86_64")]
        if crate::poser::kernels::Isa::available().contains(&crate::poser::kernels::Isa::Avx2) {
            let mut avx2 = src.clone();
            // SAFETY: the CPU has AVX2 and FMA (checked above)
            unsafe { smooth_rows_avx2(&w, &src, &mut avx2, width, 6..144) };
            assert_eq!(avx2, portable, "same operations in the same order");
        }
        assert_eq!(portable[..6], src[..6], "columns outside the range stay");
    }
}
