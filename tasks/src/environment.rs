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
    /// Everything that decides the next steps, mid-episode included.
    fn state(&self) -> EnvState;
    /// Continues exactly from `state` (of this task): the next steps equal those the saved
    /// environment would have taken, bit for bit. Refuses a state of other dimensions or with
    /// values that are not finite.
    fn restore(&mut self, state: &EnvState) -> Result<(), StepError>;
    /// Whether [`Environment::state`] and [`Environment::restore`] continue an episode
    /// exactly, as anf's tasks do. An env that cannot (one stepped through Python) is never
    /// saved: a resumed lockstep run starts new episodes on it.
    fn saves_state(&self) -> bool {
        true
    }
}

/// An environment's state between two steps, as [`Environment::state`] takes it: for a
/// resumed run to continue the episodes its actor was in (lockstep runs resume bit for bit).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvState {
    /// Simulation time.
    pub time: f64,
    /// Generalised positions (nq).
    pub qpos: Vec<f64>,
    /// Generalised velocities (nv).
    pub qvel: Vec<f64>,
    /// The constraint solver's warm start (nv); without it the next step differs in the last bits.
    pub qacc_warmstart: Vec<f64>,
    /// Body centres of mass (nbody x 3): Humanoid's reward reads them before its step
    /// recomputes them (as Gym does), so they are part of the state.
    pub xipos: Vec<f64>,
    /// The current observation.
    pub obs: Vec<f64>,
    /// Steps of the current episode.
    pub episode_steps: u32,
    /// The episode ended (terminated or truncated).
    pub done: bool,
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

    fn state(&self) -> EnvState {
        Task::state(self)
    }

    fn restore(&mut self, state: &EnvState) -> Result<(), StepError> {
        Task::restore(self, state)
    }
}
