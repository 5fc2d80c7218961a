//! PENE permutations: drawn from the run seed, one per period.

use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use rand::seq::SliceRandom;
use std::collections::HashMap;
use std::sync::Arc;

/// Permutation number `index` of `dim` features for a run: `out[i] =
/// unpermuted[p[i]]`. Index 0 is the identity (the first period is the plain
/// ENE); every other index is a uniformly random permutation.
pub fn permutation(run_seed: u64, index: u32, dim: usize) -> Vec<u32> {
    let mut p: Vec<u32> = (0..dim as u32).collect();
    if index != 0 {
        let seed = run_seed ^ 0x243f_6a88_85a3_08d3 ^ (u64::from(index) << 32);
        p.shuffle(&mut Xoshiro256PlusPlus::seed_from_u64(seed));
    }
    p
}

/// Permutations already drawn, by index (a run has a handful).
#[derive(Debug, Clone)]
pub struct PermutationCache {
    run_seed: u64,
    dim: usize,
    drawn: HashMap<u32, Arc<[u32]>>,
}

impl PermutationCache {
    /// An empty cache for `dim` features of the run with `run_seed`.
    pub fn new(run_seed: u64, dim: usize) -> PermutationCache {
        PermutationCache { run_seed, dim, drawn: HashMap::new() }
    }

    /// Permutation `index`, drawn on first use.
    pub fn get(&mut self, index: u32) -> Arc<[u32]> {
        let (run_seed, dim) = (self.run_seed, self.dim);
        self.drawn.entry(index).or_insert_with(|| permutation(run_seed, index, dim).into()).clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permutations_are_seeded_bijections() {
        assert_eq!(permutation(9, 0, 5), vec![0, 1, 2, 3, 4]);
        let p = permutation(9, 1, 1700);
        let mut sorted = p.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..1700).collect::<Vec<u32>>());
        assert_ne!(p, sorted);
        assert_eq!(p, permutation(9, 1, 1700));
        assert_ne!(p, permutation(9, 2, 1700));
        assert_ne!(p, permutation(10, 1, 1700));
        let mut cache = PermutationCache::new(9, 1700);
        assert_eq!(&cache.get(1)[..], &p[..]);
    }
}
