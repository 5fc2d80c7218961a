//! `HalfCheetah-v3`: run forward; never terminates.

use super::numpy::numpy_sum_squares;
use super::{Definition, ResetNoise, StepOutcome, planar_obs_dim, planar_observation};
use mujoco::{Data, Model};
use taskspec::TaskConfig;

pub(crate) struct HalfCheetah;

impl Definition for HalfCheetah {
    fn model_file(&self) -> &'static str {
        "half_cheetah.xml"
    }

    fn frame_skip(&self) -> u32 {
        5
    }

    fn obs_dim(&self, model: &Model) -> usize {
        planar_obs_dim(model)
    }

    fn reset_noise(&self) -> ResetNoise {
        ResetNoise::UniformPositionNormalVelocity(0.1)
    }

    fn observe(&self, data: &Data, _config: TaskConfig, obs: &mut [f64]) {
        planar_observation(data, obs, None);
    }

    fn reward(&self, step: &StepOutcome<'_>) -> (f64, bool) {
        let forward_reward = 1.0 * step.x_velocity;
        (forward_reward - 0.1 * numpy_sum_squares(step.action), false)
    }
}
