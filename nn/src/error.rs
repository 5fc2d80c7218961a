//! One small error enum per operation. Shape mistakes inside the hot path (wrong batch matrix
//! sizes) are programming errors and panic through assertions instead.

use thiserror::Error;

/// Building a single layer failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LayerError {
    /// A layer needs at least one input and one output.
    #[error("layer width must be positive, got {n_in} inputs and {n_out} outputs")]
    ZeroWidth {
        /// Requested number of inputs.
        n_in: usize,
        /// Requested number of outputs.
        n_out: usize,
    },
    /// The input count must fit the `u32` column indices of the sparse layout.
    #[error("{n_in} inputs do not fit u32 column indices")]
    TooManyInputs {
        /// Requested number of inputs.
        n_in: usize,
    },
    /// A sparsity must be finite and in `[0, 1)`.
    #[error("sparsity {value} is not in [0, 1)")]
    InvalidSparsity {
        /// The rejected value.
        value: f64,
    },
    /// More connections were requested than the layer has positions.
    #[error("{requested} connections requested but the layer has only {capacity} positions")]
    TooManyConnections {
        /// Requested number of connections.
        requested: usize,
        /// `n_in * n_out`, or the storage limit of `u32::MAX - 1` connections if smaller.
        capacity: usize,
    },
    /// A stored matrix's values do not fill its rows and columns.
    #[error("a stored {n_rows} x {n_cols} matrix holds {found} values")]
    MatrixShape {
        /// Its rows.
        n_rows: usize,
        /// Its columns.
        n_cols: usize,
        /// The values it holds.
        found: usize,
    },
    /// A buffer handed to `from_parts` has the wrong length.
    #[error("{what} has length {found}, expected {expected}")]
    Length {
        /// Which buffer.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Actual length.
        found: usize,
    },
    /// Row offsets must start at 0, never decrease and end at the number of stored values.
    #[error("row offsets are not a valid CSR offset array")]
    RowOffsets,
    /// The input indices of a row must be strictly increasing (sorted, no duplicates).
    #[error("input indices of output row {row} are not strictly increasing")]
    UnsortedRow {
        /// The offending output row.
        row: usize,
    },
    /// An input index is not below `n_in`.
    #[error("output row {row} references input {index}, layer has {n_in} inputs")]
    IndexOutOfRange {
        /// The offending output row.
        row: usize,
        /// The offending input index.
        index: u32,
        /// Number of inputs of the layer.
        n_in: usize,
    },
}

/// Turning layer widths and a [`crate::SparsityConfig`] into a network plan failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SpecError {
    /// A network needs an input width and at least one layer.
    #[error("a network needs at least two widths (input and output), got {found}")]
    TooFewWidths {
        /// Number of widths given.
        found: usize,
    },
    /// Every width must be positive.
    #[error("width {index} is zero")]
    ZeroWidth {
        /// Position of the zero in the width list.
        index: usize,
    },
    /// Consecutive layers must agree: `layers[i].n_out == layers[i + 1].n_in`.
    #[error("layer {layer} has {n_in} inputs but the previous layer has {prev_out} outputs")]
    WidthMismatch {
        /// The layer whose input width disagrees.
        layer: usize,
        /// Its input width.
        n_in: usize,
        /// The previous layer's output width.
        prev_out: usize,
    },
    /// A sparsity must be finite and in `[0, 1)`.
    #[error("sparsity {value} is not in [0, 1)")]
    InvalidSparsity {
        /// The rejected value.
        value: f64,
    },
    /// The configuration sparsifies every layer but the output layer, and there is only one layer.
    #[error("the configuration needs a layer before the (dense) output layer")]
    NoSparseLayer,
    /// The dense output layer alone has more weights than the global budget allows.
    #[error("global sparsity {global_sparsity} allows {budget} weights but the dense output layer has {dense_weights}")]
    Unreachable {
        /// Requested global sparsity.
        global_sparsity: f64,
        /// Weights the whole network may keep.
        budget: usize,
        /// Weights of the layers that stay dense.
        dense_weights: usize,
    },
    /// A layer was planned with more connections than positions.
    #[error("layer {layer}: {requested} connections but only {capacity} positions")]
    TooManyConnections {
        /// The layer.
        layer: usize,
        /// Planned connections.
        requested: usize,
        /// `n_in * n_out`.
        capacity: usize,
    },
    /// Building the layers failed.
    #[error("layer {layer}: {source}")]
    Layer {
        /// The layer.
        layer: usize,
        /// Why.
        source: LayerError,
    },
}

/// A SET topology update was asked for with invalid parameters.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SetError {
    /// The drop fraction must be finite and in `[0, 1]`.
    #[error("drop fraction {value} is not in [0, 1]")]
    InvalidDropFraction {
        /// The rejected value.
        value: f64,
    },
}

/// Two networks (or layers, or a network and its gradients/moments) do not have the same structure.
///
/// `layer` is the index within the network; single-layer operations report 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum StructureError {
    /// Different numbers of layers.
    #[error("expected {expected} layers, found {found}")]
    LayerCount {
        /// Layers of the reference network.
        expected: usize,
        /// Layers of the other side.
        found: usize,
    },
    /// One side has a dense layer where the other has a sparse one.
    #[error("layer {layer}: dense and sparse layers mixed")]
    Kind {
        /// The layer.
        layer: usize,
    },
    /// Input/output widths, or buffer lengths, differ.
    #[error("layer {layer}: shapes differ")]
    Shape {
        /// The layer.
        layer: usize,
    },
    /// Sparse layers (or moments) refer to different connection sets: a topology update was not
    /// propagated (see [`crate::SparseLayer::adopt_topology`] and [`crate::Adam::apply_topology`]).
    #[error("layer {layer}: sparse topologies differ")]
    Topology {
        /// The layer.
        layer: usize,
    },
}

/// Polyak averaging failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PolyakError {
    /// `tau` must be finite and in `[0, 1]`.
    #[error("tau {value} is not in [0, 1]")]
    InvalidTau {
        /// The rejected value.
        value: f64,
    },
    /// Online and target networks differ in structure.
    #[error(transparent)]
    Structure(#[from] StructureError),
}

/// An [`crate::AdamConfig`] value is out of range.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AdamConfigError {
    /// The learning rate must be finite and non-negative.
    #[error("learning rate {value} must be finite and >= 0")]
    LearningRate {
        /// The rejected value.
        value: f64,
    },
    /// Each beta must be in `[0, 1)`.
    #[error("beta {value} is not in [0, 1)")]
    Beta {
        /// The rejected value.
        value: f64,
    },
    /// Epsilon must be finite and positive.
    #[error("epsilon {value} must be finite and > 0")]
    Epsilon {
        /// The rejected value.
        value: f64,
    },
    /// Weight decay must be finite and non-negative.
    #[error("weight decay {value} must be finite and >= 0")]
    WeightDecay {
        /// The rejected value.
        value: f64,
    },
}
