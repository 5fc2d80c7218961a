//! The sparse layer against its masked-dense reference, in f32 and f64.

use nalgebra::DMatrix;
use nn::reference::MaskedDenseReference;
use nn::{Float, Init, SparseLayer};

use crate::common::{max_rel_err, rng, uniform};

fn compare<T: Float>(tol: f64, test: &str) {
    let (seed, mut rng) = rng(test);
    // 6000 inputs span several blocks of input columns.
    for (n_in, n_out, s) in [(300, 64, 0.8), (17, 33, 0.3), (40, 1, 0.9), (8, 8, 0.0), (6000, 5, 0.9)] {
        let layer =
            SparseLayer::<T>::with_sparsity(n_in, n_out, s, Init::PytorchDefault, &mut rng).expect("valid layer");
        let reference = MaskedDenseReference::from_sparse(&layer);
        let mask = layer.mask();
        for batch in [1, 3, 16, 100, 131] {
            let ctx = format!("seed {seed}, {n_in}x{n_out} s={s} batch {batch}");
            let x = uniform::<T>(&mut rng, batch, n_in);
            let gy = uniform::<T>(&mut rng, batch, n_out);

            let (mut ys, mut yd) = (DMatrix::zeros(batch, n_out), DMatrix::zeros(batch, n_out));
            layer.forward(&x, &mut ys);
            reference.forward(&x, &mut yd);
            let e = max_rel_err(ys.as_slice(), yd.as_slice());
            assert!(e < tol, "{ctx}: forward error {e}");

            let (mut gs, mut gd) = (layer.new_grads(), reference.new_grads());
            let (mut gxs, mut gxd) = (DMatrix::zeros(batch, n_in), DMatrix::zeros(batch, n_in));
            layer.backward(&x, &gy, &mut gs, Some(&mut gxs));
            reference.backward(&x, &gy, &mut gd, Some(&mut gxd));
            let gd_w = DMatrix::from_column_slice(n_out, n_in, &gd.weights);
            let at_connections: Vec<T> = (0..n_out)
                .flat_map(|j| {
                    let cols = layer.row(j).0.to_vec();
                    let gd_w = &gd_w;
                    cols.into_iter().map(move |i| gd_w[(j, i as usize)])
                })
                .collect();
            let e = max_rel_err(&gs.weights, &at_connections);
            assert!(e < tol, "{ctx}: weight gradient error {e}");
            for j in 0..n_out {
                for i in 0..n_in {
                    if !mask[(j, i)] {
                        assert_eq!(gd_w[(j, i)], T::zero(), "{ctx}: reference masks absent");
                    }
                }
            }
            let e = max_rel_err(gs.bias.as_slice(), gd.bias.as_slice());
            assert!(e < tol, "{ctx}: bias gradient error {e}");
            let e = max_rel_err(gxs.as_slice(), gxd.as_slice());
            assert!(e < tol, "{ctx}: input gradient error {e}");

            let cols = n_in / 3..n_in - 1;
            let (mut ss, mut sd) = (DMatrix::zeros(batch, cols.len()), DMatrix::zeros(batch, cols.len()));
            layer.input_grad(&gy, cols.clone(), &mut ss);
            reference.input_grad(&gy, cols.clone(), &mut sd);
            let e = max_rel_err(ss.as_slice(), sd.as_slice());
            assert!(e < tol, "{ctx}: input sub-range error {e}");
        }
    }
}

#[test]
fn sparse_matches_masked_dense_f32() {
    compare::<f32>(2e-5, "sparse_matches_masked_dense_f32");
}

#[test]
fn sparse_matches_masked_dense_f64() {
    compare::<f64>(1e-12, "sparse_matches_masked_dense_f64");
}

/// A sample's output does not depend on the rest of the batch or on the batch size.
#[test]
fn forward_is_per_sample() {
    let (seed, mut rng) = rng("forward_is_per_sample");
    // 5000 inputs: several blocks of input columns.
    let layer = SparseLayer::<f32>::with_sparsity(5000, 40, 0.8, Init::XavierUniform, &mut rng).expect("valid layer");
    let x = uniform::<f32>(&mut rng, 100, 5000);
    let mut y = DMatrix::zeros(100, 40);
    layer.forward(&x, &mut y);
    for k in [0, 37, 99] {
        let xk = x.rows(k, 1).into_owned();
        let mut yk = DMatrix::zeros(1, 40);
        layer.forward(&xk, &mut yk);
        assert_eq!(yk, y.rows(k, 1), "seed {seed}: sample {k} alone");
    }
}

/// `to_dense`/`mask` and `from_dense_masked`/`from_parts` round-trip.
#[test]
fn layout_round_trips() {
    let (seed, mut rng) = rng("layout_round_trips");
    let layer = SparseLayer::<f64>::with_sparsity(23, 9, 0.7, Init::PytorchDefault, &mut rng).expect("valid layer");
    let back =
        SparseLayer::from_dense_masked(&layer.to_dense(), &layer.mask(), layer.bias().clone()).expect("valid parts");
    assert_eq!(back.col_indices(), layer.col_indices(), "seed {seed}");
    assert_eq!(back.values(), layer.values(), "seed {seed}");
    let parts = SparseLayer::from_parts(
        23,
        9,
        layer.row_offsets().to_vec(),
        layer.col_indices().to_vec(),
        layer.values().to_vec(),
        layer.bias().clone(),
    )
    .expect("valid parts");
    assert_eq!(parts.to_dense(), layer.to_dense(), "seed {seed}");
    for j in 0..9 {
        for i in 0..23 {
            let w = layer.weight(j, i);
            assert_eq!(w.is_some(), layer.mask()[(j, i)]);
            assert_eq!(w.unwrap_or(0.0), layer.to_dense()[(j, i)]);
        }
    }
}

/// Rows without connections, odd batch sizes, and a layer after SET updates (a new connection
/// set, so a new block index) still match the reference.
#[test]
fn empty_rows_and_updated_topologies_match_masked_dense() {
    let (seed, mut rng) = rng("empty_rows_and_updated_topologies_match_masked_dense");
    let dense = SparseLayer::<f64>::with_sparsity(700, 9, 0.7, Init::PytorchDefault, &mut rng).expect("valid layer");
    let mut mask = dense.mask();
    for j in [0, 4, 8] {
        mask.row_mut(j).fill(false);
    }
    let mut layer = SparseLayer::from_dense_masked(&dense.to_dense(), &mask, dense.bias().clone()).expect("valid");
    for round in 0..3 {
        let reference = MaskedDenseReference::from_sparse(&layer);
        for batch in [1, 7, 33, 100, 129] {
            let ctx = format!("seed {seed}, round {round}, batch {batch}");
            let x = uniform::<f64>(&mut rng, batch, 700);
            let gy = uniform::<f64>(&mut rng, batch, 9);
            let (mut ys, mut yd) = (DMatrix::zeros(batch, 9), DMatrix::zeros(batch, 9));
            layer.forward(&x, &mut ys);
            reference.forward(&x, &mut yd);
            assert!(max_rel_err(ys.as_slice(), yd.as_slice()) < 1e-12, "{ctx}: forward");
            let (mut gs, mut gd) = (layer.new_grads(), reference.new_grads());
            layer.weight_grads(&x, &gy, &mut gs);
            reference.backward(&x, &gy, &mut gd, None);
            let gd_w = DMatrix::from_column_slice(9, 700, &gd.weights);
            let at_connections: Vec<f64> =
                (0..9).flat_map(|j| layer.row(j).0.iter().map(move |&i| (j, i as usize))).map(|p| gd_w[p]).collect();
            assert!(max_rel_err(&gs.weights, &at_connections) < 1e-12, "{ctx}: weight gradient");
        }
        layer.set_update(0.3, &mut rng).expect("valid drop fraction");
    }
}
