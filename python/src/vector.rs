//! `anf._anf.VectorEnv`: N of anf's envs stepped in Rust threads with the GIL released, with
//! gymnasium's autoreset modes.

use crate::convert::{Shape, check_finite, read_f64, rows_array};
use crate::core::{EnvCore, ObsRow, StepRefused};
use crate::env::{env_config, make_core};
use crate::errors::{closed, guard, value_error};
use crate::options::u64_arg;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyTuple};
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

/// gymnasium's `AutoresetMode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Autoreset {
    /// The step after an episode's end resets that env: its action is ignored, its reward is 0
    /// and its flags are false.
    NextStep,
    /// An env whose episode ends is reset in the same step: the step returns the new episode's
    /// first observation, and the final one separately.
    SameStep,
    /// No env is reset but by `reset(options={"reset_mask": ...})`.
    Disabled,
}

impl Autoreset {
    fn parse(name: &str) -> PyResult<Autoreset> {
        match name {
            "NextStep" => Ok(Autoreset::NextStep),
            "SameStep" => Ok(Autoreset::SameStep),
            "Disabled" => Ok(Autoreset::Disabled),
            other => Err(value_error(format!(
                "unknown autoreset mode {other:?}: use gymnasium.vector.AutoresetMode.NEXT_STEP, SAME_STEP or DISABLED"
            ))),
        }
    }
}

/// An observation's element type: f64 for plain envs, f32 for noisy ones.
trait ObsElement: numpy::Element + Copy + Default + Send + Sync + 'static {
    fn row(values: &mut [Self]) -> ObsRow<'_>;
}

impl ObsElement for f64 {
    fn row(values: &mut [f64]) -> ObsRow<'_> {
        ObsRow::F64(values)
    }
}

impl ObsElement for f32 {
    fn row(values: &mut [f32]) -> ObsRow<'_> {
        ObsRow::F32(values)
    }
}

/// What one env's step gave.
#[derive(Debug, Clone, Copy, Default)]
struct Outcome {
    reward: f64,
    terminated: bool,
    truncated: bool,
    /// SAME_STEP: the episode ended and `Slot::final_obs` holds its last observation.
    ended: bool,
}

struct Slot<T> {
    core: EnvCore,
    /// NEXT_STEP: the episode ended, so the next step resets.
    autoreset: bool,
    outcome: Outcome,
    final_obs: Vec<T>,
}

impl<T: ObsElement> Slot<T> {
    fn step(&mut self, mode: Autoreset, action: &[f64], obs: &mut [T]) -> Result<(), StepRefused> {
        self.outcome = Outcome::default();
        if mode == Autoreset::NextStep && self.autoreset {
            self.core.reset();
        } else {
            let step = self.core.step(action)?;
            let ended = step.terminated || step.truncated;
            self.outcome =
                Outcome { reward: step.reward, terminated: step.terminated, truncated: step.truncated, ended };
            if mode == Autoreset::SameStep && ended {
                self.core.write_observation(T::row(&mut self.final_obs));
                self.core.reset();
            }
        }
        self.autoreset = mode == Autoreset::NextStep && self.outcome.ended;
        self.outcome.ended &= mode == Autoreset::SameStep;
        self.core.write_observation(T::row(obs));
        Ok(())
    }
}

/// One env's part of a step: its index, slot, action and observation row.
type Work<'a, T> = (usize, ((&'a mut Slot<T>, &'a [f64]), &'a mut [T]));

/// The envs and what stepping them needs.
struct Vector<T> {
    slots: Vec<Slot<T>>,
    mode: Autoreset,
    threads: usize,
    /// Rust threads for more than one; made again in a forked child, which has none of the
    /// parent's threads.
    pool: Option<(u32, rayon::ThreadPool)>,
    obs_dim: usize,
    action_dim: usize,
    actions: Vec<f64>,
    /// The one observation buffer of `copy=False`, overwritten by every reset and step.
    reused: Option<Py<PyArray2<T>>>,
    scratch: Vec<T>,
    stepping: Duration,
}

impl<T: ObsElement> Vector<T> {
    /// Starts the env threads (in this process) if there are to be any.
    fn ensure_pool(&mut self) -> PyResult<()> {
        if self.threads < 2 {
            return Ok(());
        }
        let pid = std::process::id();
        if self.pool.as_ref().is_none_or(|(made_in, _)| *made_in != pid) {
            if let Some((_, inherited)) = self.pool.take() {
                // A forked child's copy: its threads do not exist here, and dropping it would
                // signal them through locks one of them may have held at the fork.
                std::mem::forget(inherited);
            }
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(self.threads)
                .thread_name(|i| format!("anf-env-{i}"))
                .build()
                .map_err(|e| value_error(format!("cannot start {} env threads: {e}", self.threads)))?;
            self.pool = Some((pid, pool));
        }
        Ok(())
    }

    /// The observations as a fresh array, or written into the reused one.
    fn observations<'py>(&mut self, py: Python<'py>, values: Vec<T>) -> Bound<'py, PyAny> {
        let rows = self.slots.len();
        match &self.reused {
            None => rows_array(py, values, rows, self.obs_dim).into_any(),
            Some(array) => {
                let array = array.bind(py);
                // SAFETY: the GIL is held and no Rust reference into the array exists; a Python
                // thread can only touch it when the GIL is released, which this call does not do.
                unsafe { array.as_slice_mut() }.expect("the reused buffer is contiguous").copy_from_slice(&values);
                self.scratch = values;
                array.clone().into_any()
            }
        }
    }

    fn buffer(&mut self) -> Vec<T> {
        let len = self.slots.len() * self.obs_dim;
        let mut values = if self.reused.is_some() { std::mem::take(&mut self.scratch) } else { Vec::new() };
        values.resize(len, T::default());
        values
    }

    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<Option<u64>>, mask: Vec<bool>) -> PyResult<Bound<'py, PyAny>> {
        let mut values = self.buffer();
        let d = self.obs_dim;
        py.detach(|| {
            for (((slot, seed), reset), row) in self.slots.iter_mut().zip(&seeds).zip(&mask).zip(values.chunks_mut(d)) {
                if *reset {
                    if let Some(seed) = seed {
                        slot.core.reseed(*seed);
                    }
                    slot.core.reset();
                    slot.autoreset = false;
                }
                slot.core.write_observation(T::row(row));
            }
        });
        Ok(self.observations(py, values))
    }

    fn step<'py>(&mut self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        let (n, a, d, mode) = (self.slots.len(), self.action_dim, self.obs_dim, self.mode);
        let mut values = std::mem::take(&mut self.actions);
        let read = read_f64(actions, "actions", Shape::Rows(n, a), &mut values)
            .and_then(|_| check_finite(&values, a, "actions"))
            .and_then(|()| self.check_can_step());
        self.actions = values;
        read?;
        let mut obs = self.buffer();
        let started = Instant::now();
        let per_thread = n.div_ceil(self.threads.max(1));
        let (slots, actions) = (&mut self.slots, &self.actions);
        let pool = self.pool.as_ref().map(|(_, pool)| pool);
        let result = py.detach(|| {
            let work = |(i, ((slot, action), row)): Work<'_, T>| slot.step(mode, action, row).map_err(|e| (i, e));
            match pool {
                None => slots.iter_mut().zip(actions.chunks(a)).zip(obs.chunks_mut(d)).enumerate().try_for_each(work),
                Some(pool) => pool.install(|| {
                    slots
                        .par_iter_mut()
                        .zip(actions.par_chunks(a))
                        .zip(obs.par_chunks_mut(d))
                        .enumerate()
                        .with_min_len(per_thread)
                        .try_for_each(work)
                }),
            }
        });
        self.stepping += started.elapsed();
        result.map_err(|(i, e)| value_error(format!("env {i}: {e}")))?;
        let outcomes: Vec<Outcome> = self.slots.iter().map(|s| s.outcome).collect();
        let finals = PyList::empty(py);
        for (i, slot) in self.slots.iter().enumerate().filter(|(_, s)| s.outcome.ended) {
            finals.append((i, PyArray1::from_slice(py, &slot.final_obs)))?;
        }
        let obs = self.observations(py, obs);
        let rewards = PyArray1::from_iter(py, outcomes.iter().map(|o| o.reward));
        let terminated = PyArray1::from_iter(py, outcomes.iter().map(|o| o.terminated));
        let truncated = PyArray1::from_iter(py, outcomes.iter().map(|o| o.truncated));
        (obs, rewards, terminated, truncated, finals).into_pyobject(py)
    }

    /// Refuses a step of an env that never started, and (autoreset disabled) of one whose
    /// episode ended, before any env steps.
    fn check_can_step(&self) -> PyResult<()> {
        for (i, slot) in self.slots.iter().enumerate() {
            if self.mode == Autoreset::NextStep && slot.autoreset {
                continue;
            }
            slot.core.check_can_step().map_err(|e| value_error(format!("env {i}: {e}")))?;
        }
        Ok(())
    }
}

/// What the pyclass holds: the envs with their element type.
trait Envs: Send {
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<Option<u64>>, mask: Vec<bool>) -> PyResult<Bound<'py, PyAny>>;
    fn step<'py>(&mut self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>>;
    fn seeded(&self) -> Vec<bool>;
    fn stepping(&self) -> Duration;
    fn first(&self) -> &EnvCore;
}

impl<T: ObsElement> Envs for Vector<T> {
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<Option<u64>>, mask: Vec<bool>) -> PyResult<Bound<'py, PyAny>> {
        self.ensure_pool()?;
        Vector::reset(self, py, seeds, mask)
    }

    fn step<'py>(&mut self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        self.ensure_pool()?;
        Vector::step(self, py, actions)
    }

    fn seeded(&self) -> Vec<bool> {
        self.slots.iter().map(|s| s.core.seeded()).collect()
    }

    fn stepping(&self) -> Duration {
        self.stepping
    }

    fn first(&self) -> &EnvCore {
        &self.slots[0].core
    }
}

fn vector<T: ObsElement>(
    py: Python<'_>,
    cores: Vec<EnvCore>,
    mode: Autoreset,
    threads: usize,
    copy: bool,
) -> Box<dyn Envs> {
    let (obs_dim, action_dim) = (cores[0].obs_dim(), cores[0].task_spec().action_dim);
    let rows = cores.len();
    let slots = cores
        .into_iter()
        .map(|core| Slot {
            core,
            autoreset: false,
            outcome: Outcome::default(),
            final_obs: vec![T::default(); obs_dim],
        })
        .collect();
    let reused = (!copy).then(|| PyArray2::<T>::zeros(py, [rows, obs_dim], false).unbind());
    Box::new(Vector {
        slots,
        mode,
        threads,
        pool: None,
        obs_dim,
        action_dim,
        actions: Vec::new(),
        reused,
        scratch: Vec::new(),
        stepping: Duration::ZERO,
    })
}

/// N of anf's envs (see the Python class `anf.AnfVectorEnv`).
#[pyclass(module = "anf._anf")]
pub struct VectorEnv {
    /// `None` once closed; never locked (see `Env`).
    envs: Mutex<Option<Box<dyn Envs>>>,
    num_envs: usize,
}

impl VectorEnv {
    fn envs(&mut self) -> PyResult<&mut Box<dyn Envs>> {
        let envs = self.envs.get_mut().unwrap_or_else(PoisonError::into_inner);
        envs.as_mut().ok_or_else(|| closed("the vector environment"))
    }
}

#[pymethods]
impl VectorEnv {
    #[new]
    #[pyo3(signature = (
        task, num_envs, num_threads, autoreset_mode, copy, noise_fraction, noise_mean, noise_std,
        permute_every, noise_histograms, permutation_seed, actor_id, contact_forces,
        max_episode_steps, assets
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        task: &str,
        num_envs: &Bound<'_, PyAny>,
        num_threads: &Bound<'_, PyAny>,
        autoreset_mode: &str,
        copy: bool,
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
    ) -> PyResult<VectorEnv> {
        guard(|| {
            let count = |value: &Bound<'_, PyAny>, name: &str| -> PyResult<usize> {
                match u64_arg(value, name) {
                    Ok(n @ 1..=65_536) => Ok(n as usize),
                    _ => Err(value_error(format!("{name} must be an integer in [1, 65536], got {value}"))),
                }
            };
            let (num_envs, threads) = (count(num_envs, "num_envs")?, count(num_threads, "num_threads")?);
            let mode = Autoreset::parse(autoreset_mode)?;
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
            let first = make_core(&config, assets.clone())?;
            let source = first.noise_source().clone();
            let assets = crate::options::assets(assets);
            let mut cores = vec![first];
            for _ in 1..num_envs {
                cores.push(EnvCore::new(&config, source.clone(), &assets).map_err(value_error)?);
            }
            let envs = if config.noise.plain() {
                vector::<f64>(py, cores, mode, threads, copy)
            } else {
                vector::<f32>(py, cores, mode, threads, copy)
            };
            Ok(VectorEnv { envs: Mutex::new(Some(envs)), num_envs })
        })
    }

    /// Envs stepped together.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Features of every observation.
    #[getter]
    fn obs_dim(&mut self) -> PyResult<usize> {
        Ok(self.envs()?.first().obs_dim())
    }

    /// Observations are the task's float64 features.
    #[getter]
    fn plain(&mut self) -> PyResult<bool> {
        Ok(self.envs()?.first().plain())
    }

    /// The action box's lower bounds.
    #[getter]
    fn action_low(&mut self) -> PyResult<Vec<f64>> {
        Ok(self.envs()?.first().task_spec().action_low.clone())
    }

    /// The action box's upper bounds.
    #[getter]
    fn action_high(&mut self) -> PyResult<Vec<f64>> {
        Ok(self.envs()?.first().task_spec().action_high.clone())
    }

    /// Which envs were seeded.
    #[getter]
    fn seeded(&mut self) -> PyResult<Vec<bool>> {
        Ok(self.envs()?.seeded())
    }

    /// Seconds spent stepping envs in Rust (for the benchmark's overhead figure).
    #[getter]
    fn stepping_seconds(&mut self) -> PyResult<f64> {
        Ok(self.envs()?.stepping().as_secs_f64())
    }

    /// Resets the envs of `mask`, reseeding those with a seed; returns every env's observation.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<Option<Bound<'py, PyAny>>>,
        mask: Vec<bool>,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            if seeds.len() != self.num_envs || mask.len() != self.num_envs {
                return Err(value_error(format!(
                    "{} seeds and a reset mask of {} for {} envs: give one per env",
                    seeds.len(),
                    mask.len(),
                    self.num_envs
                )));
            }
            let seeds =
                seeds.iter().map(|s| s.as_ref().map(|s| u64_arg(s, "seed")).transpose()).collect::<PyResult<_>>()?;
            self.envs()?.reset(py, seeds, mask)
        })
    }

    /// One step of every env: `(obs, rewards, terminated, truncated, finals)`, `finals` the
    /// `(index, final observation)` of each env a SAME_STEP autoreset reset.
    fn step<'py>(&mut self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyTuple>> {
        guard(|| self.envs()?.step(py, actions))
    }

    /// Frees the envs and their threads; every later call but `close` raises `ValueError`.
    fn close(&mut self) {
        *self.envs.get_mut().unwrap_or_else(PoisonError::into_inner) = None;
    }
}
