//! The four Gym MuJoCo v3 tasks of the paper (HalfCheetah, Hopper, Walker2d,
//! Humanoid) on MuJoCo 2.2.2, with Gym's exact observation, reward,
//! termination, reset and frame-skip definitions, and their extremely noisy
//! wrapper [`NoisyTask`] (ENE / PENE, noise from the `noise` crate) over any
//! [`Environment`].
//!
//! This crate is what an actor steps. It does not choose actions, learn, or
//! talk to other processes; the MuJoCo FFI itself is in the `mujoco` crate,
//! and what the tasks are without physics (names, dimensions, action boxes)
//! in `taskspec`. Each task is one file in `gym/` behind one definition.

mod assets;
mod environment;
mod gym;
mod noisy;
mod record;
mod task;

pub use assets::{ASSETS_ENV, AssetError, Assets};
pub use environment::{EnvState, Environment};
pub use noisy::{NoisyState, NoisyTask, RestoreError};
pub use record::{
    RecordingPolicy, record_env_histograms, record_histograms, record_histograms_with, recording_actions,
};
pub use task::{Physics, Step, StepError, Task, TaskError, TaskSpec};
pub use taskspec::{ContactForces, EPISODE_STEPS, TaskConfig, TaskName, UnknownTask};
