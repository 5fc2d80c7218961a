//! Kernels of the sparse layer, specialised at run time for the CPU (AVX-512, AVX2+FMA, or
//! portable) and written with explicit SIMD (`crate::simd`).
//!
//! The batch is dense and only the weights are sparse, so the weights are stored by output neuron
//! (CSR over outputs: for output `j`, its sorted input indices and their weights) and activations
//! are feature-major (a `(batch, features)` column-major matrix, one contiguous column per
//! feature):
//!
//! - forward: for output `j`, the accumulators of the whole batch (up to 128 samples per pass on
//!   AVX-512) stay in registers while the input columns of `j`'s connections stream by; the
//!   result is written once to the contiguous output column `j`;
//! - weight gradient, needed only at existing connections (a sampled dense-dense product): for
//!   connection `(i, j)`, the dot product of input column `i` and output-gradient column `j` over
//!   the batch, with column `j` held in registers;
//! - input gradient: `grad_x[:, i] += w_ij * grad_y[:, j]` (a scatter by rows into contiguous
//!   columns), with column `j` held in registers, optionally only for inputs in a sub-range.
//!
//! For the first two, the inputs are visited in blocks of 2048 columns (0.9 MiB once packed),
//! each block first copied into a packed, cache-line-aligned layout whose columns are padded
//! with zeros to a multiple of 16 samples (a per-thread scratch buffer that is reused, so no
//! allocation after the first call). Every input column is then a run of whole cache lines that
//! the loads stream without split lines or scalar tails, and the columns a row fetches at random
//! come from a block that stays in L2 even for 37,600 inputs; these kernels are bound by how fast
//! such random columns arrive from L2, not by arithmetic. The input gradient visits the inputs
//! in the same blocks, so the part of `grad_x` it scatters into stays in L2.
//!
//! Every cost is proportional to the number of existing connections, never to `n_in * n_out`
//! (the packing copies the input once, `batch * n_in`). Each sample's output depends only on its
//! own row of the batch and is computed in the same order whatever the batch size, so a sample
//! gives bit-identical outputs in a batch of 1 or 100.

use std::any::{Any, TypeId};
use std::cell::RefCell;
use std::ops::Range;

use crate::Float;
#[cfg(target_arch = "x86_64")]
use crate::simd::{Avx2, Avx512};
use crate::simd::{LANES, LineOps, Portable};

pub(crate) use isa::Isa;

/// A borrowed CSR-by-output weight structure whose indices are known to be valid, so the
/// kernels can skip per-entry bounds checks.
#[derive(Clone, Copy)]
pub(crate) struct Csr<'a, T> {
    n_in: usize,
    row_ptr: &'a [usize],
    cols: &'a [u32],
    vals: &'a [T],
}

impl<'a, T> Csr<'a, T> {
    /// # Safety
    ///
    /// `row_ptr` is non-empty and non-decreasing with `row_ptr[last] <= cols.len()`,
    /// `vals.len() == cols.len()`, and every `cols[e] < n_in`. The kernels read input columns
    /// `cols[e]` of a `(batch, n_in)` matrix without checking.
    pub(crate) unsafe fn new_unchecked(n_in: usize, row_ptr: &'a [usize], cols: &'a [u32], vals: &'a [T]) -> Self {
        debug_assert!(!row_ptr.is_empty() && row_ptr.windows(2).all(|w| w[0] <= w[1]));
        debug_assert!(row_ptr[row_ptr.len() - 1] <= cols.len() && vals.len() == cols.len());
        debug_assert!(cols.iter().all(|&c| (c as usize) < n_in));
        Csr { n_in, row_ptr, cols, vals }
    }

    fn n_out(&self) -> usize {
        self.row_ptr.len() - 1
    }

    /// Entries of row `j` whose input index lies in `cols` (all of them if `full`).
    #[inline(always)]
    fn entries(&self, j: usize, cols: &Range<usize>, full: bool) -> Range<usize> {
        let e = self.row_ptr[j]..self.row_ptr[j + 1];
        if full {
            return e;
        }
        let row = &self.cols[e.clone()];
        let a = row.partition_point(|&c| (c as usize) < cols.start);
        let b = row.partition_point(|&c| (c as usize) < cols.end);
        e.start + a..e.start + b
    }
}

mod isa {
    use std::sync::OnceLock;

    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub(super) enum Kind {
        Portable,
        #[cfg(target_arch = "x86_64")]
        Avx2Fma,
        #[cfg(target_arch = "x86_64")]
        Avx512,
    }

    /// An instruction set the running CPU supports. Only this module can create one, and only
    /// after checking the CPU, which is what makes calling the specialised kernels sound.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub(crate) struct Isa(Kind);

    impl Isa {
        /// The best instruction set of this CPU (detected once).
        pub(crate) fn detected() -> Isa {
            static BEST: OnceLock<Isa> = OnceLock::new();
            *BEST.get_or_init(|| *Isa::available().last().expect("portable is always available"))
        }

        /// Every instruction set this CPU supports, from the portable one to the best.
        pub(crate) fn available() -> Vec<Isa> {
            let mut out = vec![Isa(Kind::Portable)];
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    out.push(Isa(Kind::Avx2Fma));
                    if std::arch::is_x86_feature_detected!("avx512f") {
                        out.push(Isa(Kind::Avx512));
                    }
                }
            }
            out
        }

        pub(super) fn kind(self) -> Kind {
            self.0
        }
    }
}

/// Generates `$name(isa, args..)`, which runs `$imp::<T, V, MAXNV>(token, args..)` with the
/// line operations `V` of the instruction set `isa`, compiled with its target features; `MAXNV`
/// is the number of 16-lane lines held in registers per pass.
macro_rules! multiversion {
    (fn $name:ident<T>($($arg:ident: $ty:ty),* $(,)?) => $imp:ident;) => {
        fn $name<T: Float>(isa: Isa, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx2,fma")]
            fn avx512<T: Float>(v: Avx512, $($arg: $ty),*) {
                $imp::<T, Avx512, 8>(v, $($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn avx2<T: Float>(v: Avx2, $($arg: $ty),*) {
                $imp::<T, Avx2, 4>(v, $($arg),*)
            }
            match isa.kind() {
                #[cfg(target_arch = "x86_64")]
                isa::Kind::Avx512 => {
                    // SAFETY: an `Isa` of kind Avx512 exists only after run-time detection of
                    // avx512f, avx2 and fma on this CPU (module `isa`), which is what both the
                    // token and the target features of `avx512` require.
                    unsafe { avx512::<T>(Avx512::new_unchecked(), $($arg),*) }
                }
                #[cfg(target_arch = "x86_64")]
                isa::Kind::Avx2Fma => {
                    // SAFETY: an `Isa` of kind Avx2Fma exists only after run-time detection of
                    // avx2 and fma on this CPU (module `isa`), which is what both the token and
                    // the target features of `avx2` require.
                    unsafe { avx2::<T>(Avx2::new_unchecked(), $($arg),*) }
                }
                isa::Kind::Portable => $imp::<T, Portable, 2>(Portable, $($arg),*),
            }
        }
    };
}

/// `LANES` values aligned to a cache line.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line<T>([T; LANES]);

/// A block of input columns in packed form: column `block.start + i` is
/// `lines[i * nv..(i + 1) * nv]`, samples past the batch are 0.
#[derive(Clone, Copy)]
struct Packed<'a, T> {
    lines: &'a [Line<T>],
    nv: usize,
    block: Block,
}

/// The same layout, being written (the input gradient of a block).
struct PackedMut<'a, T> {
    lines: &'a mut [Line<T>],
    nv: usize,
    block: Block,
}

thread_local! {
    static SCRATCH_F32: RefCell<Vec<Line<f32>>> = const { RefCell::new(Vec::new()) };
    static SCRATCH_F64: RefCell<Vec<Line<f64>>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` on this thread's scratch buffer of lines for `T` (contents unspecified).
fn with_scratch<T: Float, R>(f: impl FnOnce(&mut Vec<Line<T>>) -> R) -> R {
    fn run<U: Float, T: Float, R>(cell: &RefCell<Vec<Line<U>>>, f: impl FnOnce(&mut Vec<Line<T>>) -> R) -> Option<R> {
        let mut guard = cell.borrow_mut();
        (&mut *guard as &mut dyn Any).downcast_mut::<Vec<Line<T>>>().map(f)
    }
    let out = if TypeId::of::<T>() == TypeId::of::<f32>() {
        SCRATCH_F32.with(|cell| run(cell, f))
    } else {
        SCRATCH_F64.with(|cell| run(cell, f))
    };
    out.expect("Float is implemented for f32 and f64 only")
}

/// Packs columns `block` of the `(batch, n_in)` column-major `x` into this thread's scratch
/// buffer and runs `f` on them. `batch > 0`.
fn with_packed<T: Float, R>(x: &[T], batch: usize, block: Block, f: impl FnOnce(Packed<'_, T>) -> R) -> R {
    let x = &x[block.start * batch..block.end * batch];
    with_scratch(|buf| {
        let nv = batch.div_ceil(LANES);
        buf.resize(x.len() / batch * nv, Line([T::zero(); LANES]));
        for (col, lines) in x.chunks_exact(batch).zip(buf.chunks_exact_mut(nv)) {
            for (line, src) in lines.iter_mut().zip(col.chunks(LANES)) {
                line.0[..src.len()].copy_from_slice(src);
                line.0[src.len()..].fill(T::zero());
            }
        }
        f(Packed { lines: buf, nv, block })
    })
}

/// `s[start..start + N]` as an array, unchecked.
///
/// # Safety
///
/// `start + N <= s.len()`.
#[inline(always)]
unsafe fn load<T, const N: usize>(s: &[T], start: usize) -> &[T; N] {
    debug_assert!(start + N <= s.len());
    // SAFETY: in bounds by the caller's guarantee; `[T; N]` has the alignment of `T`.
    unsafe { &*s.as_ptr().add(start).cast::<[T; N]>() }
}

/// `s[start..start + N]` as a mutable array, unchecked.
///
/// # Safety
///
/// `start + N <= s.len()`.
#[inline(always)]
unsafe fn load_mut<T, const N: usize>(s: &mut [T], start: usize) -> &mut [T; N] {
    debug_assert!(start + N <= s.len());
    // SAFETY: in bounds by the caller's guarantee; `[T; N]` has the alignment of `T`; the
    // returned borrow is tied to the unique borrow of `s`.
    unsafe { &mut *s.as_mut_ptr().add(start).cast::<[T; N]>() }
}

/// Runs `$f::<T, V, NV>(g0, ..)` over `$n` lines in groups `g0..g0 + NV`, `NV <= $max`.
macro_rules! for_each_line_group {
    ($n:expr, $max:expr, |$g0:ident| $f:ident::<$t:ty, $v:ty>($($arg:expr),*)) => {{
        let mut $g0 = 0;
        while $g0 < $n {
            let n = ($n - $g0).min($max);
            match n {
                8 => $f::<$t, $v, 8>($($arg),*),
                7 => $f::<$t, $v, 7>($($arg),*),
                6 => $f::<$t, $v, 6>($($arg),*),
                5 => $f::<$t, $v, 5>($($arg),*),
                4 => $f::<$t, $v, 4>($($arg),*),
                3 => $f::<$t, $v, 3>($($arg),*),
                2 => $f::<$t, $v, 2>($($arg),*),
                _ => $f::<$t, $v, 1>($($arg),*),
            }
            $g0 += n;
        }
    }};
}

/// Input columns per block. The kernels visit the inputs block by block, so the columns they
/// fetch at random come from a packed block that stays in L2 however wide the layer is (0.9 MiB
/// at batch 100 in f32; 37,600 inputs would be 17 MiB). The same blocks for every batch size
/// keep a sample's result independent of the batch size.
const BLOCK_COLS: usize = 2048;

/// A block of input columns `start..end`; `whole` if it is the entire input.
#[derive(Clone, Copy)]
struct Block {
    start: usize,
    end: usize,
    whole: bool,
}

impl Block {
    fn range(self) -> Range<usize> {
        self.start..self.end
    }
}

/// The blocks of `cols` (inputs of a layer with `n_in` inputs).
fn blocks(cols: Range<usize>, n_in: usize) -> impl Iterator<Item = Block> {
    (cols.start..cols.end).step_by(BLOCK_COLS).map(move |start| {
        let end = (start + BLOCK_COLS).min(cols.end);
        Block { start, end, whole: start == 0 && end == n_in }
    })
}

/// `y = x W^T + b` for a `(batch, n_in)` input `x` and a `(batch, n_out)` output `y`, both
/// column-major slices.
pub(crate) fn forward<T: Float>(isa: Isa, a: Csr<'_, T>, bias: &[T], x: &[T], batch: usize, y: &mut [T]) {
    assert_eq!(x.len(), batch * a.n_in, "sparse forward: input length");
    assert_eq!(y.len(), batch * a.n_out(), "sparse forward: output length");
    assert_eq!(bias.len(), a.n_out(), "sparse forward: bias length");
    if batch == 0 {
        return;
    }
    for block in blocks(0..a.n_in, a.n_in) {
        with_packed(x, batch, block, |xp| forward_packed(isa, a, bias, xp, batch, y));
    }
}

multiversion! {
    fn forward_packed<T>(a: Csr<'_, T>, bias: &[T], xp: Packed<'_, T>, batch: usize, y: &mut [T]) => forward_impl;
}

#[inline(always)]
fn forward_impl<T: Float + LineOps<V>, V: Copy, const MAXNV: usize>(
    v: V,
    a: Csr<'_, T>,
    bias: &[T],
    xp: Packed<'_, T>,
    batch: usize,
    y: &mut [T],
) {
    assert_eq!(xp.lines.len(), (xp.block.end - xp.block.start) * xp.nv, "sparse forward: packed length");
    assert!(xp.nv * LANES >= batch, "sparse forward: packed width");
    for_each_line_group!(xp.nv, MAXNV, |g0| forward_pass::<T, V>(v, a, bias, xp, batch, g0, y));
}

#[inline(always)]
fn forward_pass<T: Float + LineOps<V>, V: Copy, const NV: usize>(
    v: V,
    a: Csr<'_, T>,
    bias: &[T],
    xp: Packed<'_, T>,
    batch: usize,
    g0: usize,
    y: &mut [T],
) {
    let block = xp.block;
    let (start, end) = (g0 * LANES, batch.min((g0 + NV) * LANES));
    let cols = block.range();
    let first = block.start == 0;
    for (j, &b) in bias.iter().enumerate() {
        let e = a.entries(j, &cols, block.whole);
        let mut acc = [T::zeros(v); NV];
        for (&c, &w) in a.cols[e.clone()].iter().zip(&a.vals[e]) {
            // SAFETY: `entries` keeps `block.start <= c < block.end`, `g0 + NV <= nv` (line
            // groups) and `lines.len() == (block.end - block.start) * nv` (asserted), so the
            // lines lie inside the packed block.
            let xl = unsafe { load::<Line<T>, NV>(xp.lines, (c as usize - block.start) * xp.nv + g0) };
            let ws = T::broadcast(v, w);
            for k in 0..NV {
                acc[k] = T::mac(v, acc[k], ws, T::load_line(v, &xl[k].0));
            }
        }
        let base = T::broadcast(v, if first { b } else { T::zero() });
        let mut res = [Line([T::zero(); LANES]); NV];
        for k in 0..NV {
            T::store_line(v, &mut res[k].0, T::add_lines(v, acc[k], base));
        }
        let out = &mut y[j * batch + start..j * batch + end];
        for (chunk, line) in out.chunks_mut(LANES).zip(&res) {
            for (o, &r) in chunk.iter_mut().zip(&line.0) {
                *o = if first { r } else { *o + r };
            }
        }
    }
}

/// Weight gradient at the existing connections: `gw[e] = sum_k x[k, i_e] * gy[k, j_e]`.
pub(crate) fn weight_grad<T: Float>(isa: Isa, a: Csr<'_, T>, x: &[T], gy: &[T], batch: usize, gw: &mut [T]) {
    assert_eq!(x.len(), batch * a.n_in, "sparse weight_grad: input length");
    assert_eq!(gy.len(), batch * a.n_out(), "sparse weight_grad: grad_y length");
    assert_eq!(gw.len(), a.cols.len(), "sparse weight_grad: gradient length");
    gw.fill(T::zero());
    if batch == 0 {
        return;
    }
    for block in blocks(0..a.n_in, a.n_in) {
        with_packed(x, batch, block, |xp| weight_grad_packed(isa, a, xp, gy, batch, gw));
    }
}

multiversion! {
    fn weight_grad_packed<T>(a: Csr<'_, T>, xp: Packed<'_, T>, gy: &[T], batch: usize, gw: &mut [T]) => weight_grad_impl;
}

#[inline(always)]
fn weight_grad_impl<T: Float + LineOps<V>, V: Copy, const MAXNV: usize>(
    v: V,
    a: Csr<'_, T>,
    xp: Packed<'_, T>,
    gy: &[T],
    batch: usize,
    gw: &mut [T],
) {
    assert_eq!(xp.lines.len(), (xp.block.end - xp.block.start) * xp.nv, "sparse weight_grad: packed length");
    assert!(xp.nv * LANES >= batch, "sparse weight_grad: packed width");
    for_each_line_group!(xp.nv, MAXNV, |g0| weight_grad_pass::<T, V>(v, a, xp, gy, batch, g0, gw));
}

#[inline(always)]
fn weight_grad_pass<T: Float + LineOps<V>, V: Copy, const NV: usize>(
    v: V,
    a: Csr<'_, T>,
    xp: Packed<'_, T>,
    gy: &[T],
    batch: usize,
    g0: usize,
    gw: &mut [T],
) {
    let block = xp.block;
    let (start, end) = (g0 * LANES, batch.min((g0 + NV) * LANES));
    let cols = block.range();
    for j in 0..a.n_out() {
        let mut padded = [Line([T::zero(); LANES]); NV];
        for (line, src) in padded.iter_mut().zip(gy[j * batch + start..j * batch + end].chunks(LANES)) {
            line.0[..src.len()].copy_from_slice(src);
        }
        let g: [<T as LineOps<V>>::L; NV] = std::array::from_fn(|k| T::load_line(v, &padded[k].0));
        let e = a.entries(j, &cols, block.whole);
        for (&c, o) in a.cols[e.clone()].iter().zip(&mut gw[e]) {
            // SAFETY: as in `forward_pass`.
            let xl = unsafe { load::<Line<T>, NV>(xp.lines, (c as usize - block.start) * xp.nv + g0) };
            // Two accumulators (even and odd lines) halve the dependency chain.
            let (mut even, mut odd) = (T::zeros(v), T::zeros(v));
            for k in 0..NV {
                let x = T::load_line(v, &xl[k].0);
                if k % 2 == 0 {
                    even = T::mac(v, even, x, g[k]);
                } else {
                    odd = T::mac(v, odd, x, g[k]);
                }
            }
            *o += T::sum_line(v, T::add_lines(v, even, odd));
        }
    }
}

/// Input gradient for the inputs in `cols`: `gx[:, i - cols.start] = sum_j w_ij gy[:, j]`,
/// `gx` a `(batch, cols.len())` column-major slice (overwritten). Block by block, the scatter
/// goes to a zeroed, packed copy of the block of `gx` (whole aligned lines) that is then copied
/// out.
pub(crate) fn input_grad<T: Float>(isa: Isa, a: Csr<'_, T>, gy: &[T], batch: usize, cols: Range<usize>, gx: &mut [T]) {
    assert!(cols.start <= cols.end && cols.end <= a.n_in, "sparse input_grad: column range");
    assert_eq!(gy.len(), batch * a.n_out(), "sparse input_grad: grad_y length");
    assert_eq!(gx.len(), batch * cols.len(), "sparse input_grad: output length");
    if batch == 0 {
        return;
    }
    let nv = batch.div_ceil(LANES);
    for block in blocks(cols.clone(), a.n_in) {
        with_scratch(|buf| {
            buf.clear();
            buf.resize((block.end - block.start) * nv, Line([T::zero(); LANES]));
            input_grad_block(isa, a, gy, batch, PackedMut { lines: buf, nv, block });
            let out = &mut gx[(block.start - cols.start) * batch..(block.end - cols.start) * batch];
            for (col, lines) in out.chunks_exact_mut(batch).zip(buf.chunks_exact(nv)) {
                for (dst, line) in col.chunks_mut(LANES).zip(lines.iter()) {
                    dst.copy_from_slice(&line.0[..dst.len()]);
                }
            }
        });
    }
}

multiversion! {
    fn input_grad_block<T>(a: Csr<'_, T>, gy: &[T], batch: usize, out: PackedMut<'_, T>) => input_grad_impl;
}

#[inline(always)]
fn input_grad_impl<T: Float + LineOps<V>, V: Copy, const MAXNV: usize>(
    v: V,
    a: Csr<'_, T>,
    gy: &[T],
    batch: usize,
    mut out: PackedMut<'_, T>,
) {
    assert_eq!(out.lines.len(), (out.block.end - out.block.start) * out.nv, "sparse input_grad: packed length");
    assert!(out.nv * LANES >= batch, "sparse input_grad: packed width");
    for_each_line_group!(out.nv, MAXNV, |g0| input_grad_pass::<T, V>(v, a, gy, batch, g0, &mut out));
}

#[inline(always)]
fn input_grad_pass<T: Float + LineOps<V>, V: Copy, const NV: usize>(
    v: V,
    a: Csr<'_, T>,
    gy: &[T],
    batch: usize,
    g0: usize,
    out: &mut PackedMut<'_, T>,
) {
    let (block, nv) = (out.block, out.nv);
    let (start, end) = (g0 * LANES, batch.min((g0 + NV) * LANES));
    let cols = block.range();
    for j in 0..a.n_out() {
        let e = a.entries(j, &cols, block.whole);
        if e.is_empty() {
            continue;
        }
        let mut padded = [Line([T::zero(); LANES]); NV];
        for (line, src) in padded.iter_mut().zip(gy[j * batch + start..j * batch + end].chunks(LANES)) {
            line.0[..src.len()].copy_from_slice(src);
        }
        let g: [<T as LineOps<V>>::L; NV] = std::array::from_fn(|k| T::load_line(v, &padded[k].0));
        for (&c, &w) in a.cols[e.clone()].iter().zip(&a.vals[e]) {
            let ws = T::broadcast(v, w);
            // SAFETY: `entries` keeps `block.start <= c < block.end`, `g0 + NV <= nv` (line
            // groups) and `out.lines.len() == (block.end - block.start) * nv` (asserted), so the lines
            // lie inside `out`.
            let ol = unsafe { load_mut::<Line<T>, NV>(out.lines, (c as usize - block.start) * nv + g0) };
            for k in 0..NV {
                let sum = T::mac(v, T::load_line(v, &ol[k].0), ws, g[k]);
                T::store_line(v, &mut ol[k].0, sum);
            }
        }
    }
}

/// `out[j] = sum of column j` of a column-major matrix with `rows` rows (bias gradients).
pub(crate) fn column_sums<T: Float>(m: &[T], rows: usize, out: &mut [T]) {
    assert_eq!(m.len(), rows * out.len(), "column sums: lengths");
    if rows == 0 {
        out.fill(T::zero());
        return;
    }
    for (o, col) in out.iter_mut().zip(m.chunks_exact(rows)) {
        let mut acc = [T::zero(); LANES];
        let mut chunks = col.chunks_exact(LANES);
        for c in &mut chunks {
            for (a, &x) in acc.iter_mut().zip(c) {
                *a += x;
            }
        }
        let mut w = LANES;
        while w > 1 {
            w /= 2;
            for l in 0..w {
                let hi = acc[l + w];
                acc[l] += hi;
            }
        }
        *o = chunks.remainder().iter().fold(acc[0], |s, &x| s + x);
    }
}

#[cfg(test)]
mod tests {
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    use super::*;

    /// A random CSR structure with sorted, unique columns per row.
    fn random_csr(rng: &mut StdRng, n_in: usize, n_out: usize, density: f64) -> (Vec<usize>, Vec<u32>, Vec<f64>) {
        let mut row_ptr = vec![0];
        let mut cols = Vec::new();
        for _ in 0..n_out {
            for i in 0..n_in {
                if rng.random::<f64>() < density {
                    cols.push(i as u32);
                }
            }
            row_ptr.push(cols.len());
        }
        let vals = cols.iter().map(|_| rng.random_range(-1.0..1.0)).collect();
        (row_ptr, cols, vals)
    }

    fn close(a: &[f64], b: &[f64], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() < 1e-12 * (1.0 + y.abs()), "{what}[{k}]: {x} vs {y}");
        }
    }

    /// Every instruction set this CPU has, against plain loops, over batch sizes that exercise
    /// every chunk width, partial lines and several line groups.
    #[test]
    fn kernels_match_naive_loops_on_every_isa() {
        let seed = 0x5eed_u64 ^ u64::from(std::process::id());
        let mut rng = StdRng::seed_from_u64(seed);
        let (n_in, n_out) = (37, 11);
        let (row_ptr, cols, vals) = random_csr(&mut rng, n_in, n_out, 0.4);
        // SAFETY: `random_csr` builds valid offsets and column indices below `n_in`.
        let a = unsafe { Csr::new_unchecked(n_in, &row_ptr, &cols, &vals) };
        let bias: Vec<f64> = (0..n_out).map(|_| rng.random_range(-1.0..1.0)).collect();
        for batch in [1, 3, 4, 5, 16, 17, 100, 129, 300] {
            let x: Vec<f64> = (0..batch * n_in).map(|_| rng.random_range(-1.0..1.0)).collect();
            let gy: Vec<f64> = (0..batch * n_out).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut y_ref = vec![0.0; batch * n_out];
            let mut gw_ref = vec![0.0; cols.len()];
            let mut gx_ref = vec![0.0; batch * n_in];
            for j in 0..n_out {
                for e in row_ptr[j]..row_ptr[j + 1] {
                    let i = cols[e] as usize;
                    for k in 0..batch {
                        y_ref[j * batch + k] += vals[e] * x[i * batch + k];
                        gw_ref[e] += x[i * batch + k] * gy[j * batch + k];
                        gx_ref[i * batch + k] += vals[e] * gy[j * batch + k];
                    }
                }
                for k in 0..batch {
                    y_ref[j * batch + k] += bias[j];
                }
            }
            let sums_ref: Vec<f64> = gy.chunks(batch).map(|c| c.iter().sum()).collect();
            for isa in Isa::available() {
                let what = format!("seed {seed}, {isa:?}, batch {batch}");
                let mut y = vec![f64::NAN; batch * n_out];
                forward(isa, a, &bias, &x, batch, &mut y);
                close(&y, &y_ref, &format!("{what}: forward"));
                let mut gw = vec![f64::NAN; cols.len()];
                weight_grad(isa, a, &x, &gy, batch, &mut gw);
                close(&gw, &gw_ref, &format!("{what}: weight grad"));
                let mut gx = vec![f64::NAN; batch * n_in];
                input_grad(isa, a, &gy, batch, 0..n_in, &mut gx);
                close(&gx, &gx_ref, &format!("{what}: input grad"));
                let mut sub = vec![f64::NAN; batch * 9];
                input_grad(isa, a, &gy, batch, 20..29, &mut sub);
                close(&sub, &gx_ref[20 * batch..29 * batch], &format!("{what}: input sub-range"));
                let mut sums = vec![f64::NAN; n_out];
                column_sums(&gy, batch, &mut sums);
                close(&sums, &sums_ref, &format!("{what}: column sums"));
            }
        }
    }

    /// In f32 the vectorised paths agree with the portable one, across several blocks of inputs
    /// and with the packed scratch reused across calls of different shapes.
    #[test]
    fn f32_paths_agree() {
        let mut rng = StdRng::seed_from_u64(3);
        for (n_in, n_out, batch) in [(300, 20, 100), (5, 3, 1), (64, 64, 130), (2100, 4, 33)] {
            let (row_ptr, cols, vals64) = random_csr(&mut rng, n_in, n_out, 0.2);
            let vals: Vec<f32> = vals64.iter().map(|&v| v as f32).collect();
            // SAFETY: `random_csr` builds valid offsets and column indices below `n_in`.
            let a = unsafe { Csr::new_unchecked(n_in, &row_ptr, &cols, &vals) };
            let bias = vec![0.5f32; n_out];
            let x: Vec<f32> = (0..batch * n_in).map(|_| rng.random_range(-1.0..1.0)).collect();
            let gy: Vec<f32> = (0..batch * n_out).map(|_| rng.random_range(-1.0..1.0)).collect();
            let close = |p: &[f32], q: &[f32], what: &str| {
                for (k, (p, q)) in p.iter().zip(q).enumerate() {
                    assert!((p - q).abs() < 1e-4 * (1.0 + q.abs()), "{what}[{k}]: {p} vs {q}");
                }
            };
            let mut reference = None;
            for isa in Isa::available() {
                let mut y = vec![0.0; batch * n_out];
                forward(isa, a, &bias, &x, batch, &mut y);
                let mut gw = vec![0.0; cols.len()];
                weight_grad(isa, a, &x, &gy, batch, &mut gw);
                let mut gx = vec![0.0; batch * n_in];
                input_grad(isa, a, &gy, batch, 0..n_in, &mut gx);
                match &reference {
                    None => reference = Some((y, gw, gx)),
                    Some((y0, gw0, gx0)) => {
                        close(&y, y0, &format!("{isa:?} forward"));
                        close(&gw, gw0, &format!("{isa:?} weight grad"));
                        close(&gx, gx0, &format!("{isa:?} input grad"));
                    }
                }
            }
        }
    }
}
