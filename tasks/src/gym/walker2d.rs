//! `Walker2d-v3`: walk forward on two legs while healthy.

use super::{Definition, ResetNoise, StepOutcome, planar_obs_dim, planar_observation, walking_reward};
use mujoco::{Data, Model};
use taskspec::TaskConfig;

pub(crate) struct Walker2d;

impl Definition for Walker2d {
    fn model_file(&self) -> &'static str {
        "walker2d.xml"
    }

    fn frame_skip(&self) -> u32 {
        4
    }

    fn obs_dim(&self, model: &Model) -> usize {
        planar_obs_dim(model)
    }

    fn reset_noise(&self) -> ResetNoise {
        ResetNoise::Uniform(5e-3)
    }

    fn observe(&self, data: &Data, _config: TaskConfig, obs: &mut [f64]) {
        planar_observation(data, obs, Some(10.0));
    }

    fn reward(&self, step: &StepOutcome<'_>) -> (f64, bool) {
        walking_reward(step, healthy(step.data.qpos()))
    }
}

/// 0.8 < z < 2.0 and -1 < angle < 1.
fn healthy(qpos: &[f64]) -> bool {
    let (z, angle) = (qpos[1], qpos[2]);
    0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
}
