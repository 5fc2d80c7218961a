//! A truly sparse linear layer: only existing connections are stored, and every operation costs
//! time proportional to their number.
//!
//! Layout: CSR over *outputs* — for each output neuron `j`, the sorted list of its input indices
//! and their weights. Why: the batch is dense and only the weights are sparse. With activations
//! feature-major (each feature's batch column contiguous), this is the layout in which
//!
//! - the forward pass keeps output `j`'s accumulators for the whole batch (100 samples) in
//!   registers while the input columns of `j`'s connections in one block of inputs stream by
//!   (blocks small enough for L1; the layer keeps where each row's entries of each block start);
//! - the weight gradient, needed only at existing connections, is a sampled dense-dense product:
//!   at connection `(i, j)`, the dot product of input column `i` and output-gradient column `j`
//!   over the batch, both contiguous;
//! - the input gradient `grad_x[:, i] += w_ij * grad_y[:, j]` scatters by rows into contiguous
//!   columns, and a sub-range of inputs is a binary search per row away.
//!
//! Nothing costs `n_in * n_out` (the block index has `n_out` entries per 64 inputs). See
//! `kernels.rs` for the loops.

use std::ops::Range;
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::Float;
use crate::error::{LayerError, PolyakError, StructureError};
use crate::init::{Init, fill_uniform};
use crate::kernels::{self, Csr, Isa};
use crate::layer::{LayerGrads, check_tau, column_sums, polyak_slice};
use crate::set::{Occupancy, grow_uniform};
use crate::sparsity::connections_for_sparsity;

/// Identifies one connection set. Cloning a layer keeps the id; every topology change creates a
/// fresh one. Polyak averaging and Adam moments check ids to catch a topology update
/// that was not propagated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TopologyId(u64);

impl TopologyId {
    pub(crate) fn fresh() -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(1);
        TopologyId(NEXT.fetch_add(1, Ordering::Relaxed))
    }
}

/// A sparse linear layer `y = x W^T + b` storing only its existing connections. A deserialized
/// layer goes through [`SparseLayer::from_parts`]'s checks and keeps its stored [`TopologyId`]
/// (give restored networks fresh ids with [`crate::relink_restored`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(
    try_from = "SparseParts<T>",
    bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>")
)]
pub struct SparseLayer<T> {
    pub(crate) n_in: usize,
    pub(crate) n_out: usize,
    /// `row_ptr[j]..row_ptr[j + 1]` index the connections of output `j`.
    pub(crate) row_ptr: Vec<usize>,
    /// Input index of each connection, strictly increasing within a row.
    pub(crate) cols: Vec<u32>,
    /// Weight of each connection.
    pub(crate) values: Vec<T>,
    pub(crate) bias: DVector<T>,
    pub(crate) topology: TopologyId,
    /// Where each row's entries of each group of inputs start (`kernels::block_starts`), derived
    /// from `row_ptr` and `cols` and rebuilt with them; not serialized.
    #[serde(skip)]
    pub(crate) block_starts: Vec<u32>,
}

/// The serialized form of a [`SparseLayer`], validated on the way in.
#[derive(Deserialize)]
struct SparseParts<T: nalgebra::Scalar> {
    n_in: usize,
    n_out: usize,
    row_ptr: Vec<usize>,
    cols: Vec<u32>,
    values: Vec<T>,
    bias: DVector<T>,
    topology: TopologyId,
}

impl<T: Float> TryFrom<SparseParts<T>> for SparseLayer<T> {
    type Error = LayerError;

    fn try_from(p: SparseParts<T>) -> Result<Self, LayerError> {
        let layer = SparseLayer::from_parts(p.n_in, p.n_out, p.row_ptr, p.cols, p.values, p.bias)?;
        Ok(SparseLayer { topology: p.topology, ..layer })
    }
}

/// Storage slots are addressed by `u32` (one value is reserved as a marker).
pub(crate) const MAX_CONNECTIONS: usize = u32::MAX as usize - 1;

fn check_dims(n_in: usize, n_out: usize) -> Result<(), LayerError> {
    if n_in == 0 || n_out == 0 {
        return Err(LayerError::ZeroWidth { n_in, n_out });
    }
    if u32::try_from(n_in).is_err() {
        return Err(LayerError::TooManyInputs { n_in });
    }
    Ok(())
}

impl<T: Float> SparseLayer<T> {
    /// A layer with exactly `connections` connections placed uniformly at random over all
    /// `n_in * n_out` positions (not per neuron). Weights and bias follow `init` with the dense
    /// fan-in/fan-out and no rescaling, which is the same distribution as initialising dense and
    /// masking; only the kept weights are drawn. Randomness: positions first, then weights in
    /// storage order, then biases.
    pub fn new_random<R: Rng + ?Sized>(
        n_in: usize,
        n_out: usize,
        connections: usize,
        init: Init,
        rng: &mut R,
    ) -> Result<Self, LayerError> {
        check_dims(n_in, n_out)?;
        let capacity = n_in * n_out;
        if connections > capacity.min(MAX_CONNECTIONS) {
            return Err(LayerError::TooManyConnections {
                requested: connections,
                capacity: capacity.min(MAX_CONNECTIONS),
            });
        }
        let mut occ = Occupancy::empty(n_in, n_out);
        let positions = grow_uniform(&mut occ, connections, rng);
        let mut row_ptr = Vec::with_capacity(n_out + 1);
        let mut cols = Vec::with_capacity(connections);
        row_ptr.push(0);
        let mut next = 0;
        for j in 0..n_out {
            let end = (j + 1) * n_in;
            while next < positions.len() && positions[next] < end {
                cols.push((positions[next] - j * n_in) as u32);
                next += 1;
            }
            row_ptr.push(cols.len());
        }
        let mut values = vec![T::zero(); connections];
        fill_uniform(&mut values, init.weight_bound(n_in, n_out), rng);
        let mut bias = DVector::zeros(n_out);
        fill_uniform(bias.as_mut_slice(), init.bias_bound(n_in), rng);
        Ok(Self::assemble(n_in, n_out, row_ptr, cols, values, bias))
    }

    /// [`SparseLayer::new_random`] with `round((1 - sparsity) * n_in * n_out)` connections.
    pub fn with_sparsity<R: Rng + ?Sized>(
        n_in: usize,
        n_out: usize,
        sparsity: f64,
        init: Init,
        rng: &mut R,
    ) -> Result<Self, LayerError> {
        check_dims(n_in, n_out)?;
        let connections =
            connections_for_sparsity(n_in * n_out, sparsity).ok_or(LayerError::InvalidSparsity { value: sparsity })?;
        Self::new_random(n_in, n_out, connections, init, rng)
    }

    /// A layer from its raw CSR-by-output parts (e.g. received from the learner), validated.
    pub fn from_parts(
        n_in: usize,
        n_out: usize,
        row_ptr: Vec<usize>,
        cols: Vec<u32>,
        values: Vec<T>,
        bias: DVector<T>,
    ) -> Result<Self, LayerError> {
        check_dims(n_in, n_out)?;
        let len = |what, expected, found| {
            if expected == found { Ok(()) } else { Err(LayerError::Length { what, expected, found }) }
        };
        if cols.len() > MAX_CONNECTIONS {
            return Err(LayerError::TooManyConnections { requested: cols.len(), capacity: MAX_CONNECTIONS });
        }
        len("row offsets", n_out + 1, row_ptr.len())?;
        len("values", cols.len(), values.len())?;
        len("bias", n_out, bias.len())?;
        if row_ptr[0] != 0 || row_ptr[n_out] != cols.len() || row_ptr.windows(2).any(|w| w[0] > w[1]) {
            return Err(LayerError::RowOffsets);
        }
        for j in 0..n_out {
            let row = &cols[row_ptr[j]..row_ptr[j + 1]];
            if row.windows(2).any(|w| w[0] >= w[1]) {
                return Err(LayerError::UnsortedRow { row: j });
            }
            if let Some(&index) = row.last().filter(|&&c| c as usize >= n_in) {
                return Err(LayerError::IndexOutOfRange { row: j, index, n_in });
            }
        }
        Ok(Self::assemble(n_in, n_out, row_ptr, cols, values, bias))
    }

    /// A layer with a fresh topology id from valid parts.
    fn assemble(
        n_in: usize,
        n_out: usize,
        row_ptr: Vec<usize>,
        cols: Vec<u32>,
        values: Vec<T>,
        bias: DVector<T>,
    ) -> Self {
        let block_starts = kernels::block_starts(n_in, &row_ptr, &cols);
        SparseLayer { n_in, n_out, row_ptr, cols, values, bias, topology: TopologyId::fresh(), block_starts }
    }

    /// Replaces the connection set (valid parts) and gives it `topology`.
    pub(crate) fn set_topology(&mut self, row_ptr: Vec<usize>, cols: Vec<u32>, values: Vec<T>, topology: TopologyId) {
        self.block_starts = kernels::block_starts(self.n_in, &row_ptr, &cols);
        (self.row_ptr, self.cols, self.values, self.topology) = (row_ptr, cols, values, topology);
    }

    /// The connections where `mask` is true, with the weights of `weights` (both `(n_out, n_in)`).
    pub fn from_dense_masked(weights: &DMatrix<T>, mask: &DMatrix<bool>, bias: DVector<T>) -> Result<Self, LayerError> {
        let (n_out, n_in) = weights.shape();
        check_dims(n_in, n_out)?;
        if mask.shape() != weights.shape() {
            return Err(LayerError::Length { what: "mask", expected: n_in * n_out, found: mask.len() });
        }
        let mut row_ptr = vec![0];
        let mut cols = Vec::new();
        let mut values = Vec::new();
        for j in 0..n_out {
            for i in 0..n_in {
                if mask[(j, i)] {
                    cols.push(i as u32);
                    values.push(weights[(j, i)]);
                }
            }
            row_ptr.push(cols.len());
        }
        Self::from_parts(n_in, n_out, row_ptr, cols, values, bias)
    }

    /// Number of inputs.
    pub fn n_in(&self) -> usize {
        self.n_in
    }

    /// Number of outputs.
    pub fn n_out(&self) -> usize {
        self.n_out
    }

    /// Number of existing connections (= stored weights).
    pub fn connections(&self) -> usize {
        self.cols.len()
    }

    /// Number of positions, `n_in * n_out`.
    pub fn capacity(&self) -> usize {
        self.n_in * self.n_out
    }

    /// Fraction of absent positions.
    pub fn sparsity(&self) -> f64 {
        1.0 - self.connections() as f64 / self.capacity() as f64
    }

    /// The current connection set.
    pub fn topology_id(&self) -> TopologyId {
        self.topology
    }

    /// CSR row offsets (`n_out + 1` entries).
    pub fn row_offsets(&self) -> &[usize] {
        &self.row_ptr
    }

    /// Input index of every connection, in storage order.
    pub fn col_indices(&self) -> &[u32] {
        &self.cols
    }

    /// Weight of every connection, in storage order.
    pub fn values(&self) -> &[T] {
        &self.values
    }

    /// Mutable weights (the topology cannot be changed through them).
    pub fn values_mut(&mut self) -> &mut [T] {
        &mut self.values
    }

    /// Biases.
    pub fn bias(&self) -> &DVector<T> {
        &self.bias
    }

    /// Mutable biases.
    pub fn bias_mut(&mut self) -> &mut DVector<T> {
        &mut self.bias
    }

    /// Input indices and weights of output `j`.
    pub fn row(&self, j: usize) -> (&[u32], &[T]) {
        let e = self.row_ptr[j]..self.row_ptr[j + 1];
        (&self.cols[e.clone()], &self.values[e])
    }

    /// Weight of connection `(j, i)` (output `j`, input `i`), `None` if absent.
    pub fn weight(&self, j: usize, i: usize) -> Option<T> {
        let (cols, vals) = self.row(j);
        cols.binary_search(&(i as u32)).ok().map(|k| vals[k])
    }

    /// The dense `(n_out, n_in)` weight matrix, zero at absent positions.
    pub fn to_dense(&self) -> DMatrix<T> {
        let mut w = DMatrix::zeros(self.n_out, self.n_in);
        for j in 0..self.n_out {
            let (cols, vals) = self.row(j);
            for (&i, &v) in cols.iter().zip(vals) {
                w[(j, i as usize)] = v;
            }
        }
        w
    }

    /// The `(n_out, n_in)` mask of existing connections.
    pub fn mask(&self) -> DMatrix<bool> {
        let mut m = DMatrix::from_element(self.n_out, self.n_in, false);
        for j in 0..self.n_out {
            for &i in self.row(j).0 {
                m[(j, i as usize)] = true;
            }
        }
        m
    }

    /// For every input neuron, its number of existing outgoing connections.
    pub fn connections_per_input(&self) -> Vec<u32> {
        let mut counts = vec![0u32; self.n_in];
        for &i in &self.cols {
            counts[i as usize] += 1;
        }
        counts
    }

    /// Gradient buffers of the right size for this layer.
    pub fn new_grads(&self) -> LayerGrads<T> {
        LayerGrads::zeros(self.connections(), self.n_out)
    }

    fn csr(&self) -> Csr<'_, T> {
        // SAFETY: every constructor and topology change of `SparseLayer` (new_random,
        // from_parts, set_update, adopt_topology) leaves `row_ptr` with `n_out + 1`
        // non-decreasing offsets ending at `cols.len() == values.len()`, every row sorted with
        // column indices below `n_in`, and goes through `assemble` or `set_topology`, which
        // rebuild `block_starts` from them (`adopt_topology` copies all three from `online`); the
        // fields are private to the crate and never resized elsewhere.
        unsafe { Csr::new_unchecked(self.n_in, &self.row_ptr, &self.cols, &self.values, &self.block_starts) }
    }

    /// `y = x W^T + b` for `x` of shape `(batch, n_in)` into the preallocated `y`, `(batch, n_out)`.
    pub fn forward(&self, x: &DMatrix<T>, y: &mut DMatrix<T>) {
        let batch = x.nrows();
        assert_eq!(x.ncols(), self.n_in, "sparse forward: input width");
        assert_eq!(y.shape(), (batch, self.n_out), "sparse forward: output shape");
        kernels::forward(Isa::detected(), self.csr(), self.bias.as_slice(), x.as_slice(), batch, y.as_mut_slice());
    }

    /// Weight gradients (at existing connections only) and bias gradients, overwriting `grads`,
    /// and, if asked, the full input gradient `grad_x = grad_y W`, `(batch, n_in)`.
    pub fn backward(
        &self,
        x: &DMatrix<T>,
        grad_y: &DMatrix<T>,
        grads: &mut LayerGrads<T>,
        grad_x: Option<&mut DMatrix<T>>,
    ) {
        self.weight_grads(x, grad_y, grads);
        if let Some(gx) = grad_x {
            self.input_grad(grad_y, 0..self.n_in, gx);
        }
    }

    /// Weight and bias gradients only, overwriting `grads`.
    pub fn weight_grads(&self, x: &DMatrix<T>, grad_y: &DMatrix<T>, grads: &mut LayerGrads<T>) {
        let batch = x.nrows();
        assert_eq!(x.ncols(), self.n_in, "sparse backward: input width");
        assert_eq!(grad_y.shape(), (batch, self.n_out), "sparse backward: grad_y shape");
        assert_eq!(grads.weights.len(), self.connections(), "sparse backward: grads");
        match &mut grads.all_positions {
            Some(all) => {
                // Every position for the optimizer's moments; the existing ones read from it.
                assert_eq!(all.shape(), (self.n_in, self.n_out), "sparse backward: all-position grads");
                crate::layer::transposed_product(x, grad_y, all.as_mut_slice());
                for j in 0..self.n_out {
                    let row = &all.as_slice()[j * self.n_in..(j + 1) * self.n_in];
                    for e in self.row_ptr[j]..self.row_ptr[j + 1] {
                        grads.weights[e] = row[self.cols[e] as usize];
                    }
                }
            }
            None => kernels::weight_grad(
                Isa::detected(),
                self.csr(),
                x.as_slice(),
                grad_y.as_slice(),
                batch,
                &mut grads.weights,
            ),
        }
        column_sums(grad_y, &mut grads.bias);
    }

    /// Input gradient for the input columns `cols` only: `grad_x = grad_y W[:, cols]`, with
    /// `grad_x` of shape `(batch, cols.len())`, overwritten. No weight gradients.
    pub fn input_grad(&self, grad_y: &DMatrix<T>, cols: Range<usize>, grad_x: &mut DMatrix<T>) {
        let batch = grad_y.nrows();
        assert_eq!(grad_y.ncols(), self.n_out, "sparse input_grad: grad_y width");
        assert!(cols.start <= cols.end && cols.end <= self.n_in, "sparse input_grad: column range");
        assert_eq!(grad_x.shape(), (batch, cols.len()), "sparse input_grad: grad_x shape");
        kernels::input_grad(Isa::detected(), self.csr(), grad_y.as_slice(), batch, cols, grad_x.as_mut_slice());
    }

    /// Makes this (target) layer use `online`'s connection set: values at positions in both are
    /// kept, positions only in `online` start at 0, the others disappear. Biases are untouched.
    pub fn adopt_topology(&mut self, online: &SparseLayer<T>) -> Result<(), StructureError> {
        if (self.n_in, self.n_out) != (online.n_in, online.n_out) {
            return Err(StructureError::Shape { layer: 0 });
        }
        if self.topology == online.topology {
            return Ok(());
        }
        let mut values = Vec::with_capacity(online.connections());
        for j in 0..self.n_out {
            let (old_cols, old_vals) = self.row(j);
            let mut k = 0;
            for &c in online.row(j).0 {
                while k < old_cols.len() && old_cols[k] < c {
                    k += 1;
                }
                let keep = k < old_cols.len() && old_cols[k] == c;
                values.push(if keep { old_vals[k] } else { T::zero() });
            }
        }
        self.row_ptr.clone_from(&online.row_ptr);
        self.cols.clone_from(&online.cols);
        self.block_starts.clone_from(&online.block_starts);
        self.values = values;
        self.topology = online.topology;
        Ok(())
    }

    /// `self = tau * online + (1 - tau) * self` for weights and biases. Both layers must share
    /// the connection set (see [`SparseLayer::adopt_topology`]).
    pub fn polyak_from(&mut self, online: &SparseLayer<T>, tau: f64) -> Result<(), PolyakError> {
        check_tau(tau)?;
        if (self.n_in, self.n_out) != (online.n_in, online.n_out) {
            return Err(StructureError::Shape { layer: 0 }.into());
        }
        if self.topology != online.topology {
            return Err(StructureError::Topology { layer: 0 }.into());
        }
        polyak_slice(&mut self.values, &online.values, tau);
        polyak_slice(self.bias.as_mut_slice(), online.bias.as_slice(), tau);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    use super::*;

    fn assert_indexed(layer: &SparseLayer<f32>, what: &str) {
        assert_eq!(layer.block_starts, kernels::block_starts(layer.n_in, &layer.row_ptr, &layer.cols), "{what}");
    }

    /// The block index follows the connection set through every way a layer gets one.
    #[test]
    fn block_index_follows_topology_changes() {
        let mut rng = StdRng::seed_from_u64(11);
        let mut online = SparseLayer::<f32>::with_sparsity(300, 20, 0.8, Init::PytorchDefault, &mut rng).unwrap();
        assert_indexed(&online, "new_random");
        let mut target = online.clone();
        for round in 0..3 {
            online.set_update(0.3, &mut rng).unwrap();
            assert_indexed(&online, &format!("set_update {round}"));
            target.adopt_topology(&online).unwrap();
            assert_indexed(&target, &format!("adopt_topology {round}"));
        }
        let parts = SparseParts {
            n_in: online.n_in,
            n_out: online.n_out,
            row_ptr: online.row_ptr.clone(),
            cols: online.cols.clone(),
            values: online.values.clone(),
            bias: online.bias.clone(),
            topology: online.topology,
        };
        assert_indexed(&SparseLayer::try_from(parts).unwrap(), "deserialized");
    }
}
