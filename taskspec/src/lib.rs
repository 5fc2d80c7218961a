//! What a run's environment is, without its physics: the four Gym MuJoCo v3 tasks of the
//! paper (names and Gym ids, variants ([`TaskConfig`]), dimensions, action boxes and the time
//! limit), or an env of the user's own made by a Python callable ([`PythonEnv`]: its entry
//! point and the spec the launcher read from its spaces), together [`EnvConfig`]. Configs,
//! reports and the learner need only this; the `tasks` crate adds the physics (and checks
//! these constants against the models it loads), the `python` crate steps a Python env.
//!
//! Not here: MuJoCo, Python, models, stepping.

mod python_env;

pub use python_env::{InvalidPythonEnv, PythonEnv};

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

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

    /// Gym's action box of every action component, `[low, high]` (the model's actuator
    /// `ctrlrange`, which the physics checks when it loads the model).
    pub fn action_bound(self) -> (f64, f64) {
        match self {
            TaskName::HalfCheetah | TaskName::Hopper | TaskName::Walker2d => (-1.0, 1.0),
            TaskName::Humanoid => (-0.4, 0.4),
        }
    }

    /// The lower and upper bounds of the action, one value per component.
    pub fn action_box(self) -> (Vec<f64>, Vec<f64>) {
        let ((_, actions), (low, high)) = (self.dims(), self.action_bound());
        (vec![low; actions], vec![high; actions])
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

/// A run's environment: one of anf's tasks, or an env of the user's own.
///
/// In `config.json` a task is `{"name": "HalfCheetah-v3", "contact_forces": ...}` (as before
/// envs of one's own existed) and an env of one's own `{"python": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum EnvConfig {
    /// One of the four MuJoCo tasks, stepped by anf's Rust actors.
    Task(TaskConfig),
    /// A gymnasium env of the user's own, stepped by Python actors.
    Python {
        /// Its entry point and spec.
        python: PythonEnv,
    },
}

impl EnvConfig {
    /// The env's name in logs, reports and the handshake: the Gym id of a task, the
    /// registered id or class name of an env of one's own.
    pub fn name(&self) -> &str {
        match self {
            EnvConfig::Task(task) => task.name.id(),
            EnvConfig::Python { python } => &python.name,
        }
    }

    /// Features of the plain observation and action components.
    pub fn dims(&self) -> (usize, usize) {
        match self {
            EnvConfig::Task(task) => task.name.dims(),
            EnvConfig::Python { python } => (python.obs_dim, python.action_low.len()),
        }
    }

    /// The lower and upper bounds of the action, one value per component.
    pub fn action_box(&self) -> (Vec<f64>, Vec<f64>) {
        match self {
            EnvConfig::Task(task) => task.name.action_box(),
            EnvConfig::Python { python } => (python.action_low.clone(), python.action_high.clone()),
        }
    }

    /// Env steps after which an episode is truncated.
    pub fn episode_steps(&self) -> u32 {
        match self {
            EnvConfig::Task(_) => EPISODE_STEPS,
            EnvConfig::Python { python } => python.max_episode_steps,
        }
    }

    /// The task, for an env anf steps itself.
    pub fn task(&self) -> Option<TaskConfig> {
        match self {
            EnvConfig::Task(task) => Some(*task),
            EnvConfig::Python { .. } => None,
        }
    }

    /// The env of one's own, if it is one.
    pub fn python(&self) -> Option<&PythonEnv> {
        match self {
            EnvConfig::Task(_) => None,
            EnvConfig::Python { python } => Some(python),
        }
    }

    /// Checks an env of one's own (a task is valid by construction).
    pub fn validate(&self) -> Result<(), InvalidPythonEnv> {
        self.python().map_or(Ok(()), PythonEnv::validate)
    }
}

impl From<TaskConfig> for EnvConfig {
    fn from(task: TaskConfig) -> EnvConfig {
        EnvConfig::Task(task)
    }
}

impl fmt::Display for EnvConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl<'de> Deserialize<'de> for EnvConfig {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        // One struct with every field, so that an unknown field or a wrong value is named (an
        // untagged enum would only say that no variant matched).
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Fields {
            name: Option<TaskName>,
            contact_forces: Option<ContactForces>,
            python: Option<PythonEnv>,
        }
        let fields = Fields::deserialize(deserializer)?;
        match (fields.name, fields.python) {
            (Some(name), None) => {
                Ok(EnvConfig::Task(TaskConfig { name, contact_forces: fields.contact_forces.unwrap_or_default() }))
            }
            (None, Some(python)) if fields.contact_forces.is_none() => Ok(EnvConfig::Python { python }),
            (None, Some(_)) => {
                Err(serde::de::Error::custom("contact_forces is a setting of Humanoid-v3, not of an env of one's own"))
            }
            (Some(_), Some(_)) => Err(serde::de::Error::custom("the task has both a name and a python env: give one")),
            (None, None) => Err(serde::de::Error::custom("the task needs a name (one of anf's tasks) or a python env")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_ones_are_refused_naming_the_choices() {
        for task in TaskName::ALL {
            assert_eq!(task.id().parse::<TaskName>().unwrap(), task);
            let json = serde_json::to_string(&task).unwrap();
            assert_eq!(json, format!("\"{}\"", task.id()));
        }
        let err = "Ant-v3".parse::<TaskName>().unwrap_err().to_string();
        assert!(err.contains("Ant-v3") && err.contains("Humanoid-v3"), "{err}");
    }

    #[test]
    fn action_boxes_have_one_bound_per_action() {
        // Gym's v3 models: every actuator's ctrlrange is [-1, 1], Humanoid's [-0.4, 0.4].
        let (low, high) = TaskName::Humanoid.action_box();
        assert_eq!((low.len(), high.len()), (17, 17));
        assert!(low.iter().all(|&l| l == -0.4) && high.iter().all(|&h| h == 0.4));
        assert_eq!(TaskName::Hopper.action_box(), (vec![-1.0; 3], vec![1.0; 3]));
    }
}
