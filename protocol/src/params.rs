//! Policy params snapshots: the owned form, its wire encoding and a plain
//! forward pass.
//!
//! # Wire layout
//!
//! A snapshot travels as a [`ParamsHeader`] plus a `[u32]` slice of words
//! (in shared memory), or as one message of both ([`ParamsSnapshot::encode_message`]).
//! For each layer in order:
//! - dense: `n_out * n_in` weight bits (`f32::to_bits`), column-major as
//!   nalgebra stores an `(n_out, n_in)` matrix (element `(j, i)` at
//!   `i * n_out + j`), then `n_out` bias bits;
//! - sparse (CSR by output neuron): `n_out + 1` row offsets, `nnz` column
//!   indices, `nnz` value bits, then `n_out` bias bits.
//!
//! Decoding checks everything a forward pass relies on, so a decoded
//! snapshot can be evaluated without further checks.

use crate::wire::{Head, LayerDesc, LayerKind, MAX_ACTIONS, MAX_LAYERS, ParamsHeader, PayloadError};

/// One layer of a policy MLP.
#[derive(Debug, Clone, PartialEq)]
pub enum SnapshotLayer {
    /// A dense layer.
    Dense {
        /// Input width.
        n_in: u32,
        /// Output width.
        n_out: u32,
        /// `n_out * n_in` weights, column-major: `(j, i)` at `i * n_out + j`.
        weights: Vec<f32>,
        /// `n_out` biases.
        bias: Vec<f32>,
    },
    /// A sparse layer in CSR form by output neuron.
    Sparse {
        /// Input width.
        n_in: u32,
        /// Output width.
        n_out: u32,
        /// `n_out + 1` offsets: `row_ptr[j]..row_ptr[j + 1]` are output `j`'s entries.
        row_ptr: Vec<u32>,
        /// Input index of each entry, strictly increasing within a row.
        cols: Vec<u32>,
        /// Weight of each entry.
        values: Vec<f32>,
        /// `n_out` biases.
        bias: Vec<f32>,
    },
}

impl SnapshotLayer {
    /// Input width.
    pub fn n_in(&self) -> u32 {
        match self {
            Self::Dense { n_in, .. } | Self::Sparse { n_in, .. } => *n_in,
        }
    }

    /// Output width.
    pub fn n_out(&self) -> u32 {
        match self {
            Self::Dense { n_out, .. } | Self::Sparse { n_out, .. } => *n_out,
        }
    }

    /// Number of existing connections (biases not counted).
    pub fn connections(&self) -> u64 {
        match self {
            Self::Dense { n_in, n_out, .. } => u64::from(*n_in) * u64::from(*n_out),
            Self::Sparse { values, .. } => values.len() as u64,
        }
    }

    fn kind(&self) -> LayerKind {
        match self {
            Self::Dense { .. } => LayerKind::Dense,
            Self::Sparse { .. } => LayerKind::Sparse,
        }
    }

    fn words(&self) -> u64 {
        let n_out = u64::from(self.n_out());
        match self {
            Self::Dense { .. } => self.connections() + n_out,
            Self::Sparse { .. } => (n_out + 1) + 2 * self.connections() + n_out,
        }
    }
}

/// A complete policy: what the learner publishes and actors act with.
///
/// On the wire it is a [`ParamsHeader`] plus a `[u32]` slice holding, for
/// each layer in order: dense, `n_out * n_in` weight bits (`f32::to_bits`,
/// column-major, element `(j, i)` at `i * n_out + j`) then `n_out` bias bits;
/// sparse, `n_out + 1` row offsets, `nnz` column indices, `nnz` value bits,
/// then `n_out` bias bits.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamsSnapshot {
    /// Version of these params.
    pub policy_version: u64,
    /// How the MLP output becomes an action.
    pub head: Head,
    /// Input width (the noisy observation dimension).
    pub obs_dim: u32,
    /// Action dimension (at most [`MAX_ACTIONS`]).
    pub action_dim: u32,
    /// `action = action_offset + action_scale * tanh(...)`, `action_dim` values.
    pub action_scale: Vec<f32>,
    /// See `action_scale`.
    pub action_offset: Vec<f32>,
    /// The layers, input first (at most [`MAX_LAYERS`]); ReLU between layers,
    /// the last layer linear.
    pub layers: Vec<SnapshotLayer>,
}

/// A snapshot or its wire form is inconsistent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The header is from another protocol version.
    #[error(transparent)]
    Version(#[from] PayloadError),
    /// The head code is unknown.
    #[error("params head code {0} is unknown (0: tanh-Gaussian, 1: deterministic tanh)")]
    UnknownHead(u32),
    /// Layer count out of range.
    #[error("params have {0} layers; 1..={MAX_LAYERS} are supported")]
    LayerCount(usize),
    /// Action dimension out of range.
    #[error("params action_dim is {0}; 1..={MAX_ACTIONS} are supported")]
    ActionDim(u32),
    /// `action_scale` / `action_offset` length or values are wrong.
    #[error("params {field} is invalid: {reason}")]
    ActionAffine {
        /// `action_scale` or `action_offset`.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A layer kind code is unknown.
    #[error("layer {layer} has the unknown kind code {code} (0: dense, 1: sparse)")]
    UnknownKind {
        /// Layer index.
        layer: usize,
        /// The code found.
        code: u32,
    },
    /// Consecutive layers do not chain, or the ends do not match the dims.
    #[error("layer {layer} {what} is {found} but must be {expected}")]
    Width {
        /// Layer index.
        layer: usize,
        /// Which width.
        what: &'static str,
        /// The width found.
        found: u64,
        /// The width required.
        expected: u64,
    },
    /// A layer has more connections than a `u32` count can describe.
    #[error("layer {layer} has {connections} connections; at most 4294967295 are supported")]
    TooLarge {
        /// Layer index.
        layer: usize,
        /// Connections found.
        connections: u64,
    },
    /// A part of a layer has the wrong number of entries.
    #[error("layer {layer} {part} has {found} entries but must have {expected}")]
    Length {
        /// Layer index.
        layer: usize,
        /// Which part.
        part: &'static str,
        /// Entries found.
        found: u64,
        /// Entries required.
        expected: u64,
    },
    /// CSR structure is broken.
    #[error("layer {layer} sparse structure is invalid: {reason}")]
    Csr {
        /// Layer index.
        layer: usize,
        /// What is wrong.
        reason: String,
    },
    /// A weight or bias is NaN or infinite.
    #[error("layer {layer} {part}[{index}] is not finite")]
    NonFinite {
        /// Layer index.
        layer: usize,
        /// `weights`, `values` or `bias`.
        part: &'static str,
        /// Entry index.
        index: usize,
    },
    /// The word slice does not have the length the header implies.
    #[error("params payload has {found} words but the header describes {expected}")]
    PayloadLength {
        /// Words found.
        found: u64,
        /// Words required.
        expected: u64,
    },
    /// A params message is not a header followed by whole words.
    #[error("a params message of {found} bytes is not a {header}-byte header followed by whole 4-byte words")]
    MessageLength {
        /// Bytes found.
        found: usize,
        /// Bytes of the header.
        header: usize,
    },
    /// An encode target has the wrong length.
    #[error("encode target has {found} words but the snapshot needs {expected}; size it with encoded_len()")]
    TargetLength {
        /// Words available.
        found: usize,
        /// Words required.
        expected: usize,
    },
}

fn check_len(layer: usize, part: &'static str, found: usize, expected: u64) -> Result<(), DecodeError> {
    if found as u64 == expected {
        Ok(())
    } else {
        Err(DecodeError::Length { layer, part, found: found as u64, expected })
    }
}

fn check_finite(layer: usize, part: &'static str, values: &[f32]) -> Result<(), DecodeError> {
    // Every value is read (no early exit), so that this vectorises: it runs over each params
    // message of a megabyte at both ends.
    if values.iter().fold(true, |all, v| all & v.is_finite()) {
        return Ok(());
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(DecodeError::NonFinite { layer, part, index }),
        None => Ok(()),
    }
}

fn check_csr(layer: usize, n_in: u32, n_out: u32, row_ptr: &[u32], cols: &[u32]) -> Result<(), DecodeError> {
    let csr = |reason: String| DecodeError::Csr { layer, reason };
    check_len(layer, "row_ptr", row_ptr.len(), u64::from(n_out) + 1)?;
    if row_ptr[0] != 0 {
        return Err(csr(format!("row_ptr[0] is {} but must be 0", row_ptr[0])));
    }
    let last = row_ptr[row_ptr.len() - 1];
    if last as usize != cols.len() {
        return Err(csr(format!("row_ptr[n_out] is {last} but there are {} entries", cols.len())));
    }
    for (j, w) in row_ptr.windows(2).enumerate() {
        if w[0] > w[1] {
            return Err(csr(format!("row_ptr decreases at row {j}: {} > {}", w[0], w[1])));
        }
        // Before slicing: a row may end past the entries and a later row_ptr decrease.
        if w[1] > last {
            return Err(csr(format!("row_ptr[{}] is {} but there are {last} entries", j + 1, w[1])));
        }
        let row = &cols[w[0] as usize..w[1] as usize];
        if let Some(&c) = row.iter().find(|&&c| c >= n_in) {
            return Err(csr(format!("row {j} has column {c} >= n_in {n_in}")));
        }
        if row.windows(2).any(|p| p[0] >= p[1]) {
            return Err(csr(format!("row {j} columns are not strictly increasing")));
        }
    }
    Ok(())
}

impl ParamsSnapshot {
    /// Checks everything [`Self::encode_into`] and a forward pass over the layers rely on.
    pub fn validate(&self) -> Result<(), DecodeError> {
        if !(1..=MAX_ACTIONS as u32).contains(&self.action_dim) {
            return Err(DecodeError::ActionDim(self.action_dim));
        }
        for (field, values) in [("action_scale", &self.action_scale), ("action_offset", &self.action_offset)] {
            if values.len() != self.action_dim as usize {
                return Err(DecodeError::ActionAffine {
                    field,
                    reason: format!("{} values for action_dim {}", values.len(), self.action_dim),
                });
            }
            if values.iter().any(|v| !v.is_finite()) {
                return Err(DecodeError::ActionAffine { field, reason: "a value is not finite".into() });
            }
        }
        if !(1..=MAX_LAYERS).contains(&self.layers.len()) {
            return Err(DecodeError::LayerCount(self.layers.len()));
        }
        let mut width = u64::from(self.obs_dim);
        for (k, layer) in self.layers.iter().enumerate() {
            let what = if k == 0 { "n_in (obs_dim)" } else { "n_in (previous n_out)" };
            if u64::from(layer.n_in()) != width {
                return Err(DecodeError::Width { layer: k, what, found: layer.n_in().into(), expected: width });
            }
            if layer.n_out() == 0 {
                return Err(DecodeError::Width { layer: k, what: "n_out", found: 0, expected: 1 });
            }
            width = layer.n_out().into();
            match layer {
                SnapshotLayer::Dense { n_in, n_out, weights, bias } => {
                    let connections = u64::from(*n_in) * u64::from(*n_out);
                    if connections > u64::from(u32::MAX) {
                        return Err(DecodeError::TooLarge { layer: k, connections });
                    }
                    check_len(k, "weights", weights.len(), u64::from(*n_in) * u64::from(*n_out))?;
                    check_len(k, "bias", bias.len(), (*n_out).into())?;
                    check_finite(k, "weights", weights)?;
                    check_finite(k, "bias", bias)?;
                }
                SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias } => {
                    check_len(k, "values", values.len(), cols.len() as u64)?;
                    if cols.len() as u64 > u64::from(u32::MAX) {
                        return Err(DecodeError::TooLarge { layer: k, connections: cols.len() as u64 });
                    }
                    check_csr(k, *n_in, *n_out, row_ptr, cols)?;
                    check_len(k, "bias", bias.len(), (*n_out).into())?;
                    check_finite(k, "values", values)?;
                    check_finite(k, "bias", bias)?;
                }
            }
        }
        let expected = self.head.output_dim(self.action_dim);
        if width != expected {
            let what = match self.head {
                Head::TanhGaussian => "n_out (2 * action_dim for the tanh-Gaussian head)",
                Head::DeterministicTanh => "n_out (action_dim for the deterministic head)",
            };
            return Err(DecodeError::Width { layer: self.layers.len() - 1, what, found: width, expected });
        }
        Ok(())
    }

    /// Number of payload words of the encoding.
    pub fn encoded_len(&self) -> usize {
        self.layers.iter().map(SnapshotLayer::words).sum::<u64>() as usize
    }

    /// Number of existing connections over all layers (biases not counted).
    pub fn connections(&self) -> u64 {
        self.layers.iter().map(SnapshotLayer::connections).sum()
    }

    /// The wire header (validates the snapshot).
    pub fn header(&self) -> Result<ParamsHeader, DecodeError> {
        self.validate()?;
        Ok(self.header_of_valid())
    }

    fn header_of_valid(&self) -> ParamsHeader {
        let mut header = ParamsHeader::empty();
        header.head = self.head.code();
        header.policy_version = self.policy_version;
        header.obs_dim = self.obs_dim;
        header.action_dim = self.action_dim;
        header.n_layers = self.layers.len() as u32;
        for (desc, layer) in header.layers.iter_mut().zip(&self.layers) {
            *desc = LayerDesc {
                n_in: layer.n_in(),
                n_out: layer.n_out(),
                kind: layer.kind().code(),
                nnz: layer.connections() as u32,
            };
        }
        let n = self.action_dim as usize;
        header.action_scale[..n].copy_from_slice(&self.action_scale);
        header.action_offset[..n].copy_from_slice(&self.action_offset);
        header
    }

    /// Writes the payload words into `out`, which must be exactly
    /// [`Self::encoded_len`] long (validates the snapshot).
    pub fn encode_into(&self, out: &mut [u32]) -> Result<(), DecodeError> {
        self.validate()?;
        let expected = self.encoded_len();
        if out.len() != expected {
            return Err(DecodeError::TargetLength { found: out.len(), expected });
        }
        let mut at = 0;
        self.for_each_part(|part| {
            out[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        });
        Ok(())
    }

    /// The snapshot as one message: the header's bytes, then the payload words' (in the
    /// machine's order, little-endian on every target anf builds for, as every record).
    /// Validates the snapshot once.
    pub fn encode_message(&self) -> Result<Vec<u8>, DecodeError> {
        self.validate()?;
        let header = self.header_of_valid();
        let mut bytes = Vec::with_capacity(size_of::<ParamsHeader>() + 4 * self.encoded_len());
        bytes.extend_from_slice(bytemuck::bytes_of(&header));
        self.for_each_part(|part| bytes.extend_from_slice(bytemuck::cast_slice(part)));
        Ok(bytes)
    }

    /// Decodes and validates a message of [`Self::encode_message`].
    pub fn decode_message(bytes: &[u8]) -> Result<Self, DecodeError> {
        let bad_length = DecodeError::MessageLength { found: bytes.len(), header: size_of::<ParamsHeader>() };
        let Some((head, payload)) = bytes.split_at_checked(size_of::<ParamsHeader>()) else { return Err(bad_length) };
        if payload.len() % 4 != 0 {
            return Err(bad_length);
        }
        let header: ParamsHeader = bytemuck::pod_read_unaligned(head);
        // The words are read in place where the buffer allows (it usually does), else copied.
        match bytemuck::try_cast_slice::<u8, u32>(payload) {
            Ok(words) => Self::decode(&header, words),
            Err(_) => {
                let words: Vec<u32> =
                    payload.chunks_exact(4).map(|c| u32::from_ne_bytes([c[0], c[1], c[2], c[3]])).collect();
                Self::decode(&header, &words)
            }
        }
    }

    /// Each part of the payload, in wire order, as words.
    fn for_each_part(&self, mut part: impl FnMut(&[u32])) {
        for layer in &self.layers {
            match layer {
                SnapshotLayer::Dense { weights, bias, .. } => {
                    part(bytemuck::cast_slice(weights));
                    part(bytemuck::cast_slice(bias));
                }
                SnapshotLayer::Sparse { row_ptr, cols, values, bias, .. } => {
                    part(row_ptr);
                    part(cols);
                    part(bytemuck::cast_slice(values));
                    part(bytemuck::cast_slice(bias));
                }
            }
        }
    }

    /// Decodes and validates a received snapshot.
    pub fn decode(header: &ParamsHeader, words: &[u32]) -> Result<Self, DecodeError> {
        crate::wire::check_version("params", header.protocol_version)?;
        let head = Head::from_code(header.head).ok_or(DecodeError::UnknownHead(header.head))?;
        let n_layers = header.n_layers as usize;
        if !(1..=MAX_LAYERS).contains(&n_layers) {
            return Err(DecodeError::LayerCount(n_layers));
        }
        if !(1..=MAX_ACTIONS as u32).contains(&header.action_dim) {
            return Err(DecodeError::ActionDim(header.action_dim));
        }
        for (field, values) in [("action_scale", &header.action_scale), ("action_offset", &header.action_offset)] {
            if values[header.action_dim as usize..].iter().any(|&v| v != 0.0) {
                return Err(DecodeError::ActionAffine { field, reason: "entries past action_dim are not zero".into() });
            }
        }
        let descs = &header.layers[..n_layers];
        let mut expected_words = 0u64;
        for (k, desc) in descs.iter().enumerate() {
            let n_out = u64::from(desc.n_out);
            let dense = u64::from(desc.n_in) * n_out;
            expected_words += match LayerKind::from_code(desc.kind) {
                Some(LayerKind::Dense) => {
                    if u64::from(desc.nnz) != dense {
                        return Err(DecodeError::Length {
                            layer: k,
                            part: "nnz",
                            found: desc.nnz.into(),
                            expected: dense,
                        });
                    }
                    dense + n_out
                }
                Some(LayerKind::Sparse) => (n_out + 1) + 2 * u64::from(desc.nnz) + n_out,
                None => return Err(DecodeError::UnknownKind { layer: k, code: desc.kind }),
            };
        }
        if words.len() as u64 != expected_words {
            return Err(DecodeError::PayloadLength { found: words.len() as u64, expected: expected_words });
        }
        let mut words = Words(words);
        let mut layers = Vec::with_capacity(n_layers);
        for desc in descs {
            let (n_in, n_out) = (desc.n_in, desc.n_out);
            let layer = if desc.kind == LayerKind::Dense.code() {
                let weights = words.floats(desc.nnz.into());
                SnapshotLayer::Dense { n_in, n_out, weights, bias: words.floats(n_out.into()) }
            } else {
                let row_ptr = words.take(u64::from(n_out) + 1).to_vec();
                let cols = words.take(desc.nnz.into()).to_vec();
                let values = words.floats(desc.nnz.into());
                SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias: words.floats(n_out.into()) }
            };
            layers.push(layer);
        }
        let n = header.action_dim as usize;
        let snapshot = Self {
            policy_version: header.policy_version,
            head,
            obs_dim: header.obs_dim,
            action_dim: header.action_dim,
            action_scale: header.action_scale[..n].to_vec(),
            action_offset: header.action_offset[..n].to_vec(),
            layers,
        };
        snapshot.validate()?;
        Ok(snapshot)
    }
}

/// Reads a payload front to back; the total length is checked beforehand.
struct Words<'a>(&'a [u32]);

impl<'a> Words<'a> {
    fn take(&mut self, n: u64) -> &'a [u32] {
        let (head, tail) = self.0.split_at(n as usize);
        self.0 = tail;
        head
    }

    fn floats(&mut self, n: u64) -> Vec<f32> {
        bytemuck::cast_slice(self.take(n)).to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{Lcg, anf_policy, dense, sparse};
    use crate::wire::PROTOCOL_VERSION;
    use proptest::prelude::*;

    #[test]
    fn encode_decode_round_trip_dense_and_sparse() {
        for head in [Head::TanhGaussian, Head::DeterministicTanh] {
            let snapshot = anf_policy(170, 32, 6, head, 3);
            let header = snapshot.header().unwrap();
            let mut words = vec![0u32; snapshot.encoded_len()];
            snapshot.encode_into(&mut words).unwrap();
            assert_eq!(ParamsSnapshot::decode(&header, &words).unwrap(), snapshot);
        }
    }

    #[test]
    fn encoded_len_matches_the_layout() {
        let snapshot = anf_policy(10, 8, 2, Head::DeterministicTanh, 1);
        let nnz = snapshot.layers[0].connections() as usize;
        assert_eq!(snapshot.encoded_len(), (8 + 1) + 2 * nnz + 8 + (8 * 8 + 8) + (8 * 2 + 2));
    }

    /// The words of the module doc's layout, written out by hand for a dense and a sparse
    /// layer, and the message: the header's bytes, then those words little-endian.
    #[test]
    fn the_payload_and_the_message_follow_the_documented_layout() {
        let snapshot = ParamsSnapshot {
            policy_version: 7,
            head: Head::DeterministicTanh,
            obs_dim: 3,
            action_dim: 1,
            action_scale: vec![2.0],
            action_offset: vec![0.5],
            layers: vec![
                SnapshotLayer::Sparse {
                    n_in: 3,
                    n_out: 2,
                    row_ptr: vec![0, 2, 3],
                    cols: vec![0, 2, 1],
                    values: vec![1.5, -2.0, 0.25],
                    bias: vec![0.1, 0.2],
                },
                SnapshotLayer::Dense { n_in: 2, n_out: 1, weights: vec![3.0, -4.0], bias: vec![0.3] },
            ],
        };
        let b = f32::to_bits;
        let sparse = [0, 2, 3, 0, 2, 1, b(1.5), b(-2.0), b(0.25), b(0.1), b(0.2)];
        let dense = [b(3.0), b(-4.0), b(0.3)];
        let expected: Vec<u32> = sparse.into_iter().chain(dense).collect();
        let mut words = vec![0; snapshot.encoded_len()];
        snapshot.encode_into(&mut words).unwrap();
        assert_eq!(words, expected);
        let message = snapshot.encode_message().unwrap();
        let header = snapshot.header().unwrap();
        let mut expected_message = bytemuck::bytes_of(&header).to_vec();
        expected_message.extend(expected.iter().flat_map(|w| w.to_le_bytes()));
        assert_eq!(message, expected_message);
        assert_eq!(ParamsSnapshot::decode_message(&message).unwrap(), snapshot);
    }

    /// A message read from an address that is not 4-byte aligned (the words are copied), and
    /// messages cut short or with a torn last word, which are refused naming the length.
    #[test]
    fn messages_decode_from_any_alignment_and_bad_lengths_are_refused() {
        let snapshot = anf_policy(12, 8, 2, Head::TanhGaussian, 5);
        let message = snapshot.encode_message().unwrap();
        let mut shifted = vec![0u8; message.len() + 1];
        shifted[1..].copy_from_slice(&message);
        assert_eq!(ParamsSnapshot::decode_message(&shifted[1..]).unwrap(), snapshot);
        let header = size_of::<ParamsHeader>();
        for len in [0, header - 1, message.len() - 1] {
            assert_eq!(
                ParamsSnapshot::decode_message(&message[..len]),
                Err(DecodeError::MessageLength { found: len, header }),
                "{len} bytes"
            );
        }
        assert!(matches!(
            ParamsSnapshot::decode_message(&message[..message.len() - 4]),
            Err(DecodeError::PayloadLength { .. })
        ));
    }

    fn encoded(snapshot: &ParamsSnapshot) -> (ParamsHeader, Vec<u32>) {
        let mut words = vec![0; snapshot.encoded_len()];
        snapshot.encode_into(&mut words).unwrap();
        (snapshot.header().unwrap(), words)
    }

    #[test]
    fn decode_rejects_inconsistent_wire_data() {
        let snapshot = anf_policy(6, 4, 2, Head::TanhGaussian, 9);
        let (header, words) = encoded(&snapshot);

        let mut h = header;
        h.protocol_version = PROTOCOL_VERSION + 1;
        assert!(matches!(ParamsSnapshot::decode(&h, &words), Err(DecodeError::Version(_))));

        assert!(matches!(
            ParamsSnapshot::decode(&header, &words[1..]),
            Err(DecodeError::PayloadLength { found, expected }) if found + 1 == expected
        ));

        let mut h = header;
        h.layers[1].n_in = 5;
        h.layers[1].nnz = 5 * 4;
        let mut longer = words.clone();
        longer.extend([0; 4]);
        assert!(matches!(ParamsSnapshot::decode(&h, &longer), Err(DecodeError::Width { layer: 1, .. })));

        let mut h = header;
        h.layers[0].n_in = 7;
        assert!(matches!(ParamsSnapshot::decode(&h, &words), Err(DecodeError::Width { layer: 0, .. })));

        let mut h = header;
        h.head = Head::DeterministicTanh.code();
        assert!(matches!(ParamsSnapshot::decode(&h, &words), Err(DecodeError::Width { layer: 2, .. })));

        let mut h = header;
        h.layers[2].kind = 9;
        assert_eq!(ParamsSnapshot::decode(&h, &words), Err(DecodeError::UnknownKind { layer: 2, code: 9 }));

        let mut h = header;
        h.action_scale[5] = 1.0;
        assert!(matches!(ParamsSnapshot::decode(&h, &words), Err(DecodeError::ActionAffine { .. })));

        let mut bad = words.clone();
        bad[0] = 1;
        assert!(matches!(ParamsSnapshot::decode(&header, &bad), Err(DecodeError::Csr { layer: 0, .. })));

        let SnapshotLayer::Sparse { ref row_ptr, ref cols, .. } = snapshot.layers[0] else { unreachable!() };
        let nnz = cols.len();
        let row = row_ptr.windows(2).find(|w| w[1] - w[0] >= 2).expect("test data needs a row with two entries");
        let first = 5 + row[0] as usize;
        let mut bad = words.clone();
        bad.swap(first, first + 1);
        let err = ParamsSnapshot::decode(&header, &bad).unwrap_err();
        assert!(matches!(err, DecodeError::Csr { layer: 0, .. }), "{err}");

        let mut bad = words.clone();
        bad[5 + nnz] = f32::NAN.to_bits();
        assert_eq!(
            ParamsSnapshot::decode(&header, &bad),
            Err(DecodeError::NonFinite { layer: 0, part: "values", index: 0 })
        );

        let mut bad = words.clone();
        bad[5] = 6;
        let err = ParamsSnapshot::decode(&header, &bad).unwrap_err();
        assert!(matches!(err, DecodeError::Csr { layer: 0, .. }), "{err}");

        // A row ending past the entries, with a decrease after it (found by a property test:
        // it sliced the column indices out of bounds).
        let mut bad = words.clone();
        bad[1] = u32::MAX;
        let err = ParamsSnapshot::decode(&header, &bad).unwrap_err();
        assert!(err.to_string().contains("row_ptr[1] is 4294967295 but there are"), "{err}");
    }

    #[test]
    fn validate_rejects_bad_owned_snapshots() {
        let good = anf_policy(6, 4, 2, Head::TanhGaussian, 2);
        let mut s = good.clone();
        s.layers.clear();
        assert_eq!(s.validate(), Err(DecodeError::LayerCount(0)));
        let mut s = good.clone();
        s.action_dim = 33;
        assert_eq!(s.validate(), Err(DecodeError::ActionDim(33)));
        let mut s = good.clone();
        s.action_scale.pop();
        assert!(matches!(s.validate(), Err(DecodeError::ActionAffine { field: "action_scale", .. })));
        let mut s = good.clone();
        if let SnapshotLayer::Dense { bias, .. } = &mut s.layers[1] {
            bias[2] = f32::INFINITY;
        }
        assert_eq!(s.validate(), Err(DecodeError::NonFinite { layer: 1, part: "bias", index: 2 }));
        let mut words = vec![0; good.encoded_len() + 1];
        assert!(matches!(good.encode_into(&mut words), Err(DecodeError::TargetLength { .. })));
    }

    /// A valid snapshot: 1 to 4 layers, each dense or sparse, with small random shapes.
    fn snapshots() -> impl Strategy<Value = ParamsSnapshot> {
        let hidden = prop::collection::vec((1u32..12, any::<bool>()), 0..4);
        (1u32..24, hidden, any::<bool>(), any::<bool>(), 1..=MAX_ACTIONS as u32, 0.0f32..1.0, any::<u64>()).prop_map(
            |(obs_dim, hidden, last_sparse, gaussian, action_dim, density, seed)| {
                let head = if gaussian { Head::TanhGaussian } else { Head::DeterministicTanh };
                let mut rng = Lcg(seed);
                let out = (head.output_dim(action_dim) as u32, last_sparse);
                let (mut n_in, mut layers) = (obs_dim, Vec::new());
                for (n_out, is_sparse) in hidden.into_iter().chain([out]) {
                    let layer =
                        if is_sparse { sparse(n_in, n_out, density, &mut rng) } else { dense(n_in, n_out, &mut rng) };
                    layers.push(layer);
                    n_in = n_out;
                }
                ParamsSnapshot {
                    policy_version: seed,
                    head,
                    obs_dim,
                    action_dim,
                    action_scale: (0..action_dim).map(|_| rng.next_f32()).collect(),
                    action_offset: (0..action_dim).map(|_| rng.next_f32()).collect(),
                    layers,
                }
            },
        )
    }

    /// Values that reach the checks: small codes and widths, special floats, anything.
    fn word() -> impl Strategy<Value = u32> {
        prop_oneof![
            0u32..4,
            0u32..64,
            Just(u32::MAX),
            Just(f32::NAN.to_bits()),
            Just(f32::INFINITY.to_bits()),
            any::<u32>()
        ]
    }

    /// Header field `field` (in declaration order, arrays flattened) of `h`.
    fn header_field(h: &mut ParamsHeader, field: usize) -> &mut u32 {
        match field {
            0 => &mut h.protocol_version,
            1 => &mut h.head,
            2 => &mut h.obs_dim,
            3 => &mut h.action_dim,
            4 => &mut h.n_layers,
            5 => &mut h.reserved,
            f if f < 6 + 4 * MAX_LAYERS => {
                let desc = &mut h.layers[(f - 6) / 4];
                [&mut desc.n_in, &mut desc.n_out, &mut desc.kind, &mut desc.nnz].into_iter().nth((f - 6) % 4).unwrap()
            }
            f => unreachable!("header field {f}"),
        }
    }
    const HEADER_FIELDS: usize = 6 + 4 * MAX_LAYERS;

    /// A decoded snapshot is the canonical form of its wire data: it encodes back to the same
    /// words, and to the same header up to the parts decoding ignores (reserved, unused layers).
    fn assert_canonical(snapshot: &ParamsSnapshot, header: &ParamsHeader, words: &[u32]) -> Result<(), TestCaseError> {
        let (h, w) = encoded(snapshot);
        prop_assert_eq!(&w[..], words);
        let mut expected = *header;
        expected.reserved = 0;
        expected.layers[header.n_layers as usize..].fill(LayerDesc::default());
        prop_assert_eq!(h, expected);
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn valid_snapshots_round_trip(snapshot in snapshots()) {
            let (header, words) = encoded(&snapshot);
            prop_assert_eq!(words.len(), snapshot.encoded_len());
            prop_assert_eq!(&ParamsSnapshot::decode(&header, &words).unwrap(), &snapshot);
            prop_assert_eq!(ParamsSnapshot::decode_message(&snapshot.encode_message().unwrap()).unwrap(), snapshot);
        }

        /// The header fixes every length, so a payload word can only break the CSR structure
        /// or a value.
        #[test]
        fn a_changed_payload_word_decodes_canonically_or_is_refused_as_csr_or_non_finite(
            snapshot in snapshots(),
            changes in prop::collection::vec((any::<prop::sample::Index>(), word()), 1..4),
        ) {
            let (header, mut words) = encoded(&snapshot);
            let len = words.len();
            for (at, value) in changes {
                words[at.index(len)] = value;
            }
            match ParamsSnapshot::decode(&header, &words) {
                Ok(decoded) => assert_canonical(&decoded, &header, &words)?,
                Err(DecodeError::Csr { .. } | DecodeError::NonFinite { .. }) => {}
                Err(e) => prop_assert!(false, "unexpected error {e}"),
            }
        }

        #[test]
        fn a_payload_of_another_length_is_refused_with_both_lengths(snapshot in snapshots(), len in 0usize..2000) {
            let (header, mut words) = encoded(&snapshot);
            let expected = words.len() as u64;
            prop_assume!(len as u64 != expected);
            words.resize(len, 0);
            prop_assert_eq!(
                ParamsSnapshot::decode(&header, &words),
                Err(DecodeError::PayloadLength { found: len as u64, expected })
            );
        }

        #[test]
        fn a_changed_header_decodes_canonically_or_is_refused(
            snapshot in snapshots(),
            changes in prop::collection::vec((0..HEADER_FIELDS, word()), 1..4),
            scale in prop::option::of((0..MAX_ACTIONS, any::<f32>())),
        ) {
            let (mut header, words) = encoded(&snapshot);
            for (field, value) in changes {
                *header_field(&mut header, field) = value;
            }
            if let Some((i, value)) = scale {
                header.action_scale[i] = value;
            }
            let result = ParamsSnapshot::decode(&header, &words);
            if header.protocol_version != PROTOCOL_VERSION {
                prop_assert!(matches!(result, Err(DecodeError::Version(_))), "{result:?}");
            } else if let Ok(decoded) = result {
                assert_canonical(&decoded, &header, &words)?;
            }
        }

        /// Headers and payloads from scratch, with small values so that some pass the checks.
        #[test]
        fn arbitrary_wire_data_decodes_canonically_or_is_refused(
            fields in prop::collection::vec(prop_oneof![0u32..3, 1u32..9, word()], HEADER_FIELDS),
            words in prop::collection::vec(word(), 0..200),
        ) {
            let mut header = ParamsHeader::empty();
            for (field, value) in fields.into_iter().enumerate().skip(1) {
                *header_field(&mut header, field) = value;
            }
            if let Ok(decoded) = ParamsSnapshot::decode(&header, &words) {
                assert_canonical(&decoded, &header, &words)?;
            }
        }
    }

    /// Every layer claims the most a header can describe; decoding must refuse by the payload
    /// length before allocating anything for the layers (else this aborts, out of memory).
    #[test]
    fn huge_claimed_layers_are_refused_before_allocating() {
        let mut header = ParamsHeader::empty();
        (header.n_layers, header.action_dim) = (MAX_LAYERS as u32, 1);
        header.action_scale[0] = 1.0;
        for desc in &mut header.layers {
            *desc = LayerDesc { n_in: u32::MAX, n_out: u32::MAX, kind: LayerKind::Sparse.code(), nnz: u32::MAX };
        }
        let per_layer = (u64::from(u32::MAX) + 1) + 2 * u64::from(u32::MAX) + u64::from(u32::MAX);
        assert_eq!(
            ParamsSnapshot::decode(&header, &[0; 16]),
            Err(DecodeError::PayloadLength { found: 16, expected: MAX_LAYERS as u64 * per_layer })
        );
        header.layers[0].kind = LayerKind::Dense.code();
        assert!(matches!(
            ParamsSnapshot::decode(&header, &[0; 16]),
            Err(DecodeError::Length { layer: 0, part: "nnz", .. })
        ));
    }
}
