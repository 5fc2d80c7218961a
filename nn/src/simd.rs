//! Explicit SIMD for the sparse kernels: operations on a "line" of 16 lanes held in registers,
//! for each instruction set the kernels are compiled for. Written with `core::arch` intrinsics
//! rather than left to the auto-vectoriser, whose choices for these loops changed with the
//! target CPU (with `target-cpu=native` it kept the accumulators on the stack, 5x slower).
//!
//! The items are `pub` inside this private module only so that the sealed `Float` trait can
//! require them; nothing here is reachable from outside the crate.

use nalgebra::RealField;

/// Samples per line.
pub const LANES: usize = 16;

/// Portable code, no intrinsics (any CPU).
#[derive(Clone, Copy)]
pub struct Portable;

/// Proof that the CPU has AVX-512F, AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub struct Avx512(());

/// Proof that the CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub struct Avx2(());

#[cfg(target_arch = "x86_64")]
impl Avx512 {
    /// # Safety
    ///
    /// The CPU supports avx512f, avx2 and fma.
    pub(crate) unsafe fn new_unchecked() -> Self {
        Avx512(())
    }
}

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    /// # Safety
    ///
    /// The CPU supports avx2 and fma.
    pub(crate) unsafe fn new_unchecked() -> Self {
        Avx2(())
    }
}

/// Line operations of the scalar `Self` with the instruction set `I` (a token proving the CPU
/// supports it).
pub trait LineOps<I: Copy>: Sized + Copy {
    /// One line of `LANES` values in registers.
    type L: Copy;
    /// All lanes 0.
    fn zeros(isa: I) -> Self::L;
    /// All lanes `x`.
    fn broadcast(isa: I, x: Self) -> Self::L;
    /// Loads a line (any alignment).
    fn load_line(isa: I, src: &[Self; LANES]) -> Self::L;
    /// Stores a line (any alignment).
    fn store_line(isa: I, dst: &mut [Self; LANES], v: Self::L);
    /// `acc + a * b`, fused where the instruction set has FMA.
    fn mac(isa: I, acc: Self::L, a: Self::L, b: Self::L) -> Self::L;
    /// `a + b`.
    fn add_lines(isa: I, a: Self::L, b: Self::L) -> Self::L;
    /// Sum of the lanes.
    fn sum_line(isa: I, v: Self::L) -> Self;
}

/// Every instruction set's line operations (a supertrait of the sealed `Float`).
#[cfg(target_arch = "x86_64")]
pub trait AllLineOps: LineOps<Portable> + LineOps<Avx512> + LineOps<Avx2> {}
#[cfg(target_arch = "x86_64")]
impl<T: LineOps<Portable> + LineOps<Avx512> + LineOps<Avx2>> AllLineOps for T {}

/// Every instruction set's line operations (a supertrait of the sealed `Float`).
#[cfg(not(target_arch = "x86_64"))]
pub trait AllLineOps: LineOps<Portable> {}
#[cfg(not(target_arch = "x86_64"))]
impl<T: LineOps<Portable>> AllLineOps for T {}

impl<T: RealField + Copy> LineOps<Portable> for T {
    type L = [T; LANES];
    #[inline(always)]
    fn zeros(_: Portable) -> Self::L {
        [T::zero(); LANES]
    }
    #[inline(always)]
    fn broadcast(_: Portable, x: T) -> Self::L {
        [x; LANES]
    }
    #[inline(always)]
    fn load_line(_: Portable, src: &[T; LANES]) -> Self::L {
        *src
    }
    #[inline(always)]
    fn store_line(_: Portable, dst: &mut [T; LANES], v: Self::L) {
        *dst = v;
    }
    #[inline(always)]
    fn mac(_: Portable, acc: Self::L, a: Self::L, b: Self::L) -> Self::L {
        std::array::from_fn(|l| acc[l] + a[l] * b[l])
    }
    #[inline(always)]
    fn add_lines(_: Portable, a: Self::L, b: Self::L) -> Self::L {
        std::array::from_fn(|l| a[l] + b[l])
    }
    #[inline(always)]
    fn sum_line(_: Portable, v: Self::L) -> T {
        let mut v = v;
        let mut w = LANES;
        while w > 1 {
            w /= 2;
            for l in 0..w {
                let hi = v[l + w];
                v[l] += hi;
            }
        }
        v[0]
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{Avx2, Avx512, LANES, LineOps};

    // SAFETY (every `unsafe` block of this module): the methods take a token (`Avx512` or
    // `Avx2`) that exists only when the CPU has the instruction set the intrinsics need (see
    // its `new_unchecked`), and every pointer is derived from a reference to a whole line of
    // `LANES` values, so each load or store of `k` registers stays inside that line.

    impl LineOps<Avx512> for f32 {
        type L = __m512;
        #[inline(always)]
        fn zeros(_: Avx512) -> __m512 {
            // SAFETY: see the module comment.
            unsafe { _mm512_setzero_ps() }
        }
        #[inline(always)]
        fn broadcast(_: Avx512, x: f32) -> __m512 {
            // SAFETY: see the module comment.
            unsafe { _mm512_set1_ps(x) }
        }
        #[inline(always)]
        fn load_line(_: Avx512, src: &[f32; LANES]) -> __m512 {
            // SAFETY: see the module comment; 16 f32 are one register.
            unsafe { _mm512_loadu_ps(src.as_ptr()) }
        }
        #[inline(always)]
        fn store_line(_: Avx512, dst: &mut [f32; LANES], v: __m512) {
            // SAFETY: see the module comment; 16 f32 are one register.
            unsafe { _mm512_storeu_ps(dst.as_mut_ptr(), v) }
        }
        #[inline(always)]
        fn mac(_: Avx512, acc: __m512, a: __m512, b: __m512) -> __m512 {
            // SAFETY: see the module comment.
            unsafe { _mm512_fmadd_ps(a, b, acc) }
        }
        #[inline(always)]
        fn add_lines(_: Avx512, a: __m512, b: __m512) -> __m512 {
            // SAFETY: see the module comment.
            unsafe { _mm512_add_ps(a, b) }
        }
        #[inline(always)]
        fn sum_line(_: Avx512, v: __m512) -> f32 {
            // SAFETY: see the module comment.
            unsafe { _mm512_reduce_add_ps(v) }
        }
    }

    impl LineOps<Avx512> for f64 {
        type L = [__m512d; 2];
        #[inline(always)]
        fn zeros(_: Avx512) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm512_setzero_pd(); 2] }
        }
        #[inline(always)]
        fn broadcast(_: Avx512, x: f64) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm512_set1_pd(x); 2] }
        }
        #[inline(always)]
        fn load_line(_: Avx512, src: &[f64; LANES]) -> Self::L {
            let p = src.as_ptr();
            // SAFETY: see the module comment; 16 f64 are two registers of 8.
            unsafe { [_mm512_loadu_pd(p), _mm512_loadu_pd(p.add(8))] }
        }
        #[inline(always)]
        fn store_line(_: Avx512, dst: &mut [f64; LANES], v: Self::L) {
            let p = dst.as_mut_ptr();
            // SAFETY: see the module comment; 16 f64 are two registers of 8.
            unsafe {
                _mm512_storeu_pd(p, v[0]);
                _mm512_storeu_pd(p.add(8), v[1]);
            }
        }
        #[inline(always)]
        fn mac(_: Avx512, acc: Self::L, a: Self::L, b: Self::L) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm512_fmadd_pd(a[0], b[0], acc[0]), _mm512_fmadd_pd(a[1], b[1], acc[1])] }
        }
        #[inline(always)]
        fn add_lines(_: Avx512, a: Self::L, b: Self::L) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm512_add_pd(a[0], b[0]), _mm512_add_pd(a[1], b[1])] }
        }
        #[inline(always)]
        fn sum_line(_: Avx512, v: Self::L) -> f64 {
            // SAFETY: see the module comment.
            unsafe { _mm512_reduce_add_pd(_mm512_add_pd(v[0], v[1])) }
        }
    }

    impl LineOps<Avx2> for f32 {
        type L = [__m256; 2];
        #[inline(always)]
        fn zeros(_: Avx2) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm256_setzero_ps(); 2] }
        }
        #[inline(always)]
        fn broadcast(_: Avx2, x: f32) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm256_set1_ps(x); 2] }
        }
        #[inline(always)]
        fn load_line(_: Avx2, src: &[f32; LANES]) -> Self::L {
            let p = src.as_ptr();
            // SAFETY: see the module comment; 16 f32 are two registers of 8.
            unsafe { [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))] }
        }
        #[inline(always)]
        fn store_line(_: Avx2, dst: &mut [f32; LANES], v: Self::L) {
            let p = dst.as_mut_ptr();
            // SAFETY: see the module comment; 16 f32 are two registers of 8.
            unsafe {
                _mm256_storeu_ps(p, v[0]);
                _mm256_storeu_ps(p.add(8), v[1]);
            }
        }
        #[inline(always)]
        fn mac(_: Avx2, acc: Self::L, a: Self::L, b: Self::L) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm256_fmadd_ps(a[0], b[0], acc[0]), _mm256_fmadd_ps(a[1], b[1], acc[1])] }
        }
        #[inline(always)]
        fn add_lines(_: Avx2, a: Self::L, b: Self::L) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm256_add_ps(a[0], b[0]), _mm256_add_ps(a[1], b[1])] }
        }
        #[inline(always)]
        fn sum_line(_: Avx2, v: Self::L) -> f32 {
            // SAFETY: see the module comment.
            unsafe {
                let s = _mm256_add_ps(v[0], v[1]);
                let q = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s));
                let d = _mm_add_ps(q, _mm_movehl_ps(q, q));
                _mm_cvtss_f32(_mm_add_ss(d, _mm_movehdup_ps(d)))
            }
        }
    }

    impl LineOps<Avx2> for f64 {
        type L = [__m256d; 4];
        #[inline(always)]
        fn zeros(_: Avx2) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm256_setzero_pd(); 4] }
        }
        #[inline(always)]
        fn broadcast(_: Avx2, x: f64) -> Self::L {
            // SAFETY: see the module comment.
            unsafe { [_mm256_set1_pd(x); 4] }
        }
        #[inline(always)]
        fn load_line(_: Avx2, src: &[f64; LANES]) -> Self::L {
            let p = src.as_ptr();
            // SAFETY: see the module comment; 16 f64 are four registers of 4.
            unsafe { [0, 4, 8, 12].map(|k| _mm256_loadu_pd(p.add(k))) }
        }
        #[inline(always)]
        fn store_line(_: Avx2, dst: &mut [f64; LANES], v: Self::L) {
            let p = dst.as_mut_ptr();
            for (k, r) in v.into_iter().enumerate() {
                // SAFETY: see the module comment; register `k` covers lanes `4k..4k + 4`.
                unsafe { _mm256_storeu_pd(p.add(4 * k), r) }
            }
        }
        #[inline(always)]
        fn mac(_: Avx2, acc: Self::L, a: Self::L, b: Self::L) -> Self::L {
            // SAFETY: see the module comment.
            std::array::from_fn(|k| unsafe { _mm256_fmadd_pd(a[k], b[k], acc[k]) })
        }
        #[inline(always)]
        fn add_lines(_: Avx2, a: Self::L, b: Self::L) -> Self::L {
            // SAFETY: see the module comment.
            std::array::from_fn(|k| unsafe { _mm256_add_pd(a[k], b[k]) })
        }
        #[inline(always)]
        fn sum_line(_: Avx2, v: Self::L) -> f64 {
            // SAFETY: see the module comment.
            unsafe {
                let s = _mm256_add_pd(_mm256_add_pd(v[0], v[1]), _mm256_add_pd(v[2], v[3]));
                let q = _mm_add_pd(_mm256_castpd256_pd128(s), _mm256_extractf128_pd::<1>(s));
                _mm_cvtsd_f64(_mm_add_sd(q, _mm_unpackhi_pd(q, q)))
            }
        }
    }
}
