//! The dense linear layer, the gradient buffers shared by both layer kinds, and [`Layer`], which
//! is either kind.

use std::ops::Range;

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector, Dyn};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Float;
use crate::error::{LayerError, PolyakError, StructureError};
use crate::init::{Init, fill_uniform};
use crate::sparse::SparseLayer;

/// Gradients of one layer's parameters, laid out like the parameters: `weights` has one entry per
/// stored weight in the layer's storage order (dense: column-major `(n_out, n_in)`; sparse: CSR
/// order, existing connections only), `bias` one per output.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerGrads<T> {
    /// Weight gradients in storage order.
    pub weights: Vec<T>,
    /// Bias gradients.
    pub bias: DVector<T>,
    /// For a sparse layer whose optimizer keeps moments at every position
    /// ([`crate::SparseMoments::AllPositions`]): the weight gradient at every position, present
    /// or absent, as an `(n_in, n_out)` matrix (column `j`: output `j`'s gradient over all
    /// inputs, in the order of the layer's rows). The backward pass fills it when it is there
    /// (see [`crate::Adam::new_grads`]).
    pub all_positions: Option<DMatrix<T>>,
}

impl<T: Float> LayerGrads<T> {
    /// Zero gradients for `n_weights` stored weights and `n_out` biases.
    pub fn zeros(n_weights: usize, n_out: usize) -> Self {
        LayerGrads { weights: vec![T::zero(); n_weights], bias: DVector::zeros(n_out), all_positions: None }
    }
}

/// A dense linear layer `y = x W^T + b`, `W` of shape `(n_out, n_in)`. A deserialized layer goes
/// through [`DenseLayer::from_parts`]'s checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    try_from = "DenseParts<T>",
    bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>")
)]
pub struct DenseLayer<T> {
    weights: DMatrix<T>,
    bias: DVector<T>,
}

/// The serialized form of a [`DenseLayer`], validated on the way in.
#[derive(Deserialize)]
struct DenseParts<T: nalgebra::Scalar> {
    weights: StoredMatrix<T>,
    bias: DVector<T>,
}

/// A `DMatrix` as nalgebra serializes it: values in column-major order, rows, columns.
/// Decoded by hand because nalgebra multiplies rows by columns unchecked, which a damaged
/// file can overflow.
#[derive(Deserialize)]
struct StoredMatrix<T>(Vec<T>, usize, usize);

impl<T: Float> TryFrom<DenseParts<T>> for DenseLayer<T> {
    type Error = LayerError;

    fn try_from(p: DenseParts<T>) -> Result<Self, LayerError> {
        let StoredMatrix(values, n_rows, n_cols) = p.weights;
        if n_rows.checked_mul(n_cols) != Some(values.len()) {
            return Err(LayerError::MatrixShape { n_rows, n_cols, found: values.len() });
        }
        DenseLayer::from_parts(DMatrix::from_vec(n_rows, n_cols, values), p.bias)
    }
}

impl<T: Float> DenseLayer<T> {
    /// A layer initialised by `init` (weights in column-major order, then biases).
    pub fn new<R: Rng + ?Sized>(n_in: usize, n_out: usize, init: Init, rng: &mut R) -> Result<Self, LayerError> {
        if n_in == 0 || n_out == 0 {
            return Err(LayerError::ZeroWidth { n_in, n_out });
        }
        let mut weights = DMatrix::zeros(n_out, n_in);
        fill_uniform(weights.as_mut_slice(), init.weight_bound(n_in, n_out), rng);
        let mut bias = DVector::zeros(n_out);
        fill_uniform(bias.as_mut_slice(), init.bias_bound(n_in), rng);
        Ok(DenseLayer { weights, bias })
    }

    /// A layer from explicit weights `(n_out, n_in)` and biases `(n_out)`.
    pub fn from_parts(weights: DMatrix<T>, bias: DVector<T>) -> Result<Self, LayerError> {
        let (n_out, n_in) = weights.shape();
        if n_in == 0 || n_out == 0 {
            return Err(LayerError::ZeroWidth { n_in, n_out });
        }
        if bias.len() != n_out {
            return Err(LayerError::Length { what: "bias", expected: n_out, found: bias.len() });
        }
        Ok(DenseLayer { weights, bias })
    }

    /// Number of inputs.
    pub fn n_in(&self) -> usize {
        self.weights.ncols()
    }

    /// Number of outputs.
    pub fn n_out(&self) -> usize {
        self.weights.nrows()
    }

    /// Weights, `(n_out, n_in)`.
    pub fn weights(&self) -> &DMatrix<T> {
        &self.weights
    }

    /// Mutable weights.
    pub fn weights_mut(&mut self) -> &mut DMatrix<T> {
        &mut self.weights
    }

    /// Biases.
    pub fn bias(&self) -> &DVector<T> {
        &self.bias
    }

    /// Mutable biases.
    pub fn bias_mut(&mut self) -> &mut DVector<T> {
        &mut self.bias
    }

    /// Gradient buffers of the right size for this layer.
    pub fn new_grads(&self) -> LayerGrads<T> {
        LayerGrads::zeros(self.weights.len(), self.n_out())
    }

    /// `W^T` as a strided view, so `x W^T` goes through nalgebra's GEMM without a copy.
    fn weights_t(&self) -> DMatrixView<'_, T, Dyn, Dyn> {
        DMatrixView::from_slice_with_strides(self.weights.as_slice(), self.n_in(), self.n_out(), self.n_out(), 1)
    }

    /// `y = x W^T + b` for `x` of shape `(batch, n_in)` into the preallocated `y`, `(batch, n_out)`.
    pub fn forward(&self, x: &DMatrix<T>, y: &mut DMatrix<T>) {
        self.forward_act(x, y, false);
    }

    /// [`DenseLayer::forward`], followed by ReLU if `relu`, with the bias and the ReLU in one
    /// pass over `y` after the product (nalgebra's column iterators would store one value at a
    /// time).
    pub(crate) fn forward_act(&self, x: &DMatrix<T>, y: &mut DMatrix<T>, relu: bool) {
        let batch = x.nrows();
        assert_eq!(x.ncols(), self.n_in(), "dense forward: input width");
        assert_eq!(y.shape(), (batch, self.n_out()), "dense forward: output shape");
        if batch == 0 {
            return;
        }
        if batch == 1 {
            self.forward_one(x.as_slice(), y.as_mut_slice(), relu);
            return;
        }
        y.gemm(T::one(), x, &self.weights_t(), T::zero());
        for (col, &b) in y.as_mut_slice().chunks_exact_mut(batch).zip(self.bias.iter()) {
            if relu {
                for v in col {
                    *v = (*v + b).max(T::zero());
                }
            } else {
                for v in col {
                    *v += b;
                }
            }
        }
    }

    /// One sample (acting): `y = b + sum_i x_i W[:, i]` over the contiguous columns of `W`,
    /// skipping inputs that are 0 (half of them after a ReLU). nalgebra's own loop, which it
    /// uses for a 1-row product, walks the transposed view one scalar at a time and made acting
    /// ten times slower.
    fn forward_one(&self, x: &[T], y: &mut [T], relu: bool) {
        y.copy_from_slice(self.bias.as_slice());
        for (column, &xi) in self.weights.as_slice().chunks_exact(self.n_out()).zip(x) {
            if xi != T::zero() {
                for (out, &w) in y.iter_mut().zip(column) {
                    *out += xi * w;
                }
            }
        }
        if relu {
            for v in y {
                *v = v.max(T::zero());
            }
        }
    }

    /// Weight and bias gradients, overwriting `grads`, and, if asked, the full input gradient
    /// `grad_x = grad_y W`, `(batch, n_in)`.
    pub fn backward(
        &self,
        x: &DMatrix<T>,
        grad_y: &DMatrix<T>,
        grads: &mut LayerGrads<T>,
        grad_x: Option<&mut DMatrix<T>>,
    ) {
        self.weight_grads(x, grad_y, grads);
        if let Some(gx) = grad_x {
            self.input_grad(grad_y, 0..self.n_in(), gx);
        }
    }

    /// Weight and bias gradients only, overwriting `grads`: `dW = grad_y^T x`.
    pub fn weight_grads(&self, x: &DMatrix<T>, grad_y: &DMatrix<T>, grads: &mut LayerGrads<T>) {
        let batch = x.nrows();
        assert_eq!(x.ncols(), self.n_in(), "dense backward: input width");
        assert_eq!(grad_y.shape(), (batch, self.n_out()), "dense backward: grad_y shape");
        assert_eq!(grads.weights.len(), self.weights.len(), "dense backward: grads");
        transposed_product(grad_y, x, &mut grads.weights);
        column_sums(grad_y, &mut grads.bias);
    }

    /// Input gradient for the input columns `cols` only: `grad_x = grad_y W[:, cols]`, with
    /// `grad_x` of shape `(batch, cols.len())`, overwritten. No weight gradients.
    pub fn input_grad(&self, grad_y: &DMatrix<T>, cols: Range<usize>, grad_x: &mut DMatrix<T>) {
        let batch = grad_y.nrows();
        assert_eq!(grad_y.ncols(), self.n_out(), "dense input_grad: grad_y width");
        assert!(cols.start <= cols.end && cols.end <= self.n_in(), "dense input_grad: column range");
        assert_eq!(grad_x.shape(), (batch, cols.len()), "dense input_grad: grad_x shape");
        let w = self.weights.columns(cols.start, cols.len());
        grad_x.gemm(T::one(), grad_y, &w, T::zero());
    }

    /// `self = tau * online + (1 - tau) * self` for weights and biases.
    pub fn polyak_from(&mut self, online: &DenseLayer<T>, tau: f64) -> Result<(), PolyakError> {
        check_tau(tau)?;
        if self.weights.shape() != online.weights.shape() {
            return Err(StructureError::Shape { layer: 0 }.into());
        }
        polyak_slice(self.weights.as_mut_slice(), online.weights.as_slice(), tau);
        polyak_slice(self.bias.as_mut_slice(), online.bias.as_slice(), tau);
        Ok(())
    }
}

/// Either kind of linear layer, with the same operations.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>"))]
pub enum Layer<T> {
    /// All `n_in * n_out` weights stored.
    Dense(DenseLayer<T>),
    /// Only existing connections stored.
    Sparse(SparseLayer<T>),
}

impl<T: Float> Layer<T> {
    /// Number of inputs.
    pub fn n_in(&self) -> usize {
        match self {
            Layer::Dense(l) => l.n_in(),
            Layer::Sparse(l) => l.n_in(),
        }
    }

    /// Number of outputs.
    pub fn n_out(&self) -> usize {
        match self {
            Layer::Dense(l) => l.n_out(),
            Layer::Sparse(l) => l.n_out(),
        }
    }

    /// Number of existing weights (biases not counted).
    pub fn weight_count(&self) -> usize {
        match self {
            Layer::Dense(l) => l.weights().len(),
            Layer::Sparse(l) => l.connections(),
        }
    }

    /// The sparse layer, if this is one.
    pub fn as_sparse(&self) -> Option<&SparseLayer<T>> {
        match self {
            Layer::Sparse(l) => Some(l),
            Layer::Dense(_) => None,
        }
    }

    /// The sparse layer, mutably, if this is one.
    pub fn as_sparse_mut(&mut self) -> Option<&mut SparseLayer<T>> {
        match self {
            Layer::Sparse(l) => Some(l),
            Layer::Dense(_) => None,
        }
    }

    /// The dense layer, if this is one.
    pub fn as_dense(&self) -> Option<&DenseLayer<T>> {
        match self {
            Layer::Dense(l) => Some(l),
            Layer::Sparse(_) => None,
        }
    }

    /// Stored weights in storage order (see [`LayerGrads`]).
    pub fn weights_flat(&self) -> &[T] {
        match self {
            Layer::Dense(l) => l.weights().as_slice(),
            Layer::Sparse(l) => l.values(),
        }
    }

    /// Biases.
    pub fn bias(&self) -> &DVector<T> {
        match self {
            Layer::Dense(l) => l.bias(),
            Layer::Sparse(l) => l.bias(),
        }
    }

    /// Mutable stored weights and biases.
    pub fn params_mut(&mut self) -> (&mut [T], &mut [T]) {
        match self {
            Layer::Dense(l) => (l.weights.as_mut_slice(), l.bias.as_mut_slice()),
            Layer::Sparse(l) => (l.values.as_mut_slice(), l.bias.as_mut_slice()),
        }
    }

    /// For every input neuron, its number of existing outgoing connections (`n_out` for dense).
    pub fn connections_per_input(&self) -> Vec<u32> {
        match self {
            Layer::Dense(l) => vec![l.n_out() as u32; l.n_in()],
            Layer::Sparse(l) => l.connections_per_input(),
        }
    }

    /// Gradient buffers of the right size for this layer.
    pub fn new_grads(&self) -> LayerGrads<T> {
        match self {
            Layer::Dense(l) => l.new_grads(),
            Layer::Sparse(l) => l.new_grads(),
        }
    }

    /// See [`DenseLayer::forward`] / [`SparseLayer::forward`].
    pub fn forward(&self, x: &DMatrix<T>, y: &mut DMatrix<T>) {
        match self {
            Layer::Dense(l) => l.forward(x, y),
            Layer::Sparse(l) => l.forward(x, y),
        }
    }

    /// [`Layer::forward`], followed by ReLU if `relu`.
    pub(crate) fn forward_act(&self, x: &DMatrix<T>, y: &mut DMatrix<T>, relu: bool) {
        match self {
            Layer::Dense(l) => l.forward_act(x, y, relu),
            Layer::Sparse(l) => {
                l.forward(x, y);
                if relu {
                    for v in y.as_mut_slice() {
                        *v = v.max(T::zero());
                    }
                }
            }
        }
    }

    /// See [`DenseLayer::backward`] / [`SparseLayer::backward`].
    pub fn backward(
        &self,
        x: &DMatrix<T>,
        grad_y: &DMatrix<T>,
        grads: &mut LayerGrads<T>,
        grad_x: Option<&mut DMatrix<T>>,
    ) {
        match self {
            Layer::Dense(l) => l.backward(x, grad_y, grads, grad_x),
            Layer::Sparse(l) => l.backward(x, grad_y, grads, grad_x),
        }
    }

    /// See [`DenseLayer::weight_grads`] / [`SparseLayer::weight_grads`].
    pub fn weight_grads(&self, x: &DMatrix<T>, grad_y: &DMatrix<T>, grads: &mut LayerGrads<T>) {
        match self {
            Layer::Dense(l) => l.weight_grads(x, grad_y, grads),
            Layer::Sparse(l) => l.weight_grads(x, grad_y, grads),
        }
    }

    /// See [`DenseLayer::input_grad`] / [`SparseLayer::input_grad`].
    pub fn input_grad(&self, grad_y: &DMatrix<T>, cols: Range<usize>, grad_x: &mut DMatrix<T>) {
        match self {
            Layer::Dense(l) => l.input_grad(grad_y, cols, grad_x),
            Layer::Sparse(l) => l.input_grad(grad_y, cols, grad_x),
        }
    }
}

/// `out = a^T b`, `(a.ncols(), b.ncols())` column-major (a weight gradient: `grad_y^T x`).
pub(crate) fn transposed_product<T: Float>(a: &DMatrix<T>, b: &DMatrix<T>, out: &mut [T]) {
    let (batch, rows, cols) = (a.nrows(), a.ncols(), b.ncols());
    assert_eq!(b.nrows(), batch, "transposed product: batch");
    let mut product = DMatrixViewMut::from_slice(out, rows, cols);
    // GEMM with a transposed (strided) view of `a`, no copy, when every dimension is large
    // enough for nalgebra to hand the product to matrixmultiply, which honours strides.
    // nalgebra's own loop for small products (any dimension <= 5 in 0.35) mis-sizes strided
    // left operands and writes out of bounds, so small products take the dot-product route
    // `gemm_tr`, which needs no transposed operand.
    if rows > 8 && cols > 8 && batch > 8 {
        let a_t = DMatrixView::from_slice_with_strides(a.as_slice(), rows, batch, batch, 1);
        product.gemm(T::one(), &a_t, b, T::zero());
    } else {
        product.gemm_tr(T::one(), a, b, T::zero());
    }
}

/// `out[j] = sum of column j` (bias gradient).
pub(crate) fn column_sums<T: Float>(m: &DMatrix<T>, out: &mut DVector<T>) {
    assert_eq!(out.len(), m.ncols(), "bias gradient length");
    crate::kernels::column_sums(m.as_slice(), m.nrows(), out.as_mut_slice());
}

pub(crate) fn check_tau(tau: f64) -> Result<(), PolyakError> {
    if tau.is_finite() && (0.0..=1.0).contains(&tau) { Ok(()) } else { Err(PolyakError::InvalidTau { value: tau }) }
}

/// `target = tau * online + (1 - tau) * target`, elementwise.
pub(crate) fn polyak_slice<T: Float>(target: &mut [T], online: &[T], tau: f64) {
    debug_assert_eq!(target.len(), online.len());
    let (a, b) = (T::of_f64(tau), T::of_f64(1.0 - tau));
    for (t, &o) in target.iter_mut().zip(online) {
        *t = a * o + b * *t;
    }
}
