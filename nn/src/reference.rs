//! The masked-dense reference implementation of a sparse layer, as simulated sparsity does it
//! (dense weights with zeros at absent positions, weight gradient multiplied by the mask). It
//! costs `n_in * n_out` per sample whatever the sparsity; it exists to test [`SparseLayer`]
//! against and to measure the sparse kernels' speed-up. Not for training.

use std::ops::Range;

use nalgebra::DMatrix;

use crate::Float;
use crate::layer::{DenseLayer, LayerGrads};
use crate::sparse::SparseLayer;

/// A dense layer plus a 0/1 mask, equivalent to a [`SparseLayer`].
#[derive(Debug, Clone)]
pub struct MaskedDenseReference<T> {
    dense: DenseLayer<T>,
    /// `(n_out, n_in)`, 1 at existing connections.
    mask: DMatrix<T>,
}

impl<T: Float> MaskedDenseReference<T> {
    /// The masked-dense equivalent of `layer`.
    pub fn from_sparse(layer: &SparseLayer<T>) -> Self {
        let mask = layer.mask().map(|m| if m { T::one() } else { T::zero() });
        let dense =
            DenseLayer::from_parts(layer.to_dense(), layer.bias().clone()).expect("a sparse layer has positive widths");
        MaskedDenseReference { dense, mask }
    }

    /// The underlying dense layer (zeros at absent positions).
    pub fn dense(&self) -> &DenseLayer<T> {
        &self.dense
    }

    /// Gradient buffers: dense, `(n_out, n_in)` column-major.
    pub fn new_grads(&self) -> LayerGrads<T> {
        self.dense.new_grads()
    }

    /// `y = x (W * M)^T + b`.
    pub fn forward(&self, x: &DMatrix<T>, y: &mut DMatrix<T>) {
        self.dense.forward(x, y);
    }

    /// Dense weight gradient times the mask, bias gradient, and optionally the input gradient.
    pub fn backward(
        &self,
        x: &DMatrix<T>,
        grad_y: &DMatrix<T>,
        grads: &mut LayerGrads<T>,
        grad_x: Option<&mut DMatrix<T>>,
    ) {
        self.dense.backward(x, grad_y, grads, grad_x);
        for (g, &m) in grads.weights.iter_mut().zip(self.mask.iter()) {
            *g *= m;
        }
    }

    /// Input gradient for the input columns `cols`, `(batch, cols.len())`.
    pub fn input_grad(&self, grad_y: &DMatrix<T>, cols: Range<usize>, grad_x: &mut DMatrix<T>) {
        self.dense.input_grad(grad_y, cols, grad_x);
    }
}
