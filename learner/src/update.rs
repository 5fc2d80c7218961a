//! One update of the agent from the replay buffer, as both training loops do it.

use agents::{Agent, BatchRef, NEXT_OBS_PASSES, OBS_PASSES, UpdateMetrics};
use rand::Rng;
use replay::{Batch, Draws, ReplayBuffer};

/// A batch with room for one noise draw per forward pass of an update.
pub fn new_batch(batch_size: usize, noisy_dim: usize, action_dim: usize) -> Batch {
    Batch::with_draws(batch_size, noisy_dim, action_dim, Draws { obs: OBS_PASSES, next_obs: NEXT_OBS_PASSES })
}

/// Samples a batch with as many noise draws as the agent's next update has passes (under
/// fresh-per-forward noise; one otherwise), then updates the agent on it.
pub fn sample_and_update<R: Rng + ?Sized>(
    agent: &mut Agent<f32>,
    replay: &mut ReplayBuffer,
    rng: &mut R,
    batch: &mut Batch,
) -> Result<UpdateMetrics, crate::LearnerError> {
    let passes = agent.passes();
    let wanted = Draws { obs: passes.obs, next_obs: passes.next_obs };
    let batch_size = agent.config().batch_size;
    let made = replay.sample(batch_size, rng, batch, wanted)?;
    let metrics = agent.update(BatchRef {
        obs: &batch.obs[..made.obs],
        actions: &batch.actions,
        rewards: &batch.rewards,
        terminated: &batch.terminated,
        next_obs: &batch.next_obs[..made.next_obs],
    })?;
    Ok(metrics)
}
