//! What this CPU allows the sparse forward pass at most, measured without the layer around it.
//!
//! ```text
//! cargo run --release -p nn --example l1_ceiling -- [n_in=3760] [sparsity=0.8] [batch=100] [n_out=256]
//! ```
//!
//! The forward's inner loop does, per connection, one FMA per 16-sample line of the batch, each
//! fed by a load of a randomly chosen input column from a block held in L1. This times that loop
//! alone (AVX-512, 64 columns, no rows, no packing), and FMAs with no loads at all. It then
//! prints the time the layer's connections would take at that rate: a lower bound for
//! `sparse_bench`'s forward row, before packing and row overheads.

use std::time::Instant;

const LANES: usize = 16;
const LINES: usize = 7;
const COLS: usize = 64;

#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([f32; LANES]);

fn arg<T: std::str::FromStr>(k: usize, default: T) -> T {
    std::env::args().nth(k).and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// Best of five runs of `f`, in seconds.
fn best(mut f: impl FnMut()) -> f64 {
    (0..5)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{LANES, LINES, Line};

    /// `reps` passes over `cols`: per entry, `LINES` FMAs whose second operand is a line of the
    /// column `cols[e]` of `block`.
    ///
    /// # Safety
    ///
    /// The CPU has AVX-512F, and every `cols[e] * LINES + LINES <= block.len()`.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn fed_from_l1(block: &[Line], cols: &[u32], weights: &[f32], reps: usize) -> f32 {
        let mut acc = [_mm512_setzero_ps(); LINES];
        for _ in 0..reps {
            for (&c, &w) in cols.iter().zip(weights) {
                // SAFETY: in bounds by the caller's guarantee; lines are 64-byte aligned.
                let x = unsafe { block.as_ptr().add(c as usize * LINES) }.cast::<f32>();
                let w = _mm512_set1_ps(w);
                for (k, a) in acc.iter_mut().enumerate() {
                    // SAFETY: line `k < LINES` of the column, inside `block`.
                    *a = _mm512_fmadd_ps(w, unsafe { _mm512_load_ps(x.add(k * LANES)) }, *a);
                }
            }
        }
        acc.iter().map(|&a| _mm512_reduce_add_ps(a)).sum()
    }

    /// `reps` rounds of 12 independent FMAs on registers.
    ///
    /// # Safety
    ///
    /// The CPU has AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn registers_only(reps: usize) -> f32 {
        let mut acc = [_mm512_setzero_ps(); 12];
        let (a, b) = (_mm512_set1_ps(0.999), _mm512_set1_ps(1e-3));
        for _ in 0..reps {
            for x in acc.iter_mut() {
                *x = _mm512_fmadd_ps(a, *x, b);
            }
        }
        acc.iter().map(|&a| _mm512_reduce_add_ps(a)).sum()
    }
}

fn main() {
    let n_in: usize = arg(1, 3760);
    let sparsity: f64 = arg(2, 0.8);
    let batch: usize = arg(3, 100);
    let n_out: usize = arg(4, 256);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        let block = vec![Line([0.5; LANES]); COLS * LINES];
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let cols: Vec<u32> = (0..4096)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 33) % COLS as u64) as u32
            })
            .collect();
        let weights = vec![1e-3f32; cols.len()];
        let reps = 1000;
        let t_reg = best(|| {
            // SAFETY: AVX-512F was detected just above.
            std::hint::black_box(unsafe { avx512::registers_only(reps * cols.len()) });
        });
        let t_l1 = best(|| {
            // SAFETY: AVX-512F was detected; every column index is below COLS, and the block
            // has COLS * LINES lines.
            std::hint::black_box(unsafe { avx512::fed_from_l1(&block, &cols, &weights, reps) });
        });
        let fmas_reg = (reps * cols.len() * 12) as f64;
        let entries = (reps * cols.len()) as f64;
        println!("zmm FMAs, registers only:            {:.2} G/s", fmas_reg / t_reg * 1e-9);
        println!(
            "zmm FMAs fed from L1 ({LINES} per column):  {:.2} G/s, {:.2} ns per connection",
            entries * LINES as f64 / t_l1 * 1e-9,
            t_l1 / entries * 1e9
        );
        let connections = ((1.0 - sparsity) * (n_in * n_out) as f64).round();
        let lines = batch.div_ceil(LANES) as f64;
        println!(
            "{n_in} x {n_out}, sparsity {sparsity}, batch {batch}: {connections:.0} connections x {lines} lines \
             take at least {:.0} us at that rate",
            connections * lines * (t_l1 / (entries * LINES as f64)) * 1e6
        );
        return;
    }
    let _ = (n_in, sparsity, batch, n_out);
    println!("this CPU has no AVX-512: nothing to measure");
}
