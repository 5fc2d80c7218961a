//! How close the dense products run to this CPU's limit: its measured f32 FMA peak, and the
//! speed of a dense layer's products at given shapes.
//! For benchmarks (`anf bench kernels`, `anf bench learner`); training never calls it.

use std::hint::black_box;
use std::time::{Duration, Instant};

use nalgebra::DMatrix;

use crate::kernels::Isa;

/// The f32 FMA rate one thread of this CPU reaches with the widest vectors it has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// The instructions measured, e.g. "AVX2 + FMA (vfmadd231ps ymm)".
    pub instructions: &'static str,
    /// GFLOP/s (a fused multiply-add counts as two).
    pub gflops: f64,
}

/// Measures [`Peak`] for about `budget`: 12 independent chains of vector FMAs, enough to keep
/// every FMA unit busy through its latency. `None` on a CPU without AVX2 and FMA.
pub fn fma_peak(budget: Duration) -> Option<Peak> {
    #[cfg(target_arch = "x86_64")]
    {
        let isa = Isa::detected();
        if let Some(token) = isa.avx512() {
            #[target_feature(enable = "avx512f,avx2,fma")]
            fn chains(_: crate::simd::Avx512, rounds: u64) -> f32 {
                use std::arch::x86_64::*;
                let (a, b) = (_mm512_set1_ps(black_box(0.999_999)), _mm512_set1_ps(black_box(1e-6)));
                let mut acc = [_mm512_set1_ps(black_box(1.0)); 12];
                for _ in 0..rounds {
                    for v in &mut acc {
                        *v = _mm512_fmadd_ps(*v, a, b);
                    }
                }
                acc.iter().map(|&v| _mm512_reduce_add_ps(v)).sum()
            }
            // SAFETY: the token proves avx512f, avx2 and fma (run-time detection in `Isa`).
            let gflops = measure(budget, 12 * 16 * 2, |rounds| unsafe { chains(token, rounds) });
            return Some(Peak { instructions: "AVX-512 (vfmadd231ps zmm)", gflops });
        }
        if let Some(token) = isa.avx2() {
            #[target_feature(enable = "avx2,fma")]
            fn chains(_: crate::simd::Avx2, rounds: u64) -> f32 {
                use std::arch::x86_64::*;
                let (a, b) = (_mm256_set1_ps(black_box(0.999_999)), _mm256_set1_ps(black_box(1e-6)));
                let mut acc = [_mm256_set1_ps(black_box(1.0)); 12];
                for _ in 0..rounds {
                    for v in &mut acc {
                        *v = _mm256_fmadd_ps(*v, a, b);
                    }
                }
                let mut lanes = [0.0f32; 8];
                let mut total = 0.0;
                for v in acc {
                    // SAFETY: `lanes` holds the 8 f32 of one register.
                    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
                    total += lanes.iter().sum::<f32>();
                }
                total
            }
            // SAFETY: the token proves avx2 and fma (run-time detection in `Isa`).
            let gflops = measure(budget, 12 * 8 * 2, |rounds| unsafe { chains(token, rounds) });
            return Some(Peak { instructions: "AVX2 + FMA (vfmadd231ps ymm)", gflops });
        }
    }
    let _ = budget;
    None
}

/// GFLOP/s of `chains(rounds)`, each round `flops` FLOPs, for about `budget`.
fn measure(budget: Duration, flops: u64, mut chains: impl FnMut(u64) -> f32) -> f64 {
    let mut rounds = 1 << 16;
    loop {
        let start = Instant::now();
        std::hint::black_box(chains(std::hint::black_box(rounds)));
        let elapsed = start.elapsed();
        if elapsed >= budget / 4 {
            // The best of a few: the machine's neighbours only ever slow a measurement down.
            let mut best = elapsed;
            for _ in 0..3 {
                let start = Instant::now();
                std::hint::black_box(chains(std::hint::black_box(rounds)));
                best = best.min(start.elapsed());
            }
            return (rounds * flops) as f64 / best.as_secs_f64() / 1e9;
        }
        // Far below overflow: 2^40 rounds take hours at any FMA rate.
        assert!(rounds < 1 << 40, "the FMA chains take no time: the measurement was optimised away");
        rounds *= 2;
    }
}

/// Which product of a dense layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Product {
    /// `y = relu(x W^T + b)`: batch by n_out, depth n_in.
    Forward,
    /// `grad_x = grad_y W`: batch by n_in, depth n_out.
    InputGrad,
    /// `dW = grad_y^T x` and the bias gradient: n_out by n_in, depth batch.
    WeightGrad,
}

/// GFLOP/s of `product` of a dense f32 layer with `n_in` inputs and `n_out` outputs at
/// `batch`, as the layers run it: the best of `rounds` runs of about `budget`.
pub fn product_speed(
    product: Product,
    batch: usize,
    n_in: usize,
    n_out: usize,
    budget: Duration,
    rounds: usize,
) -> f64 {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(1);
    let layer =
        crate::DenseLayer::<f32>::new(n_in, n_out, crate::Init::PytorchDefault, &mut rng).expect("widths above 0");
    let mut random = |r: usize, c: usize| DMatrix::<f32>::from_fn(r, c, |_, _| rng.random_range(-1.0f32..1.0));
    let (x, grad_y) = (random(batch, n_in), random(batch, n_out));
    let flops = 2.0 * (batch * n_in * n_out) as f64;
    let mut y = DMatrix::zeros(batch, n_out);
    let mut grad_x = DMatrix::zeros(batch, n_in);
    let mut grads = layer.new_grads();
    let mut run = |_: usize| match product {
        Product::Forward => layer.forward_act(&x, &mut y, true),
        Product::InputGrad => layer.input_grad(&grad_y, 0..n_in, &mut grad_x),
        Product::WeightGrad => layer.weight_grads(&x, &grad_y, &mut grads),
    };
    (0..rounds).map(|_| flops * calls_per_second(budget, &mut run) / 1e9).fold(0.0, f64::max)
}

fn calls_per_second(budget: Duration, f: &mut impl FnMut(usize)) -> f64 {
    let start = Instant::now();
    let mut calls = 0;
    while start.elapsed() < budget {
        f(calls);
        calls += 1;
    }
    calls as f64 / start.elapsed().as_secs_f64()
}
