//! What a replay buffer stores and how it replays noise, and what that costs
//! in memory.

use noise::NoiseKey;
use serde::{Deserialize, Serialize};
use std::mem::size_of;

/// How observations are kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Storage {
    /// The `d_og` original features and the [`NoiseKey`] of every observation;
    /// the noisy vector is regenerated at sampling time. Memory does not grow
    /// with the noise fraction.
    #[default]
    Compact,
    /// The `d_ene` noisy features as the environment emitted them, and their
    /// keys. Memory grows with `d_ene`; meant for comparison and testing.
    /// Fresh noise and the current permutation are made from the stored
    /// vector's original features and noise values.
    Full,
}

/// Which noise features a replayed observation carries. The paper's results
/// come from the authors' code, which stores only the original features and
/// adds new noise features inside every network forward pass; stored noise is
/// the environment-level reading of the ENE (a noisy sensor whose readings
/// are kept), a harder problem (see README, "Noise semantics").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseReplay {
    /// A fresh noise draw for every forward pass of an update that reads the
    /// batch (the paper's semantics, as the authors' code): the caller asks
    /// for the number of draws per side ([`Draws`]); every sample of every
    /// draw gets its own noise.
    #[default]
    FreshPerForward,
    /// One fresh noise draw per sampled batch, shared by every forward pass.
    #[serde(alias = "fresh")]
    FreshPerBatch,
    /// Exactly the noise each observation was collected with.
    #[serde(alias = "as_collected")]
    Stored,
}

impl NoiseReplay {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            NoiseReplay::FreshPerForward => "fresh-per-forward",
            NoiseReplay::FreshPerBatch => "fresh-per-batch",
            NoiseReplay::Stored => "stored",
        }
    }
}

/// Which PENE permutation a replayed observation is shuffled by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PermutationReplay {
    /// The permutation the trainer last set with
    /// [`ReplayBuffer::set_current_permutation`](crate::ReplayBuffer::set_current_permutation),
    /// for all replayed data, as the authors' code applies its current
    /// permutation inside every forward pass.
    #[default]
    Current,
    /// The permutation in force when the observation was collected.
    AsCollected,
}

impl PermutationReplay {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PermutationReplay::Current => "current",
            PermutationReplay::AsCollected => "as-collected",
        }
    }
}

/// How many noisy versions of a batch's observations and next observations
/// to make: one per forward pass that reads them under
/// [`NoiseReplay::FreshPerForward`], one for every other mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Draws {
    /// Versions of `obs`.
    pub obs: usize,
    /// Versions of `next_obs`.
    pub next_obs: usize,
}

impl Draws {
    /// One version of each.
    pub const ONE: Draws = Draws { obs: 1, next_obs: 1 };
}

/// Everything that configures a [`ReplayBuffer`](crate::ReplayBuffer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// Transitions kept; when full, each push overwrites the oldest. At least 1.
    /// Paper: 1,000,000.
    pub capacity: usize,
    /// How observations are kept.
    pub storage: Storage,
    /// Which noise replayed observations carry.
    pub noise_replay: NoiseReplay,
    /// Which permutation replayed observations are shuffled by.
    pub permutation_replay: PermutationReplay,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            capacity: 1_000_000,
            storage: Storage::Compact,
            noise_replay: NoiseReplay::FreshPerForward,
            permutation_replay: PermutationReplay::Current,
        }
    }
}

impl ReplayConfig {
    /// Memory for `capacity` transitions once the buffer is full, in bytes
    /// (saturating): what a trainer should check against the machine before
    /// a run starts.
    pub fn max_bytes(&self, original_dim: usize, noisy_dim: usize, action_dim: usize) -> u64 {
        let per_transition = bytes_per_transition(original_dim, noisy_dim, action_dim, self.storage);
        (self.capacity as u64).saturating_mul(per_transition as u64)
    }
}

/// Bytes one stored transition occupies, without allocating anything:
///
/// - compact: `2 * (4 * d_og + size_of::<NoiseKey>()) + 4 * action_dim + 4 + 1`
///   (obs and next_obs as original f32 features and a key, the action, the
///   reward, the terminated flag);
/// - full: `2 * (4 * d_ene + size_of::<NoiseKey>()) + 4 * action_dim + 4 + 1`.
///
/// The ring buffer's bookkeeping and the sampling scratch (a few blocks of
/// `d_ene` values) are independent of the capacity and not counted.
pub fn bytes_per_transition(original_dim: usize, noisy_dim: usize, action_dim: usize, storage: Storage) -> usize {
    let observation = match storage {
        Storage::Compact => size_of::<f32>() * original_dim + size_of::<NoiseKey>(),
        Storage::Full => size_of::<f32>() * noisy_dim + size_of::<NoiseKey>(),
    };
    2 * observation + size_of::<f32>() * action_dim + size_of::<f32>() + size_of::<bool>()
}

#[cfg(test)]
mod tests {
    use super::*;

    const GIB: u64 = 1 << 30;

    #[test]
    fn humanoid_at_99_percent_noise_fits_only_compact() {
        let config = ReplayConfig::default();
        let compact = config.max_bytes(376, 37_600, 17);
        let full = ReplayConfig { storage: Storage::Full, ..config }.max_bytes(376, 37_600, 17);
        assert!(compact < 8 * GIB, "compact needs {compact} bytes");
        assert!(full > 24 * GIB, "full needs only {full} bytes");
    }

    #[test]
    fn formula_counts_every_field() {
        let key = size_of::<NoiseKey>();
        assert_eq!(bytes_per_transition(17, 170, 6, Storage::Compact), 2 * (68 + key) + 24 + 5);
        assert_eq!(bytes_per_transition(17, 170, 6, Storage::Full), 2 * (680 + key) + 24 + 5);
        assert_eq!(
            bytes_per_transition(17, 17, 6, Storage::Full),
            bytes_per_transition(17, 1700, 6, Storage::Full) - 8 * 1683
        );
    }

    #[test]
    fn config_reads_partial_files_and_rejects_unknown_fields() {
        let config: ReplayConfig = serde_json::from_str(r#"{"capacity": 10, "noise_replay": "stored"}"#).unwrap();
        assert_eq!(config, ReplayConfig { capacity: 10, noise_replay: NoiseReplay::Stored, ..ReplayConfig::default() });
        // Run folders written before the modes were renamed keep their meaning.
        let old: ReplayConfig =
            serde_json::from_str(r#"{"noise_replay": "as_collected", "permutation_replay": "as_collected"}"#).unwrap();
        assert_eq!((old.noise_replay, old.permutation_replay), (NoiseReplay::Stored, PermutationReplay::AsCollected));
        let old: ReplayConfig = serde_json::from_str(r#"{"noise_replay": "fresh"}"#).unwrap();
        assert_eq!(old.noise_replay, NoiseReplay::FreshPerBatch);
        // The paper's semantics are the default.
        let default = ReplayConfig::default();
        assert_eq!(
            (default.noise_replay, default.permutation_replay),
            (NoiseReplay::FreshPerForward, PermutationReplay::Current)
        );
        assert!(serde_json::from_str::<ReplayConfig>(r#"{"capacty": 10}"#).is_err());
        let text = serde_json::to_string(&ReplayConfig::default()).unwrap();
        assert_eq!(serde_json::from_str::<ReplayConfig>(&text).unwrap(), ReplayConfig::default());
    }
}
