//! What the learner core delegates: the gradient math. anf's own agents are one trainer; a
//! user's learner (behind the Python end) is another. The core keeps every protocol duty
//! (replay, the replay ratio's update accounting, params publication, evaluation points, logs,
//! checkpoints, flow control), so no trainer re-implements them.

use crate::LearnerError;
use agents::{Agent, Connectivity, UpdateMetrics};
use params::{ParamsSnapshot, snapshot_of};
use rand::rngs::Xoshiro256PlusPlus;
use replay::{Batch, ReplayBuffer};

/// The learning part of a learner: updates from the replay buffer, and the actor they make.
pub trait Trainer {
    /// Which kind of trainer this is, kept in `checkpoint.bin`: a checkpoint is resumed only by
    /// a trainer of its kind.
    const KIND: &'static str;
    /// Updates done so far (after a resume: its checkpoint's too).
    fn updates(&self) -> u64;
    /// One update: draws its batch from `replay` with `rng` (into `batch`, which is reused),
    /// then trains on it. Counts one update.
    fn update(
        &mut self,
        replay: &mut ReplayBuffer,
        rng: &mut Xoshiro256PlusPlus,
        batch: &mut Batch,
    ) -> Result<UpdateMetrics, LearnerError>;
    /// The actor's params now, as actors and the evaluation actor act with them, with
    /// `policy_version` = [`Trainer::updates`]; `low`/`high` is the task's action box.
    fn snapshot(&self, low: &[f64], high: &[f64]) -> Result<ParamsSnapshot, LearnerError>;
    /// Connections per input of every sparse layer, the original features being at `positions`
    /// (empty: nothing to report).
    fn connectivity(&self, positions: &[usize]) -> Vec<Connectivity>;
    /// Whether the topology changes during training (connectivity is logged after update 0).
    fn dynamic_topology(&self) -> bool;
    /// The state `checkpoint.bin` keeps (its restore is the trainer's own constructor).
    fn checkpoint(&self) -> Result<Vec<u8>, LearnerError>;
    /// Scalars of the trainer's own for the metrics row now being written (`user/<name>`
    /// columns), over the updates since the last row; taking them starts the next block.
    fn user_scalars(&mut self) -> Vec<(String, f64)> {
        Vec::new()
    }
}

impl Trainer for Agent<f32> {
    const KIND: &'static str = "anf";

    fn updates(&self) -> u64 {
        Agent::updates(self)
    }

    fn update(
        &mut self,
        replay: &mut ReplayBuffer,
        rng: &mut Xoshiro256PlusPlus,
        batch: &mut Batch,
    ) -> Result<UpdateMetrics, LearnerError> {
        crate::update::sample_and_update(self, replay, rng, batch)
    }

    fn snapshot(&self, low: &[f64], high: &[f64]) -> Result<ParamsSnapshot, LearnerError> {
        Ok(snapshot_of(self.actor(), self.head(), Agent::updates(self), low, high))
    }

    fn connectivity(&self, positions: &[usize]) -> Vec<Connectivity> {
        Agent::connectivity(self, positions)
    }

    fn dynamic_topology(&self) -> bool {
        self.config().topology.is_dynamic()
    }

    fn checkpoint(&self) -> Result<Vec<u8>, LearnerError> {
        Ok(Agent::checkpoint(self))
    }
}
