//! The SET topology update.

use std::collections::HashSet;
use std::time::Instant;

use nn::{Init, SetError, SparseLayer, TopologyUpdate};
use rand::SeedableRng;
use rand::rngs::StdRng;

use crate::common::rng;

/// Checks the CSR invariants: per row sorted, unique, in range; total count.
fn check_layout(layer: &SparseLayer<f32>, count: usize, ctx: &str) {
    assert_eq!(layer.connections(), count, "{ctx}: count");
    for j in 0..layer.n_out() {
        let (cols, _) = layer.row(j);
        assert!(cols.windows(2).all(|w| w[0] < w[1]), "{ctx}: row {j} sorted, no duplicates");
        assert!(cols.iter().all(|&c| (c as usize) < layer.n_in()), "{ctx}: row {j} in range");
    }
}

/// Old slots that no new slot comes from.
fn dropped_slots(update: &TopologyUpdate, old_len: usize) -> Vec<usize> {
    let kept: HashSet<usize> = (0..update.len()).filter_map(|s| update.source(s)).collect();
    (0..old_len).filter(|s| !kept.contains(s)).collect()
}

fn positions(layer: &SparseLayer<f32>) -> Vec<(usize, u32)> {
    (0..layer.n_out()).flat_map(|j| layer.row(j).0.iter().map(move |&c| (j, c))).collect()
}

#[test]
fn drop_smallest_grow_zero() {
    let (seed, mut rng) = rng("drop_smallest_grow_zero");
    for (n_in, n_out, s, d_f) in [(170, 256, 0.8, 0.05), (30, 20, 0.5, 0.3), (10, 10, 0.05, 0.05)] {
        let ctx = format!("seed {seed}, {n_in}x{n_out} s={s} d_f={d_f}");
        let mut layer =
            SparseLayer::<f32>::with_sparsity(n_in, n_out, s, Init::XavierUniform, &mut rng).expect("valid layer");
        let count = layer.connections();
        let old_values = layer.values().to_vec();
        let old_positions = positions(&layer);
        let update = layer.set_update(d_f, &mut rng).expect("valid drop fraction");
        let n_drop = (d_f * count as f64).floor() as usize;
        assert_eq!(update.changed(), n_drop, "{ctx}: floor(d_f * count) dropped");
        check_layout(&layer, count, &ctx);
        assert_ne!(update.before(), update.after(), "{ctx}: new topology id");
        assert_eq!(layer.topology_id(), update.after());

        let dropped = dropped_slots(&update, count);
        assert_eq!(dropped.len(), n_drop, "{ctx}: dropped slots");
        let max_dropped = dropped.iter().map(|&s| old_values[s].abs()).fold(0.0, f32::max);
        let dropped_set: HashSet<usize> = dropped.iter().copied().collect();
        let min_kept =
            (0..count).filter(|s| !dropped_set.contains(s)).map(|s| old_values[s].abs()).fold(f32::INFINITY, f32::min);
        assert!(max_dropped <= min_kept, "{ctx}: dropped {max_dropped} > kept {min_kept}");

        let new_positions = positions(&layer);
        let mut grown = 0;
        for (slot, (&w, position)) in layer.values().iter().zip(&new_positions).enumerate() {
            match update.source(slot) {
                Some(old) => {
                    assert_eq!(w, old_values[old], "{ctx}: survivor keeps w");
                    assert_eq!(*position, old_positions[old], "{ctx}: same position");
                }
                None => {
                    grown += 1;
                    assert_eq!(w, 0.0, "{ctx}: grown starts at 0");
                }
            }
        }
        assert_eq!(grown, n_drop, "{ctx}: as many grown as dropped");
    }
}

/// Ties at the drop threshold (grown weights are exactly 0): exactly floor(d_f * N) drop, the
/// first in storage order, not every tied weight as in the authors' code.
#[test]
fn tied_magnitudes_drop_exactly_the_fraction_in_storage_order() {
    // 10 outputs x 20 inputs, 10 connections per row at inputs 0, 2, ..., 18; weights
    // 0 everywhere except the last row, whose weights are 1.
    let (n_in, n_out) = (20, 10);
    let row_ptr: Vec<usize> = (0..=n_out).map(|j| 10 * j).collect();
    let cols: Vec<u32> = (0..n_out).flat_map(|_| (0..10).map(|k| 2 * k)).collect();
    let values: Vec<f32> = (0..100).map(|s| if s >= 90 { 1.0 } else { 0.0 }).collect();
    let mut layer =
        SparseLayer::from_parts(n_in, n_out, row_ptr, cols, values, nalgebra::DVector::zeros(n_out)).unwrap();
    let update = layer.set_update(0.05, &mut StdRng::seed_from_u64(3)).unwrap();
    // 90 weights tie at 0: floor(0.05 * 100) = 5 drop, slots 0..5 (the first of row 0).
    assert_eq!(update.changed(), 5);
    assert_eq!(dropped_slots(&update, 100), [0, 1, 2, 3, 4]);
    check_layout(&layer, 100, "ties");
}

#[test]
fn seeded_reproducibility() {
    let (seed, mut rng) = rng("seeded_reproducibility");
    let base = SparseLayer::<f32>::with_sparsity(200, 64, 0.8, Init::PytorchDefault, &mut rng).expect("valid layer");
    let run = |s: u64| {
        let mut layer = base.clone();
        let mut r = StdRng::seed_from_u64(s);
        for _ in 0..3 {
            layer.set_update(0.05, &mut r).expect("valid drop fraction");
        }
        (layer.row_offsets().to_vec(), layer.col_indices().to_vec(), layer.values().to_vec())
    };
    assert_eq!(run(seed), run(seed), "seed {seed}: same seed, same topology");
    assert_ne!(run(seed).1, run(seed ^ 1).1, "seed {seed}: other seed, other topology");
    let init = |s: u64| {
        let mut r = StdRng::seed_from_u64(s);
        SparseLayer::<f32>::with_sparsity(50, 40, 0.8, Init::XavierUniform, &mut r)
            .expect("valid layer")
            .col_indices()
            .to_vec()
    };
    assert_eq!(init(seed), init(seed), "seed {seed}: same seed, same initial mask");
    assert_ne!(init(seed), init(seed ^ 1), "seed {seed}: other seed, other initial mask");
}

/// Growth chooses among the positions absent after the drop, so the dropped position can come
/// back: a 2 x 2 layer with 3 connections drops 1 and then has 2 candidates.
#[test]
fn dropped_position_may_regrow() {
    let (seed, _) = rng("dropped_position_may_regrow");
    let (mut regrown, mut moved) = (0, 0);
    for k in 0..400 {
        let mut r = StdRng::seed_from_u64(seed.wrapping_add(k));
        let mut layer = SparseLayer::<f32>::new_random(2, 2, 3, Init::XavierUniform, &mut r).expect("valid layer");
        let before = positions(&layer);
        let update = layer.set_update(0.34, &mut r).expect("valid drop fraction");
        assert_eq!(update.changed(), 1);
        check_layout(&layer, 3, "2x2");
        if positions(&layer) == before {
            regrown += 1;
        } else {
            moved += 1;
        }
    }
    assert!(regrown > 120 && moved > 120, "seed {seed}: regrown {regrown}, moved {moved}");
}

#[test]
fn edge_cases() {
    let (seed, mut rng) = rng("set_edge_cases");
    let mut layer = SparseLayer::<f32>::with_sparsity(30, 10, 0.5, Init::XavierUniform, &mut rng).expect("valid layer");
    for bad in [-0.1, 1.5, f64::NAN] {
        assert!(matches!(layer.set_update(bad, &mut rng), Err(SetError::InvalidDropFraction { .. })));
    }
    let id = layer.topology_id();
    let update = layer.set_update(0.0, &mut rng).expect("valid drop fraction");
    assert_eq!((update.changed(), update.before(), update.after()), (0, id, id));
    assert_eq!(layer.topology_id(), id, "nothing dropped, same topology");
    let update = layer.set_update(1.0, &mut rng).expect("valid drop fraction");
    assert_eq!(update.changed(), 150, "seed {seed}: drop everything");
    assert!(layer.values().iter().all(|&w| w == 0.0));
    check_layout(&layer, 150, "d_f = 1");
    // Dense layer (no absent position): everything dropped comes back.
    let mut full = SparseLayer::<f32>::with_sparsity(6, 5, 0.0, Init::XavierUniform, &mut rng).expect("valid layer");
    full.set_update(0.5, &mut rng).expect("valid drop fraction");
    check_layout(&full, 30, "dense");
}

/// A Humanoid n_f 0.99 input layer (37,600 x 256 at 80% sparsity, 1.9M connections): the
/// update keeps every invariant. Its duration is printed, not asserted.
#[test]
fn large_layer_update() {
    let (seed, mut rng) = rng("large_layer_update");
    let mut layer =
        SparseLayer::<f32>::with_sparsity(37_600, 256, 0.8, Init::XavierUniform, &mut rng).expect("valid layer");
    let count = layer.connections();
    assert_eq!(count, 1_925_120);
    let t = Instant::now();
    let update = layer.set_update(0.05, &mut rng).expect("valid drop fraction");
    eprintln!("SET update of 37,600 x 256 at s = 0.8: {:?}", t.elapsed());
    assert_eq!(update.changed(), 96_256, "seed {seed}");
    check_layout(&layer, count, &format!("seed {seed}"));
    let grown = (0..update.len()).filter(|&s| update.source(s).is_none()).count();
    assert_eq!(grown, 96_256);
}
