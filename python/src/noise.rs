//! `anf._anf.NoiseStreams`: anf's noise features over another library's observations, one
//! stream per env (the package's `anf.wrappers.NoisyObservation` and its vector counterpart).

use crate::convert::{Shape, read_f64, row_array, rows_array};
use crate::errors::{guard, value_error};
use crate::options::{NoiseOptions, u64_arg};
use noise::{NoiseSource, ObservationStream, actor_stream};
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::{Mutex, PoisonError};

/// `observe_all`'s events: env `i`'s observation is unchanged, after a step, after a reset.
const KEEP: u8 = 0;
const STEP: u8 = 1;
const RESET: u8 = 2;

/// One env's stream and its step count (which times PENE permutations).
struct EnvStream {
    observations: Option<ObservationStream>,
    env_steps: u64,
}

impl EnvStream {
    fn seeded(&mut self) -> PyResult<&mut ObservationStream> {
        self.observations
            .as_mut()
            .ok_or_else(|| value_error("the noise stream has no seed: reset the environment with a seed first"))
    }

    /// The current noisy observation.
    fn current(&mut self) -> PyResult<&[f32]> {
        Ok(self.seeded()?.observation())
    }

    /// Emits the observation after a reset (`reset`) or a step, as anf's noisy tasks do.
    fn emit(&mut self, source: &NoiseSource, original: &[f64], reset: bool) -> PyResult<&[f32]> {
        let env_steps = self.env_steps;
        let observations = self.seeded()?;
        if reset {
            observations.set_permutation(source.permutation_index(env_steps));
        }
        observations.emit(original.iter().map(|&v| v as f32));
        if !reset {
            self.env_steps += 1;
        }
        Ok(self.seeded()?.observation())
    }
}

struct Streams {
    source: NoiseSource,
    actor_id: u32,
    envs: Vec<EnvStream>,
    original: Vec<f64>,
}

/// Noise streams for `num_envs` envs with observations of `original_dim` features.
#[pyclass(module = "anf._anf")]
pub struct NoiseStreams {
    /// Never locked (see `Env`).
    streams: Mutex<Streams>,
}

impl NoiseStreams {
    fn streams(&mut self) -> &mut Streams {
        self.streams.get_mut().unwrap_or_else(PoisonError::into_inner)
    }

    fn index(&mut self, index: usize) -> PyResult<&mut EnvStream> {
        let envs = &mut self.streams().envs;
        let count = envs.len();
        envs.get_mut(index).ok_or_else(|| value_error(format!("env index {index} is out of range: {count} envs")))
    }
}

#[pymethods]
impl NoiseStreams {
    #[new]
    #[pyo3(signature = (
        original_dim, num_envs, noise_fraction, noise_mean, noise_std, permute_every,
        noise_histograms, permutation_seed, actor_id
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        original_dim: usize,
        num_envs: usize,
        noise_fraction: f64,
        noise_mean: Option<f64>,
        noise_std: Option<f64>,
        permute_every: Option<&Bound<'_, PyAny>>,
        noise_histograms: Option<PathBuf>,
        permutation_seed: &Bound<'_, PyAny>,
        actor_id: &Bound<'_, PyAny>,
    ) -> PyResult<NoiseStreams> {
        guard(|| {
            if original_dim == 0 || num_envs == 0 {
                return Err(value_error(format!(
                    "noise needs observations of at least one feature and at least one env, got {original_dim} features and {num_envs} envs"
                )));
            }
            let options = NoiseOptions::new(
                noise_fraction,
                noise_mean,
                noise_std,
                permute_every,
                noise_histograms,
                permutation_seed,
            )?;
            let actor_id = u32::try_from(u64_arg(actor_id, "actor_id")?)
                .map_err(|_| value_error(format!("actor_id must be below 2**32, got {actor_id}")))?;
            let envs = (0..num_envs).map(|_| EnvStream { observations: None, env_steps: 0 }).collect();
            let streams = Streams { source: options.source(original_dim, None)?, actor_id, envs, original: Vec::new() };
            Ok(NoiseStreams { streams: Mutex::new(streams) })
        })
    }

    /// Features of every noisy observation (`d_ene`).
    #[getter]
    fn noisy_dim(&mut self) -> usize {
        self.streams().source.noisy_dim()
    }

    /// Features of the observations the noise is added to (`d_og`).
    #[getter]
    fn original_dim(&mut self) -> usize {
        self.streams().source.original_dim()
    }

    /// Whether env `index` has a seeded stream.
    fn seeded(&mut self, index: usize) -> PyResult<bool> {
        Ok(self.index(index)?.observations.is_some())
    }

    /// Starts env `index`'s stream from `seed`: the stream anf's actor `actor_id` of a run with
    /// seed `seed` has.
    fn reseed(&mut self, index: usize, seed: &Bound<'_, PyAny>) -> PyResult<()> {
        let seed = u64_arg(seed, "seed")?;
        let streams = self.streams();
        let (source, stream) = (streams.source.clone(), actor_stream(seed, streams.actor_id));
        *self.index(index)? = EnvStream { observations: Some(ObservationStream::new(source, stream)), env_steps: 0 };
        Ok(())
    }

    /// The noisy observation of env `index` after a reset (`reset`) or a step.
    fn observe<'py>(
        &mut self,
        py: Python<'py>,
        index: usize,
        original: &Bound<'py, PyAny>,
        reset: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let dim = self.streams().source.original_dim();
            let mut values = std::mem::take(&mut self.streams().original);
            let read = read_f64(original, "observation", Shape::Row(dim), &mut values);
            self.streams().original = values;
            read?;
            let Streams { source, envs, original, .. } = self.streams();
            let count = envs.len();
            let env = envs
                .get_mut(index)
                .ok_or_else(|| value_error(format!("env index {index} is out of range: {count} envs")))?;
            Ok(row_array(py, env.emit(source, original, reset)?).into_any())
        })
    }

    /// The noisy observations of every env: by `events`, env `i`'s observation is its current
    /// one (0), the one after a step (1) or after a reset (2).
    fn observe_all<'py>(
        &mut self,
        py: Python<'py>,
        originals: &Bound<'py, PyAny>,
        events: Vec<u8>,
    ) -> PyResult<Bound<'py, PyAny>> {
        guard(|| {
            let streams = self.streams();
            let (n, dim, noisy) = (streams.envs.len(), streams.source.original_dim(), streams.source.noisy_dim());
            if events.len() != n {
                return Err(value_error(format!("{} events for {n} envs: give one per env", events.len())));
            }
            let mut values = std::mem::take(&mut streams.original);
            let read = read_f64(originals, "observations", Shape::Rows(n, dim), &mut values);
            streams.original = values;
            read?;
            let Streams { source, envs, original, .. } = streams;
            let mut out = Vec::with_capacity(n * noisy);
            for ((env, row), event) in envs.iter_mut().zip(original.chunks(dim)).zip(events) {
                let noisy = match event {
                    KEEP => env.current()?,
                    STEP => env.emit(source, row, false)?,
                    RESET => env.emit(source, row, true)?,
                    other => return Err(value_error(format!("unknown event {other}: 0 keep, 1 step, 2 reset"))),
                };
                out.extend_from_slice(noisy);
            }
            Ok(rows_array(py, out, n, noisy).into_any())
        })
    }
}
