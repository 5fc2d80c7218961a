//! An env of the user's own: a gymnasium env made by a Python callable, as a run's config
//! keeps it (entry point, keyword arguments and the spec read from its spaces before the run).

use serde::{Deserialize, Serialize};

/// A gymnasium env of the user's own, with its spec as the launcher's probe read it
/// (`python -m anf.envspec`). Every process of the run derives its dimensions from this, and a
/// Python actor checks the env it makes against it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PythonEnv {
    /// `python:MODULE:CALLABLE` (`CALLABLE(**kwargs)` returns a `gymnasium.Env`) or `gym:ID`
    /// (`gymnasium.make(ID, **kwargs)`).
    pub entry: String,
    /// The keyword arguments the env is made with.
    #[serde(default)]
    pub kwargs: serde_json::Map<String, serde_json::Value>,
    /// Its name in reports: the registered id, or the env's class name.
    pub name: String,
    /// Features of one observation.
    pub obs_dim: usize,
    /// Lower bound of every action component.
    pub action_low: Vec<f64>,
    /// Upper bound of every action component.
    pub action_high: Vec<f64>,
    /// Env steps after which an episode is truncated.
    pub max_episode_steps: u32,
}

/// An env of one's own that a run cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidPythonEnv {
    /// The entry point is not of either form.
    #[error("--env {0:?}: an env of your own is python:MODULE:CALLABLE or gym:ID")]
    Entry(String),
    /// No name.
    #[error("the env of {entry:?} has an empty name")]
    Name {
        /// The entry point.
        entry: String,
    },
    /// No observation features.
    #[error("the env of {entry:?} has no observation features: anf needs a 1-D Box of at least one")]
    NoFeatures {
        /// The entry point.
        entry: String,
    },
    /// The action box is empty or its bounds differ in length.
    #[error(
        "the env of {entry:?} has {low} lower and {high} upper action bounds: anf needs a 1-D Box of at least one action"
    )]
    ActionBox {
        /// The entry point.
        entry: String,
        /// Lower bounds given.
        low: usize,
        /// Upper bounds given.
        high: usize,
    },
    /// An action bound is not finite or not below its upper bound.
    #[error(
        "action component {index} of the env of {entry:?} is [{low}, {high}]: anf's policies act in a box with finite bounds, low below high"
    )]
    ActionBound {
        /// The entry point.
        entry: String,
        /// The component.
        index: usize,
        /// Its lower bound.
        low: f64,
        /// Its upper bound.
        high: f64,
    },
    /// No time limit.
    #[error(
        "the env of {entry:?} has no time limit: wrap it in gymnasium.wrappers.TimeLimit, register it with max_episode_steps, or give --max-episode-steps"
    )]
    NoTimeLimit {
        /// The entry point.
        entry: String,
    },
}

impl PythonEnv {
    /// Checks the form of an entry point (not that it imports: the probe does that).
    pub fn check_entry(entry: &str) -> Result<(), InvalidPythonEnv> {
        let bad = || InvalidPythonEnv::Entry(entry.to_owned());
        match entry.split_once(':') {
            Some(("gym", id)) if !id.is_empty() => Ok(()),
            Some(("python", rest)) => match rest.split_once(':') {
                Some((module, callable)) if !module.is_empty() && !callable.is_empty() => Ok(()),
                _ => Err(bad()),
            },
            _ => Err(bad()),
        }
    }

    /// Checks that a run can use this env.
    pub fn validate(&self) -> Result<(), InvalidPythonEnv> {
        PythonEnv::check_entry(&self.entry)?;
        let entry = || self.entry.clone();
        if self.name.is_empty() {
            return Err(InvalidPythonEnv::Name { entry: entry() });
        }
        if self.obs_dim == 0 {
            return Err(InvalidPythonEnv::NoFeatures { entry: entry() });
        }
        let (low, high) = (self.action_low.len(), self.action_high.len());
        if low == 0 || low != high {
            return Err(InvalidPythonEnv::ActionBox { entry: entry(), low, high });
        }
        for (index, (&low, &high)) in self.action_low.iter().zip(&self.action_high).enumerate() {
            if !(low.is_finite() && high.is_finite() && low < high) {
                return Err(InvalidPythonEnv::ActionBound { entry: entry(), index, low, high });
            }
        }
        if self.max_episode_steps == 0 {
            return Err(InvalidPythonEnv::NoTimeLimit { entry: entry() });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvConfig, TaskConfig, TaskName};

    fn point_mass() -> PythonEnv {
        PythonEnv {
            entry: "python:envs.point_mass:make".into(),
            kwargs: serde_json::Map::new(),
            name: "PointMass".into(),
            obs_dim: 2,
            action_low: vec![-1.0],
            action_high: vec![1.0],
            max_episode_steps: 100,
        }
    }

    #[test]
    fn entries_of_either_form_pass_and_others_are_refused() {
        for good in ["gym:Pendulum-v1", "python:envs.point_mass:make", "python:a:b.c"] {
            assert_eq!(PythonEnv::check_entry(good), Ok(()), "{good}");
        }
        for bad in ["Pendulum-v1", "gym:", "python:mod", "python::make", "python:mod:", "torch:x:y", ""] {
            let err = PythonEnv::check_entry(bad).unwrap_err().to_string();
            assert!(err.contains("python:MODULE:CALLABLE or gym:ID"), "{bad}: {err}");
        }
    }

    #[test]
    fn a_spec_anf_cannot_use_is_refused_naming_what_is_wrong() {
        assert_eq!(point_mass().validate(), Ok(()));
        type Change = fn(&mut PythonEnv);
        let cases: [(Change, &str); 6] = [
            (|e| e.obs_dim = 0, "no observation features"),
            (|e| e.action_high.push(1.0), "1 lower and 2 upper"),
            (|e| (e.action_low, e.action_high) = (vec![], vec![]), "0 lower and 0 upper"),
            (|e| e.action_high[0] = f64::INFINITY, "component 0"),
            (|e| e.action_low[0] = 1.0, "[1, 1]"),
            (|e| e.max_episode_steps = 0, "--max-episode-steps"),
        ];
        for (change, expected) in cases {
            let mut env = point_mass();
            change(&mut env);
            let err = env.validate().unwrap_err().to_string();
            assert!(err.contains(expected), "{err}");
        }
    }

    #[test]
    fn configs_of_tasks_read_as_before_and_envs_of_ones_own_round_trip() {
        // The form config.json has had since before envs of one's own.
        let old: EnvConfig = serde_json::from_str(r#"{"name":"Hopper-v3","contact_forces":"gym-v3-zero"}"#).unwrap();
        assert_eq!(old, EnvConfig::Task(TaskConfig::new(TaskName::Hopper)));
        let short: EnvConfig = serde_json::from_str(r#"{"name":"Hopper-v3"}"#).unwrap();
        assert_eq!(short, old);
        assert_eq!(serde_json::to_string(&old).unwrap(), r#"{"name":"Hopper-v3","contact_forces":"gym-v3-zero"}"#);
        let own = EnvConfig::Python { python: point_mass() };
        let json = serde_json::to_string(&own).unwrap();
        assert!(json.starts_with(r#"{"python":{"entry":"python:envs.point_mass:make""#), "{json}");
        assert_eq!(serde_json::from_str::<EnvConfig>(&json).unwrap(), own);
        assert_eq!((own.name(), own.dims(), own.episode_steps()), ("PointMass", (2, 1), 100));
        assert_eq!(own.task(), None);
    }

    #[test]
    fn a_task_field_of_neither_or_both_kinds_is_refused_by_name() {
        let both = r#"{"name":"Hopper-v3","python":{"entry":"gym:X","name":"X","obs_dim":1,"action_low":[0],"action_high":[1],"max_episode_steps":1}}"#;
        let cases = [
            (both, "both a name and a python env"),
            ("{}", "needs a name"),
            (r#"{"name":"Hopper-v3","colour":1}"#, "unknown field `colour`"),
            (r#"{"name":"Ant-v3"}"#, "Ant-v3"),
        ];
        for (json, expected) in cases {
            let err = serde_json::from_str::<EnvConfig>(json).unwrap_err().to_string();
            assert!(err.contains(expected), "{json}: {err}");
        }
        let forces = r#"{"contact_forces":"computed","python":{"entry":"gym:X","name":"X","obs_dim":1,"action_low":[0],"action_high":[1],"max_episode_steps":1}}"#;
        let err = serde_json::from_str::<EnvConfig>(forces).unwrap_err().to_string();
        assert!(err.contains("contact_forces is a setting of Humanoid-v3"), "{err}");
    }
}
