//! The dense layers' three f32 products (forward, input gradient, weight gradient) with
//! register-blocked AVX-512 and AVX2 micro-kernels that read the operands where they lie.
//!
//! Written by hand because a general GEMM (matrixmultiply, through nalgebra) packs both operands
//! into panels on every call, which at these shapes (batch 100 by 256 by 256 and by the heads)
//! costs as much as a tenth of an update, and fuses nothing. Here the layouts are already right
//! for one micro-kernel: the left operand is feature-major (one contiguous column of `m` values
//! per `k`), so its columns load straight into vector registers, and every right-hand value is
//! broadcast from memory at any stride. Only the weight gradient's `grad_y` is transposed once
//! per call (`n_out * batch` values, about 1% of its FLOPs). Bias and ReLU (forward) and ReLU's
//! backward mask (input gradient) are applied in the store.
//!
//! Rounding is matrixmultiply's, so that results stay bit for bit those of before: every output
//! is one chain of fused multiply-adds over `k` in order, starting from 0, in blocks of
//! [`KC`] whose partial sums are added to the output (`acc + 0` for the first block, `acc + c`
//! after), then the bias is added and ReLU taken, as `DenseLayer` did after nalgebra's product.

use crate::kernels::Isa;

/// The depth matrixmultiply's sgemm blocks `k` by (`S_KC`): sums of longer products are
/// rounded once per block, and so are they here.
const KC: usize = 256;

/// What the store does after the last block.
#[derive(Clone, Copy)]
pub(crate) enum Epilogue<'a> {
    /// Nothing.
    Plain,
    /// Adds `bias[j]` to column `j`, then ReLU if `relu`.
    Bias { bias: &'a [f32], relu: bool },
    /// ReLU's backward: keeps an output where `mask` (laid out like the output) is above 0.
    ReluMask(&'a [f32]),
}

/// `c[i + j ldc] = sum_k a[i + k lda] * b[k rs_b + j cs_b]` for `i < m`, `j < n`, then the
/// epilogue, with the rounding of the module doc. `false` (nothing written) on a CPU without
/// AVX2 and FMA: the caller then takes the general path.
#[allow(clippy::too_many_arguments)]
pub(crate) fn product(
    isa: Isa,
    (m, n, k): (usize, usize, usize),
    (a, lda): (&[f32], usize),
    (b, rs_b, cs_b): (&[f32], usize, usize),
    (c, ldc): (&mut [f32], usize),
    epilogue: Epilogue<'_>,
) -> bool {
    if m == 0 || n == 0 {
        return true;
    }
    // Every address the kernels touch lies inside the slices (the bounds the unsafe code needs).
    assert!(k > 0 && lda >= m && ldc >= m, "gemm: k {k}, lda {lda}, ldc {ldc}, m {m}");
    assert!(a.len() >= (k - 1) * lda + m, "gemm: a holds {} values", a.len());
    assert!(b.len() > (k - 1) * rs_b + (n - 1) * cs_b, "gemm: b holds {} values", b.len());
    assert!(c.len() >= (n - 1) * ldc + m, "gemm: c holds {} values", c.len());
    match epilogue {
        Epilogue::Plain => {}
        Epilogue::Bias { bias, .. } => assert!(bias.len() >= n, "gemm: bias of {} for {n} columns", bias.len()),
        Epilogue::ReluMask(mask) => assert!(mask.len() >= (n - 1) * ldc + m, "gemm: mask of {}", mask.len()),
    }
    let shape = Shape { m, n, k, lda, rs_b, cs_b, ldc };
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(token) = isa.avx512() {
            #[target_feature(enable = "avx512f,avx2,fma")]
            fn run(_: crate::simd::Avx512, s: Shape, a: &[f32], b: &[f32], c: &mut [f32], e: Epilogue<'_>) {
                x86::drive::<x86::Zmm, 2, 12>(s, a, b, c, e);
            }
            // SAFETY: the token proves avx512f, avx2 and fma (run-time detection in `Isa`).
            unsafe { run(token, shape, a, b, c, epilogue) };
            return true;
        }
        if let Some(token) = isa.avx2() {
            #[target_feature(enable = "avx2,fma")]
            fn run(_: crate::simd::Avx2, s: Shape, a: &[f32], b: &[f32], c: &mut [f32], e: Epilogue<'_>) {
                x86::drive::<x86::Ymm, 2, 6>(s, a, b, c, e);
            }
            // SAFETY: the token proves avx2 and fma (run-time detection in `Isa`).
            unsafe { run(token, shape, a, b, c, epilogue) };
            return true;
        }
    }
    let _ = (isa, shape, a, b, c, epilogue);
    false
}

/// Sizes and strides of one product (see [`product`]).
#[derive(Clone, Copy)]
pub(crate) struct Shape {
    m: usize,
    n: usize,
    k: usize,
    lda: usize,
    rs_b: usize,
    cs_b: usize,
    ldc: usize,
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{Epilogue, KC, Shape};

    /// One instruction set's vector of f32 lanes. The methods are only called from functions
    /// compiled with that instruction set's target features, after run-time detection.
    pub(super) trait Vector: Copy {
        const LANES: usize;
        type V: Copy;
        /// Which lanes a load or store touches.
        type M: Copy;
        unsafe fn zero() -> Self::V;
        unsafe fn set1(x: f32) -> Self::V;
        /// The first `lanes` lanes (1 to `LANES`).
        unsafe fn mask(lanes: usize) -> Self::M;
        /// The lanes of `m` from `p` (the rest 0); only those are read.
        unsafe fn load(p: *const f32, m: Self::M) -> Self::V;
        /// All lanes from `p`.
        unsafe fn load_full(p: *const f32) -> Self::V;
        /// The lanes of `m` of `v` to `p`; only those are written.
        unsafe fn store(p: *mut f32, m: Self::M, v: Self::V);
        unsafe fn fma(a: Self::V, b: Self::V, acc: Self::V) -> Self::V;
        unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
        /// ReLU: `v` where it is above 0, else +0.
        unsafe fn relu(v: Self::V) -> Self::V;
        /// `v` where `mask` is above 0, else +0.
        unsafe fn keep_where_positive(v: Self::V, mask: Self::V) -> Self::V;
    }

    /// AVX-512: 16 lanes, masked loads and stores for a partial vector.
    #[derive(Clone, Copy)]
    pub(super) struct Zmm;

    /// AVX2 with FMA: 8 lanes.
    #[derive(Clone, Copy)]
    pub(super) struct Ymm;

    // SAFETY (every `unsafe fn` and block below): callers run with the instruction set's target
    // features on a CPU that has them, and pass pointers to at least `lanes` readable (or
    // writable) f32; masked lanes are neither read nor written.
    impl Vector for Zmm {
        const LANES: usize = 16;
        type V = __m512;
        // AVX-512's masked loads and stores run at the speed of plain ones.
        type M = __mmask16;
        #[inline(always)]
        unsafe fn zero() -> __m512 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm512_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn set1(x: f32) -> __m512 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm512_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn mask(lanes: usize) -> __mmask16 {
            ((1u32 << lanes) - 1) as u16
        }
        #[inline(always)]
        unsafe fn load(p: *const f32, m: __mmask16) -> __m512 {
            // SAFETY: see above: only the lanes of `m` are read.
            unsafe { _mm512_maskz_loadu_ps(m, p) }
        }
        #[inline(always)]
        unsafe fn load_full(p: *const f32) -> __m512 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm512_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, m: __mmask16, v: __m512) {
            // SAFETY: see above: only the lanes of `m` are written.
            unsafe { _mm512_mask_storeu_ps(p, m, v) }
        }
        #[inline(always)]
        unsafe fn fma(a: __m512, b: __m512, acc: __m512) -> __m512 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm512_fmadd_ps(a, b, acc) }
        }
        #[inline(always)]
        unsafe fn add(a: __m512, b: __m512) -> __m512 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm512_add_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn relu(v: __m512) -> __m512 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm512_maskz_mov_ps(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(v, _mm512_setzero_ps()), v) }
        }
        #[inline(always)]
        unsafe fn keep_where_positive(v: __m512, mask: __m512) -> __m512 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm512_maskz_mov_ps(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(mask, _mm512_setzero_ps()), v) }
        }
    }

    impl Vector for Ymm {
        const LANES: usize = 8;
        type V = __m256;
        // `None`: all 8 lanes, plain loads and stores (AVX2's masked ones are slower).
        type M = Option<__m256i>;
        #[inline(always)]
        unsafe fn zero() -> __m256 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm256_setzero_ps() }
        }
        #[inline(always)]
        unsafe fn set1(x: f32) -> __m256 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm256_set1_ps(x) }
        }
        #[inline(always)]
        unsafe fn mask(lanes: usize) -> Option<__m256i> {
            // SAFETY: see the comment above the impls.
            let index = unsafe { _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7) };
            // SAFETY: see the comment above the impls.
            (lanes < 8).then(|| unsafe { _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes as i32), index) })
        }
        #[inline(always)]
        unsafe fn load(p: *const f32, m: Option<__m256i>) -> __m256 {
            match m {
                // SAFETY: see above: 8 readable f32 at `p`.
                None => unsafe { _mm256_loadu_ps(p) },
                // SAFETY: see above: only the lanes whose mask word is negative are read.
                Some(m) => unsafe { _mm256_maskload_ps(p, m) },
            }
        }
        #[inline(always)]
        unsafe fn load_full(p: *const f32) -> __m256 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm256_loadu_ps(p) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, m: Option<__m256i>, v: __m256) {
            match m {
                // SAFETY: see above: 8 writable f32 at `p`.
                None => unsafe { _mm256_storeu_ps(p, v) },
                // SAFETY: see above: only the lanes whose mask word is negative are written.
                Some(m) => unsafe { _mm256_maskstore_ps(p, m, v) },
            }
        }
        #[inline(always)]
        unsafe fn fma(a: __m256, b: __m256, acc: __m256) -> __m256 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm256_fmadd_ps(a, b, acc) }
        }
        #[inline(always)]
        unsafe fn add(a: __m256, b: __m256) -> __m256 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm256_add_ps(a, b) }
        }
        #[inline(always)]
        unsafe fn relu(v: __m256) -> __m256 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm256_and_ps(v, _mm256_cmp_ps::<_CMP_GT_OQ>(v, _mm256_setzero_ps())) }
        }
        #[inline(always)]
        unsafe fn keep_where_positive(v: __m256, mask: __m256) -> __m256 {
            // SAFETY: see the comment above the impls.
            unsafe { _mm256_and_ps(v, _mm256_cmp_ps::<_CMP_GT_OQ>(mask, _mm256_setzero_ps())) }
        }
    }

    /// Tiles of `MV` vectors of rows by `NR` columns over the whole output, `k` in blocks of
    /// [`KC`]. Each column tile's block of `b` is first copied into a small contiguous panel
    /// (at most `KC` by `NR` values, in L1), so that the kernel's broadcasts are at fixed
    /// offsets whatever `b`'s strides; the row tiles then stream by.
    #[inline(always)]
    pub(super) fn drive<S: Vector, const MV: usize, const NR: usize>(
        s: Shape,
        a: &[f32],
        b: &[f32],
        c: &mut [f32],
        e: Epilogue<'_>,
    ) {
        let vectors = s.m.div_ceil(S::LANES);
        let last_lanes = s.m - (vectors - 1) * S::LANES;
        let blocks = s.k.div_ceil(KC);
        let mut panel = [0.0f32; KC * 12];
        debug_assert!(NR <= 12);
        for j0 in (0..s.n).step_by(NR) {
            let nr = NR.min(s.n - j0);
            for block in 0..blocks {
                let k0 = block * KC;
                let kc = KC.min(s.k - k0);
                for kk in 0..kc {
                    let row = (k0 + kk) * s.rs_b + j0 * s.cs_b;
                    for j in 0..nr {
                        panel[kk * nr + j] = b[row + j * s.cs_b];
                    }
                }
                for v0 in (0..vectors).step_by(MV) {
                    let mv = MV.min(vectors - v0);
                    let t = Tile {
                        i0: v0 * S::LANES,
                        j0,
                        kc,
                        k0,
                        lanes_of_last: if v0 + mv == vectors { last_lanes } else { S::LANES },
                        first: block == 0,
                        last: block + 1 == blocks,
                    };
                    // SAFETY: `product` checked that every index below m, n, k lies inside the
                    // slices, and the tile stays below them (`mv`, `nr`, `lanes_of_last`); the
                    // panel holds `kc` rows of `nr` values.
                    unsafe { tile_of::<S, NR>(mv, nr, s, t, a, &panel, c, e) };
                }
            }
        }
    }

    /// Where one tile lies and which block of `k` it sums.
    #[derive(Clone, Copy)]
    struct Tile {
        i0: usize,
        j0: usize,
        k0: usize,
        kc: usize,
        lanes_of_last: usize,
        first: bool,
        last: bool,
    }

    /// The kernel for `mv` (1 or 2) vectors by `nr` columns, each a compile-time shape, the
    /// last vector masked or not.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tile_of<S: Vector, const NR: usize>(
        mv: usize,
        nr: usize,
        s: Shape,
        t: Tile,
        a: &[f32],
        panel: &[f32],
        c: &mut [f32],
        e: Epilogue<'_>,
    ) {
        macro_rules! by_columns {
            ($mv:literal, $masked:literal) => {
                // SAFETY: the caller's guarantee, for this shape.
                unsafe {
                    match nr {
                        1 => kernel::<S, $mv, 1, $masked>(s, t, a, panel, c, e),
                        2 => kernel::<S, $mv, 2, $masked>(s, t, a, panel, c, e),
                        3 => kernel::<S, $mv, 3, $masked>(s, t, a, panel, c, e),
                        4 => kernel::<S, $mv, 4, $masked>(s, t, a, panel, c, e),
                        5 => kernel::<S, $mv, 5, $masked>(s, t, a, panel, c, e),
                        6 if NR == 6 => kernel::<S, $mv, NR, $masked>(s, t, a, panel, c, e),
                        6 => kernel::<S, $mv, 6, $masked>(s, t, a, panel, c, e),
                        7 => kernel::<S, $mv, 7, $masked>(s, t, a, panel, c, e),
                        8 => kernel::<S, $mv, 8, $masked>(s, t, a, panel, c, e),
                        9 => kernel::<S, $mv, 9, $masked>(s, t, a, panel, c, e),
                        10 => kernel::<S, $mv, 10, $masked>(s, t, a, panel, c, e),
                        11 => kernel::<S, $mv, 11, $masked>(s, t, a, panel, c, e),
                        _ => kernel::<S, $mv, NR, $masked>(s, t, a, panel, c, e),
                    }
                }
            };
        }
        let masked = t.lanes_of_last < S::LANES;
        match (mv, masked) {
            (2, false) => by_columns!(2, false),
            (2, true) => by_columns!(2, true),
            (_, false) => by_columns!(1, false),
            (_, true) => by_columns!(1, true),
        }
    }

    /// One `MV` x `NR` tile over one block of `k`: the accumulators stay in registers, each
    /// `a` column is loaded once per `k` (its last vector masked if `MASKED`) and each panel
    /// value broadcast from memory.
    #[inline(always)]
    unsafe fn kernel<S: Vector, const MV: usize, const NR: usize, const MASKED: bool>(
        s: Shape,
        t: Tile,
        a: &[f32],
        panel: &[f32],
        c: &mut [f32],
        e: Epilogue<'_>,
    ) {
        let (a, panel, c) = (a.as_ptr(), panel.as_ptr(), c.as_mut_ptr());
        // SAFETY: (the whole body) the caller's guarantee that rows i0..i0 + (MV - 1) LANES +
        // lanes_of_last, columns j0..j0 + NR and k0..k0 + kc lie inside the operands, and that
        // the panel holds kc rows of NR values.
        unsafe {
            let full = S::mask(S::LANES);
            let last = S::mask(t.lanes_of_last);
            let mask_of = |v: usize| if MASKED && v + 1 == MV { last } else { full };
            let mut acc = [[S::zero(); MV]; NR];
            let mut column = a.add(t.k0 * s.lda + t.i0);
            let mut row = panel;
            for _ in 0..t.kc {
                let av: [S::V; MV] = std::array::from_fn(|v| {
                    if MASKED && v + 1 == MV {
                        S::load(column.add(v * S::LANES), last)
                    } else {
                        S::load_full(column.add(v * S::LANES))
                    }
                });
                for (j, acc) in acc.iter_mut().enumerate() {
                    let bj = S::set1(*row.add(j));
                    for v in 0..MV {
                        acc[v] = S::fma(av[v], bj, acc[v]);
                    }
                }
                column = column.add(s.lda);
                row = row.add(NR);
            }
            for (j, acc) in acc.iter().enumerate() {
                let at = (t.j0 + j) * s.ldc + t.i0;
                for (v, &sum) in acc.iter().enumerate() {
                    let out = c.add(at + v * S::LANES);
                    let before = if t.first { S::zero() } else { S::load(out, mask_of(v)) };
                    let mut value = S::add(sum, before);
                    if t.last {
                        match e {
                            Epilogue::Plain => {}
                            Epilogue::Bias { bias, relu } => {
                                value = S::add(value, S::set1(bias[t.j0 + j]));
                                if relu {
                                    value = S::relu(value);
                                }
                            }
                            Epilogue::ReluMask(mask) => {
                                let m = S::load(mask.as_ptr().add(at + v * S::LANES), mask_of(v));
                                value = S::keep_where_positive(value, m);
                            }
                        }
                    }
                    S::store(out, mask_of(v), value);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    /// Values of many magnitudes and signs, an eighth of them 0 (as after a ReLU).
    fn random(rows: usize, cols: usize, rng: &mut Xoshiro256PlusPlus) -> DMatrix<f32> {
        DMatrix::from_fn(rows, cols, |_, _| {
            if rng.random::<f32>() < 0.125 {
                0.0
            } else {
                rng.random_range(-1.0f32..1.0) * 10f32.powi(rng.random_range(-3..3))
            }
        })
    }

    fn bits(m: &DMatrix<f32>) -> Vec<u32> {
        m.iter().map(|v| v.to_bits()).collect()
    }

    /// The kernels of every instruction set this CPU has (the portable one has none).
    fn kernel_sets() -> Vec<Isa> {
        let sets: Vec<Isa> = Isa::available().into_iter().skip(1).collect();
        println!("instruction sets with kernels here: {sets:?}");
        sets
    }

    /// Awkward shapes: rows not a multiple of 16 or 8, column counts around the tile width,
    /// depths beyond matrixmultiply's block of 256 (the dense input layers at n_f 0.98); every
    /// dimension above 5, where nalgebra hands products to matrixmultiply.
    const SHAPES: [(usize, usize, usize); 12] = [
        (100, 256, 256),
        (100, 256, 17),
        (100, 6, 256),
        (256, 170, 100),
        (7, 13, 9),
        (17, 12, 600),
        (33, 25, 257),
        (16, 11, 512),
        (100, 256, 850),
        (6, 6, 6),
        (31, 7, 40),
        (256, 17, 100),
    ];

    /// Bit for bit nalgebra's product (matrixmultiply's sgemm at these sizes), with the right
    /// operand in either orientation, with bias and ReLU, and with ReLU's backward mask.
    #[test]
    fn products_are_bit_for_bit_those_of_nalgebras_gemm() {
        let seed = 20261222;
        println!("seed {seed}");
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        for isa in kernel_sets() {
            for (m, n, k) in SHAPES {
                let a = random(m, k, &mut rng);
                let b = random(k, n, &mut rng);
                let bias: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
                let mask = random(m, n, &mut rng);
                let mut expected = DMatrix::<f32>::zeros(m, n);
                expected.gemm(1.0, &a, &b, 0.0);
                let (bt, what) = (b.transpose(), format!("{isa:?} m {m} n {n} k {k}"));
                for (b_slice, rs, cs) in [(b.as_slice(), 1, k), (bt.as_slice(), n, 1)] {
                    let mut c = DMatrix::<f32>::from_element(m, n, f32::NAN);
                    let done = product(
                        isa,
                        (m, n, k),
                        (a.as_slice(), m),
                        (b_slice, rs, cs),
                        (c.as_mut_slice(), m),
                        Epilogue::Plain,
                    );
                    assert!(done, "{what}");
                    assert_eq!(bits(&c), bits(&expected), "{what}, b strides {rs} {cs}");
                }
                for relu in [false, true] {
                    let mut c = DMatrix::<f32>::zeros(m, n);
                    let epilogue = Epilogue::Bias { bias: &bias, relu };
                    product(isa, (m, n, k), (a.as_slice(), m), (b.as_slice(), 1, k), (c.as_mut_slice(), m), epilogue);
                    // What `DenseLayer::forward_act` did after nalgebra's product.
                    let mut reference = expected.clone();
                    for (col, &bj) in reference.as_mut_slice().chunks_exact_mut(m).zip(&bias) {
                        for v in col {
                            *v = if relu { (*v + bj).max(0.0) } else { *v + bj };
                        }
                    }
                    assert_eq!(bits(&c), bits(&reference), "{what}, bias, relu {relu}");
                }
                let mut c = DMatrix::<f32>::zeros(m, n);
                let epilogue = Epilogue::ReluMask(mask.as_slice());
                product(isa, (m, n, k), (a.as_slice(), m), (b.as_slice(), 1, k), (c.as_mut_slice(), m), epilogue);
                let reference = expected.zip_map(&mask, |v, a| if a > 0.0 { v } else { 0.0 });
                assert_eq!(bits(&c), bits(&reference), "{what}, ReLU mask");
            }
        }
    }

    /// The output's leading dimension may exceed its rows; nothing outside the rows is written.
    #[test]
    fn a_strided_output_keeps_the_rows_outside_the_product() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let (m, n, k, ldc) = (20, 9, 30, 37);
        let (a, b) = (random(m, k, &mut rng), random(k, n, &mut rng));
        let mut expected = DMatrix::<f32>::zeros(m, n);
        expected.gemm(1.0, &a, &b, 0.0);
        for isa in kernel_sets() {
            let mut c = vec![-7.0f32; ldc * n];
            product(isa, (m, n, k), (a.as_slice(), m), (b.as_slice(), 1, k), (&mut c, ldc), Epilogue::Plain);
            for j in 0..n {
                let column = &c[j * ldc..(j + 1) * ldc];
                assert_eq!(&column[..m], expected.column(j).as_slice(), "{isa:?} column {j}");
                assert!(column[m..].iter().all(|&v| v == -7.0), "{isa:?} column {j}: rows past m untouched");
            }
        }
    }

    #[test]
    #[should_panic(expected = "gemm: a holds")]
    fn an_operand_too_short_for_its_shape_is_refused() {
        let isa = Isa::detected();
        let (a, b, mut c) = (vec![0.0f32; 10], vec![0.0f32; 100], vec![0.0f32; 100]);
        product(isa, (6, 6, 6), (&a, 6), (&b, 1, 6), (&mut c, 6), Epilogue::Plain);
    }
}
