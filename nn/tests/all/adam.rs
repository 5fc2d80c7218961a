//! Adam: PyTorch's formulas, the shared step counter, moments of sparse layers.

use nalgebra::{DMatrix, DVector};
use nn::{
    Adam, AdamConfig, AdamConfigError, DenseLayer, Init, Layer, LayerGrads, Mlp, MlpGrads, MlpSpec, SparseLayer,
    SparseMoments, SparsityConfig, StructureError,
};
use rand::RngExt;

use crate::common::rng;

fn one_weight_net(w: f64, b: f64) -> Mlp<f64> {
    let layer =
        DenseLayer::from_parts(DMatrix::from_element(1, 1, w), DVector::from_element(1, b)).expect("valid layer");
    Mlp::from_layers(vec![Layer::Dense(layer)]).expect("valid net")
}

fn grads(gw: f64, gb: f64) -> MlpGrads<f64> {
    MlpGrads { layers: vec![LayerGrads { weights: vec![gw], bias: DVector::from_element(1, gb), all_positions: None }] }
}

/// Two steps worked out by hand from PyTorch's Adam (L2 weight decay added to the gradient):
///
/// ```text
/// g = grad + wd p;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2
/// p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
/// ```
///
/// With lr 0.1, betas (0.5, 0.75), eps 0.01, wd 0.1, w = 0.5 and gradient 0.2 at step 1:
/// g = 0.25, m = 0.125, v = 0.015625, denominator 0.125 / 0.5 + 0.01 = 0.26,
/// w = 0.5 - 0.2 * 0.125 / 0.26 = 0.403846...; step 2 (gradient -0.1) likewise.
#[test]
fn two_steps_match_pytorch_formula() {
    let config = AdamConfig { lr: 0.1, beta1: 0.5, beta2: 0.75, eps: 0.01, weight_decay: 0.1 };
    let mut net = one_weight_net(0.5, -0.3);
    let mut adam = Adam::new(config, &net).expect("valid config");
    let expected = [
        // (w, m_w, v_w, b, m_b, v_b) after each step.
        (0.403_846_153_846_153_85, 0.125, 0.015_625, -0.3875, 0.035, 0.001_225),
        (
            0.379_596_547_042_108_6,
            0.032_692_307_692_307_69,
            0.012_607_248_520_710_06,
            -0.441_967_992_541_555_67,
            0.023_125,
            0.000_950_390_625,
        ),
    ];
    for (step, ((gw, gb), exp)) in [(0.2, 0.1), (-0.1, 0.05)].into_iter().zip(expected).enumerate() {
        adam.step(&mut net, &grads(gw, gb)).expect("matching structure");
        let layer = net.layers()[0].as_dense().expect("dense");
        let m = adam.moments(0);
        let got = (layer.weights()[(0, 0)], m.weights.m[0], m.weights.v[0], layer.bias()[0], m.bias.m[0], m.bias.v[0]);
        let pairs = [(got.0, exp.0), (got.1, exp.1), (got.2, exp.2), (got.3, exp.3), (got.4, exp.4), (got.5, exp.5)];
        for (k, (g, e)) in pairs.into_iter().enumerate() {
            assert!((g - e).abs() < 1e-12, "step {}: quantity {k}: {g} vs {e}", step + 1);
        }
    }
    assert_eq!(adam.steps(), 2);
}

/// The paper's defaults (lr 1e-3, betas (0.9, 0.999), eps 1e-8, wd 2e-4), same formula.
#[test]
fn default_config_two_steps() {
    let config = AdamConfig::default();
    assert_eq!(config, AdamConfig { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 2e-4 });
    let mut net = one_weight_net(0.5, 0.0);
    let mut adam = Adam::new(config, &net).expect("valid config");
    adam.step(&mut net, &grads(0.2, 0.0)).expect("matching structure");
    let w = net.layers()[0].as_dense().expect("dense").weights()[(0, 0)];
    assert!((w - 0.499_000_000_049_975).abs() < 1e-13, "step 1: {w}");
    adam.step(&mut net, &grads(-0.1, 0.0)).expect("matching structure");
    let w = net.layers()[0].as_dense().expect("dense").weights()[(0, 0)];
    assert!((w - 0.498_733_084_616_335).abs() < 1e-13, "step 2: {w}");
    // A zero bias with zero gradient stays exactly zero (weight decay of 0 is 0).
    assert_eq!(net.layers()[0].bias()[0], 0.0);
}

#[test]
fn config_is_validated() {
    let net = one_weight_net(0.0, 0.0);
    let bad = |f: fn(&mut AdamConfig)| {
        let mut c = AdamConfig::default();
        f(&mut c);
        Adam::new(c, &net).err()
    };
    assert_eq!(bad(|c| c.lr = -1.0), Some(AdamConfigError::LearningRate { value: -1.0 }));
    assert_eq!(bad(|c| c.beta1 = 1.0), Some(AdamConfigError::Beta { value: 1.0 }));
    assert_eq!(bad(|c| c.beta2 = f64::NAN).map(|e| matches!(e, AdamConfigError::Beta { .. })), Some(true));
    assert_eq!(bad(|c| c.eps = 0.0), Some(AdamConfigError::Epsilon { value: 0.0 }));
    assert_eq!(bad(|c| c.weight_decay = -2e-4), Some(AdamConfigError::WeightDecay { value: -2e-4 }));
}

fn random_grads(net: &Mlp<f64>, rng: &mut rand::rngs::StdRng) -> MlpGrads<f64> {
    let mut g = net.new_grads();
    for l in &mut g.layers {
        l.weights.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        l.bias.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
    }
    g
}

/// Moments live only at existing connections; a topology update carries the survivors' moments
/// and starts grown connections at m = v = 0; absent positions never change.
#[test]
fn sparse_moments_follow_topology() {
    let (seed, mut rng) = rng("sparse_moments_follow_topology");
    let spec = MlpSpec::new(&[20, 10, 3], SparsityConfig::Anf { input_sparsity: 0.7 }).expect("valid spec");
    let mut net: Mlp<f64> = Mlp::new(&spec, Init::XavierUniform, &mut rng).expect("valid net");
    let mut adam = Adam::new(AdamConfig::default(), &net).expect("valid config");
    assert_eq!(adam.moments(0).weights.m.len(), 60, "moments only for connections");
    for _ in 0..3 {
        let g = random_grads(&net, &mut rng);
        adam.step(&mut net, &g).expect("matching structure");
    }
    let mask_before = net.layers()[0].as_sparse().expect("sparse").mask();
    let (m_old, v_old) = (adam.moments(0).weights.m.clone(), adam.moments(0).weights.v.clone());
    assert!(m_old.iter().all(|&m| m != 0.0), "seed {seed}: moments after three steps");

    let updates = net.set_update(0.2, &mut rng).expect("valid drop fraction");
    assert_eq!(updates.len(), 1, "one sparse layer");
    let g = random_grads(&net, &mut rng);
    assert_eq!(
        adam.step(&mut net, &g),
        Err(StructureError::Topology { layer: 0 }),
        "seed {seed}: stepping with stale moments is refused"
    );
    adam.apply_topology(&updates).expect("fresh update");
    assert_eq!(
        adam.apply_topology(&updates),
        Err(StructureError::Topology { layer: 0 }),
        "seed {seed}: an update applies once"
    );
    let (_, update) = &updates[0];
    let mom = adam.moments(0);
    let mut grown = 0;
    for slot in 0..update.len() {
        match update.source(slot) {
            Some(s) => {
                assert_eq!(mom.weights.m[slot], m_old[s], "seed {seed}: carried m");
                assert_eq!(mom.weights.v[slot], v_old[s], "seed {seed}: carried v");
            }
            None => {
                grown += 1;
                assert_eq!((mom.weights.m[slot], mom.weights.v[slot]), (0.0, 0.0));
            }
        }
    }
    assert_eq!(grown, 12, "seed {seed}: floor(0.2 * 60) grown");

    let sparse = net.layers()[0].as_sparse().expect("sparse");
    let (mask, before) = (sparse.mask(), sparse.to_dense());
    adam.step(&mut net, &g).expect("matching structure");
    let after = net.layers()[0].as_sparse().expect("sparse").to_dense();
    for j in 0..10 {
        for i in 0..20 {
            if mask[(j, i)] {
                assert_ne!(after[(j, i)], before[(j, i)], "seed {seed}: existing updated");
            } else {
                assert_eq!(after[(j, i)], 0.0, "seed {seed}: absent stays 0");
            }
        }
    }
    assert_ne!(mask, mask_before, "seed {seed}: the topology changed");
    assert_eq!(adam.steps(), 4);
}

/// Sokar et al.'s DS optimizer, as PyTorch's Adam over a masked dense layer, written out in a
/// dense f64 reference: the gradient at every position (`grad_y^T x`), moments for every
/// position, L2 only on existing weights (absent ones are 0), and only existing weights change.
/// After a SET update the moments stay, so a regrown connection's first step uses the
/// history its position accumulated while absent.
#[test]
fn moments_at_every_position_follow_a_masked_dense_adam() {
    let (seed, mut rng) = rng("moments_at_every_position_follow_a_masked_dense_adam");
    let (n_in, n_out, batch) = (7, 5, 9);
    let layer = SparseLayer::<f64>::with_sparsity(n_in, n_out, 0.6, Init::XavierUniform, &mut rng).expect("valid");
    let mut net = Mlp::from_layers(vec![Layer::Sparse(layer)]).expect("valid net");
    let config = AdamConfig::default();
    let mut adam = Adam::with_sparse_moments(config, &net, SparseMoments::AllPositions).expect("valid config");
    assert_eq!(adam.moments(0).weights.m.len(), n_in * n_out, "seed {seed}: a moment per position");
    let mut grads = adam.new_grads(&net);
    // Reference state: dense weights (0 where absent), mask, moments, bias.
    let dense_of = |net: &Mlp<f64>| {
        let l = net.layers()[0].as_sparse().expect("sparse");
        let mut w = DMatrix::zeros(n_out, n_in);
        let mut mask = DMatrix::from_element(n_out, n_in, false);
        for j in 0..n_out {
            let (cols, values) = l.row(j);
            for (&c, &v) in cols.iter().zip(values) {
                (w[(j, c as usize)], mask[(j, c as usize)]) = (v, true);
            }
        }
        (w, mask, l.bias().clone())
    };
    let (mut w, mut mask, mut b) = dense_of(&net);
    let (mut m, mut v) = (DMatrix::<f64>::zeros(n_out, n_in), DMatrix::<f64>::zeros(n_out, n_in));
    let (mut mb, mut vb) = (DVector::<f64>::zeros(n_out), DVector::<f64>::zeros(n_out));
    let mut ws = net.workspace();
    for t in 1..=6u64 {
        if t == 4 {
            let updates = net.set_update(0.3, &mut rng).expect("valid drop fraction");
            adam.apply_topology(&updates).expect("moments follow");
            let (w_after, mask_after, _) = dense_of(&net);
            let grown = (0..n_out * n_in).filter(|&p| mask_after[p] && !mask[p]).count();
            assert!(grown > 0, "seed {seed}: the update grew connections");
            (w, mask) = (w_after, mask_after);
        }
        let x = crate::common::uniform::<f64>(&mut rng, batch, n_in);
        let grad_y = crate::common::uniform::<f64>(&mut rng, batch, n_out);
        net.forward(&x, &mut ws);
        net.backward(&x, &mut ws, &grad_y, Some(&mut grads), None);
        adam.step(&mut net, &grads).expect("matching structure");
        let (bc1, bc2) = (1.0 - config.beta1.powi(t as i32), 1.0 - config.beta2.powi(t as i32));
        for j in 0..n_out {
            for i in 0..n_in {
                let g_data: f64 = (0..batch).map(|s| grad_y[(s, j)] * x[(s, i)]).sum();
                let g = g_data + config.weight_decay * w[(j, i)];
                m[(j, i)] = config.beta1 * m[(j, i)] + (1.0 - config.beta1) * g;
                v[(j, i)] = config.beta2 * v[(j, i)] + (1.0 - config.beta2) * g * g;
                if mask[(j, i)] {
                    w[(j, i)] -= config.lr / bc1 * m[(j, i)] / ((v[(j, i)] / bc2).sqrt() + config.eps);
                }
            }
            let g: f64 = (0..batch).map(|s| grad_y[(s, j)]).sum::<f64>() + config.weight_decay * b[j];
            mb[j] = config.beta1 * mb[j] + (1.0 - config.beta1) * g;
            vb[j] = config.beta2 * vb[j] + (1.0 - config.beta2) * g * g;
            b[j] -= config.lr / bc1 * mb[j] / ((vb[j] / bc2).sqrt() + config.eps);
        }
        let (got_w, got_mask, got_b) = dense_of(&net);
        assert_eq!(got_mask, mask, "seed {seed}: step {t} keeps the connection set");
        let moments = &adam.moments(0).weights;
        for j in 0..n_out {
            for i in 0..n_in {
                let q = j * n_in + i;
                let ctx = format!("seed {seed}: step {t}, output {j}, input {i}");
                assert!((got_w[(j, i)] - w[(j, i)]).abs() < 1e-12, "{ctx}: w {} vs {}", got_w[(j, i)], w[(j, i)]);
                assert!((moments.m[q] - m[(j, i)]).abs() < 1e-12, "{ctx}: m");
                assert!((moments.v[q] - v[(j, i)]).abs() < 1e-12, "{ctx}: v");
            }
            assert!((got_b[j] - b[j]).abs() < 1e-12, "seed {seed}: step {t}, bias {j}");
        }
    }
}

/// Without the all-position gradient buffer the optimizer refuses the step.
#[test]
fn moments_at_every_position_need_the_gradient_at_every_position() {
    let (_, mut rng) = rng("moments_at_every_position_need_the_gradient_at_every_position");
    let layer = SparseLayer::<f64>::with_sparsity(6, 4, 0.5, Init::XavierUniform, &mut rng).expect("valid");
    let mut net = Mlp::from_layers(vec![Layer::Sparse(layer)]).expect("valid net");
    let mut adam = Adam::with_sparse_moments(AdamConfig::default(), &net, SparseMoments::AllPositions).unwrap();
    let plain = net.new_grads();
    assert_eq!(adam.step(&mut net, &plain), Err(StructureError::Shape { layer: 0 }));
    let grads = adam.new_grads(&net);
    assert!(adam.step(&mut net, &grads).is_ok());
}
