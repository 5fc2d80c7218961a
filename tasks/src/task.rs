//! Gym MuJoCo v3 tasks: HalfCheetah, Hopper, Walker2d and Humanoid with Gym's
//! observation, reward, termination, reset and frame-skip definitions.

use crate::assets::{AssetError, Assets};
use mujoco::{Data, LoadError, MakeDataError, Model};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

/// Gym's time limit for all four tasks.
pub const EPISODE_STEPS: u32 = 1000;

/// One of the four tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TaskName {
    /// `HalfCheetah-v3`: 17 features, 6 actions, never terminates.
    #[serde(rename = "HalfCheetah-v3")]
    HalfCheetah,
    /// `Hopper-v3`: 11 features, 3 actions.
    #[serde(rename = "Hopper-v3")]
    Hopper,
    /// `Walker2d-v3`: 17 features, 6 actions.
    #[serde(rename = "Walker2d-v3")]
    Walker2d,
    /// `Humanoid-v3`: 376 features, 17 actions.
    #[serde(rename = "Humanoid-v3")]
    Humanoid,
}

impl TaskName {
    /// All tasks, in the paper's order of size.
    pub const ALL: [TaskName; 4] = [TaskName::HalfCheetah, TaskName::Hopper, TaskName::Walker2d, TaskName::Humanoid];

    /// Gym's id, e.g. `HalfCheetah-v3`.
    pub fn id(self) -> &'static str {
        match self {
            TaskName::HalfCheetah => "HalfCheetah-v3",
            TaskName::Hopper => "Hopper-v3",
            TaskName::Walker2d => "Walker2d-v3",
            TaskName::Humanoid => "Humanoid-v3",
        }
    }

    /// Features of the plain observation and action components, as Gym defines them (the
    /// same as a built [`Task`]'s spec; known without loading the model).
    pub fn dims(self) -> (usize, usize) {
        match self {
            TaskName::HalfCheetah => (17, 6),
            TaskName::Hopper => (11, 3),
            TaskName::Walker2d => (17, 6),
            TaskName::Humanoid => (376, 17),
        }
    }

    /// The MJCF file in the assets folder.
    pub fn model_file(self) -> &'static str {
        match self {
            TaskName::HalfCheetah => "half_cheetah.xml",
            TaskName::Hopper => "hopper.xml",
            TaskName::Walker2d => "walker2d.xml",
            TaskName::Humanoid => "humanoid.xml",
        }
    }

    fn frame_skip(self) -> u32 {
        match self {
            TaskName::HalfCheetah | TaskName::Humanoid => 5,
            TaskName::Hopper | TaskName::Walker2d => 4,
        }
    }
}

impl fmt::Display for TaskName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

/// The name is not one of the four tasks.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown task {0:?}: choose one of HalfCheetah-v3, Hopper-v3, Walker2d-v3, Humanoid-v3")]
pub struct UnknownTask(pub String);

impl FromStr for TaskName {
    type Err = UnknownTask;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        TaskName::ALL.into_iter().find(|t| t.id() == s).ok_or_else(|| UnknownTask(s.to_owned()))
    }
}

/// What Humanoid's `cfrc_ext` features (obs[292:376]) contain.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactForces {
    /// Zero, as in Gym's Humanoid-v3 on MuJoCo 2.x (which never calls
    /// `mj_rnePostConstraint`); the contact cost is then 0 as well. The
    /// paper's setting.
    #[default]
    GymV3Zero,
    /// Computed with `mj_rnePostConstraint` after stepping, and charged as
    /// contact cost.
    Computed,
}

/// Which task, with which variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// The task.
    pub name: TaskName,
    /// Humanoid's contact-force features (ignored by the other tasks).
    #[serde(default)]
    pub contact_forces: ContactForces,
}

impl TaskConfig {
    /// The task with its default (paper) variant.
    pub fn new(name: TaskName) -> TaskConfig {
        TaskConfig { name, contact_forces: ContactForces::default() }
    }
}

/// Dimensions and constants of a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    /// The task.
    pub name: TaskName,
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
}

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
        /// "qpos" or "qvel".
        what: &'static str,
        /// Model size.
        expected: usize,
        /// Values given.
        found: usize,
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
        let path = assets.verified(config.name.model_file())?;
        let model = Arc::new(Model::from_xml(&path)?);
        let data = Data::new(model.clone())?;
        let frame_skip = config.name.frame_skip();
        let range = model.actuator_ctrlrange();
        let spec = TaskSpec {
            name: config.name,
            obs_dim: obs_dim(config.name, &model),
            action_dim: model.nu(),
            action_low: range.iter().map(|r| r[0]).collect(),
            action_high: range.iter().map(|r| r[1]).collect(),
            frame_skip,
            dt: model.timestep() * f64::from(frame_skip),
            nq: model.nq(),
            nv: model.nv(),
        };
        let obs = vec![0.0; spec.obs_dim];
        let mut task = Task { config, spec, data, obs, episode_steps: 0, done: false };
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
        let scale = reset_noise_scale(self.config.name);
        let mut qpos: Vec<f64> = model.qpos0().to_vec();
        for q in &mut qpos {
            *q += rng.random_range(-scale..scale);
        }
        let qvel: Vec<f64> = match self.config.name {
            TaskName::HalfCheetah => (0..nv).map(|_| scale * rng.sample::<f64, _>(StandardNormal)).collect(),
            _ => (0..nv).map(|_| rng.random_range(-scale..scale)).collect(),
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
        let name = self.config.name;
        let before = match name {
            TaskName::Humanoid => mass_center_x(&self.data),
            _ => self.data.qpos()[0],
        };
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..self.spec.frame_skip {
            self.data.step();
        }
        let contact_forces = name == TaskName::Humanoid && self.config.contact_forces == ContactForces::Computed;
        if contact_forces {
            self.data.rne_post_constraint();
        }
        let after = match name {
            TaskName::Humanoid => mass_center_x(&self.data),
            _ => self.data.qpos()[0],
        };
        let x_velocity = (after - before) / self.spec.dt;
        self.write_observation();
        let qpos = self.data.qpos();
        let (reward, terminated) = match name {
            TaskName::HalfCheetah => {
                let forward_reward = 1.0 * x_velocity;
                (forward_reward - 0.1 * numpy_sum_squares(action), false)
            }
            TaskName::Hopper | TaskName::Walker2d => {
                let rewards = x_velocity + 1.0;
                let costs = 1e-3 * numpy_sum_squares(action);
                let healthy = if name == TaskName::Hopper {
                    hopper_healthy(qpos, self.data.qvel())
                } else {
                    walker_healthy(qpos)
                };
                (rewards - costs, !healthy)
            }
            TaskName::Humanoid => {
                let rewards = 1.25 * x_velocity + 5.0;
                let ctrl_cost = 0.1 * numpy_sum_squares(self.data.ctrl());
                let contact_cost =
                    if contact_forces { (5e-7 * numpy_sum_squares(self.data.cfrc_ext())).min(10.0) } else { 0.0 };
                let healthy = 1.0 < qpos[2] && qpos[2] < 2.0;
                (rewards - (ctrl_cost + contact_cost), !healthy)
            }
        };
        self.episode_steps += 1;
        let truncated = self.episode_steps >= EPISODE_STEPS;
        self.done = terminated || truncated;
        Ok(Step { reward, terminated, truncated })
    }

    fn write_observation(&mut self) {
        let data = &self.data;
        let obs = &mut self.obs;
        match self.config.name {
            TaskName::HalfCheetah => {
                let qpos = &data.qpos()[1..];
                obs[..qpos.len()].copy_from_slice(qpos);
                obs[qpos.len()..].copy_from_slice(data.qvel());
            }
            TaskName::Hopper | TaskName::Walker2d => {
                let qpos = &data.qpos()[1..];
                obs[..qpos.len()].copy_from_slice(qpos);
                for (o, v) in obs[qpos.len()..].iter_mut().zip(data.qvel()) {
                    *o = v.clamp(-10.0, 10.0);
                }
            }
            TaskName::Humanoid => {
                let parts =
                    [&data.qpos()[2..], data.qvel(), data.cinert(), data.cvel(), data.qfrc_actuator(), data.cfrc_ext()];
                let mut at = 0;
                for part in parts {
                    obs[at..at + part.len()].copy_from_slice(part);
                    at += part.len();
                }
                let contact = at - data.cfrc_ext().len();
                if self.config.contact_forces == ContactForces::GymV3Zero {
                    obs[contact..].fill(0.0);
                }
            }
        }
    }
}

fn obs_dim(name: TaskName, model: &Model) -> usize {
    match name {
        TaskName::HalfCheetah | TaskName::Hopper | TaskName::Walker2d => model.nq() - 1 + model.nv(),
        TaskName::Humanoid => model.nq() - 2 + model.nv() + model.nbody() * (10 + 6 + 6) + model.nv(),
    }
}

fn reset_noise_scale(name: TaskName) -> f64 {
    match name {
        TaskName::HalfCheetah => 0.1,
        TaskName::Hopper | TaskName::Walker2d => 5e-3,
        TaskName::Humanoid => 1e-2,
    }
}

fn check_state(task: TaskName, what: &'static str, values: &[f64], expected: usize) -> Result<(), StepError> {
    if values.len() != expected {
        return Err(StepError::StateLength { task, what, expected, found: values.len() });
    }
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(StepError::StateNotFinite { what, index, value });
    }
    Ok(())
}

/// Hopper: every value of concat(qpos, qvel)[2:] in (-100, 100), z > 0.7,
/// |angle| < 0.2.
fn hopper_healthy(qpos: &[f64], qvel: &[f64]) -> bool {
    let state_ok = qpos[2..].iter().chain(qvel).all(|&v| -100.0 < v && v < 100.0);
    let (z, angle) = (qpos[1], qpos[2]);
    state_ok && z > 0.7 && -0.2 < angle && angle < 0.2
}

/// Walker2d: 0.8 < z < 2.0 and -1 < angle < 1.
fn walker_healthy(qpos: &[f64]) -> bool {
    let (z, angle) = (qpos[1], qpos[2]);
    0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
}

/// x of the centre of mass: sum(body_mass * xipos) / sum(body_mass).
fn mass_center_x(data: &Data) -> f64 {
    let mass = data.model().body_mass();
    let xipos = data.xipos();
    let weighted: f64 = mass.iter().zip(xipos.chunks_exact(3)).map(|(m, p)| m * p[0]).sum();
    weighted / numpy_sum(mass)
}

/// `np.sum(np.square(values))` in numpy's summation order.
fn numpy_sum_squares(values: &[f64]) -> f64 {
    let mut squares = [0.0f64; 64];
    if values.len() <= squares.len() {
        for (s, v) in squares.iter_mut().zip(values) {
            *s = v * v;
        }
        numpy_sum(&squares[..values.len()])
    } else {
        numpy_sum(&values.iter().map(|v| v * v).collect::<Vec<_>>())
    }
}

/// numpy's `add.reduce` of a contiguous float64 array: pairwise summation,
/// with eight interleaved partial sums per block of up to 128 values.
/// Matching it keeps rewards bit-identical to Gym's.
fn numpy_sum(values: &[f64]) -> f64 {
    pairwise_sum(values)
}

fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        return a.iter().fold(0.0, |acc, v| acc + v);
    }
    if n <= 128 {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let blocks = n - n % 8;
        for chunk in a[8..blocks].chunks_exact(8) {
            for (acc, v) in r.iter_mut().zip(chunk) {
                *acc += v;
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for v in &a[blocks..] {
            res += v;
        }
        return res;
    }
    let half = (n / 2) - (n / 2) % 8;
    pairwise_sum(&a[..half]) + pairwise_sum(&a[half..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_unknown_names_list_the_choices() {
        for name in TaskName::ALL {
            assert_eq!(name.id().parse::<TaskName>(), Ok(name));
        }
        let err = "Ant-v3".parse::<TaskName>().unwrap_err().to_string();
        assert!(err.contains("Ant-v3") && err.contains("Humanoid-v3"), "{err}");
    }

    #[test]
    fn numpy_summation_order() {
        // From 8 values on, numpy keeps eight partial sums, then adds the rest.
        let a = [1e16, 1.0, -1e16, 1.0, 0.0, 0.0, 0.0, 0.0, 3.0];
        let expected = (((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))) + a[8];
        assert_eq!(numpy_sum(&a), expected);
        assert_ne!(numpy_sum(&a), a.iter().fold(0.0, |s, v| s + v), "the order matters for this input");
        assert_eq!(numpy_sum(&[]), 0.0);
        assert_eq!(numpy_sum(&[2.0, 3.0]), 5.0);
        let long: Vec<f64> = (0..300).map(f64::from).collect();
        assert_eq!(numpy_sum(&long), 44850.0);
    }
}
