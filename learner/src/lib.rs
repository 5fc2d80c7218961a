//! The learner side of anf: the learner core ([`LearnerCore`], the one
//! training loop: transitions in, floor(training transitions x R) updates,
//! params, evaluation points, logs and checkpoints out), the learner process
//! that runs it over shared memory ([`run_learner`]), and checkpoints.
//!
//! The algorithms are in `agents`, the replay buffer in `replay`, how the
//! core reaches its actors in `transport`; `train-local` runs this same core
//! over the in-process transport (`local`). This crate only wires them
//! together and writes files.

mod checkpoint;
mod core;
mod logs;
mod process;
mod trainer;
mod update;

pub use checkpoint::{
    CHECKPOINT_FILE, CheckpointError, FORMAT_VERSION, LearnerState, load as load_checkpoint,
    load_with as load_checkpoint_with, save as save_checkpoint,
};
pub use core::{
    CoreFiles, Counts, LearnerCore, LearnerLogs, LearnerReport, Status, StreamCounts, fresh_state, fresh_state_with,
};
pub use process::{LearnerSetup, run_learner, run_learner_with};
pub use trainer::Trainer;
pub use update::{new_batch, sample_and_update};

/// Why the learner could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The run config is unreadable.
    #[error(transparent)]
    Config(#[from] runconfig::ConfigFileError),
    /// The noise settings are invalid.
    #[error(transparent)]
    Noise(#[from] noise::NoiseConfigError),
    /// The agent could not be built or updated.
    #[error(transparent)]
    Agent(#[from] agents::AgentError),
    /// The replay buffer refused its settings.
    #[error("replay buffer: {0}")]
    ReplayNew(#[from] replay::NewError),
    /// The replay buffer refused a transition.
    #[error("replay buffer: {0}")]
    ReplayPush(#[from] replay::PushError),
    /// The replay buffer could not fill a batch.
    #[error("replay buffer: {0}")]
    ReplaySample(#[from] replay::SampleError),
    /// Talking to the actors failed.
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    /// A log could not be written.
    #[error(transparent)]
    Log(#[from] runconfig::RunDirError),
    /// A policy file could not be written.
    #[error(transparent)]
    Policy(#[from] params::PolicyFileError),
    /// The checkpoint could not be written, or the one to resume from is refused.
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    /// Another learner writes this run folder.
    #[error(transparent)]
    Lock(#[from] runconfig::LockError),
    /// A trainer other than anf's agent failed (its own message).
    #[error("trainer: {0}")]
    Trainer(String),
}
