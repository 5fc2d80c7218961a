//! Helpers shared by the test modules.

use std::time::{SystemTime, UNIX_EPOCH};

use nalgebra::DMatrix;
use nn::Float;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// A seed from `NN_TEST_SEED` or the clock, printed so a failure can be replayed.
pub fn seed(test: &str) -> u64 {
    let seed = std::env::var("NN_TEST_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        let t = SystemTime::now().duration_since(UNIX_EPOCH).expect("clock after 1970");
        t.as_nanos() as u64 ^ 0x9e37_79b9_7f4a_7c15
    });
    eprintln!("{test}: NN_TEST_SEED={seed}");
    seed
}

/// A seeded generator for `test` (seed printed).
pub fn rng(test: &str) -> (u64, StdRng) {
    let s = seed(test);
    (s, StdRng::seed_from_u64(s))
}

/// A matrix of `U(-1, 1)` entries.
pub fn uniform<T: Float>(rng: &mut StdRng, rows: usize, cols: usize) -> DMatrix<T> {
    DMatrix::from_fn(rows, cols, |_, _| T::of_f64(rng.random_range(-1.0..1.0)))
}

/// Largest `|a - b| / (1 + |b|)` over two equally long sequences.
pub fn max_rel_err<T: Float>(a: &[T], b: &[T]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x.as_f64() - y.as_f64()).abs() / (1.0 + y.as_f64().abs())).fold(0.0, f64::max)
}

/// `0.5 * ||y - t||^2` and its gradient `y - t`.
pub fn half_sq_loss(y: &DMatrix<f64>, t: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
    let d = y - t;
    (0.5 * d.norm_squared(), d)
}
