//! A multilayer perceptron: linear layers (dense or sparse) with ReLU between them and a linear
//! output. Heads (tanh-Gaussian, deterministic tanh) and losses belong to the caller.

use std::ops::Range;

use nalgebra::DMatrix;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Float;
use crate::error::{PolyakError, SetError, SpecError, StructureError};
use crate::init::Init;
use crate::layer::{DenseLayer, Layer, LayerGrads};
use crate::set::TopologyUpdate;
use crate::sparse::SparseLayer;
use crate::sparsity::{Connectivity, MlpSpec};

/// An MLP: `layers[0]` takes the input, ReLU after every layer but the last. A deserialized
/// network goes through [`Mlp::from_layers`]'s checks.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(
    try_from = "Vec<Layer<T>>",
    bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>")
)]
pub struct Mlp<T> {
    layers: Vec<Layer<T>>,
}

impl<T: Float> TryFrom<Vec<Layer<T>>> for Mlp<T> {
    type Error = SpecError;

    fn try_from(layers: Vec<Layer<T>>) -> Result<Self, SpecError> {
        Mlp::from_layers(layers)
    }
}

/// Gradients of every layer of an [`Mlp`], input layer first.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpGrads<T> {
    /// One entry per layer.
    pub layers: Vec<LayerGrads<T>>,
}

/// Activations kept between [`Mlp::forward`] and [`Mlp::backward`], and the backward buffers.
/// Reused across calls: it allocates only when the batch size changes, so keep one workspace
/// per batch size (e.g. one for acting with batch 1, one for training with batch 100).
#[derive(Debug, Clone)]
pub struct MlpWorkspace<T> {
    /// Output of every layer: post-ReLU for hidden layers, linear for the last.
    acts: Vec<DMatrix<T>>,
    /// Gradient with respect to each hidden layer's output (`acts[k]`, `k < layers - 1`).
    grads: Vec<DMatrix<T>>,
}

impl<T: Float> MlpWorkspace<T> {
    /// Output of layer `k` of the last forward pass (post-ReLU for hidden layers).
    pub fn activation(&self, k: usize) -> &DMatrix<T> {
        &self.acts[k]
    }

    /// Output of the network from the last forward pass.
    pub fn output(&self) -> &DMatrix<T> {
        self.acts.last().expect("an MLP has at least one layer")
    }

    fn ensure_batch(&mut self, batch: usize) {
        for m in self.acts.iter_mut().chain(self.grads.iter_mut()) {
            if m.nrows() != batch {
                *m = DMatrix::zeros(batch, m.ncols());
            }
        }
    }
}

/// Request for the gradient with respect to some input columns of an MLP.
#[derive(Debug)]
pub struct InputGrad<'a, T> {
    /// The input columns, e.g. the action part `obs_dim..obs_dim + act_dim` of a critic's input.
    pub cols: Range<usize>,
    /// Output, `(batch, cols.len())`, overwritten.
    pub out: &'a mut DMatrix<T>,
}

/// The topology updates of one [`Mlp::set_update`]: `(layer index, update)` per sparse layer.
pub type MlpTopologyUpdate = Vec<(usize, TopologyUpdate)>;

impl<T: Float> Mlp<T> {
    /// Builds the planned network. Randomness is drawn layer by layer, input layer first.
    pub fn new<R: Rng + ?Sized>(spec: &MlpSpec, init: Init, rng: &mut R) -> Result<Self, SpecError> {
        let layers = spec
            .layers()
            .iter()
            .enumerate()
            .map(|(k, l)| {
                let layer = match l.connectivity {
                    Connectivity::Dense => DenseLayer::new(l.n_in, l.n_out, init, rng).map(Layer::Dense),
                    Connectivity::Sparse { connections } => {
                        SparseLayer::new_random(l.n_in, l.n_out, connections, init, rng).map(Layer::Sparse)
                    }
                };
                layer.map_err(|source| SpecError::Layer { layer: k, source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Mlp { layers })
    }

    /// A network from given layers, whose widths must chain.
    pub fn from_layers(layers: Vec<Layer<T>>) -> Result<Self, SpecError> {
        if layers.is_empty() {
            return Err(SpecError::TooFewWidths { found: 0 });
        }
        for k in 1..layers.len() {
            if layers[k - 1].n_out() != layers[k].n_in() {
                return Err(SpecError::WidthMismatch {
                    layer: k,
                    n_in: layers[k].n_in(),
                    prev_out: layers[k - 1].n_out(),
                });
            }
        }
        Ok(Mlp { layers })
    }

    /// The layers, input layer first.
    pub fn layers(&self) -> &[Layer<T>] {
        &self.layers
    }

    /// Layer `k`, mutably (e.g. to run a SET update on one layer or to load parameters). Changing
    /// its widths breaks the network; forward passes assert the shapes.
    pub fn layer_mut(&mut self, k: usize) -> &mut Layer<T> {
        &mut self.layers[k]
    }

    /// Input width.
    pub fn n_in(&self) -> usize {
        self.layers[0].n_in()
    }

    /// Output width.
    pub fn n_out(&self) -> usize {
        self.layers[self.layers.len() - 1].n_out()
    }

    /// Existing weights of the network (biases not counted), as in the paper's tables.
    pub fn weight_count(&self) -> usize {
        self.layers.iter().map(Layer::weight_count).sum()
    }

    /// For every input neuron, its number of existing outgoing connections in the input layer.
    pub fn connections_per_input(&self) -> Vec<u32> {
        self.layers[0].connections_per_input()
    }

    /// Zero gradient buffers for this network.
    pub fn new_grads(&self) -> MlpGrads<T> {
        MlpGrads { layers: self.layers.iter().map(Layer::new_grads).collect() }
    }

    /// A workspace for this network (sized on first use).
    pub fn workspace(&self) -> MlpWorkspace<T> {
        let n = self.layers.len();
        MlpWorkspace {
            acts: self.layers.iter().map(|l| DMatrix::zeros(0, l.n_out())).collect(),
            grads: self.layers[..n - 1].iter().map(|l| DMatrix::zeros(0, l.n_out())).collect(),
        }
    }

    /// Runs the network on `x`, `(batch, n_in)`; the output `(batch, n_out)` stays in `ws`.
    pub fn forward<'w>(&self, x: &DMatrix<T>, ws: &'w mut MlpWorkspace<T>) -> &'w DMatrix<T> {
        assert_eq!(ws.acts.len(), self.layers.len(), "workspace of another network");
        ws.ensure_batch(x.nrows());
        let last = self.layers.len() - 1;
        for (k, layer) in self.layers.iter().enumerate() {
            let (done, rest) = ws.acts.split_at_mut(k);
            let input = if k == 0 { x } else { &done[k - 1] };
            layer.forward_act(input, &mut rest[0], k < last);
        }
        &ws.acts[last]
    }

    /// Backpropagates `grad_y`, the loss gradient with respect to the output of the last
    /// [`Mlp::forward`] (which must have run on the same `x` with this `ws`).
    ///
    /// - `grads`: if given, overwritten with the parameter gradients; if `None`, no weight
    ///   gradient is computed at all (e.g. the actor update passing through a critic).
    /// - `grad_x`: if given, the gradient with respect to the input columns `cols` only.
    pub fn backward(
        &self,
        x: &DMatrix<T>,
        ws: &mut MlpWorkspace<T>,
        grad_y: &DMatrix<T>,
        mut grads: Option<&mut MlpGrads<T>>,
        mut grad_x: Option<InputGrad<'_, T>>,
    ) {
        let batch = x.nrows();
        assert_eq!(ws.acts.len(), self.layers.len(), "workspace of another network");
        assert_eq!(ws.acts[0].nrows(), batch, "backward without a forward on this batch");
        assert_eq!(grad_y.shape(), (batch, self.n_out()), "backward: grad_y shape");
        if let Some(g) = &grads {
            assert_eq!(g.layers.len(), self.layers.len(), "gradients of another network");
        }
        if grads.is_none() && grad_x.is_none() {
            return;
        }
        let last = self.layers.len() - 1;
        for (k, layer) in self.layers.iter().enumerate().rev() {
            let input = if k == 0 { x } else { &ws.acts[k - 1] };
            let (below, here) = ws.grads.split_at_mut(k);
            let g = if k == last { grad_y } else { &here[0] };
            let weight_grads = |grads: Option<&mut MlpGrads<T>>| {
                if let Some(gr) = grads {
                    layer.weight_grads(input, g, &mut gr.layers[k]);
                }
            };
            if k > 0 {
                let gin = &mut below[k - 1];
                let below_act = &ws.acts[k - 1];
                // The weight and the input gradient only read `g`: on both cores when one is idle.
                rayon::join(
                    || weight_grads(grads.as_deref_mut()),
                    || {
                        layer.input_grad(g, 0..layer.n_in(), gin);
                        relu_backward(gin, below_act);
                    },
                );
            } else {
                weight_grads(grads.as_deref_mut());
                if let Some(req) = grad_x.as_mut() {
                    layer.input_grad(g, req.cols.clone(), req.out);
                }
            }
        }
    }

    /// SET update of every sparse layer (see [`SparseLayer::set_update`]), input layer first,
    /// all drawing from `rng`. Apply the result to the optimizer with
    /// [`crate::Adam::apply_topology`] and to target networks with [`Mlp::adopt_topology`].
    pub fn set_update<R: Rng + ?Sized>(
        &mut self,
        drop_fraction: f64,
        rng: &mut R,
    ) -> Result<MlpTopologyUpdate, SetError> {
        if !(drop_fraction.is_finite() && (0.0..=1.0).contains(&drop_fraction)) {
            return Err(SetError::InvalidDropFraction { value: drop_fraction });
        }
        let mut out = Vec::new();
        for (k, layer) in self.layers.iter_mut().enumerate() {
            if let Layer::Sparse(l) = layer {
                out.push((k, l.set_update(drop_fraction, rng)?));
            }
        }
        Ok(out)
    }

    fn check_structure(&self, other: &Mlp<T>) -> Result<(), StructureError> {
        if self.layers.len() != other.layers.len() {
            return Err(StructureError::LayerCount { expected: other.layers.len(), found: self.layers.len() });
        }
        for (k, (a, b)) in self.layers.iter().zip(&other.layers).enumerate() {
            if std::mem::discriminant(a) != std::mem::discriminant(b) {
                return Err(StructureError::Kind { layer: k });
            }
            if (a.n_in(), a.n_out()) != (b.n_in(), b.n_out()) {
                return Err(StructureError::Shape { layer: k });
            }
        }
        Ok(())
    }

    /// Makes every sparse layer of this (target) network use the connection set of the same
    /// layer of `online` (see [`SparseLayer::adopt_topology`]).
    pub fn adopt_topology(&mut self, online: &Mlp<T>) -> Result<(), StructureError> {
        self.check_structure(online)?;
        for (t, o) in self.layers.iter_mut().zip(&online.layers) {
            if let (Layer::Sparse(t), Layer::Sparse(o)) = (t, o) {
                t.adopt_topology(o)?;
            }
        }
        Ok(())
    }

    /// Polyak averaging of every parameter: `self = tau * online + (1 - tau) * self`. Sparse
    /// layers must share `online`'s topology (call [`Mlp::adopt_topology`] after updates).
    pub fn polyak_from(&mut self, online: &Mlp<T>, tau: f64) -> Result<(), PolyakError> {
        crate::layer::check_tau(tau)?;
        self.check_structure(online)?;
        for (k, (t, o)) in self.layers.iter().zip(&online.layers).enumerate() {
            if let (Layer::Sparse(t), Layer::Sparse(o)) = (t, o)
                && t.topology_id() != o.topology_id()
            {
                return Err(StructureError::Topology { layer: k }.into());
            }
        }
        for (k, (t, o)) in self.layers.iter_mut().zip(&online.layers).enumerate() {
            match (t, o) {
                (Layer::Dense(t), Layer::Dense(o)) => t.polyak_from(o, tau)?,
                (Layer::Sparse(t), Layer::Sparse(o)) => t.polyak_from(o, tau)?,
                _ => return Err(StructureError::Kind { layer: k }.into()),
            }
        }
        Ok(())
    }
}

/// `g *= (a > 0)`: ReLU's derivative from its output (0 at the kink, as in PyTorch).
fn relu_backward<T: Float>(g: &mut DMatrix<T>, a: &DMatrix<T>) {
    // Plain slices and a select, not a branch: this vectorises; nalgebra's
    // matrix iterators and a conditional store do not.
    for (g, &a) in g.as_mut_slice().iter_mut().zip(a.as_slice()) {
        *g = if a > T::zero() { *g } else { T::zero() };
    }
}
