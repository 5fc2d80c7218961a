//! Adam with L2 weight decay, PyTorch semantics (`torch.optim.Adam`, `amsgrad = False`), with
//! moments only for existing connections of sparse layers ("MaskAdam" made truly sparse).

use serde::{Deserialize, Serialize};

use crate::Float;
use crate::error::{AdamConfigError, StructureError};
use crate::layer::Layer;
use crate::mlp::{Mlp, MlpGrads};
use crate::set::TopologyUpdate;
use crate::sparse::{SparseLayer, TopologyId};

/// Adam hyperparameters. The defaults are the paper's shared ones (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate (1e-3).
    pub lr: f64,
    /// Decay of the first moment (0.9).
    pub beta1: f64,
    /// Decay of the second moment (0.999).
    pub beta2: f64,
    /// Added to the denominator (1e-8).
    pub eps: f64,
    /// L2 penalty added to the gradient, `g += weight_decay * param`, for every parameter
    /// including biases (2e-4).
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 2e-4 }
    }
}

impl AdamConfig {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<(), AdamConfigError> {
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !non_negative(self.lr) {
            return Err(AdamConfigError::LearningRate { value: self.lr });
        }
        for beta in [self.beta1, self.beta2] {
            if !(beta.is_finite() && (0.0..1.0).contains(&beta)) {
                return Err(AdamConfigError::Beta { value: beta });
            }
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return Err(AdamConfigError::Epsilon { value: self.eps });
        }
        if !non_negative(self.weight_decay) {
            return Err(AdamConfigError::WeightDecay { value: self.weight_decay });
        }
        Ok(())
    }
}

/// First and second moments of one flat parameter tensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Moments<T> {
    /// First moment (`exp_avg`).
    pub m: Vec<T>,
    /// Second moment (`exp_avg_sq`).
    pub v: Vec<T>,
}

impl<T: Float> Moments<T> {
    /// Zero moments for `len` parameters.
    pub fn zeros(len: usize) -> Self {
        Moments { m: vec![T::zero(); len], v: vec![T::zero(); len] }
    }

    /// One Adam update of `param` with gradient `grad`, `t` being the optimizer's step number
    /// after incrementing (1 for the first step):
    ///
    /// ```text
    /// g = grad + wd * p
    /// m = m + (1 - b1) * (g - m)          (= b1 m + (1 - b1) g, PyTorch's lerp)
    /// v = b2 * v + (1 - b2) * g^2
    /// p = p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
    /// ```
    pub fn update(&mut self, config: &AdamConfig, t: u64, param: &mut [T], grad: &[T]) {
        assert_eq!(param.len(), grad.len(), "adam: gradient length");
        assert_eq!(param.len(), self.m.len(), "adam: moments length");
        update_split(AdamStep::new(config, t), param, grad, &mut self.m, &mut self.v);
    }
}

impl<T: Float> Moments<T> {
    /// One Adam update of a sparse layer whose moments cover every position (output by
    /// output, `n_in` each), with `all_grads` the weight gradient at every position in the
    /// same order. The L2 term applies to existing weights (absent ones are 0); only existing
    /// weights change, as PyTorch's Adam over a masked dense layer followed by the mask.
    fn update_all_positions(&mut self, config: &AdamConfig, t: u64, layer: &mut SparseLayer<T>, all_grads: &[T]) {
        let (n_in, n_out) = (layer.n_in(), layer.n_out());
        assert_eq!(self.m.len(), n_in * n_out, "adam: moments of every position");
        assert_eq!(all_grads.len(), n_in * n_out, "adam: gradient of every position");
        let c = AdamStep::new(config, t);
        let SparseLayer { row_ptr, cols, values, .. } = layer;
        for j in 0..n_out {
            let span = j * n_in..(j + 1) * n_in;
            let (m, v, g) = (&mut self.m[span.clone()], &mut self.v[span.clone()], &all_grads[span]);
            let mut e = row_ptr[j];
            for i in 0..n_in {
                let existing = e < row_ptr[j + 1] && cols[e] as usize == i;
                let w = if existing { values[e] } else { T::zero() };
                let g = g[i] + c.weight_decay * w;
                m[i] += c.one_minus_b1 * (g - m[i]);
                v[i] = c.b2 * v[i] + c.one_minus_b2 * g * g;
                if existing {
                    values[e] -= c.step_size * m[i] / (v[i].sqrt() * c.inv_bc2_sqrt + c.eps);
                    e += 1;
                }
            }
        }
    }
}

/// Parameters per half below which a tensor is updated in one piece: splitting costs a
/// hand-over to the other core.
const SPLIT_MIN: usize = 16 * 1024;

/// The per-step constants of an Adam update.
#[derive(Clone, Copy)]
struct AdamStep<T> {
    step_size: T,
    inv_bc2_sqrt: T,
    weight_decay: T,
    one_minus_b1: T,
    b2: T,
    one_minus_b2: T,
    eps: T,
}

impl<T: Float> AdamStep<T> {
    /// The constants of step `t` (1 for the first).
    fn new(config: &AdamConfig, t: u64) -> AdamStep<T> {
        let ti = i32::try_from(t).unwrap_or(i32::MAX);
        AdamStep {
            step_size: T::of_f64(config.lr / (1.0 - config.beta1.powi(ti))),
            // sqrt(v) / sqrt(1 - b2^t) as a product: one division per parameter less (they bound
            // this loop's speed), the same value up to rounding.
            inv_bc2_sqrt: T::of_f64(1.0 / (1.0 - config.beta2.powi(ti)).sqrt()),
            weight_decay: T::of_f64(config.weight_decay),
            one_minus_b1: T::of_f64(1.0 - config.beta1),
            b2: T::of_f64(config.beta2),
            one_minus_b2: T::of_f64(1.0 - config.beta2),
            eps: T::of_f64(config.eps),
        }
    }
}

/// Updates large tensors in two halves, on both cores when the other one is idle (the update of
/// every parameter is independent of the others, so the result does not depend on the split).
fn update_split<T: Float>(c: AdamStep<T>, p: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
    if p.len() < 2 * SPLIT_MIN {
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m).zip(v) {
            let g = g + c.weight_decay * *p;
            *m += c.one_minus_b1 * (g - *m);
            *v = c.b2 * *v + c.one_minus_b2 * g * g;
            *p -= c.step_size * *m / (v.sqrt() * c.inv_bc2_sqrt + c.eps);
        }
        return;
    }
    let half = p.len() / 2;
    let (p0, p1) = p.split_at_mut(half);
    let (g0, g1) = g.split_at(half);
    let (m0, m1) = m.split_at_mut(half);
    let (v0, v1) = v.split_at_mut(half);
    rayon::join(|| update_split(c, p0, g0, m0, v0), || update_split(c, p1, g1, m1, v1));
}

/// Which positions of a sparse layer have Adam moments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SparseMoments {
    /// Existing connections only (ANF's masked Adam, "MaskAdam" in the authors' code): a
    /// dropped connection's moments are gone, a grown one starts at `m = v = 0`.
    #[default]
    Existing,
    /// Every position, present or absent, as PyTorch's Adam over a masked dense layer (Sokar
    /// et al.'s DS): an absent weight's moments keep following its gradient, so a regrown
    /// connection takes an informed first step. The backward pass then computes the weight
    /// gradient at every position (a dense product).
    AllPositions,
}

/// Moments of one layer: weights in storage order (existing connections only for a sparse
/// layer under [`SparseMoments::Existing`]; under [`SparseMoments::AllPositions`] one per
/// position, output by output, `n_in` each) and biases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayerMoments<T> {
    /// Moments of the stored weights.
    pub weights: Moments<T>,
    /// Moments of the biases.
    pub bias: Moments<T>,
    /// The connection set the weight moments are aligned with (`None` for a dense layer).
    topology: Option<TopologyId>,
}

/// Adam over all parameters of one [`Mlp`], with one step counter shared by all of them. A
/// deserialized optimizer is checked against its network by [`crate::relink_restored`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Adam<T> {
    config: AdamConfig,
    steps: u64,
    layers: Vec<LayerMoments<T>>,
    /// Checkpoints written before this choice existed hold masked moments.
    #[serde(default)]
    sparse_moments: SparseMoments,
}

/// Moments a layer's weights have under `sparse_moments`.
fn moment_count<T: Float>(layer: &Layer<T>, sparse_moments: SparseMoments) -> usize {
    match (layer, sparse_moments) {
        (Layer::Sparse(s), SparseMoments::AllPositions) => s.n_in() * s.n_out(),
        _ => layer.weight_count(),
    }
}

impl<T: Float> Adam<T> {
    /// An optimizer for `net` with zero moments, for existing connections only.
    pub fn new(config: AdamConfig, net: &Mlp<T>) -> Result<Self, AdamConfigError> {
        Adam::with_sparse_moments(config, net, SparseMoments::Existing)
    }

    /// An optimizer for `net` with zero moments at the positions `sparse_moments` names.
    pub fn with_sparse_moments(
        config: AdamConfig,
        net: &Mlp<T>,
        sparse_moments: SparseMoments,
    ) -> Result<Self, AdamConfigError> {
        config.validate()?;
        let layers = net
            .layers()
            .iter()
            .map(|l| LayerMoments {
                weights: Moments::zeros(moment_count(l, sparse_moments)),
                bias: Moments::zeros(l.n_out()),
                topology: l.as_sparse().map(|s| s.topology_id()),
            })
            .collect();
        Ok(Adam { config, steps: 0, layers, sparse_moments })
    }

    /// Which positions of sparse layers have moments.
    pub fn sparse_moments(&self) -> SparseMoments {
        self.sparse_moments
    }

    /// Gradient buffers for `net` as this optimizer reads them: with the weight gradient at
    /// every position for sparse layers under [`SparseMoments::AllPositions`].
    pub fn new_grads(&self, net: &Mlp<T>) -> MlpGrads<T> {
        let mut grads = net.new_grads();
        if self.sparse_moments == SparseMoments::AllPositions {
            for (g, l) in grads.layers.iter_mut().zip(net.layers()) {
                if let Layer::Sparse(s) = l {
                    g.all_positions = Some(nalgebra::DMatrix::zeros(s.n_in(), s.n_out()));
                }
            }
        }
        grads
    }

    /// The hyperparameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The moments of layer `k`.
    pub fn moments(&self, k: usize) -> &LayerMoments<T> {
        &self.layers[k]
    }

    /// Checks that the moments fit `net`: one entry per layer, lengths, and for a sparse layer
    /// its connection set.
    pub(crate) fn check_aligned(&self, net: &Mlp<T>) -> Result<(), StructureError> {
        if self.layers.len() != net.layers().len() {
            return Err(StructureError::LayerCount { expected: net.layers().len(), found: self.layers.len() });
        }
        for (k, (layer, mom)) in net.layers().iter().zip(&self.layers).enumerate() {
            let (w, n) = (moment_count(layer, self.sparse_moments), layer.n_out());
            if [mom.weights.m.len(), mom.weights.v.len()] != [w, w] || [mom.bias.m.len(), mom.bias.v.len()] != [n, n] {
                return Err(StructureError::Shape { layer: k });
            }
            if mom.topology != layer.as_sparse().map(|s| s.topology_id()) {
                return Err(StructureError::Topology { layer: k });
            }
        }
        Ok(())
    }

    /// Points the moments of sparse layer `k` at connection set `id` (see
    /// [`crate::relink_restored`]).
    pub(crate) fn set_topology(&mut self, k: usize, id: TopologyId) {
        self.layers[k].topology = Some(id);
    }

    /// One optimizer step on `net` with gradients `grads`. Checks first that moments, gradients
    /// and network agree (lengths and sparse topologies); on error nothing is changed.
    pub fn step(&mut self, net: &mut Mlp<T>, grads: &MlpGrads<T>) -> Result<(), StructureError> {
        let n = net.layers().len();
        for found in [grads.layers.len(), self.layers.len()] {
            if found != n {
                return Err(StructureError::LayerCount { expected: n, found });
            }
        }
        for (k, ((layer, g), mom)) in net.layers().iter().zip(&grads.layers).zip(&self.layers).enumerate() {
            let w = layer.weight_count();
            let all_positions = matches!(layer, Layer::Sparse(_)) && self.sparse_moments == SparseMoments::AllPositions;
            let all_grads_fit = g.all_positions.as_ref().map(|a| a.shape()) == Some((layer.n_in(), layer.n_out()));
            if g.weights.len() != w
                || mom.weights.m.len() != moment_count(layer, self.sparse_moments)
                || g.bias.len() != layer.n_out()
                || mom.bias.m.len() != layer.n_out()
                || (all_positions && !all_grads_fit)
            {
                return Err(StructureError::Shape { layer: k });
            }
            if let Layer::Sparse(s) = layer
                && mom.topology != Some(s.topology_id())
            {
                return Err(StructureError::Topology { layer: k });
            }
        }
        self.steps += 1;
        for (k, mom) in self.layers.iter_mut().enumerate() {
            let g = &grads.layers[k];
            match (net.layer_mut(k), &g.all_positions) {
                (Layer::Sparse(layer), Some(all)) if self.sparse_moments == SparseMoments::AllPositions => {
                    mom.weights.update_all_positions(&self.config, self.steps, layer, all.as_slice());
                    mom.bias.update(&self.config, self.steps, layer.bias_mut().as_mut_slice(), g.bias.as_slice());
                }
                (layer, _) => {
                    let (w, b) = layer.params_mut();
                    mom.weights.update(&self.config, self.steps, w, &g.weights);
                    mom.bias.update(&self.config, self.steps, b, g.bias.as_slice());
                }
            }
        }
        Ok(())
    }

    /// Moves the weight moments of the updated layers to their new layout: surviving connections
    /// keep theirs, grown connections start at `m = v = 0` ([`SparseMoments::Existing`]); under
    /// [`SparseMoments::AllPositions`] every position keeps its moments. Call after
    /// [`Mlp::set_update`].
    pub fn apply_topology(&mut self, updates: &[(usize, TopologyUpdate)]) -> Result<(), StructureError> {
        let all_positions = self.sparse_moments == SparseMoments::AllPositions;
        for &(k, ref u) in updates {
            let mom =
                self.layers.get(k).ok_or(StructureError::LayerCount { expected: k + 1, found: self.layers.len() })?;
            if mom.topology != Some(u.before()) || (!all_positions && mom.weights.m.len() != u.len()) {
                return Err(StructureError::Topology { layer: k });
            }
        }
        for &(k, ref u) in updates {
            let mom = &mut self.layers[k];
            if u.before() != u.after() {
                if !all_positions {
                    mom.weights.m = u.remap(&mom.weights.m, T::zero());
                    mom.weights.v = u.remap(&mom.weights.v, T::zero());
                }
                mom.topology = Some(u.after());
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    use super::*;

    #[test]
    fn f32_update_follows_the_formula_on_split_tensors() {
        let seed: u64 = rand::random();
        println!("seed {seed}");
        let mut rng = StdRng::seed_from_u64(seed);
        // Large enough to be split over both cores.
        let n = 4 * SPLIT_MIN + rng.random_range(0..100);
        let random =
            |rng: &mut StdRng, scale: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(-scale..scale)).collect() };
        let (p0, g) = (random(&mut rng, 1.0), random(&mut rng, 0.1));
        let (m0, v0) = (random(&mut rng, 0.01), random(&mut rng, 0.01).iter().map(|x| x * x).collect::<Vec<_>>());
        let config = AdamConfig::default();
        let mut moments = Moments { m: m0.clone(), v: v0.clone() };
        let mut p = p0.clone();
        moments.update(&config, 3, &mut p, &g);
        let Moments { m, v } = &moments;
        for i in 0..n {
            let gi = f64::from(g[i]) + 2e-4 * f64::from(p0[i]);
            let mi = 0.9 * f64::from(m0[i]) + 0.1 * gi;
            let vi = 0.999 * f64::from(v0[i]) + 1e-3 * gi * gi;
            let denom = vi.sqrt() / (1.0 - 0.999f64.powi(3)).sqrt() + 1e-8;
            let pi = f64::from(p0[i]) - 1e-3 / (1.0 - 0.9f64.powi(3)) * mi / denom;
            // f32 rounding, relative to the size of the terms that are summed.
            assert!((f64::from(m[i]) - mi).abs() <= 1e-6 * (f64::from(m0[i]).abs() + gi.abs()), "m[{i}]");
            assert!((f64::from(v[i]) - vi).abs() <= 1e-6 * (f64::from(v0[i]) + gi * gi), "v[{i}]");
            // The step itself is one of the terms: with v near 0 it can be far larger than p0.
            let size = f64::from(p0[i]).abs() + (pi - f64::from(p0[i])).abs() + 1e-2;
            assert!((f64::from(p[i]) - pi).abs() <= 1e-6 * size, "p[{i}]: {} vs {pi}", p[i]);
        }
    }
}
