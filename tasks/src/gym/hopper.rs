//! `Hopper-v3`: hop forward on one leg while healthy.

use super::{Definition, ResetNoise, StepOutcome, planar_obs_dim, planar_observation, walking_reward};
use mujoco::{Data, Model};
use taskspec::TaskConfig;

pub(crate) struct Hopper;

impl Definition for Hopper {
    fn model_file(&self) -> &'static str {
        "hopper.xml"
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
        walking_reward(step, healthy(step.data.qpos(), step.data.qvel()))
    }
}

/// Every value of concat(qpos, qvel)[2:] in (-100, 100), z > 0.7, |angle| < 0.2.
fn healthy(qpos: &[f64], qvel: &[f64]) -> bool {
    let state_ok = qpos[2..].iter().chain(qvel).all(|&v| -100.0 < v && v < 100.0);
    let (z, angle) = (qpos[1], qpos[2]);
    state_ok && z > 0.7 && -0.2 < angle && angle < 0.2
}
