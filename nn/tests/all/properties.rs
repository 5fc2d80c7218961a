//! Property tests: the sparsity allocation and the SET invariants on arbitrary shapes.

use nn::{Connectivity, Init, MlpSpec, SparseLayer, SparsityConfig, SparsityDistribution, SpecError};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::StdRng;

/// `floor(x)`, or the nearest integer when `x` is within `1e-12` (relative) of it: the crate's
/// documented counting rule.
fn floor_count(x: f64) -> usize {
    let r = x.round();
    if (x - r).abs() <= 1e-12 * x.abs().max(1.0) { r as usize } else { x.floor() as usize }
}

proptest! {
    /// Sparser keeps exactly floor((1 - s) * dense) weights, the output layer dense, and gives
    /// every sparse layer its proportional share to within one connection.
    #[test]
    fn sparser_allocation(widths in prop::collection::vec(1usize..300, 3..6), s in 0.0f64..0.99) {
        match MlpSpec::new(&widths, SparsityConfig::Sparser { global_sparsity: s, distribution: SparsityDistribution::Uniform }) {
            Err(SpecError::Unreachable { .. }) => {
                let last = widths[widths.len() - 2] * widths[widths.len() - 1];
                let total: usize = widths.windows(2).map(|w| w[0] * w[1]).sum();
                prop_assert!(last as f64 > (1.0 - s) * total as f64 - 1.0);
            }
            Err(e) => prop_assert!(false, "unexpected error {e}"),
            Ok(spec) => {
                let dense = spec.dense_weight_count();
                prop_assert_eq!(spec.weight_count(), floor_count((1.0 - s) * dense as f64));
                let layers = spec.layers();
                prop_assert_eq!(layers[layers.len() - 1].connectivity, Connectivity::Dense);
                let last = layers[layers.len() - 1].n_in * layers[layers.len() - 1].n_out;
                let budget = spec.weight_count() - last;
                let sparse_total = (dense - last) as f64;
                for l in &layers[..layers.len() - 1] {
                    let share = budget as f64 * (l.n_in * l.n_out) as f64 / sparse_total;
                    prop_assert!((l.weight_count() as f64 - share).abs() < 1.0 + 1e-9);
                    prop_assert!(l.weight_count() <= l.n_in * l.n_out);
                }
            }
        }
    }

    /// SET keeps the count, the per-row order and uniqueness, and starts grown weights at 0.
    #[test]
    fn set_invariants(n_in in 1usize..40, n_out in 1usize..40, s in 0.0f64..0.99, d_f in 0.0f64..=1.0, seed: u64) {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut layer = SparseLayer::<f32>::with_sparsity(n_in, n_out, s, Init::XavierUniform, &mut rng).unwrap();
        let count = layer.connections();
        let update = layer.set_update(d_f, &mut rng).unwrap();
        prop_assert_eq!(layer.connections(), count);
        prop_assert_eq!(update.changed(), floor_count(d_f * count as f64));
        for j in 0..n_out {
            let (cols, _) = layer.row(j);
            prop_assert!(cols.windows(2).all(|w| w[0] < w[1]));
            prop_assert!(cols.iter().all(|&c| (c as usize) < n_in));
        }
        for slot in 0..update.len() {
            if update.source(slot).is_none() {
                prop_assert_eq!(layer.values()[slot], 0.0);
            }
        }
        prop_assert_eq!(layer.connections_per_input().iter().sum::<u32>() as usize, count);
    }
}
