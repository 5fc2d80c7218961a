//! Initialisation: weight distributions and the initial random mask.

use nn::{DenseLayer, Init, LayerError, SparseLayer};
use rand::SeedableRng;
use rand::rngs::StdRng;

use crate::common::rng;

#[test]
fn initial_mask_count_is_exact() {
    let (seed, mut rng) = rng("initial_mask_count_is_exact");
    for (n_in, n_out, s, expected) in [
        (170, 256, 0.8, 8_704),
        (3760, 256, 0.8, 192_512),
        (110, 256, 0.9, 2_816),
        (3, 3, 0.5, 5),
        (7, 3, 0.0, 21),
        (1, 1, 0.99, 0),
    ] {
        let layer =
            SparseLayer::<f32>::with_sparsity(n_in, n_out, s, Init::XavierUniform, &mut rng).expect("valid layer");
        assert_eq!(layer.connections(), expected, "seed {seed}: {n_in}x{n_out} s={s}");
        assert_eq!(layer.connections_per_input().iter().sum::<u32>() as usize, expected);
    }
}

/// Placed uniformly over the whole layer, not per neuron: per-input and per-output counts have
/// the mean `n * (1 - s)` and the spread of a hypergeometric draw, not zero spread.
#[test]
fn initial_mask_is_uniform() {
    let (seed, mut rng) = rng("initial_mask_is_uniform");
    let layer = SparseLayer::<f32>::with_sparsity(3760, 256, 0.8, Init::XavierUniform, &mut rng).expect("valid layer");
    let per_input = layer.connections_per_input();
    let stats = |c: &[f64]| {
        let mean = c.iter().sum::<f64>() / c.len() as f64;
        let var = c.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (c.len() - 1) as f64;
        (mean, var)
    };
    let counts: Vec<f64> = per_input.iter().map(|&c| f64::from(c)).collect();
    let (mean, var) = stats(&counts);
    assert!((mean - 51.2).abs() < 1e-9, "seed {seed}: mean per input {mean}");
    // Hypergeometric variance 256 * 0.2 * 0.8 * (N - 256) / (N - 1) ~ 40.95 (sample standard
    // error ~ 0.95); per-neuron placement would give 0.
    assert!((35.0..47.0).contains(&var), "seed {seed}: variance per input {var}");
    let per_output: Vec<f64> = (0..256).map(|j| layer.row(j).0.len() as f64).collect();
    let (mean, var) = stats(&per_output);
    assert!((mean - 752.0).abs() < 1e-9, "seed {seed}: mean per output {mean}");
    // 3760 * 0.2 * 0.8 ~ 601 (standard error ~ 53).
    assert!((400.0..800.0).contains(&var), "seed {seed}: variance per output {var}");

    // Every position is equally likely: inclusion frequencies over many small layers.
    let mut hits = [0u32; 12];
    for k in 0..3000 {
        let mut r = StdRng::seed_from_u64(seed.wrapping_add(k));
        let l = SparseLayer::<f32>::new_random(4, 3, 3, Init::XavierUniform, &mut r).expect("valid");
        for j in 0..3 {
            for &i in l.row(j).0 {
                hits[j * 4 + i as usize] += 1;
            }
        }
    }
    for (p, &h) in hits.iter().enumerate() {
        assert!((630..870).contains(&h), "seed {seed}: position {p} chosen {h} of 3000 (expect 750)");
    }
}

#[test]
fn weight_distributions() {
    let (seed, mut rng) = rng("weight_distributions");
    let (n_in, n_out) = (170, 256);
    let xavier = (6.0f64 / (n_in + n_out) as f64).sqrt();
    let torch = 1.0 / (n_in as f64).sqrt();
    for init in [Init::XavierUniform, Init::PytorchDefault] {
        let (wb, bb) = match init {
            Init::XavierUniform => (xavier, 0.0),
            Init::PytorchDefault => (torch, torch),
        };
        assert_eq!(init.weight_bound(n_in, n_out), wb);
        let dense = DenseLayer::<f64>::new(n_in, n_out, init, &mut rng).expect("valid layer");
        let sparse = SparseLayer::<f64>::with_sparsity(n_in, n_out, 0.8, init, &mut rng).expect("valid layer");
        for (w, b, what) in [
            (dense.weights().as_slice(), dense.bias().as_slice(), "dense"),
            (sparse.values(), sparse.bias().as_slice(), "sparse"),
        ] {
            let max = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(max <= wb && max > 0.99 * wb, "seed {seed}: {init:?} {what}: max |w| {max}, bound {wb}");
            let mean = w.iter().sum::<f64>() / w.len() as f64;
            assert!(mean.abs() < 0.05 * wb, "seed {seed}: {init:?} {what}: mean {mean}");
            let var = w.iter().map(|v| v * v).sum::<f64>() / w.len() as f64;
            let expected = wb * wb / 3.0;
            assert!((var / expected - 1.0).abs() < 0.1, "seed {seed}: {init:?} {what}: variance");
            let bmax = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if bb == 0.0 {
                assert_eq!(bmax, 0.0, "{init:?} {what}: zero biases");
            } else {
                assert!(bmax <= bb && bmax > 0.9 * bb, "seed {seed}: {init:?} {what}: bias bound");
            }
        }
    }
}

#[test]
fn invalid_layers_are_errors() {
    let mut rng = StdRng::seed_from_u64(0);
    assert_eq!(
        SparseLayer::<f32>::with_sparsity(10, 10, 1.0, Init::XavierUniform, &mut rng).err(),
        Some(LayerError::InvalidSparsity { value: 1.0 })
    );
    assert_eq!(
        SparseLayer::<f32>::new_random(10, 10, 101, Init::XavierUniform, &mut rng).err(),
        Some(LayerError::TooManyConnections { requested: 101, capacity: 100 })
    );
    assert_eq!(
        DenseLayer::<f32>::new(0, 3, Init::XavierUniform, &mut rng).err(),
        Some(LayerError::ZeroWidth { n_in: 0, n_out: 3 })
    );
    let bias = nalgebra::DVector::<f32>::zeros(2);
    let parts = |rp: Vec<usize>, cols: Vec<u32>| {
        let n = cols.len();
        SparseLayer::from_parts(4, 2, rp, cols, vec![0.0; n], bias.clone()).err()
    };
    assert_eq!(parts(vec![0, 2, 3], vec![0, 3, 1]), None);
    assert_eq!(parts(vec![0, 2, 3], vec![3, 0, 1]), Some(LayerError::UnsortedRow { row: 0 }));
    assert_eq!(parts(vec![0, 2, 3], vec![1, 1, 1]), Some(LayerError::UnsortedRow { row: 0 }));
    assert_eq!(parts(vec![0, 2, 3], vec![0, 4, 1]), Some(LayerError::IndexOutOfRange { row: 0, index: 4, n_in: 4 }));
    assert_eq!(parts(vec![0, 3, 2], vec![0, 1, 2]), Some(LayerError::RowOffsets));
    assert_eq!(
        parts(vec![0, 3], vec![0, 1, 2]),
        Some(LayerError::Length { what: "row offsets", expected: 3, found: 2 })
    );
}
