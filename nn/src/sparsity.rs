//! Which layers are sparse and with how many connections, and parameter counting.
//!
//! # Allocation rule
//!
//! - A layer with its own sparsity `s` (ANF's input layer) keeps `round((1 - s) * n_in * n_out)`
//!   connections (SPEC §7).
//! - A global sparsity `s` (DS, Sparser) fixes the whole network's weight count at
//!   `floor((1 - s) * dense_total)`. The output layer stays dense; the remaining budget is split
//!   over the sparse layers (all others) by the [`SparsityDistribution`]: in proportion to their
//!   sizes `n_in * n_out` (uniform: one common density) or to `n_in + n_out` (Erdős–Rényi); a
//!   layer whose share exceeds its size becomes dense and the rest is split again. Each layer
//!   is rounded by largest remainder (it first gets the floor of its exact share, leftover
//!   connections go one each to the layers with the largest fractional parts, earlier layer
//!   first on ties), so the layer counts add up to the budget exactly.
//!
//! This reproduces the paper's actor parameter counts exactly (HalfCheetah n_f 0.9, Sparser 80%:
//! `floor(0.2 * 110,592) = 22,118`, split 8,213 + 12,369 + 1,536 dense). Products like
//! `(1 - 0.8) * n` are evaluated in `f64` and snapped to the nearest integer when within `1e-12`
//! relative of it, so floating-point noise never moves a count by one.

use crate::error::SpecError;
use crate::sparse::MAX_CONNECTIONS;

/// Sparsity of the whole network used by DS-SAC/DS-TD3 (Sokar et al. 2022).
pub const DS_GLOBAL_SPARSITY: f64 = 0.5;

/// Default input-layer sparsity of ANF (`s_i`).
pub const ANF_INPUT_SPARSITY: f64 = 0.8;

/// How a global sparsity is split over the sparse layers of a network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SparsityDistribution {
    /// One common density for every sparse layer (the paper's Sparser-ANF).
    #[default]
    Uniform,
    /// Erdős–Rényi (Mocanu et al. 2018, used by Sokar et al.'s DS): connections in proportion
    /// to `n_in + n_out`, so a large layer is sparser than a small one.
    ErdosRenyi,
}

/// Which layers of an MLP are sparse, and how sparse.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum SparsityConfig {
    /// Every layer dense (SAC, TD3).
    #[default]
    Dense,
    /// Only the input layer sparse, at `input_sparsity` (ANF; paper default 0.8, see
    /// [`SparsityConfig::anf`]). Also Static-ANF, which simply never updates the topology.
    Anf {
        /// Sparsity of the input layer, in `[0, 1)`.
        input_sparsity: f64,
    },
    /// Every layer except the output sparse, split by `distribution` so that the whole network
    /// is [`DS_GLOBAL_SPARSITY`] (50%) sparse.
    Ds {
        /// How the connections are split over the sparse layers.
        distribution: SparsityDistribution,
    },
    /// Input and hidden layers sparse, split by `distribution` so that the whole network reaches
    /// `global_sparsity`; output dense (Sparser-ANF).
    Sparser {
        /// Sparsity of the whole network, in `[0, 1)`.
        global_sparsity: f64,
        /// How the connections are split over the sparse layers.
        distribution: SparsityDistribution,
    },
}

impl SparsityConfig {
    /// ANF with the paper's input sparsity 0.8.
    pub fn anf() -> Self {
        SparsityConfig::Anf { input_sparsity: ANF_INPUT_SPARSITY }
    }
}

/// Whether a layer stores all weights or only some connections.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connectivity {
    /// All `n_in * n_out` weights.
    Dense,
    /// Exactly `connections` connections.
    Sparse {
        /// Number of existing connections.
        connections: usize,
    },
}

/// Plan of one layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerSpec {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// Dense or sparse with how many connections.
    pub connectivity: Connectivity,
}

impl LayerSpec {
    /// Existing weights of the layer.
    pub fn weight_count(&self) -> usize {
        match self.connectivity {
            Connectivity::Dense => self.n_in * self.n_out,
            Connectivity::Sparse { connections } => connections,
        }
    }

    /// Fraction of absent weights.
    pub fn sparsity(&self) -> f64 {
        1.0 - self.weight_count() as f64 / (self.n_in * self.n_out) as f64
    }
}

/// A validated plan of an MLP: consecutive widths agree and connection counts fit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MlpSpec {
    layers: Vec<LayerSpec>,
}

impl MlpSpec {
    /// The plan for widths `[input, hidden.., output]` under `sparsity` (allocation rule in the
    /// module documentation).
    pub fn new(widths: &[usize], sparsity: SparsityConfig) -> Result<Self, SpecError> {
        if widths.len() < 2 {
            return Err(SpecError::TooFewWidths { found: widths.len() });
        }
        if let Some(index) = widths.iter().position(|&w| w == 0) {
            return Err(SpecError::ZeroWidth { index });
        }
        let mut layers: Vec<LayerSpec> = widths
            .windows(2)
            .map(|w| LayerSpec { n_in: w[0], n_out: w[1], connectivity: Connectivity::Dense })
            .collect();
        match sparsity {
            SparsityConfig::Dense => {}
            SparsityConfig::Anf { input_sparsity } => {
                let first = &mut layers[0];
                let connections = connections_for_sparsity(first.n_in * first.n_out, input_sparsity)
                    .ok_or(SpecError::InvalidSparsity { value: input_sparsity })?;
                first.connectivity = Connectivity::Sparse { connections };
            }
            SparsityConfig::Ds { distribution } => allocate_global(&mut layers, DS_GLOBAL_SPARSITY, distribution)?,
            SparsityConfig::Sparser { global_sparsity, distribution } => {
                allocate_global(&mut layers, global_sparsity, distribution)?
            }
        }
        Self::from_layers(layers)
    }

    /// A plan from explicit layers, validated.
    pub fn from_layers(layers: Vec<LayerSpec>) -> Result<Self, SpecError> {
        if layers.is_empty() {
            return Err(SpecError::TooFewWidths { found: 0 });
        }
        for (k, l) in layers.iter().enumerate() {
            if l.n_in == 0 {
                return Err(SpecError::ZeroWidth { index: k });
            }
            if l.n_out == 0 {
                return Err(SpecError::ZeroWidth { index: k + 1 });
            }
            if k > 0 && layers[k - 1].n_out != l.n_in {
                return Err(SpecError::WidthMismatch { layer: k, n_in: l.n_in, prev_out: layers[k - 1].n_out });
            }
            let capacity = (l.n_in * l.n_out).min(MAX_CONNECTIONS);
            if l.weight_count() > capacity {
                return Err(SpecError::TooManyConnections { layer: k, requested: l.weight_count(), capacity });
            }
        }
        Ok(MlpSpec { layers })
    }

    /// The layers, input layer first.
    pub fn layers(&self) -> &[LayerSpec] {
        &self.layers
    }

    /// Existing weights of the whole network (biases not counted), as in the paper's tables.
    pub fn weight_count(&self) -> usize {
        self.layers.iter().map(LayerSpec::weight_count).sum()
    }

    /// Weights of the same network fully dense.
    pub fn dense_weight_count(&self) -> usize {
        self.layers.iter().map(|l| l.n_in * l.n_out).sum()
    }
}

/// Sparsifies every layer but the last so that the network keeps `floor((1 - s) * total)` weights,
/// split over them by `distribution`.
fn allocate_global(layers: &mut [LayerSpec], s: f64, distribution: SparsityDistribution) -> Result<(), SpecError> {
    if !valid_sparsity(s) {
        return Err(SpecError::InvalidSparsity { value: s });
    }
    let last = layers.len() - 1;
    if last == 0 {
        return Err(SpecError::NoSparseLayer);
    }
    let size = |l: &LayerSpec| (l.n_in * l.n_out) as u128;
    let total: usize = layers.iter().map(|l| l.n_in * l.n_out).sum();
    let budget = floor_count((1.0 - s) * total as f64);
    // Layers that would get more than their size are dense; the rest is split again.
    let mut dense = vec![false; layers.len()];
    dense[last] = true;
    loop {
        let dense_weights: usize = (0..layers.len()).filter(|&k| dense[k]).map(|k| size(&layers[k]) as usize).sum();
        let Some(sparse_budget) = budget.checked_sub(dense_weights) else {
            return Err(SpecError::Unreachable { global_sparsity: s, budget, dense_weights });
        };
        let sparse: Vec<usize> = (0..layers.len()).filter(|&k| !dense[k]).collect();
        if sparse.is_empty() {
            return Err(SpecError::NoSparseLayer);
        }
        let weight = |k: usize| match distribution {
            SparsityDistribution::Uniform => size(&layers[k]),
            SparsityDistribution::ErdosRenyi => (layers[k].n_in + layers[k].n_out) as u128,
        };
        let (b, weights_total) = (sparse_budget as u128, sparse.iter().map(|&k| weight(k)).sum::<u128>());
        let mut counts: Vec<u128> = sparse.iter().map(|&k| b * weight(k) / weights_total).collect();
        if let Some(full) = sparse.iter().zip(&counts).position(|(&k, &c)| c >= size(&layers[k])) {
            dense[sparse[full]] = true;
            continue;
        }
        let mut by_remainder: Vec<usize> = (0..sparse.len()).collect();
        by_remainder.sort_by_key(|&i| std::cmp::Reverse(b * weight(sparse[i]) % weights_total));
        let leftover = b - counts.iter().sum::<u128>();
        for &i in by_remainder.iter().take(leftover as usize) {
            counts[i] += 1;
        }
        for (&k, c) in sparse.iter().zip(counts) {
            layers[k].connectivity = Connectivity::Sparse { connections: c as usize };
        }
        return Ok(());
    }
}

fn valid_sparsity(s: f64) -> bool {
    s.is_finite() && (0.0..1.0).contains(&s)
}

/// `round((1 - s) * capacity)`, `None` if `s` is not a valid sparsity.
pub(crate) fn connections_for_sparsity(capacity: usize, s: f64) -> Option<usize> {
    valid_sparsity(s).then(|| snapped((1.0 - s) * capacity as f64).unwrap_or_else(|x| x.round()) as usize)
}

/// `floor(x)` for a non-negative count, snapped to the nearest integer when within `1e-12`
/// (relative) of it.
pub(crate) fn floor_count(x: f64) -> usize {
    snapped(x).unwrap_or_else(f64::floor).max(0.0) as usize
}

/// `Ok(n)` if `x` is within `1e-12` (relative) of the integer `n`, else `Err(x)`. Products like
/// `(1 - 0.8) * n` err by about `1e-16` relative, far inside.
fn snapped(x: f64) -> Result<f64, f64> {
    let r = x.round();
    if (x - r).abs() <= 1e-12 * x.abs().max(1.0) { Ok(r) } else { Err(x) }
}
