//! `anf._anf.run_actor`: an actor process of a run whose env is one of the user's own (a
//! gymnasium env made by `anf.envspec.make_env`). The process is anf's actor (`actor::cli`:
//! the same arguments, links, loop, noise, policy, flow control and logs as `anf-actor`); only
//! the env's `reset` and `step` are Python, behind [`PyEnv`]. The process runs no other Python,
//! so it keeps the GIL throughout.

use actor::ActorError;
use clap::Parser;
use numpy::{PyArray1, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::intern;
use pyo3::prelude::*;
use rand::Rng;
use runconfig::TrainConfig;
use tasks::{EnvState, Environment, Step, StepError, TaskSpec};
use taskspec::PythonEnv;

/// A gymnasium env as an [`Environment`]: observations are read as `f64` and checked
/// (length, finite), rewards checked, episodes truncated at the run's time limit. Every
/// episode starts with `reset(seed=...)` from the actor's reset stream, so a run's episodes
/// are the same whenever its seed is.
pub struct PyEnv {
    env: Py<PyAny>,
    spec: TaskSpec,
    obs: Vec<f64>,
    max_episode_steps: u32,
    episode_steps: u32,
    done: bool,
    /// The action space holds `float32` (most gymnasium envs) rather than `float64`.
    f32_actions: bool,
    /// A `reset` that raised or returned an observation the run cannot take: reported by the
    /// next `step`, before anything of the episode is sent.
    pending: Option<StepError>,
}

/// Makes the run's env of one's own, and checks that it is still the one the run was started
/// with (the spec in `config.json`).
pub fn make_env(config: &TrainConfig) -> Result<PyEnv, ActorError> {
    let Some(python) = config.task.python() else {
        return Err(ActorError::MakeEnv(format!(
            "this run's env is {}, one of anf's tasks: its actors are anf-actor processes, not python -m anf.actor",
            config.task.name()
        )));
    };
    Python::attach(|py| make_in(py, python)).map_err(ActorError::MakeEnv)
}

pub(crate) fn make_in(py: Python<'_>, python: &PythonEnv) -> Result<PyEnv, String> {
    let fail = |e: PyErr| {
        // The traceback goes to the process's log; the message to its `error:` line.
        e.print(py);
        e.to_string()
    };
    let envspec = py.import("anf.envspec").map_err(fail)?;
    let kwargs_json = serde_json::to_string(&python.kwargs).expect("a JSON map serialises");
    let kwargs = envspec.call_method1("parse_kwargs", (kwargs_json,)).map_err(fail)?;
    let env = envspec.call_method1("make_env", (&python.entry, kwargs)).map_err(fail)?;
    let found = envspec.call_method1("spec_of", (&env, &python.entry)).map_err(fail)?;
    let obs_dim: usize = found.getattr("obs_dim").and_then(|v| v.extract()).map_err(fail)?;
    let low: Vec<f64> = found.getattr("action_low").and_then(|v| v.extract()).map_err(fail)?;
    let high: Vec<f64> = found.getattr("action_high").and_then(|v| v.extract()).map_err(fail)?;
    if (obs_dim, &low, &high) != (python.obs_dim, &python.action_low, &python.action_high) {
        return Err(format!(
            "{} now makes an env of {obs_dim} features and actions in [{low:?}, {high:?}]; the run was started with \
             {} features and [{:?}, {:?}] (config.json): start a new run for the changed env",
            python.entry, python.obs_dim, python.action_low, python.action_high
        ));
    }
    let dtype: String = env
        .getattr("action_space")
        .and_then(|s| s.getattr("dtype"))
        .and_then(|d| d.getattr("name"))
        .and_then(|n| n.extract())
        .map_err(fail)?;
    let spec = TaskSpec {
        name: python.name.clone(),
        obs_dim,
        action_dim: low.len(),
        action_low: low,
        action_high: high,
        frame_skip: 1,
        dt: 0.0,
        nq: 0,
        nv: 0,
    };
    Ok(PyEnv {
        env: env.unbind(),
        obs: vec![0.0; spec.obs_dim],
        spec,
        max_episode_steps: python.max_episode_steps,
        episode_steps: 0,
        done: true,
        f32_actions: dtype == "float32",
        pending: None,
    })
}

impl PyEnv {
    /// The env's code raised: its traceback to the log, the message to the actor's error.
    fn failed(&self, py: Python<'_>, e: PyErr, call: &str) -> StepError {
        e.print(py);
        StepError::Failed { env: self.spec.name.clone(), message: format!("its {call}() raised {e}") }
    }

    fn refused(&self, field: &'static str, problem: String) -> StepError {
        StepError::Refused { env: self.spec.name.clone(), field, problem }
    }

    /// Copies an observation in, refusing one of another shape or not finite.
    fn read_observation(&mut self, py: Python<'_>, value: &Bound<'_, PyAny>) -> Result<(), StepError> {
        let array = match value.cast::<PyUntypedArray>() {
            Ok(array) => array.clone(),
            Err(_) => {
                let np = py.import(intern!(py, "numpy")).map_err(|e| self.failed(py, e, "numpy import"))?;
                np.call_method1(intern!(py, "asarray"), (value,))
                    .and_then(|a| a.cast_into::<PyUntypedArray>().map_err(PyErr::from))
                    .map_err(|_| self.refused("observation", format!("of type {}, not an array", type_name(value))))?
            }
        };
        if array.shape() != [self.spec.obs_dim] {
            return Err(self.refused(
                "observation",
                format!("of shape {:?}, the spec's is ({},)", array.shape(), self.spec.obs_dim),
            ));
        }
        // Read without rust-numpy's borrow tracking (a shared table it consults at each borrow,
        // a measurable share of a fast env's step).
        if let Ok(a) = array.cast::<PyArray1<f64>>() {
            // SAFETY: the GIL is held and no Python runs while the values are copied, and this
            // crate never makes a mutable view of an env's array, so nothing writes it meanwhile.
            let view = unsafe { a.as_array() };
            for (dst, &v) in self.obs.iter_mut().zip(view.iter()) {
                *dst = v;
            }
        } else if let Ok(a) = array.cast::<PyArray1<f32>>() {
            // SAFETY: as above.
            let view = unsafe { a.as_array() };
            for (dst, &v) in self.obs.iter_mut().zip(view.iter()) {
                *dst = f64::from(v);
            }
        } else {
            let values: Vec<f64> = array
                .call_method1(intern!(py, "astype"), ("float64",))
                .and_then(|a| a.call_method0(intern!(py, "tolist")))
                .and_then(|l| l.extract())
                .map_err(|_| {
                    self.refused("observation", format!("of dtype {}, not a float array", dtype_name(&array)))
                })?;
            self.obs.copy_from_slice(&values);
        }
        if let Some(index) = self.obs.iter().position(|v| !v.is_finite()) {
            return Err(self.refused("observation", format!("with feature {index} = {}", self.obs[index])));
        }
        Ok(())
    }

    fn step_in(&mut self, py: Python<'_>, action: &[f64]) -> Result<Step, StepError> {
        let env = self.env.bind(py);
        let action = if self.f32_actions {
            PyArray1::from_iter(py, action.iter().map(|&a| a as f32)).into_any()
        } else {
            PyArray1::from_slice(py, action).into_any()
        };
        let result = env.call_method1(intern!(py, "step"), (action,)).map_err(|e| self.failed(py, e, "step"))?;
        let (obs, reward, terminated, truncated, _info): (Bound<'_, PyAny>, f64, bool, bool, Bound<'_, PyAny>) =
            result.extract().map_err(|_| {
                self.refused(
                    "step's result",
                    format!(
                        "{}: gymnasium's step returns (obs, reward, terminated, truncated, info)",
                        describe(&result)
                    ),
                )
            })?;
        self.read_observation(py, &obs)?;
        if !reward.is_finite() {
            return Err(self.refused("reward", format!("{reward}")));
        }
        self.episode_steps += 1;
        // The run's time limit, whether or not the env has its own TimeLimit of the same length.
        let truncated = !terminated && (truncated || self.episode_steps >= self.max_episode_steps);
        self.done = terminated || truncated;
        Ok(Step { reward, terminated, truncated })
    }
}

fn type_name(value: &Bound<'_, PyAny>) -> String {
    value.get_type().name().map_or_else(|_| "?".to_owned(), |n| n.to_string())
}

fn dtype_name(array: &Bound<'_, PyUntypedArray>) -> String {
    array.dtype().to_string()
}

fn describe(value: &Bound<'_, PyAny>) -> String {
    let text = value.repr().map_or_else(|_| type_name(value), |r| r.to_string());
    if text.len() > 120 { format!("{}...", &text[..text.floor_char_boundary(120)]) } else { text }
}

impl Environment for PyEnv {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn reset(&mut self, rng: &mut dyn Rng) -> &[f64] {
        let seed = rng.next_u32();
        self.episode_steps = 0;
        self.done = false;
        self.pending = Python::attach(|py| {
            let env = self.env.bind(py);
            let kwargs = pyo3::types::PyDict::new(py);
            kwargs.set_item(intern!(py, "seed"), seed).map_err(|e| self.failed(py, e, "reset"))?;
            let result =
                env.call_method(intern!(py, "reset"), (), Some(&kwargs)).map_err(|e| self.failed(py, e, "reset"))?;
            let (obs, _info): (Bound<'_, PyAny>, Bound<'_, PyAny>) = result.extract().map_err(|_| {
                self.refused("reset's result", format!("{}: gymnasium's reset returns (obs, info)", describe(&result)))
            })?;
            self.read_observation(py, &obs)
        })
        .err();
        &self.obs
    }

    fn set_state(&mut self, _qpos: &[f64], _qvel: &[f64]) -> Result<&[f64], StepError> {
        Err(StepError::Failed {
            env: self.spec.name.clone(),
            message: "an env of one's own has no positions and velocities to set".to_owned(),
        })
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, StepError> {
        if let Some(pending) = self.pending.take() {
            self.done = true;
            return Err(pending);
        }
        if self.done {
            return Err(StepError::EpisodeOver);
        }
        if action.len() != self.spec.action_dim {
            return Err(StepError::Failed {
                env: self.spec.name.clone(),
                message: format!("takes {} action values, got {}", self.spec.action_dim, action.len()),
            });
        }
        let result = Python::attach(|py| self.step_in(py, action));
        if result.is_err() {
            self.done = true;
        }
        result
    }

    fn state(&self) -> EnvState {
        // Only what is known without the env's internals; never restored (`saves_state`).
        EnvState {
            time: 0.0,
            qpos: Vec::new(),
            qvel: Vec::new(),
            qacc_warmstart: Vec::new(),
            xipos: Vec::new(),
            obs: self.obs.clone(),
            episode_steps: self.episode_steps,
            done: self.done,
        }
    }

    fn restore(&mut self, _state: &EnvState) -> Result<(), StepError> {
        Err(StepError::Failed {
            env: self.spec.name.clone(),
            message: "an env of one's own cannot be restored to a saved state".to_owned(),
        })
    }

    fn saves_state(&self) -> bool {
        false
    }
}

/// Runs one actor process of a run on an env of one's own, with `anf-actor`'s arguments
/// (`argv` without the program name); returns its exit status (2 for arguments it cannot
/// take, after printing clap's message, as `anf-actor` does). The env is made in this process
/// from the run's `config.json`.
#[pyfunction]
pub fn run_actor(argv: Vec<String>) -> u8 {
    let parsed = actor::cli::ActorArgs::try_parse_from(std::iter::once("python -m anf.actor".to_owned()).chain(argv));
    match parsed {
        // The GIL stays held: this process runs no other Python, and taking it back for every
        // reset and step cost a measurable share of a fast env's rate.
        Ok(args) => actor::cli::run(&args, make_env),
        Err(e) => {
            // --help and --version print to stdout and exit 0, usage errors to stderr with 2.
            let _ = e.print();
            u8::try_from(e.exit_code()).unwrap_or(2)
        }
    }
}
