//! Times the sparse layer against its masked-dense reference (f32).
//!
//! ```text
//! cargo run --release -p nn --example sparse_bench -- [n_in=3760] [sparsity=0.8] [batch=100] [n_out=256]
//! ```
//!
//! Prints the median time of each operation over many repetitions, the effective GFLOP/s (useful
//! flops only: `2 * batch * connections` for sparse, `2 * batch * n_in * n_out` for the
//! reference, scaled by the share of inputs for the sub-range row) and the speed-up. The
//! sub-range row is what a critic's action inputs cost in the actor update; the last row is
//! what an input layer costs per training step (its input gradient is never needed).

use std::time::Instant;

use nalgebra::DMatrix;
use nn::reference::MaskedDenseReference;
use nn::{Init, SparseLayer};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn arg<T: std::str::FromStr>(k: usize, default: T) -> T {
    std::env::args().nth(k).and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// Median seconds per call of `f`, measured over about 0.5 s.
fn time(mut f: impl FnMut()) -> f64 {
    f();
    let t0 = Instant::now();
    f();
    let once = t0.elapsed().as_secs_f64().max(1e-7);
    let reps = ((0.5 / once) as usize).clamp(5, 2000);
    let mut samples: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[reps / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n_in: usize = arg(1, 3760);
    let sparsity: f64 = arg(2, 0.8);
    let batch: usize = arg(3, 100);
    let n_out: usize = arg(4, 256);
    let mut rng = StdRng::seed_from_u64(1);
    let layer = SparseLayer::<f32>::with_sparsity(n_in, n_out, sparsity, Init::PytorchDefault, &mut rng)?;
    let reference = MaskedDenseReference::from_sparse(&layer);
    let x = DMatrix::<f32>::from_fn(batch, n_in, |_, _| rng.random_range(-1.0..1.0));
    let gy = DMatrix::<f32>::from_fn(batch, n_out, |_, _| rng.random_range(-1.0..1.0));
    let mut y = DMatrix::zeros(batch, n_out);
    let mut gx = DMatrix::zeros(batch, n_in);
    let mut sg = layer.new_grads();
    let mut dg = reference.new_grads();

    println!("layer {n_in} x {n_out}, sparsity {sparsity}, {} connections, batch {batch}", layer.connections());
    let sparse_flop = 2.0 * (batch * layer.connections()) as f64;
    let dense_flop = 2.0 * (batch * n_in * n_out) as f64;
    let tail = n_in.saturating_sub(17)..n_in;
    let mut gx_tail = DMatrix::zeros(batch, tail.len());
    let tail_share = tail.len() as f64 / n_in as f64;
    let rows: [(&str, f64, f64, f64); 6] = [
        ("forward", time(|| layer.forward(&x, &mut y)), time(|| reference.forward(&x, &mut y)), 1.0),
        (
            "weight grads",
            time(|| layer.weight_grads(&x, &gy, &mut sg)),
            time(|| reference.backward(&x, &gy, &mut dg, None)),
            1.0,
        ),
        (
            "input grad",
            time(|| layer.input_grad(&gy, 0..n_in, &mut gx)),
            time(|| reference.input_grad(&gy, 0..n_in, &mut gx)),
            1.0,
        ),
        (
            "input grad, last 17 cols",
            time(|| layer.input_grad(&gy, tail.clone(), &mut gx_tail)),
            time(|| reference.input_grad(&gy, tail.clone(), &mut gx_tail)),
            tail_share,
        ),
        (
            "backward (both)",
            time(|| layer.backward(&x, &gy, &mut sg, Some(&mut gx))),
            time(|| reference.backward(&x, &gy, &mut dg, Some(&mut gx))),
            2.0,
        ),
        (
            "forward + weight grads",
            time(|| {
                layer.forward(&x, &mut y);
                layer.weight_grads(&x, &gy, &mut sg);
            }),
            time(|| {
                reference.forward(&x, &mut y);
                reference.backward(&x, &gy, &mut dg, None);
            }),
            2.0,
        ),
    ];
    println!(
        "{:<26} {:>12} {:>10} {:>14} {:>10} {:>9}",
        "op", "sparse us", "GFLOP/s", "masked us", "GFLOP/s", "speed-up"
    );
    for (name, s, d, k) in rows {
        println!(
            "{name:<26} {:>12.1} {:>10.1} {:>14.1} {:>10.1} {:>8.1}x",
            s * 1e6,
            k * sparse_flop / s * 1e-9,
            d * 1e6,
            k * dense_flop / d * 1e-9,
            d / s
        );
    }
    Ok(())
}
