//! The learner's replay buffer for SAC and TD3 on extremely noisy
//! environments (ENE, PENE): it stores transitions and samples minibatches in
//! the feature-major layout the network kernels read.
//!
//! By default an observation is kept compact, as its task's original features
//! and the [`NoiseKey`](noise::NoiseKey) it was made with; sampling
//! regenerates the noisy vector bit for bit with a [`NoiseSource`](noise::NoiseSource),
//! so memory does not grow with the noise fraction (Humanoid at n_f 0.99: about
//! 3 KB per transition instead of 300 KB). By default a sampled batch gets
//! fresh noise instead, one draw per forward pass of an update, under the
//! current PENE permutation, as the authors' code (the paper's semantics);
//! the noise each observation was collected with is an option
//! ([`NoiseReplay`], [`PermutationReplay`], [`Draws`]).
//!
//! Its contents can be saved and restored ([`ReplayBuffer::checkpoint`]). This
//! crate is not a transport: it does not receive transitions from actors or
//! prioritise them. It knows nothing of the
//! algorithms beyond the fields a transition has; `terminated` alone decides
//! bootstrapping, and handling truncation is the caller's business.

mod batch;
mod buffer;
mod config;
mod rows;

pub use batch::{Batch, BatchShape};
pub use buffer::{Field, NewError, PushError, ReplayBuffer, RestoreError, SampleError, TransitionRef};
pub use config::{Draws, NoiseReplay, PermutationReplay, ReplayConfig, Storage, bytes_per_transition};
