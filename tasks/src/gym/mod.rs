//! The four tasks, one file each, behind one [`Definition`]: model file,
//! frame skip, reset noise, observation, reward and health. A new task is
//! one file here, one line in [`definition`], its constants in `taskspec`
//! and its alignment fixtures.

mod half_cheetah;
mod hopper;
mod humanoid;
pub(crate) mod numpy;
mod walker2d;

use mujoco::{Data, Model};
use taskspec::{TaskConfig, TaskName};

/// How Gym draws a reset state around the model's reference pose `qpos0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum ResetNoise {
    /// `qpos0 + U(-scale, scale)`, `qvel = U(-scale, scale)`.
    Uniform(f64),
    /// `qpos0 + U(-scale, scale)`, `qvel = scale * N(0, 1)` (HalfCheetah).
    UniformPositionNormalVelocity(f64),
}

/// What a step's reward and termination are computed from.
pub(crate) struct StepOutcome<'a> {
    /// The state after the step.
    pub data: &'a Data,
    /// The action applied.
    pub action: &'a [f64],
    /// Forward velocity of the task's x coordinate over the step.
    pub x_velocity: f64,
    /// The task's variant.
    pub config: TaskConfig,
}

/// One task's Gym v3 definition.
pub(crate) trait Definition: Sync {
    /// The MJCF file in the assets folder.
    fn model_file(&self) -> &'static str;
    /// `mj_step` calls per env step.
    fn frame_skip(&self) -> u32;
    /// Features of the observation of `model`.
    fn obs_dim(&self, model: &Model) -> usize;
    /// Gym's reset noise.
    fn reset_noise(&self) -> ResetNoise;
    /// The x coordinate whose change over a step is the forward velocity.
    fn x_position(&self, data: &Data) -> f64 {
        data.qpos()[0]
    }
    /// Work after the physics steps and before the observation (Humanoid's contact forces).
    fn after_step(&self, _data: &mut Data, _config: TaskConfig) {}
    /// Writes the observation of `data` into `obs` (`obs_dim` values).
    fn observe(&self, data: &Data, config: TaskConfig, obs: &mut [f64]);
    /// Gym's reward, and whether the step terminated the episode (unhealthy).
    fn reward(&self, step: &StepOutcome<'_>) -> (f64, bool);
}

/// The definition of `name`: the one place the task list is matched on.
pub(crate) fn definition(name: TaskName) -> &'static dyn Definition {
    match name {
        TaskName::HalfCheetah => &half_cheetah::HalfCheetah,
        TaskName::Hopper => &hopper::Hopper,
        TaskName::Walker2d => &walker2d::Walker2d,
        TaskName::Humanoid => &humanoid::Humanoid,
    }
}

/// HalfCheetah, Hopper and Walker2d: features of qpos without x, then qvel.
fn planar_obs_dim(model: &Model) -> usize {
    model.nq() - 1 + model.nv()
}

/// Hopper and Walker2d: forward velocity plus 1 for staying healthy, minus 1e-3 of the action's
/// squared norm; an unhealthy state ends the episode.
fn walking_reward(step: &StepOutcome<'_>, healthy: bool) -> (f64, bool) {
    let rewards = step.x_velocity + 1.0;
    let costs = 1e-3 * numpy::numpy_sum_squares(step.action);
    (rewards - costs, !healthy)
}

/// HalfCheetah, Hopper and Walker2d: qpos without x, then qvel.
fn planar_observation(data: &Data, obs: &mut [f64], clip_velocity: Option<f64>) {
    let qpos = &data.qpos()[1..];
    obs[..qpos.len()].copy_from_slice(qpos);
    let velocity = &mut obs[qpos.len()..];
    match clip_velocity {
        None => velocity.copy_from_slice(data.qvel()),
        Some(limit) => {
            for (o, v) in velocity.iter_mut().zip(data.qvel()) {
                *o = v.clamp(-limit, limit);
            }
        }
    }
}
