//! Saving and restoring a buffer's contents.

use crate::common::{bits, gaussian, transition};
use noise::NoiseSource;
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use replay::{Batch, Draws, ReplayBuffer, ReplayConfig, RestoreError, Storage};

const ACTION_DIM: usize = 3;

fn config(capacity: usize, storage: Storage) -> ReplayConfig {
    ReplayConfig { capacity, storage, ..ReplayConfig::default() }
}

fn filled(noise: &NoiseSource, capacity: usize, storage: Storage, pushes: usize) -> ReplayBuffer {
    let mut replay = ReplayBuffer::new(config(capacity, storage), noise.clone(), ACTION_DIM).unwrap();
    for i in 0..pushes {
        replay.push(transition(i, noise.original_dim(), ACTION_DIM, (i % 3) as u32).as_ref()).unwrap();
    }
    replay.set_current_permutation(2);
    replay
}

fn batches(replay: &mut ReplayBuffer, seed: u64) -> Vec<Vec<u32>> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let draws = Draws { obs: 3, next_obs: 2 };
    let mut batch = Batch::with_draws(16, replay.noisy_dim(), replay.action_dim(), draws);
    let mut out = Vec::new();
    for _ in 0..3 {
        replay.sample(16, &mut rng, &mut batch, draws).unwrap();
        for m in batch.obs.iter().chain(&batch.next_obs).chain([&batch.actions]) {
            out.push(bits(m.as_slice()));
        }
        out.push(bits(batch.rewards.as_slice()));
        out.push(bits(batch.terminated.as_slice()));
    }
    out
}

#[test]
fn a_restored_buffer_samples_the_same_batches_and_keeps_its_ring() {
    let noise = gaussian(0.9, 17, Some(10));
    for storage in [Storage::Compact, Storage::Full] {
        for pushes in [5, 40] {
            let mut original = filled(&noise, 30, storage, pushes);
            let bytes = original.checkpoint();
            let mut restored = ReplayBuffer::restore(config(30, storage), noise.clone(), ACTION_DIM, &bytes).unwrap();
            assert_eq!((restored.len(), restored.current_permutation()), (original.len(), 2));
            assert_eq!(batches(&mut restored, 7), batches(&mut original, 7), "{storage:?}, {pushes} pushes");
            let next = transition(99, 17, ACTION_DIM, 0);
            original.push(next.as_ref()).unwrap();
            restored.push(next.as_ref()).unwrap();
            assert_eq!(batches(&mut restored, 8), batches(&mut original, 8), "{storage:?}: same slot overwritten");
        }
    }
}

#[test]
fn damaged_or_foreign_contents_are_refused() {
    let noise = gaussian(0.9, 17, None);
    let bytes = filled(&noise, 30, Storage::Compact, 12).checkpoint();
    let restore = |capacity, noise: &NoiseSource, actions, bytes: &[u8]| {
        ReplayBuffer::restore(config(capacity, Storage::Compact), noise.clone(), actions, bytes).unwrap_err()
    };
    let err = restore(30, &noise, ACTION_DIM, &bytes[..bytes.len() - 9]);
    assert!(err.to_string().contains("truncated"), "{err}");
    assert_eq!(restore(10, &noise, ACTION_DIM, &bytes), RestoreError::Position { len: 12, next: 12, capacity: 10 });
    assert_eq!(restore(30, &noise, ACTION_DIM + 1, &bytes), RestoreError::Shape("action"));
    assert_eq!(restore(30, &gaussian(0.9, 11, None), ACTION_DIM, &bytes), RestoreError::Shape("obs"));
}
