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
    let weights = gaussian_weights(sigma);
    let mut padded = Padded::new(width, weights.len() / 2);
    padded.frames_mut(data.len() / width).copy_from_slice(data);
    padded.smooth_into(&weights, data, channels);
}

/// A row-major (frames × width) array with `radius` rows before and after its frames that
/// reflect them, so each output row of the smoothing reads its taps as one run of rows, with
/// no reflection in its loop (that took a third of the smoothing's time).
#[derive(Default)]
pub struct Padded {
    data: Vec<f32>,
    width: usize,
    radius: usize,
    frames: usize,
}

impl Padded {
    pub fn new(width: usize, radius: usize) -> Padded {
        Padded {
            width,
            radius,
            ..Default::default()
        }
    }

    /// The `frames` rows in the middle, for the caller to fill.
    pub fn frames_mut(&mut self, frames: usize) -> &mut [f32] {
        let (w, r) = (self.width, self.radius);
        self.frames = frames;
        self.data.resize((frames + 2 * r) * w, 0.0);
        &mut self.data[r * w..(r + frames) * w]
    }

    /// Gaussian smoothing with `weights` (length 2·radius + 1, centred) over time of columns
    /// `cols` of the frames, into the same columns of `dst` (frames × width); its other columns
    /// stay as they are.
    pub fn smooth_into(&mut self, weights: &[f32], dst: &mut [f32], cols: std::ops::Range<usize>) {
        let (w, r, n) = (self.width, self.radius, self.frames);
        assert!(
            weights.len() == 2 * r + 1 && dst.len() == n * w && cols.end <= w,
            "smoothing: shapes"
        );
        for i in (0..r).chain(r + n..n + 2 * r) {
            let from = reflect(i as isize - r as isize, n) + r;
            self.data.copy_within(from * w..(from + 1) * w, i * w);
        }
        smooth_rows(weights, &self.data, dst, w, cols);
    }
}

/// The smoothing of [`Padded::smooth_into`] from `padded` (its rows reflected at both ends),
/// row by row, each in blocks of columns whose sums stay in registers over all the taps (no
/// store per tap).
fn smooth_rows(
    weights: &[f32],
    padded: &[f32],
    dst: &mut [f32],
    width: usize,
    cols: std::ops::Range<usize>,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::poser::model::kernels::Isa::best() != crate::poser::model::kernels::Isa::Portable {
        // SAFETY: a path other than the portable one means the CPU has AVX2 and FMA.
        return unsafe { smooth_rows_avx2(weights, padded, dst, width, cols) };
    }
    smooth_rows_lanes(weights, padded, dst, width, cols)
}

/// [`smooth_rows`] compiled for AVX2 (the guidance's preconditioner runs it every iteration).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn smooth_rows_avx2(
    weights: &[f32],
    padded: &[f32],
    dst: &mut [f32],
    width: usize,
    cols: std::ops::Range<usize>,
) {
    smooth_rows_lanes(weights, padded, dst, width, cols)
}

/// Columns of a wide block: six AVX2 registers of sums, what the adds' latency needs in flight.
const WIDE: usize = 48;

#[inline(always)]
fn smooth_rows_lanes(
    weights: &[f32],
    padded: &[f32],
    dst: &mut [f32],
    width: usize,
    cols: std::ops::Range<usize>,
) {
    // wide blocks (or eight columns, or one, in a narrow range) with no narrower tail: the last
    // block ends at the range's end, overlapping the one before (same sums, written twice)
    let block = match cols.len() {
        l if l >= WIDE => WIDE,
        l if l >= 8 => 8,
        _ => 1,
    };
    let mut c = cols.start;
    while c < cols.end {
        let b = c.min(cols.end - block);
        match block {
            WIDE => smooth_columns::<WIDE>(weights, padded, dst, width, b),
            8 => smooth_columns::<8>(weights, padded, dst, width, b),
            _ => smooth_columns::<1>(weights, padded, dst, width, b),
        }
        c = b + block;
    }
}

/// `N` columns from `col` down all the rows, two rows at a time: the padded rows both rows'
/// taps read are loaded once for the two sums. A block runs down all the rows before the next
/// starts, so the rows its taps read (49 × 48 floats at σ 6) stay in L1.
#[inline(always)]
fn smooth_columns<const N: usize>(
    weights: &[f32],
    padded: &[f32],
    dst: &mut [f32],
    width: usize,
    col: usize,
) {
    let (n, t) = (dst.len() / width, weights.len());
    let mut f = 0;
    while f + 2 <= n {
        // the taps of output row f are padded rows f ..= f + t − 1; row f + 1's, one further
        let taps = &padded[f * width + col..];
        let row = |k: usize| &taps[k * width..][..N];
        let (mut first, mut second) = ([0.0f32; N], [0.0f32; N]);
        let v = row(0);
        for j in 0..N {
            first[j] += weights[0] * v[j];
        }
        for k in 1..t {
            let (v, w0, w1) = (row(k), weights[k], weights[k - 1]);
            for j in 0..N {
                first[j] += w0 * v[j];
                second[j] += w1 * v[j];
            }
        }
        let v = row(t);
        for j in 0..N {
            second[j] += weights[t - 1] * v[j];
        }
        dst[f * width + col..][..N].copy_from_slice(&first);
        dst[(f + 1) * width + col..][..N].copy_from_slice(&second);
        f += 2;
    }
    if f < n {
        let taps = &padded[f * width + col..];
        let mut acc = [0.0f32; N];
        for (k, &w) in weights.iter().enumerate() {
            let v = &taps[k * width..][..N];
            for j in 0..N {
                acc[j] += w * v[j];
            }
        }
        dst[f * width + col..][..N].copy_from_slice(&acc);
    }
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
        // 24 frames: fewer than the 49 taps, so some rows reflect more than once
        for frames in [40usize, 24] {
            let width = 151usize;
            let src: Vec<f32> = (0..frames * width)
                .map(|i| (i as f32 * 0.61).sin())
                .collect();
            let w = gaussian_weights(6.0);
            let mut padded = Padded::new(width, w.len() / 2);
            padded.frames_mut(frames).copy_from_slice(&src);
            // wide blocks with an overlapping last one; a whole row; eights; single columns
            for cols in [6..144, 0..151, 3..50, 10..13] {
                let mut plain = src.clone();
                for f in 0..frames {
                    for c in cols.clone() {
                        let mut sum = 0.0f32;
                        for (k, &wk) in w.iter().enumerate() {
                            let i = f as isize + k as isize - (w.len() / 2) as isize;
                            sum += wk * src[reflect(i, frames) * width + c];
                        }
                        plain[f * width + c] = sum;
                    }
                }
                let mut smoothed = src.clone();
                padded.smooth_into(&w, &mut smoothed, cols.clone());
                assert_eq!(
                    smoothed, plain,
                    "the plain loop's sums, bit for bit: {cols:?}"
                );
                // the portable path, from the rows `smooth_into` reflected
                let mut portable = src.clone();
                smooth_rows_lanes(&w, &padded.data, &mut portable, width, cols.clone());
                assert_eq!(portable, plain, "portable: {cols:?}");
                #[cfg(target_arch = "x86_64")]
                if crate::poser::model::kernels::Isa::available()
                    .contains(&crate::poser::model::kernels::Isa::Avx2)
                {
                    let mut avx2 = src.clone();
                    // SAFETY: the CPU has AVX2 and FMA (checked above)
                    unsafe { smooth_rows_avx2(&w, &padded.data, &mut avx2, width, cols.clone()) };
                    assert_eq!(avx2, plain, "AVX2: {cols:?}");
                }
            }
        }
    }
}
