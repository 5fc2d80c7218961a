//! `anf._anf.Policy`: a policy file of a run, acting as anf's actors act.

use crate::convert::{Shape, read_f64, row_array, rows_array};
use crate::errors::{guard, value_error};
use crate::options::u64_arg;
use agents::Head;
use pyo3::prelude::*;
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};

/// TD3's exploration noise (a fraction of the action bound) when no run config says otherwise:
/// the paper's, and anf's default.
const DEFAULT_EXPLORATION_NOISE: f64 = 0.1;

/// The run config beside a policy file: `runs/X/final_policy.bin` or
/// `runs/X/policies/policy-N.bin` belong to `runs/X/config.json`.
fn run_config_of(path: &Path) -> PyResult<Option<runconfig::TrainConfig>> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let candidates = [Some(dir), dir.parent().filter(|_| dir.file_name().is_some_and(|n| n == "policies"))];
    for dir in candidates.into_iter().flatten() {
        let config = dir.join("config.json");
        if config.is_file() {
            return runconfig::load(&config).map(Some).map_err(value_error);
        }
    }
    Ok(None)
}

struct Acting {
    policy: agents::Policy,
    rng: Xoshiro256PlusPlus,
    obs: Vec<f64>,
    row: Vec<f32>,
}

/// A loaded policy (see the Python class `anf.Policy`).
#[pyclass(module = "anf._anf")]
pub struct Policy {
    /// Never locked (see `Env`).
    acting: Mutex<Acting>,
    policy_version: u64,
    low: Vec<f64>,
    high: Vec<f64>,
    exploration_noise: Option<f64>,
    from_run: Option<PathBuf>,
}

impl Policy {
    fn acting(&mut self) -> &mut Acting {
        self.acting.get_mut().unwrap_or_else(PoisonError::into_inner)
    }
}

#[pymethods]
impl Policy {
    /// Loads a policy file; the action box and TD3's exploration noise come from the run's
    /// `config.json` beside it when there is one, else from the file and `exploration_noise`.
    #[staticmethod]
    #[pyo3(signature = (path, exploration_noise, seed))]
    fn load(path: PathBuf, exploration_noise: Option<f64>, seed: &Bound<'_, PyAny>) -> PyResult<Policy> {
        guard(|| {
            let seed = u64_arg(seed, "seed")?;
            if let Some(noise) = exploration_noise.filter(|n| !(n.is_finite() && *n >= 0.0)) {
                return Err(value_error(format!("exploration_noise must be finite and not negative, got {noise}")));
            }
            let snapshot = params::load_policy(&path).map_err(value_error)?;
            let config = run_config_of(&path)?;
            let (low, high) = match &config {
                Some(config) => config.task.action_box(),
                None => snapshot
                    .action_offset
                    .iter()
                    .zip(&snapshot.action_scale)
                    .map(|(&offset, &scale)| {
                        (f64::from(offset) - f64::from(scale), f64::from(offset) + f64::from(scale))
                    })
                    .unzip(),
            };
            if low.len() != snapshot.action_dim as usize {
                return Err(value_error(format!(
                    "policy file {} has {} actions, its run's task {} actions: the file is not of that run",
                    path.display(),
                    snapshot.action_dim,
                    low.len()
                )));
            }
            let noise = match (exploration_noise, &config) {
                (Some(noise), _) => noise,
                (None, Some(config)) => config.agent.exploration_noise(),
                (None, None) => DEFAULT_EXPLORATION_NOISE,
            };
            let policy = params::policy_of(&snapshot, noise, &low, &high).map_err(value_error)?;
            let deterministic = matches!(policy.head(), Head::Deterministic { .. });
            Ok(Policy {
                acting: Mutex::new(Acting {
                    policy,
                    rng: Xoshiro256PlusPlus::seed_from_u64(seed),
                    obs: Vec::new(),
                    row: Vec::new(),
                }),
                policy_version: snapshot.policy_version,
                low,
                high,
                exploration_noise: deterministic.then_some(noise),
                from_run: config.is_some().then(|| path.parent().unwrap_or(Path::new(".")).to_owned()),
            })
        })
    }

    /// Features of the observations it takes.
    #[getter]
    fn obs_dim(&mut self) -> usize {
        self.acting().policy.obs_dim()
    }

    /// Values of its actions.
    #[getter]
    fn action_dim(&self) -> usize {
        self.low.len()
    }

    /// The learner's update count when the params were taken.
    #[getter]
    fn policy_version(&self) -> u64 {
        self.policy_version
    }

    /// `"gaussian"` (SAC) or `"deterministic"` (TD3).
    #[getter]
    fn head(&mut self) -> &'static str {
        match self.acting().policy.head() {
            Head::Gaussian => "gaussian",
            Head::Deterministic { .. } => "deterministic",
        }
    }

    /// TD3's exploration noise; `None` for SAC, which explores by sampling.
    #[getter]
    fn exploration_noise(&self) -> Option<f64> {
        self.exploration_noise
    }

    /// The action box's lower bounds.
    #[getter]
    fn action_low(&self) -> Vec<f64> {
        self.low.clone()
    }

    /// The action box's upper bounds.
    #[getter]
    fn action_high(&self) -> Vec<f64> {
        self.high.clone()
    }

    /// The folder of the run config it took its action box from, if any.
    #[getter]
    fn run_dir(&self) -> Option<PathBuf> {
        self.from_run.clone()
    }

    /// Restarts its exploration stream from `seed`.
    fn seed(&mut self, seed: &Bound<'_, PyAny>) -> PyResult<()> {
        let seed = u64_arg(seed, "seed")?;
        self.acting().rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        Ok(())
    }

    /// The actions for `obs`, one row (or one observation) at a time as an actor acts.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        deterministic: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let a = self.low.len();
            let acting = self.acting();
            let d = acting.policy.obs_dim();
            let mut values = std::mem::take(&mut acting.obs);
            let shape = read_f64(obs, "obs", Shape::AnyRows(d), &mut values);
            acting.obs = values;
            let shape = shape?;
            let rows = acting.obs.len() / d;
            let mut actions = Vec::with_capacity(rows * a);
            py.detach(|| {
                let Acting { policy, rng, obs, row } = acting;
                for values in obs.chunks(d) {
                    row.clear();
                    row.extend(values.iter().map(|&v| v as f32));
                    let explore = if deterministic { None } else { Some(&mut *rng) };
                    actions.extend(policy.act(row, explore));
                }
            });
            Ok(if shape.len() == 1 {
                row_array(py, &actions).into_any()
            } else {
                rows_array(py, actions, rows, a).into_any()
            })
        })
    }
}
