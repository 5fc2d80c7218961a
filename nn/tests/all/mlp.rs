//! The MLP: composition, workspaces, connectivity statistics.

use nalgebra::DMatrix;
use nn::{DenseLayer, Init, Layer, Mlp, MlpSpec, SparsityConfig, SpecError};

use crate::common::{max_rel_err, rng, uniform};

#[test]
fn forward_is_relu_composition() {
    let (seed, mut rng) = rng("forward_is_relu_composition");
    let spec = MlpSpec::new(&[50, 32, 32, 5], SparsityConfig::anf()).expect("valid");
    let net: Mlp<f32> = Mlp::new(&spec, Init::XavierUniform, &mut rng).expect("valid");
    let mut ws = net.workspace();
    for batch in [100, 1, 7, 100] {
        let x = uniform::<f32>(&mut rng, batch, 50);
        let y = net.forward(&x, &mut ws).clone();
        let mut a = x.clone();
        for (k, layer) in net.layers().iter().enumerate() {
            let mut z = DMatrix::zeros(batch, layer.n_out());
            layer.forward(&a, &mut z);
            a = if k + 1 < net.layers().len() { z.map(|v| v.max(0.0)) } else { z };
        }
        assert_eq!(y.shape(), (batch, 5));
        assert!(max_rel_err(y.as_slice(), a.as_slice()) < 1e-6, "seed {seed}: batch {batch}");
        assert_eq!(ws.output(), &y);
        assert!(ws.activation(0).iter().all(|&v| v >= 0.0), "hidden activations are post-ReLU");
    }
}

#[test]
fn connectivity_statistic() {
    let (seed, mut rng) = rng("connectivity_statistic");
    let spec = MlpSpec::new(&[60, 20, 2], SparsityConfig::anf()).expect("valid");
    let net: Mlp<f32> = Mlp::new(&spec, Init::XavierUniform, &mut rng).expect("valid");
    let per_input = net.connections_per_input();
    let mask = net.layers()[0].as_sparse().expect("sparse").mask();
    for (i, &c) in per_input.iter().enumerate() {
        let expected = mask.column(i).iter().filter(|&&m| m).count() as u32;
        assert_eq!(c, expected, "seed {seed}: input {i}");
    }
    let dense: Mlp<f32> =
        Mlp::new(&MlpSpec::new(&[60, 20, 2], SparsityConfig::Dense).expect("valid"), Init::XavierUniform, &mut rng)
            .expect("valid");
    assert_eq!(dense.connections_per_input(), vec![20; 60]);
}

#[test]
fn from_layers_checks_widths() {
    let (_, mut rng) = rng("from_layers_checks_widths");
    let a = DenseLayer::<f32>::new(4, 3, Init::XavierUniform, &mut rng).expect("valid");
    let b = DenseLayer::<f32>::new(5, 2, Init::XavierUniform, &mut rng).expect("valid");
    assert_eq!(
        Mlp::from_layers(vec![Layer::Dense(a), Layer::Dense(b)]).err(),
        Some(SpecError::WidthMismatch { layer: 1, n_in: 5, prev_out: 3 })
    );
}

/// A dense layer is stored as nalgebra stores its matrix and vector (so files written before
/// the checked decoder load), and values that do not fill the stored shape are refused, even
/// when rows times columns overflows.
#[test]
fn a_stored_dense_layer_keeps_nalgebras_form_and_a_damaged_shape_is_refused() {
    let config = bincode::config::standard();
    let weights = DMatrix::from_vec(2, 3, vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]);
    let bias = nalgebra::DVector::from_vec(vec![0.5f32, -0.5]);
    let layer = DenseLayer::from_parts(weights.clone(), bias.clone()).unwrap();
    let bytes = bincode::serde::encode_to_vec(&layer, config).unwrap();
    assert_eq!(bytes, bincode::serde::encode_to_vec((&weights, &bias), config).unwrap());
    let (decoded, _): (DenseLayer<f32>, usize) = bincode::serde::decode_from_slice(&bytes, config).unwrap();
    assert_eq!(decoded, layer);
    for (n_rows, n_cols) in [(3, 3), (usize::MAX / 2 + 1, 2), (usize::MAX, usize::MAX)] {
        let damaged = ((vec![1.0f32; 6], n_rows, n_cols), &bias);
        let bytes = bincode::serde::encode_to_vec(damaged, config).unwrap();
        let error = bincode::serde::decode_from_slice::<DenseLayer<f32>, _>(&bytes, config).unwrap_err();
        assert!(error.to_string().contains(&format!("a stored {n_rows} x {n_cols} matrix holds 6 values")), "{error}");
    }
}
