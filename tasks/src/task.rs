//! Gym MuJoCo v3 tasks: HalfCheetah, Hopper, Walker2d and Humanoid with Gym's
//! observation, reward, termination, reset and frame-skip definitions.

use crate::assets::{AssetError, Assets};
use crate::environment::EnvState;
use crate::gym::{Definition, ResetNoise, StepOutcome, definition};
use mujoco::{Data, LoadError, MakeDataError, Model};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use taskspec::{EPISODE_STEPS, TaskConfig, TaskName};

/// Dimensions and constants of a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    /// The env's name: a task's Gym id, or an env of one's own's ([`taskspec::EnvConfig::name`]).
    pub name: String,
    /// Features of an observation.
    pub obs_dim: usize,
    /// Actions (actuators).
    pub action_dim: usize,
    /// Lower bound of every action.
    pub action_low: Vec<f64>,
    /// Upper bound of every action.
    pub action_high: Vec<f64>,
    /// `mj_step` calls per env step.
    pub frame_skip: u32,
    /// Seconds per env step: timestep x frame_skip.
    pub dt: f64,
    /// Position coordinates of the model.
    pub nq: usize,
    /// Velocity coordinates of the model.
    pub nv: usize,
}

/// A task could not be created.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TaskError {
    /// The model file is missing or altered.
    #[error(transparent)]
    Asset(#[from] AssetError),
    /// MuJoCo refused the model or is the wrong version.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// MuJoCo could not allocate its data.
    #[error(transparent)]
    MakeData(#[from] MakeDataError),
    /// The model's shape is not the task's definition (`taskspec`).
    #[error(
        "the model of {task} has {found}, the task's definition has {expected}: the assets are not Gym's v3 models"
    )]
    Shape {
        /// The task.
        task: TaskName,
        /// What the definition says.
        expected: String,
        /// What the model has.
        found: String,
    },
}

/// MuJoCo 2.2's `mjMAXVAL`: `mj_checkPos` and `mj_checkVel` reset the data to the model's
/// default state when any position or velocity exceeds it.
pub const MUJOCO_MAX_VALUE: f64 = 1e10;

/// An action or state does not fit the task.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// Wrong number of action values.
    #[error("{task} takes {expected} action values, got {found}")]
    ActionLength {
        /// The task.
        task: TaskName,
        /// Its action dimension.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// NaN or infinite action value.
    #[error("action value {index} is {value}: actions must be finite")]
    ActionNotFinite {
        /// Position in the action.
        index: usize,
        /// The value.
        value: f64,
    },
    /// `step` after the episode ended, before `reset`.
    #[error("the episode has ended (terminated or truncated): reset before stepping")]
    EpisodeOver,
    /// A state of the wrong size.
    #[error("{task} needs {expected} {what} values, got {found}")]
    StateLength {
        /// The task.
        task: TaskName,
        /// Which part of the state.
        what: &'static str,
        /// Model size.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A state value MuJoCo would not take: it resets the simulation to the model's default
    /// state when a position or velocity exceeds `mjMAXVAL` (1e10), and only warns.
    #[error(
        "{what}[{index}] is {value:e}: beyond MuJoCo's limit of {MUJOCO_MAX_VALUE:e} (mjMAXVAL), at which it \
         silently resets the simulation; use values within it"
    )]
    StateTooLarge {
        /// "qpos" or "qvel".
        what: &'static str,
        /// Position.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A NaN or infinite state value.
    #[error("{what}[{index}] is {value}: states must be finite")]
    StateNotFinite {
        /// "qpos" or "qvel".
        what: &'static str,
        /// Position.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The env's own code failed (an env of one's own: its Python `step` or `reset` raised;
    /// the traceback is in the process's log).
    #[error("{env} failed: {message}")]
    Failed {
        /// The env's name.
        env: String,
        /// What failed.
        message: String,
    },
    /// The env returned a value the run cannot take (NaN, a wrong shape): the step is not a
    /// transition and the episode is over.
    #[error("{env} returned {field} {problem}: the transition is refused and the episode restarted")]
    Refused {
        /// The env's name.
        env: String,
        /// `observation` or `reward`.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// A saved state past the end of an episode.
    #[error("a saved state has {found} steps in its episode; episodes end after {most}")]
    EpisodeSteps {
        /// Steps in the saved state.
        found: u32,
        /// Steps of a whole episode.
        most: u32,
    },
}

/// What one env step returned besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Gym's reward.
    pub reward: f64,
    /// Unhealthy: the value of next_obs is 0.
    pub terminated: bool,
    /// Time limit reached: bootstrap from next_obs.
    pub truncated: bool,
}

/// One task instance: a MuJoCo model and data plus Gym's bookkeeping.
pub struct Task {
    config: TaskConfig,
    definition: &'static dyn Definition,
    spec: TaskSpec,
    data: Data,
    obs: Vec<f64>,
    episode_steps: u32,
    done: bool,
}

impl Task {
    /// Loads the task's model from the assets folder; the state is Gym's
    /// reference state until [`Task::reset`] or [`Task::set_state`].
    pub fn new(config: TaskConfig, assets: &Assets) -> Result<Task, TaskError> {
        let definition = definition(config.name);
        let path = assets.verified(definition.model_file())?;
        let model = Arc::new(Model::from_xml(&path)?);
        let data = Data::new(model.clone())?;
        let frame_skip = definition.frame_skip();
        let range = model.actuator_ctrlrange();
        let spec = TaskSpec {
            name: config.name.id().to_owned(),
            obs_dim: definition.obs_dim(&model),
            action_dim: model.nu(),
            action_low: range.iter().map(|r| r[0]).collect(),
            action_high: range.iter().map(|r| r[1]).collect(),
            frame_skip,
            dt: model.timestep() * f64::from(frame_skip),
            nq: model.nq(),
            nv: model.nv(),
        };
        let (low, high) = config.name.action_box();
        let defined = (config.name.dims(), low, high);
        let found = ((spec.obs_dim, spec.action_dim), spec.action_low.clone(), spec.action_high.clone());
        if found != defined {
            let describe = |((obs, actions), low, high): &((usize, usize), Vec<f64>, Vec<f64>)| {
                format!("{obs} features, {actions} actions in [{low:?}, {high:?}]")
            };
            return Err(TaskError::Shape { task: config.name, expected: describe(&defined), found: describe(&found) });
        }
        let obs = vec![0.0; spec.obs_dim];
        let mut task = Task { config, definition, spec, data, obs, episode_steps: 0, done: false };
        task.data.forward();
        task.write_observation();
        Ok(task)
    }

    /// Dimensions and constants.
    pub fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    /// The configuration it was made with.
    pub fn config(&self) -> TaskConfig {
        self.config
    }

    /// The current observation (`obs_dim` values).
    pub fn observation(&self) -> &[f64] {
        &self.obs
    }

    /// Generalised positions.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Generalised velocities.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Steps taken in the current episode.
    pub fn episode_steps(&self) -> u32 {
        self.episode_steps
    }

    /// Gym's reset: `qpos = qpos0 + noise`, `qvel = noise` with the task's
    /// reset noise drawn from `rng`, then `mj_forward`.
    pub fn reset<R: Rng + ?Sized>(&mut self, rng: &mut R) -> &[f64] {
        let model = self.data.model().clone();
        let (nq, nv) = (model.nq(), model.nv());
        let noise = self.definition.reset_noise();
        let (ResetNoise::Uniform(scale) | ResetNoise::UniformPositionNormalVelocity(scale)) = noise;
        let mut qpos: Vec<f64> = model.qpos0().to_vec();
        for q in &mut qpos {
            *q += rng.random_range(-scale..scale);
        }
        let qvel: Vec<f64> = match noise {
            ResetNoise::UniformPositionNormalVelocity(_) => {
                (0..nv).map(|_| scale * rng.sample::<f64, _>(StandardNormal)).collect()
            }
            ResetNoise::Uniform(_) => (0..nv).map(|_| rng.random_range(-scale..scale)).collect(),
        };
        debug_assert_eq!(qpos.len(), nq);
        self.restart(&qpos, &qvel);
        &self.obs
    }

    /// Starts an episode from an exact state, as Gym's `reset` + `set_state`
    /// do: `mj_resetData` (which also clears the solver's warm start), write
    /// `qpos` and `qvel`, `mj_forward`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<&[f64], StepError> {
        check_state(self.config.name, "qpos", qpos, self.spec.nq)?;
        check_state(self.config.name, "qvel", qvel, self.spec.nv)?;
        self.restart(qpos, qvel);
        Ok(&self.obs)
    }

    /// The state between two steps ([`EnvState`]).
    pub fn state(&self) -> EnvState {
        let data = &self.data;
        EnvState {
            time: data.time(),
            qpos: data.qpos().to_vec(),
            qvel: data.qvel().to_vec(),
            qacc_warmstart: data.qacc_warmstart().to_vec(),
            xipos: data.xipos().to_vec(),
            obs: self.obs.clone(),
            episode_steps: self.episode_steps,
            done: self.done,
        }
    }

    /// Continues from `state`. No `mj_forward`: the next `mj_step` recomputes every derived
    /// quantity from the restored ones, exactly as it would have in the saved task. (The Gym
    /// models have no actuator activations, so `act` is not part of the state.)
    pub fn restore(&mut self, state: &EnvState) -> Result<(), StepError> {
        let name = self.config.name;
        check_state(name, "qpos", &state.qpos, self.spec.nq)?;
        check_state(name, "qvel", &state.qvel, self.spec.nv)?;
        check_finite(name, "qacc_warmstart", &state.qacc_warmstart, self.spec.nv)?;
        check_finite(name, "xipos", &state.xipos, self.data.xipos().len())?;
        check_finite(name, "obs", &state.obs, self.spec.obs_dim)?;
        check_finite(name, "time", &[state.time], 1)?;
        if state.episode_steps > EPISODE_STEPS {
            return Err(StepError::EpisodeSteps { found: state.episode_steps, most: EPISODE_STEPS });
        }
        self.data.reset();
        self.data.set_time(state.time);
        self.data.qpos_mut().copy_from_slice(&state.qpos);
        self.data.qvel_mut().copy_from_slice(&state.qvel);
        self.data.qacc_warmstart_mut().copy_from_slice(&state.qacc_warmstart);
        self.data.xipos_mut().copy_from_slice(&state.xipos);
        self.obs.copy_from_slice(&state.obs);
        self.episode_steps = state.episode_steps;
        self.done = state.done;
        Ok(())
    }

    fn restart(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.episode_steps = 0;
        self.done = false;
        self.write_observation();
    }

    /// One env step: `ctrl = action`, `frame_skip` x `mj_step`, then Gym's
    /// reward and termination. `truncated` is set on the 1000th step.
    pub fn step(&mut self, action: &[f64]) -> Result<Step, StepError> {
        if self.done {
            return Err(StepError::EpisodeOver);
        }
        if action.len() != self.spec.action_dim {
            return Err(StepError::ActionLength {
                task: self.config.name,
                expected: self.spec.action_dim,
                found: action.len(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(StepError::ActionNotFinite { index, value });
        }
        let before = self.definition.x_position(&self.data);
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..self.spec.frame_skip {
            self.data.step();
        }
        self.definition.after_step(&mut self.data, self.config);
        let x_velocity = (self.definition.x_position(&self.data) - before) / self.spec.dt;
        self.write_observation();
        let outcome = StepOutcome { data: &self.data, action, x_velocity, config: self.config };
        let (reward, terminated) = self.definition.reward(&outcome);
        self.episode_steps += 1;
        let truncated = self.episode_steps >= EPISODE_STEPS;
        self.done = terminated || truncated;
        Ok(Step { reward, terminated, truncated })
    }

    fn write_observation(&mut self) {
        self.definition.observe(&self.data, self.config, &mut self.obs);
    }
}

fn check_state(task: TaskName, what: &'static str, values: &[f64], expected: usize) -> Result<(), StepError> {
    if values.len() != expected {
        return Err(StepError::StateLength { task, what, expected, found: values.len() });
    }
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(StepError::StateNotFinite { what, index, value });
    }
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| v.abs() > MUJOCO_MAX_VALUE) {
        return Err(StepError::StateTooLarge { what, index, value });
    }
    Ok(())
}

fn check_finite(task: TaskName, what: &'static str, values: &[f64], expected: usize) -> Result<(), StepError> {
    if values.len() != expected {
        return Err(StepError::StateLength { task, what, expected, found: values.len() });
    }
    match values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((index, &value)) => Err(StepError::StateNotFinite { what, index, value }),
        None => Ok(()),
    }
}

/// A task's bare physics: its model stepped `frame_skip` times per action, without Gym's
/// observation, reward or health. For measuring what the task's bookkeeping costs
/// (`anf bench env`), not for training.
pub struct Physics {
    data: Data,
    frame_skip: u32,
}

impl Physics {
    /// Loads the model of `name`, in its reference state.
    pub fn new(name: TaskName, assets: &Assets) -> Result<Physics, TaskError> {
        let definition = definition(name);
        let model = Arc::new(Model::from_xml(&assets.verified(definition.model_file())?)?);
        let mut data = Data::new(model)?;
        data.forward();
        Ok(Physics { data, frame_skip: definition.frame_skip() })
    }

    /// `ctrl = action`, then the task's `frame_skip` physics steps. The action must have the
    /// task's action dimension.
    pub fn step(&mut self, action: &[f64]) {
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..self.frame_skip {
            self.data.step();
        }
    }

    /// Back to the reference state.
    pub fn reset(&mut self) {
        self.data.reset();
        self.data.forward();
    }
}
