//! What the noise wrapper and the actor loops need of a task.

use crate::task::{Step, StepError, Task, TaskSpec};
use rand::Rng;

/// An episodic task with continuous actions and a state of generalised positions and
/// velocities. [`Task`] (MuJoCo, Gym v3) is the implementation anf ships; another simulator
/// implements this and runs under [`crate::NoisyTask`] and the actor loops unchanged.
pub trait Environment: Send {
    /// Dimensions and constants.
    fn spec(&self) -> &TaskSpec;
    /// The current observation (`spec().obs_dim` values).
    fn observation(&self) -> &[f64];
    /// Starts an episode with the task's reset noise drawn from `rng`.
    fn reset(&mut self, rng: &mut dyn Rng) -> &[f64];
    /// Starts an episode from an exact state; refuses states of the wrong length or with
    /// values that are not finite.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<&[f64], StepError>;
    /// One env step; refuses actions of the wrong length or not finite, and steps after the
    /// episode ended.
    fn step(&mut self, action: &[f64]) -> Result<Step, StepError>;
}

impl Environment for Task {
    fn spec(&self) -> &TaskSpec {
        Task::spec(self)
    }

    fn observation(&self) -> &[f64] {
        Task::observation(self)
    }

    fn reset(&mut self, rng: &mut dyn Rng) -> &[f64] {
        Task::reset(self, rng)
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<&[f64], StepError> {
        Task::set_state(self, qpos, qvel)
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, StepError> {
        Task::step(self, action)
    }
}
