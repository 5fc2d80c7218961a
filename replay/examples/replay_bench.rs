//! Time per sampled batch of 100 for HalfCheetah-like and Humanoid-like ENEs,
//! compact vs full storage, next to the floor: regenerating the same 200 noisy
//! observations into one row with no batch layout at all.
//!
//! Run with
//! `CARGO_TARGET_DIR=/tmp/replay-target cargo run --release -p replay --example replay_bench`.

use noise::{NoiseFraction, NoiseKey, NoiseSource, NoiseSpec, actor_stream};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use replay::{Batch, Draws, NoiseReplay, PermutationReplay, ReplayBuffer, ReplayConfig, Storage, TransitionRef};
use std::error::Error;
use std::time::{Duration, Instant};

const BATCH: usize = 100;
/// Transitions stored for compact storage: more than the caches hold.
const COMPACT_TRANSITIONS: usize = 20_000;
/// Memory budget for full storage (its transitions are up to 300 KB).
const FULL_BYTES: usize = 1 << 30;

fn main() -> Result<(), Box<dyn Error>> {
    let cases = [
        ("HalfCheetah", 17, 6, 0.9),
        ("HalfCheetah", 17, 6, 0.98),
        ("HalfCheetah", 17, 6, 0.99),
        ("Humanoid", 376, 17, 0.9),
        ("Humanoid", 376, 17, 0.99),
    ];
    println!(
        "{:<12} {:>6} {:>7} {:>12} {:>12} {:>12} {:>11}",
        "task", "n_f", "d_ene", "floor ms", "compact ms", "full ms", "ns/value"
    );
    for (task, d_og, action_dim, n_f) in cases {
        let spec = NoiseSpec { noise_fraction: NoiseFraction::new(n_f)?, ..NoiseSpec::default() };
        let noise = NoiseSource::new(&spec, d_og, 1)?;
        let d_ene = noise.noisy_dim();
        let floor = floor(noise.clone());
        let compact = per_batch(noise.clone(), action_dim, Storage::Compact)?;
        let full = per_batch(noise, action_dim, Storage::Full)?;
        let values = (2 * BATCH * d_ene) as f64;
        println!(
            "{task:<12} {n_f:>6} {d_ene:>7} {:>12.3} {:>12.3} {:>12.3} {:>11.2}",
            ms(floor),
            ms(compact),
            ms(full),
            compact.as_nanos() as f64 / values
        );
    }
    Ok(())
}

fn ms(duration: Duration) -> f64 {
    duration.as_secs_f64() * 1e3
}

/// Median time of `f` over at least 5 runs and about a second, after a warm-up.
fn median(mut f: impl FnMut()) -> Duration {
    f();
    let mut times = Vec::new();
    let started = Instant::now();
    while times.len() < 5 || (started.elapsed() < Duration::from_secs(1) && times.len() < 200) {
        let t = Instant::now();
        f();
        times.push(t.elapsed());
    }
    times.sort();
    times[times.len() / 2]
}

fn per_batch(noise: NoiseSource, action_dim: usize, storage: Storage) -> Result<Duration, Box<dyn Error>> {
    let d_og = noise.original_dim();
    let d_ene = noise.noisy_dim();
    let transitions = match storage {
        Storage::Compact => COMPACT_TRANSITIONS,
        Storage::Full => (FULL_BYTES / (8 * d_ene)).clamp(BATCH, COMPACT_TRANSITIONS),
    };
    // Stored noise: compact regenerates it, full reads it in place (the comparison this measures).
    let config = ReplayConfig {
        capacity: transitions,
        storage,
        noise_replay: NoiseReplay::Stored,
        permutation_replay: PermutationReplay::AsCollected,
    };
    let mut buffer = ReplayBuffer::new(config, noise, action_dim)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let stream = actor_stream(1, 0);
    let mut obs: Vec<f32> = vec![0.0; d_og];
    let mut next_obs = obs.clone();
    let action = vec![0.1; action_dim];
    for index in 0..transitions as u64 {
        obs.copy_from_slice(&next_obs);
        next_obs.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        buffer.push(TransitionRef {
            obs: &obs,
            obs_key: NoiseKey { stream, obs_index: index, permutation: 0 },
            action: &action,
            reward: 1.0,
            terminated: false,
            next_obs: &next_obs,
            next_obs_key: NoiseKey { stream, obs_index: index + 1, permutation: 0 },
        })?;
    }
    let mut batch = Batch::new(BATCH, d_ene, action_dim);
    let mut result = Ok(());
    let time = median(|| result = buffer.sample(BATCH, &mut rng, &mut batch, Draws::ONE).map(drop));
    result?;
    Ok(time)
}

/// 200 noisy observations regenerated into one reused row.
fn floor(mut noise: NoiseSource) -> Duration {
    let original = vec![0.5; noise.original_dim()];
    let mut row = vec![0.0; noise.noisy_dim()];
    let mut obs_index = 0;
    median(|| {
        for _ in 0..2 * BATCH {
            noise.noisy_observation(&original, NoiseKey { stream: 9, obs_index, permutation: 0 }, &mut row);
            obs_index += 1;
        }
    })
}
