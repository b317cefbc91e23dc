//! The lanes' arithmetic: one f32 per frame and the operations the reverse pass needs, on an
//! AVX2 register or on plain arrays.

use super::LANES;

/// One f32 per lane and the operations the pass needs: the portable lanes, or an AVX2 register.
/// Each operation rounds as the scalar one does (IEEE add, sub, mul, div, sqrt).
pub(super) trait Simd: Copy {
    type Mask: Copy;
    fn splat(v: f32) -> Self;
    fn from_array(a: [f32; LANES]) -> Self;
    fn to_array(self) -> [f32; LANES];
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    fn div(self, o: Self) -> Self;
    fn sqrt(self) -> Self;
    /// `max(self, o)` where `self` may be NaN (then `o`, as `f32::max`).
    fn max(self, o: Self) -> Self;
    fn gt(self, o: Self) -> Self::Mask;
    fn ge(self, o: Self) -> Self::Mask;
    fn mask(m: [bool; LANES]) -> Self::Mask;
    /// Per lane: `a` where `pick`, else `b`.
    fn select(pick: Self::Mask, a: Self, b: Self) -> Self;
}

/// The portable lanes: plain arrays, which the compiler turns into SSE or NEON code.
#[derive(Clone, Copy)]
pub(super) struct Lanes([f32; LANES]);

impl Lanes {
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f32, f32) -> f32) -> Self {
        let mut out = [0.0; LANES];
        for (l, v) in out.iter_mut().enumerate() {
            *v = f(self.0[l], o.0[l]);
        }
        Lanes(out)
    }
    #[inline(always)]
    fn test(self, o: Self, f: impl Fn(f32, f32) -> bool) -> [bool; LANES] {
        let mut out = [false; LANES];
        for (l, v) in out.iter_mut().enumerate() {
            *v = f(self.0[l], o.0[l]);
        }
        out
    }
}

impl Simd for Lanes {
    type Mask = [bool; LANES];
    #[inline(always)]
    fn splat(v: f32) -> Self {
        Lanes([v; LANES])
    }
    #[inline(always)]
    fn from_array(a: [f32; LANES]) -> Self {
        Lanes(a)
    }
    #[inline(always)]
    fn to_array(self) -> [f32; LANES] {
        self.0
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self.zip(o, |a, b| a * b)
    }
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        self.zip(o, |a, b| a / b)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.zip(self, |a, _| a.sqrt())
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.zip(o, f32::max)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> [bool; LANES] {
        self.test(o, |a, b| a > b)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> [bool; LANES] {
        self.test(o, |a, b| a >= b)
    }
    #[inline(always)]
    fn mask(m: [bool; LANES]) -> [bool; LANES] {
        m
    }
    #[inline(always)]
    fn select(pick: [bool; LANES], a: Self, b: Self) -> Self {
        let mut out = b.0;
        for (l, v) in out.iter_mut().enumerate() {
            if pick[l] {
                *v = a.0[l];
            }
        }
        Lanes(out)
    }
}

/// The AVX2 lanes: one 256-bit register. Its methods are only reached from
/// `Guidance::frames_avx2`, which runs where the CPU has AVX2.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{LANES, Simd};
    use std::arch::x86_64::*;

    #[derive(Clone, Copy)]
    pub(in crate::poser::sampling::guidance::lanes) struct Avx2(__m256);

    // SAFETY (every method): reached only inside `frames_avx2`, compiled for and run on AVX2.
    impl Simd for Avx2 {
        type Mask = __m256;
        #[inline(always)]
        fn splat(v: f32) -> Self {
            Avx2(unsafe { _mm256_set1_ps(v) })
        }
        #[inline(always)]
        fn from_array(a: [f32; LANES]) -> Self {
            Avx2(unsafe { _mm256_loadu_ps(a.as_ptr()) })
        }
        #[inline(always)]
        fn to_array(self) -> [f32; LANES] {
            let mut out = [0.0; LANES];
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), self.0) };
            out
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_add_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_sub_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_mul_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn div(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_div_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            Avx2(unsafe { _mm256_sqrt_ps(self.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // maxps returns its second operand where either is NaN
            Avx2(unsafe { _mm256_max_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn gt(self, o: Self) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn ge(self, o: Self) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_GE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn mask(m: [bool; LANES]) -> __m256 {
            let mut bits = [0i32; LANES];
            for (b, on) in bits.iter_mut().zip(m) {
                *b = -(on as i32);
            }
            unsafe { _mm256_castsi256_ps(_mm256_loadu_si256(bits.as_ptr().cast())) }
        }
        #[inline(always)]
        fn select(pick: __m256, a: Self, b: Self) -> Self {
            Avx2(unsafe { _mm256_blendv_ps(b.0, a.0, pick) })
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use avx2::Avx2;
