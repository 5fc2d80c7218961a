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
    /// The sum of the lanes of every line; instruction sets with a cheaper transposing
    /// reduction of many lines at once override it.
    #[inline(always)]
    fn sum_lines<const G: usize>(isa: I, v: &[Self::L; G]) -> [Self; G] {
        std::array::from_fn(|e| Self::sum_line(isa, v[e]))
    }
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
        #[inline(always)]
        fn sum_lines<const G: usize>(isa: Avx512, v: &[__m512; G]) -> [f32; G] {
            let mut out = [0.0; G];
            let mut chunks = v.chunks_exact(LANES);
            for (o, c) in out.chunks_exact_mut(LANES).zip(&mut chunks) {
                let c: &[__m512; LANES] = c.try_into().expect("chunks of LANES lines");
                // SAFETY: see the module comment; `o` is exactly 16 f32.
                unsafe { _mm512_storeu_ps(o.as_mut_ptr(), transpose_sum(isa, c)) }
            }
            let done = out.len() - chunks.remainder().len();
            for (o, &l) in out[done..].iter_mut().zip(chunks.remainder()) {
                *o = Self::sum_line(isa, l);
            }
            out
        }
    }

    /// Lane `e` of the result is the sum of the lanes of `v[e]`: a tree of 45 shuffles and
    /// additions instead of 16 separate reductions of ~8 dependent steps each.
    #[inline(always)]
    fn transpose_sum(isa: Avx512, v: &[__m512; LANES]) -> __m512 {
        // SAFETY: see the module comment (only register operations).
        unsafe {
            // Within each 128-bit chunk: lanes 0, 2 hold partial sums of `x`, lanes 1, 3 of `y`.
            let mut pairs = [_mm512_setzero_ps(); 8];
            for (i, p) in pairs.iter_mut().enumerate() {
                let (x, y) = (v[2 * i], v[2 * i + 1]);
                *p = _mm512_add_ps(_mm512_unpacklo_ps(x, y), _mm512_unpackhi_ps(x, y));
            }
            // Each 128-bit chunk: its part of the sums of 4 consecutive lines.
            let mut quads = [_mm512_setzero_ps(); 4];
            for (i, q) in quads.iter_mut().enumerate() {
                let (x, y) = (_mm512_castps_pd(pairs[2 * i]), _mm512_castps_pd(pairs[2 * i + 1]));
                let (lo, hi) = (_mm512_unpacklo_pd(x, y), _mm512_unpackhi_pd(x, y));
                *q = _mm512_add_ps(_mm512_castpd_ps(lo), _mm512_castpd_ps(hi));
            }
            let octs = [fold(isa, quads[0], quads[1]), fold(isa, quads[2], quads[3])];
            fold(isa, octs[0], octs[1])
        }
    }

    /// Chunks `[x0 + x1, x2 + x3, y0 + y1, y2 + y3]` of the 128-bit chunks `x0..x3`, `y0..y3`.
    #[inline(always)]
    fn fold(_: Avx512, x: __m512, y: __m512) -> __m512 {
        // SAFETY: see the module comment (only register operations).
        unsafe {
            let even = _mm512_shuffle_f32x4::<0b10_00_10_00>(x, y);
            let odd = _mm512_shuffle_f32x4::<0b11_01_11_01>(x, y);
            _mm512_add_ps(even, odd)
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
#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// The transposing reduction of 16 lines (and the remainder after it) against one sum per line.
    #[test]
    fn avx512_sum_lines_match_sum_line() {
        let detected = |f: &str| match f {
            "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
            "avx2" => std::arch::is_x86_feature_detected!("avx2"),
            _ => std::arch::is_x86_feature_detected!("fma"),
        };
        if !["avx512f", "avx2", "fma"].into_iter().all(detected) {
            return;
        }
        // SAFETY: the three features the token stands for were just detected.
        let isa = unsafe { Avx512::new_unchecked() };
        let lines: [[f32; LANES]; 19] = std::array::from_fn(|e| std::array::from_fn(|l| (e * 100 + l * l) as f32));
        let v = lines.map(|l| <f32 as LineOps<Avx512>>::load_line(isa, &l));
        let expected: Vec<f32> = lines.iter().map(|l| l.iter().sum()).collect();
        assert_eq!(<f32 as LineOps<Avx512>>::sum_lines(isa, &v).to_vec(), expected);
    }
}
