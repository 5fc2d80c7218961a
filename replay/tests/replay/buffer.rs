//! What a batch contains, ring semantics, validation, the noise and
//! permutation replay options, sampling.

use crate::common::{Owned, bits, gaussian, imitated, noisy, transition};
use nalgebra::DMatrix;
use noise::{NoiseKey, NoiseSource};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use replay::{
    Batch, BatchShape, Draws, Field, NewError, NoiseReplay, PermutationReplay, PushError, ReplayBuffer, ReplayConfig,
    SampleError, Storage, bytes_per_transition,
};

const ACTION_DIM: usize = 3;

/// A buffer that replays what was collected (stored noise, collected permutation).
fn buffer(noise: NoiseSource, capacity: usize, storage: Storage) -> ReplayBuffer {
    let config = ReplayConfig {
        capacity,
        storage,
        noise_replay: NoiseReplay::Stored,
        permutation_replay: PermutationReplay::AsCollected,
    };
    ReplayBuffer::new(config, noise, ACTION_DIM).unwrap()
}

/// Every noise and permutation mode.
const MODES: [(NoiseReplay, PermutationReplay); 6] = [
    (NoiseReplay::FreshPerForward, PermutationReplay::Current),
    (NoiseReplay::FreshPerForward, PermutationReplay::AsCollected),
    (NoiseReplay::FreshPerBatch, PermutationReplay::Current),
    (NoiseReplay::FreshPerBatch, PermutationReplay::AsCollected),
    (NoiseReplay::Stored, PermutationReplay::Current),
    (NoiseReplay::Stored, PermutationReplay::AsCollected),
];

/// A draw of the observations per forward pass of an update (SAC's).
const PER_PASS: Draws = Draws { obs: 3, next_obs: 2 };

fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

fn sample(buffer: &mut ReplayBuffer, batch_size: usize, seed: u64) -> Batch {
    let mut batch = Batch::new(batch_size, buffer.noisy_dim(), buffer.action_dim());
    buffer.sample(batch_size, &mut rng(seed), &mut batch, Draws::ONE).unwrap();
    batch
}

/// A batch with `draws`, all filled as the mode makes them.
fn sample_draws(buffer: &mut ReplayBuffer, batch_size: usize, seed: u64, draws: Draws) -> (Batch, Draws) {
    let mut batch = Batch::with_draws(batch_size, buffer.noisy_dim(), buffer.action_dim(), draws);
    let made = buffer.sample(batch_size, &mut rng(seed), &mut batch, draws).unwrap();
    (batch, made)
}

fn row(matrix: &DMatrix<f32>, i: usize) -> Vec<f32> {
    matrix.row(i).iter().copied().collect()
}

fn assert_same_bits(a: &Batch, b: &Batch, context: &str) {
    assert_eq!(a.capacity(), b.capacity(), "draws, {context}");
    for (d, (x, y)) in a.obs.iter().zip(&b.obs).enumerate() {
        assert_eq!(bits(x.as_slice()), bits(y.as_slice()), "obs draw {d}, {context}");
    }
    for (d, (x, y)) in a.next_obs.iter().zip(&b.next_obs).enumerate() {
        assert_eq!(bits(x.as_slice()), bits(y.as_slice()), "next_obs draw {d}, {context}");
    }
    assert_eq!(bits(a.actions.as_slice()), bits(b.actions.as_slice()), "actions, {context}");
    assert_eq!(bits(a.rewards.as_slice()), bits(b.rewards.as_slice()), "rewards, {context}");
    assert_eq!(bits(a.terminated.as_slice()), bits(b.terminated.as_slice()), "terminated, {context}");
}

/// Every row of `batch` is the transition with that reward, its observations
/// exactly what `noise` makes of them with `key_of(collected key)`.
fn assert_rows_match(
    batch: &Batch,
    transitions: &[Owned],
    noise: &mut NoiseSource,
    key_of: impl Fn(NoiseKey) -> NoiseKey,
) {
    for i in 0..batch.rewards.len() {
        let t = transitions.iter().find(|t| t.reward == batch.rewards[i]).expect("a pushed reward");
        let context = format!("row {i}, transition {}", t.reward);
        assert_eq!(bits(&row(&batch.obs[0], i)), bits(&noisy(noise, &t.obs, key_of(t.obs_key))), "obs, {context}");
        assert_eq!(
            bits(&row(&batch.next_obs[0], i)),
            bits(&noisy(noise, &t.next_obs, key_of(t.next_obs_key))),
            "next_obs, {context}"
        );
        assert_eq!(bits(&row(&batch.actions, i)), bits(&t.action), "action, {context}");
        assert_eq!(batch.terminated[i], if t.terminated { 1.0 } else { 0.0 }, "terminated, {context}");
    }
}

#[test]
fn storage_modes_sample_bit_identical_batches() {
    let cases = [
        ("gaussian", gaussian(0.9, 17, None), 0),
        ("PENE", gaussian(0.9, 17, Some(10)), 3),
        ("imitated PENE", imitated(0.95, 11, Some(10)), 3),
    ];
    for (name, noise, permutations) in cases {
        let d_og = noise.original_dim();
        let mut compact = buffer(noise.clone(), 50, Storage::Compact);
        let mut full = buffer(noise, 50, Storage::Full);
        for i in 0..70 {
            let t = transition(i, d_og, ACTION_DIM, if permutations == 0 { 0 } else { (i % permutations) as u32 });
            compact.push(t.as_ref()).unwrap();
            full.push(t.as_ref()).unwrap();
        }
        for (batch_size, seed) in [(37, 1), (48, 2), (100, 3)] {
            let context = format!("{name}, batch {batch_size}");
            assert_same_bits(&sample(&mut compact, batch_size, seed), &sample(&mut full, batch_size, seed), &context);
        }
    }
}

#[test]
fn batch_rows_are_the_noisy_observations_of_their_transitions() {
    for noise in [gaussian(0.9, 17, Some(10)), imitated(0.8, 11, None)] {
        let d_og = noise.original_dim();
        for storage in [Storage::Compact, Storage::Full] {
            let mut replay = buffer(noise.clone(), 100, storage);
            let transitions: Vec<Owned> = (0..30).map(|i| transition(i, d_og, ACTION_DIM, (i % 3) as u32)).collect();
            for t in &transitions {
                replay.push(t.as_ref()).unwrap();
            }
            let batch = sample(&mut replay, 64, 9);
            assert_rows_match(&batch, &transitions, &mut noise.clone(), |key| key);
            let permuted = (0..batch.rewards.len()).filter(|&i| !(batch.rewards[i] as usize).is_multiple_of(3)).count();
            assert!(permuted > 0, "some sampled transitions carry a permutation");
        }
    }
}

#[test]
fn a_full_ring_overwrites_the_oldest() {
    let noise = gaussian(0.9, 17, None);
    for storage in [Storage::Compact, Storage::Full] {
        let mut replay = buffer(noise.clone(), 10, storage);
        let transitions: Vec<Owned> = (0..13).map(|i| transition(i, 17, ACTION_DIM, 0)).collect();
        for (pushed, t) in transitions.iter().enumerate() {
            replay.push(t.as_ref()).unwrap();
            assert_eq!(replay.len(), (pushed + 1).min(10));
        }
        assert_eq!((replay.len(), replay.capacity()), (10, 10));
        let batch = sample(&mut replay, 500, 4);
        let mut seen: Vec<u32> = batch.rewards.iter().map(|&r| r as u32).collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen, (3..13).collect::<Vec<u32>>(), "{storage:?}: exactly the newest 10 remain");
        assert_rows_match(&batch, &transitions[3..], &mut noise.clone(), |key| key);
    }
}

#[test]
fn bad_transitions_are_refused_naming_the_field() {
    let mut replay = buffer(gaussian(0.9, 17, None), 10, Storage::Compact);
    let good = transition(1, 17, ACTION_DIM, 0);
    let push = |replay: &mut ReplayBuffer, edit: &dyn Fn(&mut Owned)| {
        let mut t = good.clone();
        edit(&mut t);
        replay.push(t.as_ref())
    };
    let length = |field, expected, found| Err(PushError::Length { field, expected, found });
    assert_eq!(push(&mut replay, &|t| t.obs.truncate(16)), length(Field::Obs, 17, 16));
    assert_eq!(push(&mut replay, &|t| t.next_obs.push(0.0)), length(Field::NextObs, 17, 18));
    assert_eq!(push(&mut replay, &|t| t.action.clear()), length(Field::Action, ACTION_DIM, 0));
    assert_eq!(
        push(&mut replay, &|t| t.reward = f32::NAN),
        Err(PushError::NonFinite { field: Field::Reward, index: 0 })
    );
    assert_eq!(push(&mut replay, &|t| t.obs[5] = f32::NAN), Err(PushError::NonFinite { field: Field::Obs, index: 5 }));
    assert_eq!(
        push(&mut replay, &|t| t.next_obs[16] = f32::NEG_INFINITY),
        Err(PushError::NonFinite { field: Field::NextObs, index: 16 })
    );
    assert_eq!(
        push(&mut replay, &|t| t.action[2] = f32::INFINITY),
        Err(PushError::NonFinite { field: Field::Action, index: 2 })
    );
    let message = push(&mut replay, &|t| t.obs[5] = f32::NAN).unwrap_err().to_string();
    assert!(message.contains("obs") && message.contains("index 5"), "{message}");
    assert!(replay.is_empty(), "a refused transition is not stored");

    let mut batch = Batch::new(4, replay.noisy_dim(), ACTION_DIM);
    assert_eq!(replay.sample(4, &mut rng(0), &mut batch, Draws::ONE), Err(SampleError::Empty));
    replay.push(good.as_ref()).unwrap();
    assert_eq!(replay.sample(0, &mut rng(0), &mut batch, Draws::ONE), Err(SampleError::ZeroBatchSize));
    let expected = BatchShape { batch_size: 5, noisy_dim: 170, action_dim: ACTION_DIM };
    let found = Some(BatchShape { batch_size: 4, ..expected });
    assert_eq!(replay.sample(5, &mut rng(0), &mut batch, Draws::ONE), Err(SampleError::BatchShape { expected, found }));
    let mut other_ene = Batch::new(4, 171, ACTION_DIM);
    assert!(matches!(replay.sample(4, &mut rng(0), &mut other_ene, Draws::ONE), Err(SampleError::BatchShape { .. })));
    assert_eq!(replay.sample(4, &mut rng(0), &mut batch, Draws::ONE), Ok(Draws::ONE));
    // Fresh draws per forward pass need room for them in the batch.
    let config = ReplayConfig { capacity: 10, ..ReplayConfig::default() };
    let mut per_forward = ReplayBuffer::new(config, gaussian(0.9, 17, None), ACTION_DIM).unwrap();
    per_forward.push(good.as_ref()).unwrap();
    let room = Draws::ONE;
    assert_eq!(
        per_forward.sample(4, &mut rng(0), &mut batch, PER_PASS),
        Err(SampleError::Draws { asked: PER_PASS, room })
    );
    let none = Draws { obs: 0, next_obs: 1 };
    assert_eq!(per_forward.sample(4, &mut rng(0), &mut batch, none), Err(SampleError::Draws { asked: none, room }));
}

#[test]
fn configurations_that_cannot_work_are_refused() {
    let noise = gaussian(0.9, 17, None);
    let new = |config: ReplayConfig, action_dim| ReplayBuffer::new(config, noise.clone(), action_dim).err();
    let config = ReplayConfig { capacity: 10, ..ReplayConfig::default() };
    assert_eq!(new(ReplayConfig { capacity: 0, ..config }, 3), Some(NewError::Capacity));
    assert_eq!(new(config, 0), Some(NewError::ActionDim));
    let featureless = ReplayBuffer::new(config, gaussian(0.9, 0, None), 3).err();
    assert_eq!(featureless, Some(NewError::NoFeatures));
    // Full storage makes fresh noise and the current permutation from its stored vectors.
    for (noise_replay, permutation_replay) in MODES {
        let full = ReplayConfig { storage: Storage::Full, noise_replay, permutation_replay, ..config };
        assert_eq!(new(full, 3), None, "{noise_replay:?}, {permutation_replay:?}");
    }
}

#[test]
fn fresh_noise_changes_noise_features_only() {
    let noise = gaussian(0.9, 17, None);
    let config = ReplayConfig {
        capacity: 10,
        noise_replay: NoiseReplay::FreshPerBatch,
        permutation_replay: PermutationReplay::AsCollected,
        ..ReplayConfig::default()
    };
    let mut replay = ReplayBuffer::new(config, noise.clone(), ACTION_DIM).unwrap();
    let t = transition(0, 17, ACTION_DIM, 0);
    replay.push(t.as_ref()).unwrap();
    let (first, second) = (sample(&mut replay, 2, 1), sample(&mut replay, 2, 2));
    let collected = noisy(&mut noise.clone(), &t.obs, t.obs_key);
    let mut noise_parts = vec![collected[17..].to_vec()];
    for batch in [&first, &second] {
        for i in 0..2 {
            for (name, matrix, original) in
                [("obs", &batch.obs[0], &t.obs), ("next_obs", &batch.next_obs[0], &t.next_obs)]
            {
                let values = row(matrix, i);
                assert_eq!(bits(&values[..17]), bits(original), "{name} row {i} keeps the original features");
                noise_parts.push(values[17..].to_vec());
            }
        }
    }
    for a in 0..noise_parts.len() {
        for b in a + 1..noise_parts.len() {
            assert_ne!(noise_parts[a], noise_parts[b], "noise parts {a} and {b} repeat");
        }
    }
    assert_same_bits(&first, &sample(&mut replay, 2, 1), "fresh noise is seeded by the sampling generator");
}

/// The paper's semantics: every draw (one per forward pass) keeps the original features and
/// carries noise of its own, different from every other draw, sample and the collected noise;
/// the draws are seeded by the sampling generator.
#[test]
fn fresh_noise_per_forward_gives_every_draw_its_own_noise() {
    let noise = gaussian(0.9, 17, None);
    let config = ReplayConfig { capacity: 10, ..ReplayConfig::default() };
    let mut replay = ReplayBuffer::new(config, noise.clone(), ACTION_DIM).unwrap();
    let t = transition(0, 17, ACTION_DIM, 0);
    replay.push(t.as_ref()).unwrap();
    let (batch, made) = sample_draws(&mut replay, 2, 1, PER_PASS);
    assert_eq!(made, PER_PASS);
    let mut noise_parts = vec![noisy(&mut noise.clone(), &t.obs, t.obs_key)[17..].to_vec()];
    let draws = batch.obs.iter().map(|m| (m, &t.obs)).chain(batch.next_obs.iter().map(|m| (m, &t.next_obs)));
    for (d, (matrix, original)) in draws.enumerate() {
        for i in 0..2 {
            let values = row(matrix, i);
            assert_eq!(bits(&values[..17]), bits(original), "draw {d} row {i} keeps the original features");
            noise_parts.push(values[17..].to_vec());
        }
    }
    for a in 0..noise_parts.len() {
        for b in a + 1..noise_parts.len() {
            assert_ne!(noise_parts[a], noise_parts[b], "noise parts {a} and {b} repeat");
        }
    }
    assert_same_bits(&batch, &sample_draws(&mut replay, 2, 1, PER_PASS).0, "seeded by the sampling generator");
    // Fewer draws (TD3 without its actor step) fill only the first ones, the same way.
    let mut partial = Batch::with_draws(2, replay.noisy_dim(), ACTION_DIM, PER_PASS);
    let few = Draws { obs: 1, next_obs: 2 };
    assert_eq!(replay.sample(2, &mut rng(1), &mut partial, few), Ok(few));
    assert_eq!(bits(partial.obs[0].as_slice()), bits(batch.obs[0].as_slice()), "the critic's draw comes first");
}

#[test]
fn current_permutation_applies_to_all_replayed_data() {
    let noise = gaussian(0.9, 17, Some(100));
    let config = ReplayConfig {
        capacity: 10,
        noise_replay: NoiseReplay::Stored,
        permutation_replay: PermutationReplay::Current,
        ..ReplayConfig::default()
    };
    let mut replay = ReplayBuffer::new(config, noise.clone(), ACTION_DIM).unwrap();
    let transitions: Vec<Owned> = (0..6).map(|i| transition(i, 17, ACTION_DIM, (i % 2) as u32)).collect();
    for t in &transitions {
        replay.push(t.as_ref()).unwrap();
    }
    let mut check = noise.clone();
    assert_rows_match(&sample(&mut replay, 20, 3), &transitions, &mut check, |key| NoiseKey { permutation: 0, ..key });
    replay.set_current_permutation(2);
    assert_eq!(replay.current_permutation(), 2);
    let batch = sample(&mut replay, 20, 3);
    assert_rows_match(&batch, &transitions, &mut check, |key| NoiseKey { permutation: 2, ..key });

    let mut as_collected = buffer(noise, 10, Storage::Compact);
    for t in &transitions {
        as_collected.push(t.as_ref()).unwrap();
    }
    as_collected.set_current_permutation(2);
    assert_rows_match(&sample(&mut as_collected, 20, 3), &transitions, &mut check, |key| key);
}

#[test]
fn sampling_is_uniform_and_seeded() {
    let mut replay = buffer(gaussian(0.9, 17, None), 20, Storage::Compact);
    for i in 0..20 {
        replay.push(transition(i, 17, ACTION_DIM, 0).as_ref()).unwrap();
    }
    let mut generator = rng(8);
    let mut batch = Batch::new(100, replay.noisy_dim(), ACTION_DIM);
    let mut counts = [0u32; 20];
    for _ in 0..1000 {
        replay.sample(100, &mut generator, &mut batch, Draws::ONE).unwrap();
        for &reward in batch.rewards.iter() {
            counts[reward as usize] += 1;
        }
    }
    let expected = 100_000.0 / 20.0;
    let chi_square: f64 = counts.iter().map(|&c| (c as f64 - expected).powi(2) / expected).sum();
    // 19 degrees of freedom: P(chi² > 50) is about 1e-4.
    assert!(chi_square < 50.0, "chi² {chi_square}, counts {counts:?}");

    assert_same_bits(&sample(&mut replay, 100, 5), &sample(&mut replay, 100, 5), "same seed");
    assert_ne!(sample(&mut replay, 100, 5).rewards, sample(&mut replay, 100, 6).rewards, "other seed");
}

#[test]
fn clear_forgets_and_keeps_working() {
    let mut replay = buffer(gaussian(0.9, 17, None), 4, Storage::Full);
    for i in 0..6 {
        replay.push(transition(i, 17, ACTION_DIM, 0).as_ref()).unwrap();
    }
    replay.clear();
    assert!(replay.is_empty());
    let mut batch = Batch::new(3, replay.noisy_dim(), ACTION_DIM);
    assert_eq!(replay.sample(3, &mut rng(0), &mut batch, Draws::ONE), Err(SampleError::Empty));
    replay.push(transition(9, 17, ACTION_DIM, 0).as_ref()).unwrap();
    assert_eq!(replay.len(), 1);
    replay.sample(3, &mut rng(0), &mut batch, Draws::ONE).unwrap();
    assert_eq!(batch.rewards.as_slice(), &[9.0; 3]);
}

#[test]
fn memory_grows_with_use_and_stops_at_capacity() {
    let humanoid = gaussian(0.99, 376, None);
    let replay_config = ReplayConfig::default();
    let mut replay = ReplayBuffer::new(replay_config, humanoid, 17).unwrap();
    assert_eq!(replay.allocated_bytes(), 0);
    replay.push(transition(0, 376, 17, 0).as_ref()).unwrap();
    let per_transition = replay.bytes_per_transition();
    assert_eq!(per_transition, bytes_per_transition(376, 37_600, 17, Storage::Compact));
    assert!(replay.allocated_bytes() <= 1024 * per_transition, "one push of a 1e6 buffer allocates little");

    let mut small = buffer(gaussian(0.9, 17, None), 3000, Storage::Full);
    for i in 0..3500 {
        small.push(transition(i, 17, ACTION_DIM, 0).as_ref()).unwrap();
    }
    assert_eq!(small.allocated_bytes(), 3000 * small.bytes_per_transition(), "a full buffer has no slack");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any sequence of pushes: the modes agree and only the newest `capacity`
    /// transitions can be sampled.
    #[test]
    fn ring_and_modes_agree(
        capacity in 1usize..20, pushes in 1usize..50, batch_size in 1usize..40, seed: u64, mode in 0usize..6,
    ) {
        let (noise_replay, permutation_replay) = MODES[mode];
        let noise = gaussian(0.8, 11, Some(7));
        let make = |storage| {
            let config = ReplayConfig { capacity, storage, noise_replay, permutation_replay };
            ReplayBuffer::new(config, noise.clone(), ACTION_DIM).unwrap()
        };
        let (mut compact, mut full) = (make(Storage::Compact), make(Storage::Full));
        for i in 0..pushes {
            let t = transition(i, 11, ACTION_DIM, (i % 4) as u32);
            compact.push(t.as_ref()).unwrap();
            full.push(t.as_ref()).unwrap();
        }
        compact.set_current_permutation(2);
        full.set_current_permutation(2);
        prop_assert_eq!(compact.len(), pushes.min(capacity));
        let (a, made) = sample_draws(&mut compact, batch_size, seed, PER_PASS);
        let (b, _) = sample_draws(&mut full, batch_size, seed, PER_PASS);
        assert_same_bits(&a, &b, &format!("{noise_replay:?}, {permutation_replay:?}"));
        let expected = if noise_replay == NoiseReplay::FreshPerForward { PER_PASS } else { Draws::ONE };
        prop_assert_eq!(made, expected);
        let oldest = pushes.saturating_sub(capacity) as f32;
        prop_assert!(a.rewards.iter().all(|&r| r >= oldest && r < pushes as f32));
    }
}
