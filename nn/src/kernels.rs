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
//! For the first two, the inputs are visited in blocks of whole groups of 64 columns, as many as
//! keep the block's lines within 32 KiB (one group at batch 100 in f32, eight at batch 1). Each
//! block is first copied into a packed, cache-line-aligned layout whose columns are padded with
//! zeros to a multiple of 16 samples, in a per-thread scratch buffer that is reused (no
//! allocation after the first call). The columns a row fetches at random then come from L1
//! rather than L2, which served them at about half the rate the FMAs consume them; the layer
//! keeps, for every group and row, where the row's entries of that group start
//! ([`block_starts`]), so a block's entries of a row are found without a search. The forward
//! pass keeps its running sums in a packed copy of `y` between blocks; the weight gradient
//! reduces the vectors of 16 connections of a row at once (one transposing tree instead of 16
//! separate horizontal sums). The input gradient visits the inputs in blocks of 2048 columns, so
//! the part of `grad_x` it scatters into stays in L2.
//!
//! Every cost is proportional to the number of existing connections, never to `n_in * n_out`
//! (the packing copies the input once, `batch * n_in`). Each sample's output depends only on its
//! own row of the batch and is one chain of additions in storage order starting from the bias,
//! whatever the batch size or the blocks, so a sample gives bit-identical outputs in a batch of 1
//! or 100.

use std::any::{Any, TypeId};
use std::cell::RefCell;
use std::ops::Range;

use crate::Float;
#[cfg(target_arch = "x86_64")]
use crate::simd::{Avx2, Avx512};
use crate::simd::{LANES, LineOps, Portable};

pub(crate) use isa::Isa;

/// Input columns per group of [`block_starts`]; the forward and weight-gradient kernels visit
/// the inputs in blocks of whole groups.
pub(crate) const GROUP_COLS: usize = 64;

/// For every group `g` of [`GROUP_COLS`] inputs (`g = 0..=groups`, the last one past the inputs)
/// and every row `j`: `starts[g * n_out + j]`, the first entry of row `j` whose input is at least
/// `g * GROUP_COLS`. Row `j`'s entries with inputs in groups `g0..g1` are then
/// `starts[g0 * n_out + j]..starts[g1 * n_out + j]`. Needs sorted rows with inputs below `n_in`
/// and fewer than `u32::MAX` entries.
pub(crate) fn block_starts(n_in: usize, row_ptr: &[usize], cols: &[u32]) -> Vec<u32> {
    let n_out = row_ptr.len() - 1;
    let groups = n_in.div_ceil(GROUP_COLS);
    let mut starts = vec![0u32; (groups + 1) * n_out];
    for j in 0..n_out {
        let (mut e, end) = (row_ptr[j], row_ptr[j + 1]);
        for g in 0..=groups {
            while e < end && (cols[e] as usize) < g * GROUP_COLS {
                e += 1;
            }
            starts[g * n_out + j] = u32::try_from(e).expect("fewer than u32::MAX connections");
        }
    }
    starts
}

/// A borrowed CSR-by-output weight structure whose indices are known to be valid, so the
/// kernels can skip per-entry bounds checks.
#[derive(Clone, Copy)]
pub(crate) struct Csr<'a, T> {
    n_in: usize,
    row_ptr: &'a [usize],
    cols: &'a [u32],
    vals: &'a [T],
    starts: &'a [u32],
}

impl<'a, T> Csr<'a, T> {
    /// # Safety
    ///
    /// `row_ptr` is non-empty and non-decreasing with `row_ptr[last] <= cols.len()`,
    /// `vals.len() == cols.len()`, every `cols[e] < n_in`, every row sorted, and `starts` is
    /// `block_starts(n_in, row_ptr, cols)`. The kernels read input columns `cols[e]` of a
    /// `(batch, n_in)` matrix, and the entries of a row that `starts` assigns to a block of
    /// input columns in a packed copy of that block, without checking.
    pub(crate) unsafe fn new_unchecked(
        n_in: usize,
        row_ptr: &'a [usize],
        cols: &'a [u32],
        vals: &'a [T],
        starts: &'a [u32],
    ) -> Self {
        debug_assert!(!row_ptr.is_empty() && row_ptr.windows(2).all(|w| w[0] <= w[1]));
        debug_assert!(row_ptr[row_ptr.len() - 1] <= cols.len() && vals.len() == cols.len());
        debug_assert!(cols.iter().all(|&c| (c as usize) < n_in));
        debug_assert!(starts == block_starts(n_in, row_ptr, cols));
        Csr { n_in, row_ptr, cols, vals, starts }
    }

    fn n_out(&self) -> usize {
        self.row_ptr.len() - 1
    }

    fn groups(&self) -> usize {
        self.n_in.div_ceil(GROUP_COLS)
    }

    /// For every row, its first entry with an input in group `g` or later.
    #[inline(always)]
    fn group_starts(&self, g: usize) -> &'a [u32] {
        let n = self.n_out();
        &self.starts[g * n..(g + 1) * n]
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

        /// The AVX-512 token, if this is the AVX-512 instruction set.
        #[cfg(target_arch = "x86_64")]
        pub(crate) fn avx512(self) -> Option<crate::simd::Avx512> {
            // SAFETY: an `Isa` of kind Avx512 exists only after run-time detection of avx512f,
            // avx2 and fma on this CPU (`available`).
            (self.0 == Kind::Avx512).then(|| unsafe { crate::simd::Avx512::new_unchecked() })
        }

        /// The AVX2 token, if this is the AVX2 + FMA instruction set (not AVX-512's).
        #[cfg(target_arch = "x86_64")]
        pub(crate) fn avx2(self) -> Option<crate::simd::Avx2> {
            // SAFETY: an `Isa` of kind Avx2Fma exists only after run-time detection of avx2 and
            // fma on this CPU (`available`).
            (self.0 == Kind::Avx2Fma).then(|| unsafe { crate::simd::Avx2::new_unchecked() })
        }
    }
}

/// Generates `$name(isa, args..)`, which runs `$imp::<T, V, C..>(token, args..)` with the line
/// operations `V` of the instruction set `isa`, compiled with its target features, and the
/// constants `C..` given for that instruction set (the first is always the number of 16-lane
/// lines held in registers per pass).
macro_rules! multiversion {
    (
        fn $name:ident<T>($($arg:ident: $ty:ty),* $(,)?)
            => $imp:ident::<[$($c512:expr),+], [$($c2:expr),+], [$($cp:expr),+]>;
    ) => {
        fn $name<T: Float>(isa: Isa, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx2,fma")]
            fn avx512<T: Float>(v: Avx512, $($arg: $ty),*) {
                $imp::<T, Avx512, $($c512),+>(v, $($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn avx2<T: Float>(v: Avx2, $($arg: $ty),*) {
                $imp::<T, Avx2, $($c2),+>(v, $($arg),*)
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
                isa::Kind::Portable => $imp::<T, Portable, $($cp),+>(Portable, $($arg),*),
            }
        }
    };
}

/// `LANES` values aligned to a cache line.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line<T>([T; LANES]);

/// A block of input columns in packed form: the inputs of groups `groups`, column `start + i`
/// being `lines[i * nv..(i + 1) * nv]`, samples past the batch 0.
#[derive(Clone, Copy)]
struct XBlock<'a, T> {
    lines: &'a [Line<T>],
    nv: usize,
    start: usize,
    groups: (usize, usize),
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

/// Copies the columns of the column-major `src` (`batch` rows) into `dst`, `nv` lines per
/// column, padding each column with zeros. Whole lines are copied as arrays: a slice copy of
/// run-time length would call `memcpy` for each line.
fn pack<T: Float>(src: &[T], batch: usize, nv: usize, dst: &mut [Line<T>]) {
    debug_assert_eq!(src.len() / batch * nv, dst.len());
    for (col, lines) in src.chunks_exact(batch).zip(dst.chunks_exact_mut(nv)) {
        let (whole, tail) = col.as_chunks::<LANES>();
        for (line, s) in lines.iter_mut().zip(whole) {
            line.0 = *s;
        }
        if let Some(last) = lines.get_mut(whole.len()) {
            last.0 = std::array::from_fn(|l| tail.get(l).copied().unwrap_or(T::zero()));
        }
    }
}

/// The inverse of [`pack`]: the first `batch` samples of each column of `src` into `dst`.
fn unpack<T: Float>(src: &[Line<T>], batch: usize, nv: usize, dst: &mut [T]) {
    debug_assert_eq!(dst.len() / batch * nv, src.len());
    for (col, lines) in dst.chunks_exact_mut(batch).zip(src.chunks_exact(nv)) {
        let (whole, tail) = col.as_chunks_mut::<LANES>();
        for (d, line) in whole.iter_mut().zip(lines) {
            *d = line.0;
        }
        if let Some(last) = lines.get(whole.len()) {
            for (d, &s) in tail.iter_mut().zip(&last.0) {
                *d = s;
            }
        }
    }
}

/// Bytes of packed input a forward or weight-gradient pass fetches from (of a 48 KiB L1).
const L1_BYTES: usize = 32 * 1024;

/// Groups per block for `nv` lines per column (a pass holds at most 8 lines per column).
fn groups_per_block<T>(nv: usize) -> usize {
    (L1_BYTES / (nv.min(8) * size_of::<Line<T>>() * GROUP_COLS)).max(1)
}

/// Runs `f` on every block of `x` (a `(batch, n_in)` column-major input) in packed form, in
/// order, with `scratch` (`rows * nv` lines, for the caller's packed `y` or `grad_y`) alongside.
fn for_each_block<T: Float>(
    a: Csr<'_, T>,
    x: &[T],
    batch: usize,
    rows: usize,
    mut f: impl FnMut(&mut [Line<T>], XBlock<'_, T>),
    finish: impl FnOnce(&mut [Line<T>]),
) {
    let nv = batch.div_ceil(LANES);
    let span = groups_per_block::<T>(nv);
    with_scratch(|buf| {
        buf.resize((rows + (span * GROUP_COLS).min(a.n_in)) * nv, Line([T::zero(); LANES]));
        let (scratch, xbuf) = buf.split_at_mut(rows * nv);
        for g0 in (0..a.groups()).step_by(span) {
            let g1 = (g0 + span).min(a.groups());
            let (start, end) = (g0 * GROUP_COLS, (g1 * GROUP_COLS).min(a.n_in));
            let lines = &mut xbuf[..(end - start) * nv];
            pack(&x[start * batch..end * batch], batch, nv, lines);
            f(scratch, XBlock { lines, nv, start, groups: (g0, g1) });
        }
        finish(scratch);
    });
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

/// Runs `$f::<P.., NV>(g0, ..)` over `$n` lines in groups `g0..g0 + NV`, `NV <= $max`.
macro_rules! for_each_line_group {
    ($n:expr, $max:expr, |$g0:ident| $f:ident::<$($p:tt),+>($($arg:expr),*)) => {{
        let mut $g0 = 0;
        while $g0 < $n {
            let n = ($n - $g0).min($max);
            match n {
                8 => $f::<$($p),+, 8>($($arg),*),
                7 => $f::<$($p),+, 7>($($arg),*),
                6 => $f::<$($p),+, 6>($($arg),*),
                5 => $f::<$($p),+, 5>($($arg),*),
                4 => $f::<$($p),+, 4>($($arg),*),
                3 => $f::<$($p),+, 3>($($arg),*),
                2 => $f::<$($p),+, 2>($($arg),*),
                _ => $f::<$($p),+, 1>($($arg),*),
            }
            $g0 += n;
        }
    }};
}

/// Runs `$body` with `$i` bound to each of 0..16, written out 16 times.
macro_rules! unroll16 {
    (|$i:ident| $body:block) => {
        unroll16!(@ $i $body; 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15)
    };
    (@ $i:ident $body:block; $($n:literal)*) => {
        $({
            let $i: usize = $n;
            $body
        })*
    };
}

/// Input columns per block of the input gradient, whose scatter into a packed block of `grad_x`
/// then stays in L2 however wide the layer is (0.9 MiB at batch 100 in f32; 37,600 inputs would
/// be 17 MiB).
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
/// column-major slices. Every row's running sums stay in a packed copy of `y` between blocks.
pub(crate) fn forward<T: Float>(isa: Isa, a: Csr<'_, T>, bias: &[T], x: &[T], batch: usize, y: &mut [T]) {
    assert_eq!(x.len(), batch * a.n_in, "sparse forward: input length");
    assert_eq!(y.len(), batch * a.n_out(), "sparse forward: output length");
    assert_eq!(bias.len(), a.n_out(), "sparse forward: bias length");
    if batch == 0 {
        return;
    }
    let nv = batch.div_ceil(LANES);
    for_each_block(a, x, batch, a.n_out(), |yp, xb| forward_block(isa, a, bias, xb, yp), |yp| unpack(yp, batch, nv, y));
}

multiversion! {
    fn forward_block<T>(a: Csr<'_, T>, bias: &[T], xb: XBlock<'_, T>, yp: &mut [Line<T>])
        => forward_impl::<[8], [4], [2]>;
}

#[inline(always)]
fn forward_impl<T: Float + LineOps<V>, V: Copy, const MAXNV: usize>(
    v: V,
    a: Csr<'_, T>,
    bias: &[T],
    xb: XBlock<'_, T>,
    yp: &mut [Line<T>],
) {
    check_block(a, xb, "sparse forward");
    assert_eq!(yp.len(), a.n_out() * xb.nv, "sparse forward: packed output length");
    for_each_line_group!(xb.nv, MAXNV, |l0| forward_pass::<T, V>(v, a, bias, xb, l0, yp));
}

/// The invariants the passes' unchecked loads rely on: the block holds exactly the columns of
/// its groups, `nv` lines each.
fn check_block<T>(a: Csr<'_, T>, xb: XBlock<'_, T>, what: &str) {
    let (g0, g1) = xb.groups;
    assert!(g0 < g1 && g1 <= a.groups(), "{what}: block groups");
    assert_eq!(xb.start, g0 * GROUP_COLS, "{what}: block start");
    assert_eq!(xb.lines.len(), ((g1 * GROUP_COLS).min(a.n_in) - xb.start) * xb.nv, "{what}: packed length");
}

#[inline(always)]
fn forward_pass<T: Float + LineOps<V>, V: Copy, const NV: usize>(
    v: V,
    a: Csr<'_, T>,
    bias: &[T],
    xb: XBlock<'_, T>,
    l0: usize,
    yp: &mut [Line<T>],
) {
    let (nv, first) = (xb.nv, xb.groups.0 == 0);
    let (lo, hi) = (a.group_starts(xb.groups.0), a.group_starts(xb.groups.1));
    for (j, (&s, &e)) in lo.iter().zip(hi).enumerate() {
        // SAFETY: `yp.len() == n_out * nv` (asserted), `j < n_out` and `l0 + NV <= nv` (line
        // groups).
        let yl = unsafe { load_mut::<Line<T>, NV>(yp, j * nv + l0) };
        let mut acc = [T::broadcast(v, bias[j]); NV];
        if !first {
            for k in 0..NV {
                acc[k] = T::load_line(v, &yl[k].0);
            }
        }
        let e = s as usize..e as usize;
        prefetch_row(a, lo, j);
        for (&c, &w) in a.cols[e.clone()].iter().zip(&a.vals[e]) {
            // SAFETY: `block_starts` (a `Csr` invariant) gives the entries of the block's groups,
            // whose inputs `c` lie in the block, `xb.start <= c < xb.start + columns`; the block
            // has `nv` lines per column (`check_block`) and `l0 + NV <= nv` (line groups).
            let xl = unsafe { load::<Line<T>, NV>(xb.lines, (c as usize - xb.start) * nv + l0) };
            let ws = T::broadcast(v, w);
            for k in 0..NV {
                acc[k] = T::mac(v, acc[k], ws, T::load_line(v, &xl[k].0));
            }
        }
        for k in 0..NV {
            T::store_line(v, &mut yl[k].0, acc[k]);
        }
    }
}

/// Asks for row `j + 2`'s entries of this block to be fetched into L1: the 256 rows of a pass
/// read their entries at 256 different places, more streams than the hardware prefetchers
/// follow, and a row's entries left L1 since the previous block.
#[inline(always)]
fn prefetch_row<T>(a: Csr<'_, T>, lo: &[u32], j: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(&e) = lo.get(j + 2) {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: a prefetch is a hint that never faults, whatever the address (which may lie
        // past the arrays, hence `wrapping_add`); SSE is part of x86_64.
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(a.cols.as_ptr().wrapping_add(e as usize).cast());
            _mm_prefetch::<_MM_HINT_T0>(a.vals.as_ptr().wrapping_add(e as usize).cast());
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (a, lo, j);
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
    let nv = batch.div_ceil(LANES);
    let mut packed = false;
    for_each_block(
        a,
        x,
        batch,
        a.n_out(),
        |gyp, xb| {
            if !packed {
                pack(gy, batch, nv, gyp);
                packed = true;
            }
            weight_grad_block(isa, a, xb, gyp, gw);
        },
        |_| {},
    );
}

multiversion! {
    fn weight_grad_block<T>(a: Csr<'_, T>, xb: XBlock<'_, T>, gyp: &[Line<T>], gw: &mut [T])
        => weight_grad_impl::<[8, 16], [4, 4], [2, 4]>;
}

#[inline(always)]
fn weight_grad_impl<T: Float + LineOps<V>, V: Copy, const MAXNV: usize, const G: usize>(
    v: V,
    a: Csr<'_, T>,
    xb: XBlock<'_, T>,
    gyp: &[Line<T>],
    gw: &mut [T],
) {
    check_block(a, xb, "sparse weight_grad");
    assert_eq!(gyp.len(), a.n_out() * xb.nv, "sparse weight_grad: packed grad_y length");
    for_each_line_group!(xb.nv, MAXNV, |l0| weight_grad_pass::<T, V, G>(v, a, xb, gyp, l0, gw));
}

/// One line group of a block. The connections of a row go in chunks of `G`, whose `G` vector
/// sums are reduced together.
#[inline(always)]
fn weight_grad_pass<T: Float + LineOps<V>, V: Copy, const G: usize, const NV: usize>(
    v: V,
    a: Csr<'_, T>,
    xb: XBlock<'_, T>,
    gyp: &[Line<T>],
    l0: usize,
    gw: &mut [T],
) {
    let nv = xb.nv;
    let (lo, hi) = (a.group_starts(xb.groups.0), a.group_starts(xb.groups.1));
    for (j, (&s, &e)) in lo.iter().zip(hi).enumerate() {
        if s == e {
            continue;
        }
        // SAFETY: `gyp.len() == n_out * nv` (asserted), `j < n_out` and `l0 + NV <= nv` (line
        // groups).
        let gl = unsafe { load::<Line<T>, NV>(gyp, j * nv + l0) };
        let g: [<T as LineOps<V>>::L; NV] = std::array::from_fn(|k| T::load_line(v, &gl[k].0));
        let e = s as usize..e as usize;
        for (cs, out) in a.cols[e.clone()].chunks(G).zip(gw[e].chunks_mut(G)) {
            let mut acc = [T::zeros(v); G];
            // Unrolled by hand (LLVM keeps a loop over `acc` in memory): every index below is a
            // constant, so the accumulators stay in registers.
            unroll16!(|i| {
                if i < G
                    && let Some(&c) = cs.get(i)
                {
                    // SAFETY: as in `forward_pass`.
                    let xl = unsafe { load::<Line<T>, NV>(xb.lines, (c as usize - xb.start) * nv + l0) };
                    for k in 0..NV {
                        acc[i] = T::mac(v, acc[i], T::load_line(v, &xl[k].0), g[k]);
                    }
                }
            });
            let sums = T::sum_lines(v, &acc);
            match <&mut [T; G]>::try_from(&mut *out) {
                Ok(whole) => {
                    for (o, s) in whole.iter_mut().zip(sums) {
                        *o += s;
                    }
                }
                Err(_) => {
                    for (o, s) in out.iter_mut().zip(sums) {
                        *o += s;
                    }
                }
            }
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
            unpack(buf, batch, nv, &mut gx[(block.start - cols.start) * batch..(block.end - cols.start) * batch]);
        });
    }
}

multiversion! {
    fn input_grad_block<T>(a: Csr<'_, T>, gy: &[T], batch: usize, out: PackedMut<'_, T>)
        => input_grad_impl::<[8], [4], [2]>;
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

    /// A random CSR structure with sorted, unique columns per row; every third row is empty.
    fn random_csr(rng: &mut StdRng, n_in: usize, n_out: usize, density: f64) -> (Vec<usize>, Vec<u32>, Vec<f64>) {
        let mut row_ptr = vec![0];
        let mut cols = Vec::new();
        for j in 0..n_out {
            for i in 0..n_in {
                if j % 3 != 1 && rng.random::<f64>() < density {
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

    #[test]
    fn block_starts_split_rows_by_group() {
        let mut rng = StdRng::seed_from_u64(9);
        for (n_in, n_out) in [(1, 1), (64, 3), (65, 4), (300, 7)] {
            let (row_ptr, cols, _) = random_csr(&mut rng, n_in, n_out, 0.3);
            let starts = block_starts(n_in, &row_ptr, &cols);
            let groups = n_in.div_ceil(GROUP_COLS);
            assert_eq!(starts.len(), (groups + 1) * n_out);
            for j in 0..n_out {
                assert_eq!(starts[j] as usize, row_ptr[j]);
                assert_eq!(starts[groups * n_out + j] as usize, row_ptr[j + 1]);
                for g in 0..groups {
                    let e = starts[g * n_out + j] as usize..starts[(g + 1) * n_out + j] as usize;
                    assert!(cols[e].iter().all(|&c| c as usize / GROUP_COLS == g), "{n_in}x{n_out} row {j} group {g}");
                }
            }
        }
    }

    /// Every instruction set this CPU has, against plain loops, over batch sizes that exercise
    /// every chunk width, partial lines and several line groups, and over inputs that span one
    /// or several blocks (of one or several groups).
    #[test]
    fn kernels_match_naive_loops_on_every_isa() {
        let seed = 0x5eed_u64 ^ u64::from(std::process::id());
        let mut rng = StdRng::seed_from_u64(seed);
        for (n_in, n_out, density) in [(37, 11, 0.4), (700, 13, 0.1), (130, 40, 0.7)] {
            let (row_ptr, cols, vals) = random_csr(&mut rng, n_in, n_out, density);
            let starts = block_starts(n_in, &row_ptr, &cols);
            // SAFETY: `random_csr` builds valid offsets and sorted column indices below `n_in`.
            let a = unsafe { Csr::new_unchecked(n_in, &row_ptr, &cols, &vals, &starts) };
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
                let sub = n_in / 2..n_in - 3;
                for isa in Isa::available() {
                    let what = format!("seed {seed}, {n_in}x{n_out}, {isa:?}, batch {batch}");
                    let mut y = vec![f64::NAN; batch * n_out];
                    forward(isa, a, &bias, &x, batch, &mut y);
                    close(&y, &y_ref, &format!("{what}: forward"));
                    let mut gw = vec![f64::NAN; cols.len()];
                    weight_grad(isa, a, &x, &gy, batch, &mut gw);
                    close(&gw, &gw_ref, &format!("{what}: weight grad"));
                    let mut gx = vec![f64::NAN; batch * n_in];
                    input_grad(isa, a, &gy, batch, 0..n_in, &mut gx);
                    close(&gx, &gx_ref, &format!("{what}: input grad"));
                    let mut gx_sub = vec![f64::NAN; batch * sub.len()];
                    input_grad(isa, a, &gy, batch, sub.clone(), &mut gx_sub);
                    close(&gx_sub, &gx_ref[sub.start * batch..sub.end * batch], &format!("{what}: input sub-range"));
                    let mut sums = vec![f64::NAN; n_out];
                    column_sums(&gy, batch, &mut sums);
                    close(&sums, &sums_ref, &format!("{what}: column sums"));
                }
            }
        }
    }

    /// In f32 the vectorised paths agree with the portable one, across several blocks of inputs
    /// and with the packed scratch reused across calls of different shapes.
    #[test]
    fn f32_paths_agree() {
        let mut rng = StdRng::seed_from_u64(3);
        let shapes = [(300, 20, 100, 0.2), (5, 3, 1, 0.2), (64, 64, 130, 0.2), (2100, 4, 33, 0.2), (200, 9, 100, 0.9)];
        for (n_in, n_out, batch, density) in shapes {
            let (row_ptr, cols, vals64) = random_csr(&mut rng, n_in, n_out, density);
            let vals: Vec<f32> = vals64.iter().map(|&v| v as f32).collect();
            let starts = block_starts(n_in, &row_ptr, &cols);
            // SAFETY: `random_csr` builds valid offsets and sorted column indices below `n_in`.
            let a = unsafe { Csr::new_unchecked(n_in, &row_ptr, &cols, &vals, &starts) };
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
