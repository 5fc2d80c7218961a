//! The ring buffer: validated pushes, uniform sampling into a [`Batch`].

use crate::batch::{BLOCK, Batch, BatchShape, transpose_block};
use crate::config::{Draws, NoiseReplay, PermutationReplay, ReplayConfig, Storage, bytes_per_transition};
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
    /// More draws were asked for than the batch has room for, or none.
    #[error("{asked:?} draws asked for, the batch has room for {room:?} (make it with Batch::with_draws)")]
    Draws {
        /// Draws asked for.
        asked: Draws,
        /// Draws the batch holds.
        room: Draws,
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
    /// One per draw being filled, so that the draws of a batch regenerate on every core; all
    /// clones of one source (the noise is a function of the key alone). Grows to the most
    /// draws asked for.
    workers: Vec<Worker>,
    action_dim: usize,
    /// Observation rows: `d_og` original features (compact) or `d_ene` noisy
    /// ones (full).
    obs: Rows<f32>,
    next_obs: Rows<f32>,
    /// The obs and next_obs keys of every slot.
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
}

/// What one draw of a batch is made with.
#[derive(Debug, Clone)]
struct Worker {
    noise: NoiseSource,
    /// `BLOCK` regenerated noisy observations, row-major.
    scratch: Vec<f32>,
    /// Full storage: the original features taken out of a stored vector.
    original: Vec<f32>,
}

impl Worker {
    fn new(noise: NoiseSource) -> Worker {
        Worker { original: vec![0.0; noise.original_dim()], noise, scratch: Vec::new() }
    }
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
        let observation_width = match config.storage {
            Storage::Compact => noise.original_dim(),
            Storage::Full => noise.noisy_dim(),
        };
        Ok(ReplayBuffer {
            config,
            workers: vec![Worker::new(noise.clone()), Worker::new(noise)],
            action_dim,
            obs: Rows::new(observation_width),
            next_obs: Rows::new(observation_width),
            keys: Rows::new(2),
            actions: Rows::new(action_dim),
            rewards: Rows::new(1),
            terminated: Rows::new(1),
            len: 0,
            next: 0,
            current_permutation: 0,
            indices: Vec::new(),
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
        self.workers[0].noise.original_dim()
    }

    /// `d_ene`: features of every sampled observation.
    pub fn noisy_dim(&self) -> usize {
        self.workers[0].noise.noisy_dim()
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
        let d_og = self.workers[0].noise.original_dim();
        check(Field::Obs, t.obs, d_og)?;
        check(Field::Action, t.action, self.action_dim)?;
        check(Field::Reward, &[t.reward], 1)?;
        check(Field::NextObs, t.next_obs, d_og)?;

        let (slot, capacity) = (self.next, self.config.capacity);
        match self.config.storage {
            Storage::Compact => {
                self.obs.slot(slot, capacity, 0.0).copy_from_slice(t.obs);
                self.next_obs.slot(slot, capacity, 0.0).copy_from_slice(t.next_obs);
            }
            Storage::Full => {
                let noise = &mut self.workers[0].noise;
                noise.noisy_observation(t.obs, t.obs_key, self.obs.slot(slot, capacity, 0.0));
                noise.noisy_observation(t.next_obs, t.next_obs_key, self.next_obs.slot(slot, capacity, 0.0));
            }
        }
        self.keys.slot(slot, capacity, t.obs_key).copy_from_slice(&[t.obs_key, t.next_obs_key]);
        self.actions.slot(slot, capacity, 0.0).copy_from_slice(t.action);
        self.rewards.slot(slot, capacity, 0.0)[0] = t.reward;
        self.terminated.slot(slot, capacity, false)[0] = t.terminated;
        self.next = (slot + 1) % capacity;
        self.len = (self.len + 1).min(capacity);
        Ok(())
    }

    /// Fills `out` with `batch_size` transitions drawn uniformly with
    /// replacement from those stored, using `rng` only, so a seeded `rng`
    /// reproduces the batch: one draw per index, then one noise stream per
    /// fresh draw. Under [`NoiseReplay::FreshPerForward`] it makes `draws`
    /// noisy versions of each side (`out` must have room for them); under the
    /// other modes one of each, whatever `draws` says. Returns the draws made.
    /// `out` must come from [`Batch::with_draws`] (or [`Batch::new`]) with
    /// `(batch_size, noisy_dim(), action_dim())`; in steady state nothing is
    /// allocated.
    pub fn sample<R: Rng + ?Sized>(
        &mut self,
        batch_size: usize,
        rng: &mut R,
        out: &mut Batch,
        draws: Draws,
    ) -> Result<Draws, SampleError> {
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
        let made = match self.config.noise_replay {
            NoiseReplay::FreshPerForward => draws,
            NoiseReplay::FreshPerBatch | NoiseReplay::Stored => Draws::ONE,
        };
        let room = out.capacity();
        if made.obs == 0 || made.next_obs == 0 || made.obs > room.obs || made.next_obs > room.next_obs {
            return Err(SampleError::Draws { asked: draws, room });
        }

        let len = self.len;
        self.indices.clear();
        self.indices.extend((0..batch_size).map(|_| rng.random_range(0..len)));
        let batch_stream = (self.config.noise_replay == NoiseReplay::FreshPerBatch).then(|| rng.next_u64());
        // Every draw: its side, and how its noise keys are made (obs draws first).
        let mut jobs: [Option<Job<'_>>; MAX_JOBS] = Default::default();
        let (obs_draws, next_draws) = (&mut out.obs[..made.obs], &mut out.next_obs[..made.next_obs]);
        let matrices =
            obs_draws.iter_mut().map(|m| (Side::Obs, m)).chain(next_draws.iter_mut().map(|m| (Side::NextObs, m)));
        let mut count = 0;
        for (slot, (side, matrix)) in jobs.iter_mut().zip(matrices) {
            let keys = match self.config.noise_replay {
                NoiseReplay::Stored => Keys::Collected,
                NoiseReplay::FreshPerBatch => {
                    Keys::Fresh { stream: batch_stream.expect("drawn above"), stride: 2, offset: side as u64 }
                }
                NoiseReplay::FreshPerForward => Keys::Fresh { stream: rng.next_u64(), stride: 1, offset: 0 },
            };
            *slot = Some(Job { side, keys, out: matrix });
            count += 1;
        }
        assert_eq!(count, made.obs + made.next_obs, "at most {MAX_JOBS} draws per batch");
        while self.workers.len() < count {
            let worker = Worker::new(self.workers[0].noise.clone());
            self.workers.push(worker);
        }
        let fill = Fill {
            config: &self.config,
            stored: [&self.obs, &self.next_obs],
            keys: &self.keys,
            current_permutation: self.current_permutation,
            indices: &self.indices,
        };
        fill.all(&mut jobs[..count], &mut self.workers[..count]);

        let actions = out.actions.as_mut_slice();
        for (row, &slot) in self.indices.iter().enumerate() {
            for (component, &value) in self.actions.row(slot).iter().enumerate() {
                actions[component * batch_size + row] = value;
            }
            out.rewards[row] = self.rewards.row(slot)[0];
            out.terminated[row] = if self.terminated.row(slot)[0] { 1.0 } else { 0.0 };
        }
        Ok(made)
    }
}

/// Draws one batch may hold in all (a fixed bound, so that sampling never allocates).
const MAX_JOBS: usize = 8;

/// How the noise keys of one draw are made.
#[derive(Debug, Clone, Copy)]
enum Keys {
    /// The keys stored with the transitions.
    Collected,
    /// Sample `row` of the draw gets `obs_index = stride * row + offset` in `stream`.
    Fresh { stream: u64, stride: u64, offset: u64 },
}

/// One draw of one side of a batch.
struct Job<'a> {
    side: Side,
    keys: Keys,
    out: &'a mut DMatrix<f32>,
}

/// What filling any draw reads.
struct Fill<'a> {
    config: &'a ReplayConfig,
    stored: [&'a Rows<f32>; 2],
    keys: &'a Rows<NoiseKey>,
    current_permutation: u32,
    indices: &'a [usize],
}

impl Fill<'_> {
    /// Every job, split in halves over the cores (each draw is independent of the others, so
    /// the result does not depend on the thread count).
    fn all(&self, jobs: &mut [Option<Job<'_>>], workers: &mut [Worker]) {
        match jobs {
            [] => {}
            [job] => self.draw(job.as_mut().expect("filled job"), &mut workers[0]),
            _ => {
                let half = jobs.len() / 2;
                let (first, second) = jobs.split_at_mut(half);
                let (first_workers, second_workers) = workers.split_at_mut(half);
                rayon::join(|| self.all(first, first_workers), || self.all(second, second_workers));
            }
        }
    }

    /// Writes the sampled slots' noisy (next) observations of one draw into its matrix, block
    /// by block: [`BLOCK`] samples are made row-major in the worker's scratch (or read in place
    /// when full storage replays them as collected), then transposed into the columns.
    fn draw(&self, job: &mut Job<'_>, worker: &mut Worker) {
        let Fill { config, stored, keys, current_permutation, indices } = *self;
        let stored = stored[job.side as usize];
        let width = worker.noise.noisy_dim();
        let batch_size = indices.len();
        let out = job.out.as_mut_slice();
        let as_stored =
            matches!(job.keys, Keys::Collected) && config.permutation_replay == PermutationReplay::AsCollected;
        if config.storage == Storage::Full && as_stored {
            for (block, slots) in indices.chunks(BLOCK).enumerate() {
                let mut rows: [&[f32]; BLOCK] = [&[]; BLOCK];
                for (row, &slot) in rows.iter_mut().zip(slots) {
                    *row = stored.row(slot);
                }
                transpose_block(&rows[..slots.len()], width, out, batch_size, block * BLOCK);
            }
            return;
        }
        let Worker { noise, scratch, original } = worker;
        scratch.resize(BLOCK * width, 0.0);
        for (block, slots) in indices.chunks(BLOCK).enumerate() {
            for (b, (&slot, made)) in slots.iter().zip(scratch.chunks_exact_mut(width)).enumerate() {
                let collected = keys.row(slot)[job.side as usize];
                let permutation = match config.permutation_replay {
                    PermutationReplay::Current => current_permutation,
                    PermutationReplay::AsCollected => collected.permutation,
                };
                let key = match job.keys {
                    Keys::Collected => NoiseKey { permutation, ..collected },
                    Keys::Fresh { stream, stride, offset } => {
                        NoiseKey { stream, obs_index: stride * (block * BLOCK + b) as u64 + offset, permutation }
                    }
                };
                match (config.storage, job.keys) {
                    (Storage::Compact, _) => noise.noisy_observation(stored.row(slot), key, made),
                    // The stored vector holds the collected noise: only its order changes.
                    (Storage::Full, Keys::Collected) => {
                        noise.repermute(stored.row(slot), collected.permutation, permutation, made);
                    }
                    (Storage::Full, Keys::Fresh { .. }) => {
                        noise.original_features(stored.row(slot), collected.permutation, original);
                        noise.noisy_observation(original, key, made);
                    }
                }
            }
            let mut rows: [&[f32]; BLOCK] = [&[]; BLOCK];
            for (row, made) in rows.iter_mut().zip(scratch.chunks_exact(width)).take(slots.len()) {
                *row = made;
            }
            transpose_block(&rows[..slots.len()], width, out, batch_size, block * BLOCK);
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
