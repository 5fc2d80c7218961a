//! Analytic gradients against central finite differences in f64, loss `0.5 * ||y - t||^2`.
//!
//! These run in the test harness's threads, in the CPU's default IEEE float mode, on purpose:
//! they check the math, whose values here (about 1e-3 to 1e2) are far from the subnormal range
//! where the processes' flush-to-zero mode (`nn::compute`) would change any bit.

use nalgebra::DMatrix;
use nn::{DenseLayer, Init, InputGrad, Layer, Mlp, MlpSpec, SparseLayer, SparsityConfig, SparsityDistribution};

use crate::common::{half_sq_loss, max_rel_err, rng, uniform};

const H: f64 = 1e-6;
const TOL: f64 = 1e-6;

/// Central difference of `loss` with respect to each entry of `params`, perturbed in place.
fn numeric_grad(params: &mut [f64], mut loss: impl FnMut(&[f64]) -> f64) -> Vec<f64> {
    (0..params.len())
        .map(|k| {
            let orig = params[k];
            params[k] = orig + H;
            let up = loss(params);
            params[k] = orig - H;
            let down = loss(params);
            params[k] = orig;
            (up - down) / (2.0 * H)
        })
        .collect()
}

fn layer_loss(layer: &Layer<f64>, x: &DMatrix<f64>, t: &DMatrix<f64>) -> f64 {
    let mut y = DMatrix::zeros(x.nrows(), layer.n_out());
    layer.forward(x, &mut y);
    half_sq_loss(&y, t).0
}

/// Checks weights, biases, the full input gradient and an input sub-range of one layer.
fn check_layer(layer: Layer<f64>, batch: usize, seed: u64, rng: &mut rand::rngs::StdRng) {
    let (n_in, n_out) = (layer.n_in(), layer.n_out());
    let x = uniform::<f64>(rng, batch, n_in);
    let t = uniform::<f64>(rng, batch, n_out);
    let mut y = DMatrix::zeros(batch, n_out);
    layer.forward(&x, &mut y);
    let (_, gy) = half_sq_loss(&y, &t);
    let mut grads = layer.new_grads();
    let mut gx = DMatrix::zeros(batch, n_in);
    layer.backward(&x, &gy, &mut grads, Some(&mut gx));

    let mut weights = layer.weights_flat().to_vec();
    let num_w = numeric_grad(&mut weights, |w| {
        let mut l = layer.clone();
        l.params_mut().0.copy_from_slice(w);
        layer_loss(&l, &x, &t)
    });
    let e = max_rel_err(&grads.weights, &num_w);
    assert!(e < TOL, "seed {seed}: weight gradient error {e}");

    let mut bias = layer.bias().as_slice().to_vec();
    let num_b = numeric_grad(&mut bias, |b| {
        let mut l = layer.clone();
        l.params_mut().1.copy_from_slice(b);
        layer_loss(&l, &x, &t)
    });
    let e = max_rel_err(grads.bias.as_slice(), &num_b);
    assert!(e < TOL, "seed {seed}: bias gradient error {e}");

    let mut xs = x.as_slice().to_vec();
    let num_x = numeric_grad(&mut xs, |v| {
        let xv = DMatrix::from_column_slice(batch, n_in, v);
        layer_loss(&layer, &xv, &t)
    });
    let e = max_rel_err(gx.as_slice(), &num_x);
    assert!(e < TOL, "seed {seed}: input gradient error {e}");

    let cols = n_in / 3..n_in - 1;
    let mut sub = DMatrix::zeros(batch, cols.len());
    layer.input_grad(&gy, cols.clone(), &mut sub);
    assert_eq!(sub, gx.columns(cols.start, cols.len()), "seed {seed}: input sub-range");

    // The gradients do not depend on stale buffer contents: backward overwrites.
    grads.weights.iter_mut().for_each(|g| *g = 7.0);
    layer.weight_grads(&x, &gy, &mut grads);
    let e = max_rel_err(&grads.weights, &num_w);
    assert!(e < TOL, "seed {seed}: weight gradient after reuse {e}");
}

#[test]
fn dense_layer_gradients() {
    let (seed, mut rng) = rng("dense_layer_gradients");
    for init in [Init::XavierUniform, Init::PytorchDefault] {
        let layer = DenseLayer::new(7, 5, init, &mut rng).expect("valid layer");
        check_layer(Layer::Dense(layer), 4, seed, &mut rng);
    }
}

#[test]
fn sparse_layer_gradients() {
    let (seed, mut rng) = rng("sparse_layer_gradients");
    for (n_in, n_out, s, batch) in [(9, 6, 0.5, 5), (20, 3, 0.8, 37), (5, 4, 0.0, 1)] {
        let layer = SparseLayer::with_sparsity(n_in, n_out, s, Init::PytorchDefault, &mut rng).expect("valid layer");
        check_layer(Layer::Sparse(layer), batch, seed, &mut rng);
    }
}

#[test]
fn mlp_gradients() {
    let (seed, mut rng) = rng("mlp_gradients");
    for sparsity in [
        SparsityConfig::Dense,
        SparsityConfig::Anf { input_sparsity: 0.5 },
        SparsityConfig::Sparser { global_sparsity: 0.6, distribution: SparsityDistribution::Uniform },
    ] {
        let spec = MlpSpec::new(&[6, 8, 7, 3], sparsity).expect("valid spec");
        let batch = 5;
        // A net and inputs whose hidden pre-activations all stay away from the ReLU kink, so the
        // finite differences (steps of 1e-6) never cross it. The net is drawn again too: a
        // neuron left without inputs has its bias as pre-activation whatever the inputs.
        let (net, x) = (0..10_000)
            .find_map(|_| {
                let net: Mlp<f64> = Mlp::new(&spec, Init::PytorchDefault, &mut rng).expect("valid net");
                let x = uniform::<f64>(&mut rng, batch, 6);
                (min_abs_preactivation(&net, &x) > 1e-3).then_some((net, x))
            })
            .unwrap_or_else(|| panic!("seed {seed}, {sparsity:?}: no net and inputs clear of the ReLU kink"));
        let t = uniform::<f64>(&mut rng, batch, 3);
        let mut ws = net.workspace();
        let y = net.forward(&x, &mut ws).clone();
        let (_, gy) = half_sq_loss(&y, &t);
        let mut grads = net.new_grads();
        let mut gx = DMatrix::zeros(batch, 6);
        net.backward(&x, &mut ws, &gy, Some(&mut grads), Some(InputGrad { cols: 0..6, out: &mut gx }));
        let loss = |n: &Mlp<f64>, x: &DMatrix<f64>| {
            let mut w = n.workspace();
            half_sq_loss(n.forward(x, &mut w), &t).0
        };
        for k in 0..net.layers().len() {
            let mut w = net.layers()[k].weights_flat().to_vec();
            let num = numeric_grad(&mut w, |w| {
                let mut n = net.clone();
                n.layer_mut(k).params_mut().0.copy_from_slice(w);
                loss(&n, &x)
            });
            let e = max_rel_err(&grads.layers[k].weights, &num);
            assert!(e < TOL, "seed {seed}, {sparsity:?}: layer {k} weights, error {e}");
            let mut b = net.layers()[k].bias().as_slice().to_vec();
            let num = numeric_grad(&mut b, |b| {
                let mut n = net.clone();
                n.layer_mut(k).params_mut().1.copy_from_slice(b);
                loss(&n, &x)
            });
            let e = max_rel_err(grads.layers[k].bias.as_slice(), &num);
            assert!(e < TOL, "seed {seed}, {sparsity:?}: layer {k} bias, error {e}");
        }
        let mut xs = x.as_slice().to_vec();
        let num = numeric_grad(&mut xs, |v| loss(&net, &DMatrix::from_column_slice(batch, 6, v)));
        let e = max_rel_err(gx.as_slice(), &num);
        assert!(e < TOL, "seed {seed}, {sparsity:?}: input gradient error {e}");

        // Input gradient of a sub-range only, without weight gradients (actor through critic).
        let mut sub = DMatrix::zeros(batch, 2);
        net.forward(&x, &mut ws);
        net.backward(&x, &mut ws, &gy, None, Some(InputGrad { cols: 4..6, out: &mut sub }));
        assert_eq!(sub, gx.columns(4, 2), "seed {seed}, {sparsity:?}: sub-range");
    }
}

fn min_abs_preactivation(net: &Mlp<f64>, x: &DMatrix<f64>) -> f64 {
    let mut a = x.clone();
    let mut min = f64::INFINITY;
    let hidden = net.layers().len() - 1;
    for layer in &net.layers()[..hidden] {
        let mut z = DMatrix::zeros(a.nrows(), layer.n_out());
        layer.forward(&a, &mut z);
        min = min.min(z.iter().fold(f64::INFINITY, |m, v| m.min(v.abs())));
        a = z.map(|v| v.max(0.0));
    }
    min
}
