//! `anf._anf.Env`: one of anf's tasks, noisy or plain, for the package's `gymnasium.Env`.

use crate::convert::{Shape, read_f64, row_array};
use crate::core::{EnvConfig, EnvCore};
use crate::errors::{closed, guard, value_error};
use crate::options::{NoiseOptions, assets, optional_u64_arg, u64_arg};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::path::PathBuf;
use std::sync::{Mutex, PoisonError};
use taskspec::{ContactForces, TaskConfig, TaskName};

/// The task and noise options as the Python constructors take them.
#[allow(clippy::too_many_arguments)]
pub(crate) fn env_config(
    task: &str,
    noise_fraction: f64,
    noise_mean: Option<f64>,
    noise_std: Option<f64>,
    permute_every: Option<&Bound<'_, PyAny>>,
    noise_histograms: Option<PathBuf>,
    permutation_seed: &Bound<'_, PyAny>,
    actor_id: &Bound<'_, PyAny>,
    contact_forces: bool,
    max_episode_steps: Option<&Bound<'_, PyAny>>,
) -> PyResult<EnvConfig> {
    let name: TaskName = task.parse().map_err(value_error)?;
    let contact_forces = if contact_forces { ContactForces::Computed } else { ContactForces::GymV3Zero };
    if contact_forces == ContactForces::Computed && name != TaskName::Humanoid {
        return Err(value_error(format!(
            "contact_forces is Humanoid-v3's option; {name} has no contact-force features"
        )));
    }
    let actor_id = u32::try_from(u64_arg(actor_id, "actor_id")?)
        .map_err(|_| value_error(format!("actor_id must be below 2**32, got {actor_id}")))?;
    let time_limit =
        EnvConfig::time_limit(optional_u64_arg(max_episode_steps, "max_episode_steps")?).map_err(value_error)?;
    Ok(EnvConfig {
        task: TaskConfig { name, contact_forces },
        noise: NoiseOptions::new(
            noise_fraction,
            noise_mean,
            noise_std,
            permute_every,
            noise_histograms,
            permutation_seed,
        )?,
        actor_id,
        time_limit,
    })
}

/// Builds one env of `config`.
pub(crate) fn make_core(config: &EnvConfig, assets_dir: Option<PathBuf>) -> PyResult<EnvCore> {
    let source = config.noise.source(config.task.name.dims().0, Some(config.task.name.id()))?;
    EnvCore::new(config, source, &assets(assets_dir)).map_err(value_error)
}

/// One of anf's tasks, noisy or plain (see the Python class `anf.AnfEnv`).
#[pyclass(module = "anf._anf")]
pub struct Env {
    /// `None` once closed. The mutex is never locked (methods take `&mut self`, so
    /// [`Mutex::get_mut`] suffices); it only makes the class `Sync`, as pyo3 requires.
    core: Mutex<Option<EnvCore>>,
    action: Vec<f64>,
}

impl Env {
    fn core(&mut self) -> PyResult<&mut EnvCore> {
        let core = self.core.get_mut().unwrap_or_else(PoisonError::into_inner);
        core.as_mut().ok_or_else(|| closed("the environment"))
    }

    fn observation<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let core = self.core()?;
        Ok(if core.plain() {
            row_array(py, core.plain_observation()).into_any()
        } else {
            row_array(py, core.noisy_observation()).into_any()
        })
    }
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (
        task, noise_fraction, noise_mean, noise_std, permute_every, noise_histograms,
        permutation_seed, actor_id, contact_forces, max_episode_steps, assets
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        task: &str,
        noise_fraction: f64,
        noise_mean: Option<f64>,
        noise_std: Option<f64>,
        permute_every: Option<&Bound<'_, PyAny>>,
        noise_histograms: Option<PathBuf>,
        permutation_seed: &Bound<'_, PyAny>,
        actor_id: &Bound<'_, PyAny>,
        contact_forces: bool,
        max_episode_steps: Option<&Bound<'_, PyAny>>,
        assets: Option<PathBuf>,
    ) -> PyResult<Env> {
        guard(|| {
            let config = env_config(
                task,
                noise_fraction,
                noise_mean,
                noise_std,
                permute_every,
                noise_histograms,
                permutation_seed,
                actor_id,
                contact_forces,
                max_episode_steps,
            )?;
            Ok(Env { core: Mutex::new(Some(make_core(&config, assets)?)), action: Vec::new() })
        })
    }

    /// Features of an observation.
    #[getter]
    fn obs_dim(&mut self) -> PyResult<usize> {
        Ok(self.core()?.obs_dim())
    }

    /// Features of the task's own observation (`d_og`).
    #[getter]
    fn original_dim(&mut self) -> PyResult<usize> {
        Ok(self.core()?.task_spec().obs_dim)
    }

    /// Observations are the task's float64 features (no noise, no permutation).
    #[getter]
    fn plain(&mut self) -> PyResult<bool> {
        Ok(self.core()?.plain())
    }

    /// The action box's lower bounds.
    #[getter]
    fn action_low(&mut self) -> PyResult<Vec<f64>> {
        Ok(self.core()?.task_spec().action_low.clone())
    }

    /// The action box's upper bounds.
    #[getter]
    fn action_high(&mut self) -> PyResult<Vec<f64>> {
        Ok(self.core()?.task_spec().action_high.clone())
    }

    /// Whether `reseed` was called.
    #[getter]
    fn seeded(&mut self) -> PyResult<bool> {
        Ok(self.core()?.seeded())
    }

    /// Starts the env's streams from `seed`.
    fn reseed(&mut self, seed: &Bound<'_, PyAny>) -> PyResult<()> {
        let seed = u64_arg(seed, "seed")?;
        guard(|| {
            self.core()?.reseed(seed);
            Ok(())
        })
    }

    /// Starts an episode; returns its first observation.
    fn reset<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            self.core()?.reset();
            self.observation(py)
        })
    }

    /// Starts an episode from exact generalised positions and velocities.
    fn set_state<'py>(
        &mut self,
        py: Python<'py>,
        qpos: &Bound<'py, PyAny>,
        qvel: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let (nq, nv) = {
                let spec = self.core()?.task_spec();
                (spec.nq, spec.nv)
            };
            let (mut q, mut v) = (Vec::new(), Vec::new());
            read_f64(qpos, "qpos", Shape::Row(nq), &mut q)?;
            read_f64(qvel, "qvel", Shape::Row(nv), &mut v)?;
            self.core()?.set_state(&q, &v).map_err(value_error)?;
            self.observation(py)
        })
    }

    /// The simulation's generalised positions and velocities, as float64 arrays.
    fn state<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let (qpos, qvel) = self.core()?.qpos_qvel();
        PyTuple::new(py, [row_array(py, &qpos), row_array(py, &qvel)])
    }

    /// One env step: `(obs, reward, terminated, truncated, info)`.
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        guard(|| {
            let dim = self.core()?.task_spec().action_dim;
            let mut values = std::mem::take(&mut self.action);
            let read = read_f64(action, "action", Shape::Row(dim), &mut values);
            let step = read.and_then(|_| {
                let core = self.core()?;
                py.detach(|| core.step(&values)).map_err(value_error)
            });
            self.action = values;
            let step = step?;
            let obs = self.observation(py)?;
            (obs, step.reward, step.terminated, step.truncated, PyDict::new(py)).into_pyobject(py)
        })
    }

    /// Frees the task; every later call but `close` raises `ValueError`.
    fn close(&mut self) {
        *self.core.get_mut().unwrap_or_else(PoisonError::into_inner) = None;
    }
}
