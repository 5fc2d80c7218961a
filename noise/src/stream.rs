//! Counter-based noise streams: a [`NoiseKey`] names one observation's noise.

use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64's finaliser: a bijective mix of 64 bits.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The noise stream of one actor of one run. Different actors (and the
/// evaluation actor) get unrelated streams from the same run seed.
pub fn actor_stream(run_seed: u64, actor_id: u32) -> u64 {
    mix64(mix64(run_seed ^ 0x6a09_e667_f3bc_c908).wrapping_add(u64::from(actor_id).wrapping_mul(GOLDEN_GAMMA)))
}

/// Everything needed, besides the original features, to regenerate one noisy
/// observation exactly: 20 bytes instead of `4 * d_ene`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct NoiseKey {
    /// The emitting actor's stream, from [`actor_stream`].
    pub stream: u64,
    /// Index of the observation within that stream (0, 1, 2, ... over all
    /// episodes of the actor).
    pub obs_index: u64,
    /// Which PENE permutation was applied (0: none).
    pub permutation: u32,
}

impl NoiseKey {
    /// The random generator for this observation's imitated-noise values.
    /// Seeding a small generator per observation from (stream, index) keeps
    /// the scheme counter-based: no state is carried between observations.
    pub(crate) fn rng(self) -> Xoshiro256PlusPlus {
        Xoshiro256PlusPlus::seed_from_u64(self.seed())
    }

    /// The 64-bit seed of this observation's noise values.
    pub(crate) fn seed(self) -> u64 {
        mix64(self.stream ^ mix64(self.obs_index.wrapping_mul(GOLDEN_GAMMA)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_differ_by_seed_and_actor() {
        let streams = [actor_stream(0, 0), actor_stream(0, 1), actor_stream(1, 0), actor_stream(1, 1)];
        for i in 0..streams.len() {
            for j in i + 1..streams.len() {
                assert_ne!(streams[i], streams[j]);
            }
        }
    }

    #[test]
    fn neighbouring_indices_give_unrelated_generators() {
        let key = NoiseKey { stream: actor_stream(5, 2), obs_index: 0, permutation: 0 };
        let first: Vec<u64> = (0..4).map(|i| NoiseKey { obs_index: i, ..key }.rng().next_u64()).collect();
        assert!(first.windows(2).all(|w| w[0] != w[1]));
        assert_eq!(key.rng().next_u64(), key.rng().next_u64());
    }
}
