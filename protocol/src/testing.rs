//! Records for tests of the crates that carry them (the `test-support` feature): a
//! deterministic policy snapshot and an env spec.

use crate::{EnvSpec, Head, ParamsSnapshot, SnapshotLayer};

/// A small deterministic pseudo-random sequence for test data.
pub struct Lcg(pub u64);

impl Lcg {
    /// The next value in [-1, 1).
    pub fn next_f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// A dense layer of pseudo-random values.
pub fn dense(n_in: u32, n_out: u32, rng: &mut Lcg) -> SnapshotLayer {
    SnapshotLayer::Dense {
        n_in,
        n_out,
        weights: (0..n_in * n_out).map(|_| rng.next_f32()).collect(),
        bias: (0..n_out).map(|_| rng.next_f32()).collect(),
    }
}

/// A sparse layer keeping roughly `density` of the connections.
pub fn sparse(n_in: u32, n_out: u32, density: f32, rng: &mut Lcg) -> SnapshotLayer {
    let (mut row_ptr, mut cols, mut values) = (vec![0], Vec::new(), Vec::new());
    for _ in 0..n_out {
        for i in 0..n_in {
            if (rng.next_f32() + 1.0) / 2.0 < density {
                cols.push(i);
                values.push(rng.next_f32());
            }
        }
        row_ptr.push(cols.len() as u32);
    }
    SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias: (0..n_out).map(|_| rng.next_f32()).collect() }
}

/// An ANF policy: a sparse input layer, two dense ones.
pub fn anf_policy(obs_dim: u32, hidden: u32, action_dim: u32, head: Head, seed: u64) -> ParamsSnapshot {
    let mut rng = Lcg(seed);
    let out = head.output_dim(action_dim) as u32;
    ParamsSnapshot {
        policy_version: seed,
        head,
        obs_dim,
        action_dim,
        action_scale: (0..action_dim).map(|_| 0.4).collect(),
        action_offset: vec![0.0; action_dim as usize],
        layers: vec![
            sparse(obs_dim, hidden, 0.2, &mut rng),
            dense(hidden, hidden, &mut rng),
            dense(hidden, out, &mut rng),
        ],
    }
}

/// The env spec of HalfCheetah at n_f 0.9.
pub fn halfcheetah() -> EnvSpec {
    EnvSpec {
        task: "HalfCheetah-v3".into(),
        original_dim: 17,
        noisy_dim: 170,
        action_dim: 6,
        noise_fraction: 0.9,
        noise_mean: 0.0,
        noise_std: 1.0,
        noise_kind: 0,
        permute_every: 0,
        run_seed: 7,
    }
}
