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
    /// The `d_ene` noisy features as the environment emitted them. Memory grows
    /// with `d_ene`; meant for comparison and testing. Replays only what was
    /// collected ([`NoiseReplay::AsCollected`], [`PermutationReplay::AsCollected`]).
    Full,
}

/// Which noise features a replayed observation carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseReplay {
    /// Exactly the noise the observation was collected with (the paper's ENE
    /// is a property of the environment).
    #[default]
    AsCollected,
    /// New noise for every sampled batch, as the authors' public code draws
    /// new noise at every network forward. Every observation of every batch
    /// gets its own key in a stream drawn from the sampling generator, so two
    /// samples of the same transition carry different noise. (The public code
    /// also redraws between the actor's and the critics' forward passes on one
    /// batch; here one batch has one draw.)
    Fresh,
}

/// Which PENE permutation a replayed observation is shuffled by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PermutationReplay {
    /// The permutation in force when the observation was collected.
    #[default]
    AsCollected,
    /// The permutation the trainer last set with
    /// [`ReplayBuffer::set_current_permutation`](crate::ReplayBuffer::set_current_permutation),
    /// for all replayed data, as the authors' public code does.
    Current,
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
            noise_replay: NoiseReplay::AsCollected,
            permutation_replay: PermutationReplay::AsCollected,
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
/// - full: `2 * 4 * d_ene + 4 * action_dim + 4 + 1`.
///
/// The ring buffer's bookkeeping and the sampling scratch (a few blocks of
/// `d_ene` values) are independent of the capacity and not counted.
pub fn bytes_per_transition(original_dim: usize, noisy_dim: usize, action_dim: usize, storage: Storage) -> usize {
    let observation = match storage {
        Storage::Compact => size_of::<f32>() * original_dim + size_of::<NoiseKey>(),
        Storage::Full => size_of::<f32>() * noisy_dim,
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
        assert_eq!(bytes_per_transition(17, 170, 6, Storage::Full), 2 * 680 + 24 + 5);
        assert_eq!(
            bytes_per_transition(17, 17, 6, Storage::Full),
            bytes_per_transition(17, 1700, 6, Storage::Full) - 8 * 1683
        );
    }

    #[test]
    fn config_reads_partial_files_and_rejects_unknown_fields() {
        let config: ReplayConfig = serde_json::from_str(r#"{"capacity": 10, "noise_replay": "fresh"}"#).unwrap();
        assert_eq!(config, ReplayConfig { capacity: 10, noise_replay: NoiseReplay::Fresh, ..ReplayConfig::default() });
        assert!(serde_json::from_str::<ReplayConfig>(r#"{"capacty": 10}"#).is_err());
        let text = serde_json::to_string(&ReplayConfig::default()).unwrap();
        assert_eq!(serde_json::from_str::<ReplayConfig>(&text).unwrap(), ReplayConfig::default());
    }
}
