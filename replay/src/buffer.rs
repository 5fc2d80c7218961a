//! The ring buffer: validated pushes, uniform sampling into a [`Batch`].

use crate::batch::{BLOCK, Batch, BatchShape, transpose_block};
use crate::config::{NoiseReplay, PermutationReplay, ReplayConfig, Storage, bytes_per_transition};
use crate::rows::Rows;
use nalgebra::DMatrix;
use noise::{NoiseKey, NoiseSource};
use rand::{Rng, RngExt};
use std::fmt;

/// One transition as an actor hands it over, borrowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransitionRef<'a> {
    /// Original features of the observation the action was taken in (`d_og`).
    pub obs: &'a [f32],
    /// The noise key the environment made the noisy `obs` with.
    pub obs_key: NoiseKey,
    /// The action taken (`action_dim`).
    pub action: &'a [f32],
    /// The reward received.
    pub reward: f32,
    /// The episode ended in a terminal state: the target does not bootstrap.
    /// A transition cut by the time limit (truncated) has `terminated = false`
    /// and its `next_obs` is the final observation, so it bootstraps from it.
    pub terminated: bool,
    /// Original features of the observation after the action (`d_og`).
    pub next_obs: &'a [f32],
    /// The noise key of the noisy `next_obs`.
    pub next_obs_key: NoiseKey,
}

/// A field of a [`TransitionRef`], as named in errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// [`TransitionRef::obs`].
    Obs,
    /// [`TransitionRef::action`].
    Action,
    /// [`TransitionRef::reward`].
    Reward,
    /// [`TransitionRef::next_obs`].
    NextObs,
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Field::Obs => "obs",
            Field::Action => "action",
            Field::Reward => "reward",
            Field::NextObs => "next_obs",
        })
    }
}

/// [`ReplayBuffer::new`] refused a configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NewError {
    /// A buffer must hold at least one transition.
    #[error("replay capacity must be at least 1 transition, got 0")]
    Capacity,
    /// Actions must have at least one component.
    #[error("action dimension must be at least 1, got 0")]
    ActionDim,
    /// The noise source is for a task without observation features.
    #[error("the noise source's task has no original features")]
    NoFeatures,
    /// Full storage keeps only the noisy vectors, so it cannot redraw noise.
    #[error("full storage replays the noise as collected: use compact storage for fresh noise")]
    FullStorageFreshNoise,
    /// Full storage keeps only the noisy vectors, so it cannot re-permute them.
    #[error("full storage replays the permutation as collected: use compact storage for the current permutation")]
    FullStorageCurrentPermutation,
}

/// [`ReplayBuffer::push`] refused a transition; nothing was stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PushError {
    /// A slice has the wrong number of values.
    #[error("transition {field} has {found} values, expected {expected}")]
    Length {
        /// The offending field.
        field: Field,
        /// `d_og` for observations, `action_dim` for the action.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A value is NaN or infinite.
    #[error("transition {field} has a non-finite value at index {index}")]
    NonFinite {
        /// The offending field.
        field: Field,
        /// Position of the first bad value (0 for the reward).
        index: usize,
    },
}

/// [`ReplayBuffer::sample`] could not fill the batch; the batch is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SampleError {
    /// Nothing has been pushed yet.
    #[error("cannot sample from an empty replay buffer")]
    Empty,
    /// A batch of zero transitions was asked for.
    #[error("batch size must be at least 1")]
    ZeroBatchSize,
    /// The output batch was made for other dimensions (or its fields disagree).
    #[error("output batch has shape {found:?}, expected {expected} (make it with Batch::new)")]
    BatchShape {
        /// What this buffer and batch size need.
        expected: BatchShape,
        /// What the batch has; `None` if its fields disagree with each other.
        found: Option<BatchShape>,
    },
}

/// Which of a transition's two observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Obs = 0,
    NextObs = 1,
}

mod checkpoint;

pub use checkpoint::RestoreError;

/// A fixed-capacity ring of transitions, sampled uniformly with replacement.
///
/// Storage is struct-of-arrays: one contiguous `Vec` per field, row `i` of
/// each belonging to slot `i`. The `Vec`s grow (doubling, never past
/// `capacity` rows) as transitions arrive, so a short run uses little memory
/// and a full buffer holds exactly `capacity * bytes_per_transition()` bytes
/// of transitions.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    config: ReplayConfig,
    /// One per side (obs, next_obs) so that both sides of a batch regenerate at once; the
    /// second is a clone of the first (the noise is a function of the key alone).
    noise: [NoiseSource; 2],
    action_dim: usize,
    /// Observation rows: `d_og` original features (compact) or `d_ene` noisy
    /// ones (full).
    obs: Rows<f32>,
    next_obs: Rows<f32>,
    /// Compact: the obs and next_obs keys of every slot. Full: width 0.
    keys: Rows<NoiseKey>,
    actions: Rows<f32>,
    rewards: Rows<f32>,
    terminated: Rows<bool>,
    /// Slots filled, at most `capacity`.
    len: usize,
    /// Slot the next push writes.
    next: usize,
    current_permutation: u32,
    /// Sampled slots of the batch being filled.
    indices: Vec<usize>,
    /// Compact: `BLOCK` regenerated noisy observations, row-major, one per side.
    scratch: [Vec<f32>; 2],
}

impl ReplayBuffer {
    /// An empty buffer for observations of `noise`'s task and ENE and actions
    /// of `action_dim` components. Allocates nothing for transitions yet.
    pub fn new(config: ReplayConfig, noise: NoiseSource, action_dim: usize) -> Result<ReplayBuffer, NewError> {
        if config.capacity == 0 {
            return Err(NewError::Capacity);
        }
        if action_dim == 0 {
            return Err(NewError::ActionDim);
        }
        if noise.original_dim() == 0 {
            return Err(NewError::NoFeatures);
        }
        let (observation_width, key_width) = match config.storage {
            Storage::Compact => (noise.original_dim(), 2),
            Storage::Full if config.noise_replay == NoiseReplay::Fresh => return Err(NewError::FullStorageFreshNoise),
            Storage::Full if config.permutation_replay == PermutationReplay::Current => {
                return Err(NewError::FullStorageCurrentPermutation);
            }
            Storage::Full => (noise.noisy_dim(), 0),
        };
        Ok(ReplayBuffer {
            config,
            noise: [noise.clone(), noise],
            action_dim,
            obs: Rows::new(observation_width),
            next_obs: Rows::new(observation_width),
            keys: Rows::new(key_width),
            actions: Rows::new(action_dim),
            rewards: Rows::new(1),
            terminated: Rows::new(1),
            len: 0,
            next: 0,
            current_permutation: 0,
            indices: Vec::new(),
            scratch: [Vec::new(), Vec::new()],
        })
    }

    /// The configuration it was made with.
    pub fn config(&self) -> &ReplayConfig {
        &self.config
    }

    /// Transitions stored, at most [`ReplayBuffer::capacity`].
    pub fn len(&self) -> usize {
        self.len
    }

    /// Nothing stored yet (or since [`ReplayBuffer::clear`]).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Transitions kept before the oldest is overwritten.
    pub fn capacity(&self) -> usize {
        self.config.capacity
    }

    /// `d_og`: original features of every pushed observation.
    pub fn original_dim(&self) -> usize {
        self.noise[0].original_dim()
    }

    /// `d_ene`: features of every sampled observation.
    pub fn noisy_dim(&self) -> usize {
        self.noise[0].noisy_dim()
    }

    /// Components of every action.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Bytes one stored transition occupies; see [`bytes_per_transition`].
    pub fn bytes_per_transition(&self) -> usize {
        bytes_per_transition(self.original_dim(), self.noisy_dim(), self.action_dim, self.config.storage)
    }

    /// Bytes currently allocated for transitions (grows to
    /// `capacity * bytes_per_transition()`).
    pub fn allocated_bytes(&self) -> usize {
        self.obs.allocated_bytes()
            + self.next_obs.allocated_bytes()
            + self.keys.allocated_bytes()
            + self.actions.allocated_bytes()
            + self.rewards.allocated_bytes()
            + self.terminated.allocated_bytes()
    }

    /// Sets the PENE permutation index that [`PermutationReplay::Current`]
    /// applies to every replayed observation from the next sample on (the
    /// trainer calls it when a new permutation takes effect). Without
    /// `Current`, sampling ignores it.
    pub fn set_current_permutation(&mut self, index: u32) {
        self.current_permutation = index;
    }

    /// The index last set with [`ReplayBuffer::set_current_permutation`] (0
    /// initially).
    pub fn current_permutation(&self) -> u32 {
        self.current_permutation
    }

    /// Forgets every transition, keeping the allocations.
    pub fn clear(&mut self) {
        self.obs.clear();
        self.next_obs.clear();
        self.keys.clear();
        self.actions.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.len = 0;
        self.next = 0;
    }

    /// Stores a transition, overwriting the oldest once the buffer is full.
    /// Lengths and finiteness are checked first; on error nothing changes.
    /// Full storage computes the noisy vectors here with the buffer's
    /// [`NoiseSource`], bit for bit what the environment emitted for the keys.
    pub fn push(&mut self, t: TransitionRef<'_>) -> Result<(), PushError> {
        let d_og = self.noise[0].original_dim();
        check(Field::Obs, t.obs, d_og)?;
        check(Field::Action, t.action, self.action_dim)?;
        check(Field::Reward, &[t.reward], 1)?;
        check(Field::NextObs, t.next_obs, d_og)?;

        let (slot, capacity) = (self.next, self.config.capacity);
        match self.config.storage {
            Storage::Compact => {
                self.obs.slot(slot, capacity, 0.0).copy_from_slice(t.obs);
                self.next_obs.slot(slot, capacity, 0.0).copy_from_slice(t.next_obs);
                self.keys.slot(slot, capacity, t.obs_key).copy_from_slice(&[t.obs_key, t.next_obs_key]);
            }
            Storage::Full => {
                self.noise[0].noisy_observation(t.obs, t.obs_key, self.obs.slot(slot, capacity, 0.0));
                self.noise[0].noisy_observation(t.next_obs, t.next_obs_key, self.next_obs.slot(slot, capacity, 0.0));
            }
        }
        self.actions.slot(slot, capacity, 0.0).copy_from_slice(t.action);
        self.rewards.slot(slot, capacity, 0.0)[0] = t.reward;
        self.terminated.slot(slot, capacity, false)[0] = t.terminated;
        self.next = (slot + 1) % capacity;
        self.len = (self.len + 1).min(capacity);
        Ok(())
    }

    /// Fills `out` with `batch_size` transitions drawn uniformly with
    /// replacement from those stored, using `rng` only (one draw per index,
    /// plus one for the batch's noise stream under [`NoiseReplay::Fresh`]), so
    /// a seeded `rng` reproduces the batch. `out` must come from
    /// [`Batch::new`]`(batch_size, noisy_dim(), action_dim())`; in steady state
    /// nothing is allocated.
    pub fn sample<R: Rng + ?Sized>(
        &mut self,
        batch_size: usize,
        rng: &mut R,
        out: &mut Batch,
    ) -> Result<(), SampleError> {
        if self.len == 0 {
            return Err(SampleError::Empty);
        }
        if batch_size == 0 {
            return Err(SampleError::ZeroBatchSize);
        }
        let expected = BatchShape { batch_size, noisy_dim: self.noisy_dim(), action_dim: self.action_dim };
        let found = out.shape();
        if found != Some(expected) {
            return Err(SampleError::BatchShape { expected, found });
        }

        let len = self.len;
        self.indices.clear();
        self.indices.extend((0..batch_size).map(|_| rng.random_range(0..len)));
        let fresh_stream = match self.config.noise_replay {
            NoiseReplay::AsCollected => None,
            NoiseReplay::Fresh => Some(rng.next_u64()),
        };
        // The two sides are independent: each regenerates on its own core.
        let ReplayBuffer { config, noise: [noise_obs, noise_next], obs, next_obs, keys, scratch, indices, .. } = self;
        let [scratch_obs, scratch_next] = scratch;
        let fill = Fill { config, keys, current_permutation: self.current_permutation, indices, fresh_stream };
        rayon::join(
            || fill.side(Side::Obs, noise_obs, obs, scratch_obs, &mut out.obs),
            || fill.side(Side::NextObs, noise_next, next_obs, scratch_next, &mut out.next_obs),
        );

        let actions = out.actions.as_mut_slice();
        for (row, &slot) in self.indices.iter().enumerate() {
            for (component, &value) in self.actions.row(slot).iter().enumerate() {
                actions[component * batch_size + row] = value;
            }
            out.rewards[row] = self.rewards.row(slot)[0];
            out.terminated[row] = if self.terminated.row(slot)[0] { 1.0 } else { 0.0 };
        }
        Ok(())
    }
}

/// What filling either side of a batch reads.
struct Fill<'a> {
    config: &'a ReplayConfig,
    keys: &'a Rows<NoiseKey>,
    current_permutation: u32,
    indices: &'a [usize],
    fresh_stream: Option<u64>,
}

impl Fill<'_> {
    /// Writes the sampled slots' noisy (next) observations into `out`, block
    /// by block: compact storage regenerates [`BLOCK`] samples row-major into
    /// `scratch`, full storage reads its rows in place; either way the block
    /// is then transposed into `out`'s columns.
    fn side(
        &self,
        side: Side,
        noise: &mut NoiseSource,
        stored: &Rows<f32>,
        scratch: &mut Vec<f32>,
        out: &mut DMatrix<f32>,
    ) {
        let Fill { config, keys, current_permutation, indices, fresh_stream } = *self;
        let width = noise.noisy_dim();
        let batch_size = indices.len();
        let out = out.as_mut_slice();
        match config.storage {
            Storage::Full => {
                for (block, slots) in indices.chunks(BLOCK).enumerate() {
                    let mut rows: [&[f32]; BLOCK] = [&[]; BLOCK];
                    for (row, &slot) in rows.iter_mut().zip(slots) {
                        *row = stored.row(slot);
                    }
                    transpose_block(&rows[..slots.len()], width, out, batch_size, block * BLOCK);
                }
            }
            Storage::Compact => {
                scratch.resize(BLOCK * width, 0.0);
                for (block, slots) in indices.chunks(BLOCK).enumerate() {
                    for (b, (&slot, regenerated)) in slots.iter().zip(scratch.chunks_exact_mut(width)).enumerate() {
                        let collected = keys.row(slot)[side as usize];
                        let mut key = match fresh_stream {
                            None => collected,
                            Some(stream) => NoiseKey {
                                stream,
                                obs_index: 2 * (block * BLOCK + b) as u64 + side as u64,
                                permutation: collected.permutation,
                            },
                        };
                        if config.permutation_replay == PermutationReplay::Current {
                            key.permutation = current_permutation;
                        }
                        noise.noisy_observation(stored.row(slot), key, regenerated);
                    }
                    let mut rows: [&[f32]; BLOCK] = [&[]; BLOCK];
                    for (row, regenerated) in rows.iter_mut().zip(scratch.chunks_exact(width)).take(slots.len()) {
                        *row = regenerated;
                    }
                    transpose_block(&rows[..slots.len()], width, out, batch_size, block * BLOCK);
                }
            }
        }
    }
}

/// The first problem with `values` as field `field` of `expected` values.
fn check(field: Field, values: &[f32], expected: usize) -> Result<(), PushError> {
    if values.len() != expected {
        return Err(PushError::Length { field, expected, found: values.len() });
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(PushError::NonFinite { field, index }),
        None => Ok(()),
    }
}
