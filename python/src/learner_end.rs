//! `anf._anf.run_learner`: a learner written in Python (PyTorch, JAX, numpy) as the learner
//! process of a run. anf's learner process runs as it always does (`learner::run_learner_with`:
//! lock, config, transports, replay with anf's noise, the replay ratio's update accounting,
//! params publication, evaluation points, logs, checkpoints, flow control); only the gradient
//! math is the user's, behind [`PyTrainer`]. The GIL is held only while the user's code runs.

use crate::errors::{type_error, value_error};
use agents::{NEXT_OBS_PASSES, OBS_PASSES, UpdateMetrics};
use learner::{LearnerError, LearnerSetup, Trainer};
use numpy::ndarray::{ArrayView1, ArrayView2, ShapeBuilder};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use params::ParamsSnapshot;
use protocol::{SnapshotLayer, wire};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList, PyTuple};
use rand::rngs::Xoshiro256PlusPlus;
use replay::{Batch, Draws, ReplayBuffer};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

/// One sampled minibatch, filled in place before every `update` (see the Python class
/// `anf.learner.Batch`). Its arrays are views of this memory, made once.
#[pyclass(module = "anf._anf")]
pub struct SampleBatch {
    batch: Batch,
    made: Draws,
    views: Option<Views>,
}

struct Views {
    obs: Py<PyTuple>,
    next_obs: Py<PyTuple>,
    action: Py<PyArray2<f32>>,
    reward: Py<PyArray1<f32>>,
    terminated: Py<PyArray1<f32>>,
}

/// A `(batch, features)` view of column-major `matrix`, kept alive by `owner`.
fn matrix_view<'py>(matrix: &nalgebra::DMatrix<f32>, owner: &Bound<'py, PyAny>) -> Bound<'py, PyArray2<f32>> {
    let (rows, cols) = matrix.shape();
    // SAFETY: `matrix` is column-major, `rows * cols` f32 from its pointer; the view reads
    // exactly that with strides (1, rows).
    let view = unsafe { ArrayView2::from_shape_ptr((rows, cols).strides((1, rows)), matrix.as_ptr()) };
    // SAFETY: the memory belongs to `owner`'s batch, which is never resized (its shape is the
    // run's), and `owner` is the array's base, so the memory outlives the array.
    unsafe { PyArray2::borrow_from_array(&view, owner.clone()) }
}

/// A view of `vector`, kept alive by `owner`.
fn vector_view<'py>(vector: &nalgebra::DVector<f32>, owner: &Bound<'py, PyAny>) -> Bound<'py, PyArray1<f32>> {
    // SAFETY: `vector` holds `len` contiguous f32 from its pointer.
    let view = unsafe { ArrayView1::from_shape_ptr(vector.len(), vector.as_ptr()) };
    // SAFETY: as in `matrix_view`.
    unsafe { PyArray1::borrow_from_array(&view, owner.clone()) }
}

impl SampleBatch {
    /// The views of the batch's memory (made at the first call) and the draws the last sample
    /// made.
    fn views<'py>(this: &Bound<'py, SampleBatch>) -> PyResult<PyRef<'py, SampleBatch>> {
        if this.borrow().views.is_none() {
            let (py, owner) = (this.py(), this.as_any());
            let views = {
                let me = this.borrow();
                let b = &me.batch;
                Views {
                    obs: PyTuple::new(py, b.obs.iter().map(|m| matrix_view(m, owner)))?.unbind(),
                    next_obs: PyTuple::new(py, b.next_obs.iter().map(|m| matrix_view(m, owner)))?.unbind(),
                    action: matrix_view(&b.actions, owner).unbind(),
                    reward: vector_view(&b.rewards, owner).unbind(),
                    terminated: vector_view(&b.terminated, owner).unbind(),
                }
            };
            this.borrow_mut().views = Some(views);
        }
        Ok(this.borrow())
    }

    /// The first `made` of `all` (`all` itself when every draw was made).
    fn draws<'py>(all: &Py<PyTuple>, made: usize, py: Python<'py>) -> Bound<'py, PyTuple> {
        let all = all.bind(py);
        if made == all.len() { all.clone() } else { all.get_slice(0, made) }
    }
}

fn views_of<'a>(me: &'a PyRef<'_, SampleBatch>) -> &'a Views {
    me.views.as_ref().expect("SampleBatch::views makes them")
}

#[pymethods]
impl SampleBatch {
    /// Noisy observations, one `(batch, obs_dim)` array per forward pass over `obs`.
    #[getter]
    fn obs<'py>(this: &Bound<'py, SampleBatch>) -> PyResult<Bound<'py, PyTuple>> {
        let me = SampleBatch::views(this)?;
        Ok(SampleBatch::draws(&views_of(&me).obs, me.made.obs, this.py()))
    }

    /// Noisy next observations, one `(batch, obs_dim)` array per forward pass over `next_obs`.
    #[getter]
    fn next_obs<'py>(this: &Bound<'py, SampleBatch>) -> PyResult<Bound<'py, PyTuple>> {
        let me = SampleBatch::views(this)?;
        Ok(SampleBatch::draws(&views_of(&me).next_obs, me.made.next_obs, this.py()))
    }

    /// Actions, `(batch, action_dim)`.
    #[getter]
    fn action<'py>(this: &Bound<'py, SampleBatch>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        Ok(views_of(&SampleBatch::views(this)?).action.bind(this.py()).clone())
    }

    /// Rewards, `(batch,)`.
    #[getter]
    fn reward<'py>(this: &Bound<'py, SampleBatch>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(views_of(&SampleBatch::views(this)?).reward.bind(this.py()).clone())
    }

    /// 1.0 where the episode terminated (no bootstrap), else 0.0, `(batch,)`.
    #[getter]
    fn terminated<'py>(this: &Bound<'py, SampleBatch>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(views_of(&SampleBatch::views(this)?).terminated.bind(this.py()).clone())
    }
}

/// The user's learner as a [`Trainer`]: `update(batch)`, `policy()`, `state()`,
/// `load_state(data)` of a Python object.
struct PyTrainer {
    obj: Py<PyAny>,
    updates: u64,
    batch_size: usize,
    obs_dim: usize,
    batch: Py<SampleBatch>,
    /// The Python exception that ended the run, raised again as it was once the run returns.
    failure: Arc<Mutex<Option<PyErr>>>,
}

/// Keeps `error` (raised again as it was once the run returns) and says what failed.
fn record_failure(slot: &Mutex<Option<PyErr>>, error: PyErr, what: &str) -> LearnerError {
    let message = format!("the learner's {what} raised {error}");
    *slot.lock().unwrap_or_else(PoisonError::into_inner) = Some(error);
    LearnerError::Trainer(message)
}

impl PyTrainer {
    fn fail(&self, error: PyErr, what: &str) -> LearnerError {
        record_failure(&self.failure, error, what)
    }
}

/// The metrics `update` may return, by their `metrics.csv` names.
const METRICS: [&str; 7] = ["qf1_loss", "qf2_loss", "qf1_mean", "qf2_mean", "actor_loss", "alpha", "log_prob"];

fn metrics_of(result: &Bound<'_, PyAny>) -> PyResult<UpdateMetrics> {
    let mut m = UpdateMetrics::default();
    if result.is_none() {
        return Ok(m);
    }
    let dict = result.cast::<PyDict>().map_err(|_| {
        type_error(format!(
            "update() must return None or a dict of floats (keys among {METRICS:?}), got {}",
            result.get_type().name().map(|n| n.to_string()).unwrap_or_default()
        ))
    })?;
    for (key, value) in dict.iter() {
        let key: String = key.extract().map_err(|_| type_error("update()'s dict must have str keys"))?;
        let value: f64 = value.extract().map_err(|_| {
            type_error(format!(
                "update()'s {key:?} must be a float, got {}",
                value.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        })?;
        match key.as_str() {
            "qf1_loss" => m.qf1_loss = value,
            "qf2_loss" => m.qf2_loss = value,
            "qf1_mean" => m.qf1_mean = value,
            "qf2_mean" => m.qf2_mean = value,
            "actor_loss" => m.actor_loss = Some(value),
            "alpha" => m.alpha = Some(value),
            "log_prob" => m.log_prob_mean = Some(value),
            other => {
                return Err(value_error(format!("update() returned {other:?}: metrics.csv takes {METRICS:?}")));
            }
        }
    }
    Ok(m)
}

/// The user's scalars since the last metrics row, as (name, sum, count) in the order first
/// logged; `None` while no learner runs in this process (one runs at a time).
static USER_SCALARS: Mutex<Option<Vec<(String, f64, u64)>>> = Mutex::new(None);

fn user_scalars() -> std::sync::MutexGuard<'static, Option<Vec<(String, f64, u64)>>> {
    USER_SCALARS.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Opens the store of the user's scalars for one learner run and closes it when dropped.
struct ScalarsOpen;

impl ScalarsOpen {
    fn new() -> ScalarsOpen {
        *user_scalars() = Some(Vec::new());
        ScalarsOpen
    }
}

impl Drop for ScalarsOpen {
    fn drop(&mut self) {
        *user_scalars() = None;
    }
}

/// Adds the user's scalars to the block of updates of the next metrics row (each column the
/// block's mean of its values). See `anf.learner.log`.
#[pyfunction]
#[pyo3(signature = (**scalars))]
pub fn log_scalars(scalars: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
    let mut parsed = Vec::new();
    for (key, value) in scalars.into_iter().flat_map(|d| d.iter()) {
        let name: String = key.extract()?;
        if !runconfig::valid_user_name(&name) {
            return Err(value_error(format!(
                "log() got a scalar named {name:?}: names are letters, digits and '_' (1 to 64 of them)"
            )));
        }
        let value: f64 = value.extract().map_err(|_| {
            type_error(format!(
                "log()'s {name} must be a number (a float, or what float() takes), got {}",
                value.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        })?;
        parsed.push((name, value));
    }
    let mut store = user_scalars();
    let store = store.as_mut().ok_or_else(|| {
        pyo3::exceptions::PyRuntimeError::new_err(
            "anf.learner.log() adds to the metrics of the learner that anf.learner.run is running in this \
             process: call it from your trainer's update()",
        )
    })?;
    for (name, value) in parsed {
        match store.iter_mut().find(|(n, ..)| *n == name) {
            Some((_, sum, count)) => {
                *sum += value;
                *count += 1;
            }
            None => store.push((name, value, 1)),
        }
    }
    Ok(())
}

/// Reads an f32 array of exactly `shape` (C order read), naming `what`.
fn f32_array(value: &Bound<'_, PyAny>, what: &str, shape: &[usize]) -> PyResult<Vec<f32>> {
    let np = value.py().import("numpy")?;
    let array = np.call_method1("asarray", (value,))?;
    let dtype_kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
    if dtype_kind != "f" {
        return Err(type_error(format!("{what} must be a float array, got dtype kind {dtype_kind:?}")));
    }
    let array = np.call_method1("ascontiguousarray", (array, "float32"))?;
    let array = array.cast_into::<numpy::PyArrayDyn<f32>>()?;
    if array.shape() != shape {
        return Err(value_error(format!(
            "{what} has shape {}, expected {}",
            shape_text(array.shape()),
            shape_text(shape)
        )));
    }
    let values: Vec<f32> = array.readonly().as_array().iter().copied().collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!("{what} holds a value that is not finite (flat index {i})")));
    }
    Ok(values)
}

/// A shape as numpy prints it: `(6, 110)`, `(3,)`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        more => format!("({})", more.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    }
}

fn item<'py>(dict: &Bound<'py, PyDict>, key: &str, layer: usize) -> PyResult<Bound<'py, PyAny>> {
    dict.get_item(key)?.ok_or_else(|| value_error(format!("policy layer {layer} has no {key:?}")))
}

/// One layer of `policy()`: `{"weight": (n_out, n_in), "bias": (n_out,)}` or, sparse,
/// `{"indices": (2, nnz) (output, input) pairs, "values": (nnz,), "shape": (n_out, n_in),
/// "bias": (n_out,)}` (torch's COO layout).
fn layer_of(value: &Bound<'_, PyAny>, k: usize, n_in: usize) -> PyResult<SnapshotLayer> {
    let dict = value.cast::<PyDict>().map_err(|_| type_error(format!("policy layer {k} must be a dict")))?;
    if let Some(weight) = dict.get_item("weight")? {
        let shape: Vec<usize> = weight.getattr("shape")?.extract()?;
        let [n_out, found_in] = shape[..] else {
            return Err(value_error(format!(
                "policy layer {k} weight has shape {}, expected (n_out, {n_in})",
                shape_text(&shape)
            )));
        };
        if found_in != n_in {
            return Err(value_error(format!(
                "policy layer {k} weight has shape {}, expected (n_out, {n_in}): its input is {}",
                shape_text(&shape),
                if k == 0 { "the noisy observation".to_owned() } else { format!("layer {}'s output", k - 1) }
            )));
        }
        let w = f32_array(&weight, &format!("policy layer {k} weight"), &[n_out, n_in])?;
        // The wire's dense layout is column-major: (j, i) at i * n_out + j.
        let mut weights = vec![0.0f32; n_out * n_in];
        for j in 0..n_out {
            for i in 0..n_in {
                weights[i * n_out + j] = w[j * n_in + i];
            }
        }
        let bias = f32_array(&item(dict, "bias", k)?, &format!("policy layer {k} bias"), &[n_out])?;
        return Ok(SnapshotLayer::Dense { n_in: n_in as u32, n_out: n_out as u32, weights, bias });
    }
    let (n_out, found_in): (usize, usize) = item(dict, "shape", k)?.extract()?;
    if found_in != n_in {
        return Err(value_error(format!("policy layer {k} shape is ({n_out}, {found_in}), expected (n_out, {n_in})")));
    }
    let indices = item(dict, "indices", k)?;
    let np = dict.py().import("numpy")?;
    let indices = np.call_method1("ascontiguousarray", (indices, "int64"))?.cast_into::<numpy::PyArrayDyn<i64>>()?;
    let shape = indices.shape().to_vec();
    let [2, nnz] = shape[..] else {
        return Err(value_error(format!(
            "policy layer {k} indices have shape {}, expected (2, nnz)",
            shape_text(&shape)
        )));
    };
    let flat: Vec<i64> = indices.readonly().as_array().iter().copied().collect();
    let values = f32_array(&item(dict, "values", k)?, &format!("policy layer {k} values"), &[nnz])?;
    let mut entries: Vec<(usize, usize, f32)> = Vec::with_capacity(nnz);
    for e in 0..nnz {
        let (out, inp) = (flat[e], flat[nnz + e]);
        if !(0..n_out as i64).contains(&out) || !(0..n_in as i64).contains(&inp) {
            return Err(value_error(format!(
                "policy layer {k} entry {e} is at ({out}, {inp}), outside its shape ({n_out}, {n_in})"
            )));
        }
        entries.push((out as usize, inp as usize, values[e]));
    }
    entries.sort_unstable_by_key(|&(o, i, _)| (o, i));
    if let Some(pair) = entries.windows(2).find(|p| (p[0].0, p[0].1) == (p[1].0, p[1].1)) {
        return Err(value_error(format!("policy layer {k} has two entries at ({}, {})", pair[0].0, pair[0].1)));
    }
    let mut row_ptr = vec![0u32; n_out + 1];
    for &(o, _, _) in &entries {
        row_ptr[o + 1] += 1;
    }
    for j in 0..n_out {
        row_ptr[j + 1] += row_ptr[j];
    }
    let bias = f32_array(&item(dict, "bias", k)?, &format!("policy layer {k} bias"), &[n_out])?;
    Ok(SnapshotLayer::Sparse {
        n_in: n_in as u32,
        n_out: n_out as u32,
        row_ptr,
        cols: entries.iter().map(|e| e.1 as u32).collect(),
        values: entries.iter().map(|e| e.2).collect(),
        bias,
    })
}

/// `policy()`'s `{"head": ..., "layers": [...]}` as params of `policy_version`.
fn snapshot_of_policy(
    value: &Bound<'_, PyAny>,
    obs_dim: usize,
    low: &[f64],
    high: &[f64],
    policy_version: u64,
) -> PyResult<ParamsSnapshot> {
    let dict = value
        .cast::<PyDict>()
        .map_err(|_| type_error("policy() must return a dict {\"head\": ..., \"layers\": [...]}"))?;
    let head: String = dict.get_item("head")?.ok_or_else(|| value_error("policy() has no \"head\""))?.extract()?;
    let head = match head.as_str() {
        "tanh_gaussian" | "sac" => wire::Head::TanhGaussian,
        "deterministic_tanh" | "td3" => wire::Head::DeterministicTanh,
        other => {
            return Err(value_error(format!(
                "policy() head {other:?} is unknown: \"tanh_gaussian\" (SAC: the last layer outputs [mean | log_std]) \
                 or \"deterministic_tanh\" (TD3)"
            )));
        }
    };
    let layers_value = dict.get_item("layers")?.ok_or_else(|| value_error("policy() has no \"layers\""))?;
    let list = layers_value.cast::<PyList>().map_err(|_| type_error("policy()'s \"layers\" must be a list"))?;
    let mut layers = Vec::with_capacity(list.len());
    let mut n_in = obs_dim;
    for (k, layer) in list.iter().enumerate() {
        let layer = layer_of(&layer, k, n_in)?;
        n_in = layer.n_out() as usize;
        layers.push(layer);
    }
    let snapshot = ParamsSnapshot {
        policy_version,
        head,
        obs_dim: obs_dim as u32,
        action_dim: low.len() as u32,
        action_scale: params::action_scale(low, high),
        action_offset: params::action_offset(low, high),
        layers,
    };
    snapshot.validate().map_err(|e| value_error(format!("policy(): {e}")))?;
    Ok(snapshot)
}

impl Trainer for PyTrainer {
    const KIND: &'static str = "python";

    fn updates(&self) -> u64 {
        self.updates
    }

    fn update(
        &mut self,
        replay: &mut ReplayBuffer,
        rng: &mut Xoshiro256PlusPlus,
        _batch: &mut Batch,
    ) -> Result<UpdateMetrics, LearnerError> {
        let wanted = Draws { obs: OBS_PASSES, next_obs: NEXT_OBS_PASSES };
        Python::attach(|py| {
            let batch = self.batch.bind(py);
            {
                let mut b = batch.borrow_mut();
                let SampleBatch { batch: inner, made, .. } = &mut *b;
                *made = replay.sample(self.batch_size, rng, inner, wanted)?;
            }
            let result = self.obj.bind(py).call_method1("update", (batch,));
            let metrics = result.and_then(|r| metrics_of(&r)).map_err(|e| self.fail(e, "update()"))?;
            self.updates += 1;
            Ok(metrics)
        })
    }

    fn snapshot(&self, low: &[f64], high: &[f64]) -> Result<ParamsSnapshot, LearnerError> {
        Python::attach(|py| {
            let policy = self.obj.bind(py).call_method0("policy");
            policy
                .and_then(|p| snapshot_of_policy(&p, self.obs_dim, low, high, self.updates))
                .map_err(|e| self.fail(e, "policy()"))
        })
    }

    fn connectivity(&self, _positions: &[usize]) -> Vec<agents::Connectivity> {
        Vec::new()
    }

    fn dynamic_topology(&self) -> bool {
        false
    }

    fn checkpoint(&self) -> Result<Vec<u8>, LearnerError> {
        Python::attach(|py| {
            let state = self.obj.bind(py).call_method0("state");
            let bytes = state
                .and_then(|s| {
                    s.cast::<PyBytes>()
                        .map(|b| b.as_bytes().to_vec())
                        .map_err(|_| type_error("state() must return bytes"))
                })
                .map_err(|e| self.fail(e, "state()"))?;
            Ok([&self.updates.to_le_bytes()[..], &bytes].concat())
        })
    }

    fn user_scalars(&mut self) -> Vec<(String, f64)> {
        let taken = user_scalars().as_mut().map(std::mem::take).unwrap_or_default();
        taken.into_iter().map(|(name, sum, count)| (name, sum / count as f64)).collect()
    }
}

/// The run's setup as the user's factory sees it.
fn setup_dict<'py>(py: Python<'py>, setup: &LearnerSetup) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("original_dim", setup.dims.original)?;
    d.set_item("obs_dim", setup.dims.noisy)?;
    d.set_item("action_dim", setup.dims.action)?;
    d.set_item("action_low", PyArray1::from_slice(py, &setup.low))?;
    d.set_item("action_high", PyArray1::from_slice(py, &setup.high))?;
    d.set_item("batch_size", setup.config.agent.batch_size)?;
    d.set_item("obs_passes", OBS_PASSES)?;
    d.set_item("next_obs_passes", NEXT_OBS_PASSES)?;
    d.set_item("seed", setup.config.seed)?;
    let json = serde_json::to_string(&setup.config).expect("configs serialise");
    d.set_item("config", py.import("json")?.call_method1("loads", (json,))?)?;
    Ok(d)
}

/// Runs the learner process of the run in `run_dir` with the learner `make_trainer(setup)`
/// returns (its `load_state(data)` is called on `--resume`). Returns the learner's summary.
#[pyfunction]
#[pyo3(signature = (run_dir, run_id, resume, make_trainer))]
pub fn run_learner<'py>(
    py: Python<'py>,
    run_dir: PathBuf,
    run_id: &str,
    resume: bool,
    make_trainer: Py<PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let run_id = protocol::RunId::new(run_id).map_err(value_error)?;
    let failure: Arc<Mutex<Option<PyErr>>> = Arc::default();
    let made_failure = failure.clone();
    let _scalars = ScalarsOpen::new();
    let result = py.detach(|| {
        learner::run_learner_with(&run_dir, &run_id, resume, |setup, saved| {
            Python::attach(|py| {
                let fail = |e: PyErr, what: &str| record_failure(&made_failure, e, what);
                let dict = setup_dict(py, setup).map_err(|e| fail(e, "setup"))?;
                let obj = make_trainer.bind(py).call1((dict,)).map_err(|e| fail(e, "factory"))?;
                let mut updates = 0;
                if let Some(saved) = saved {
                    let (count, user) = saved.split_at_checked(8).ok_or_else(|| {
                        LearnerError::Trainer("the checkpoint's trainer state is shorter than its update count".into())
                    })?;
                    updates = u64::from_le_bytes(count.try_into().expect("8 bytes"));
                    obj.call_method1("load_state", (PyBytes::new(py, user),)).map_err(|e| fail(e, "load_state()"))?;
                }
                let batch = SampleBatch {
                    batch: learner::new_batch(setup.config.agent.batch_size, setup.dims.noisy, setup.dims.action),
                    made: Draws { obs: 1, next_obs: 1 },
                    views: None,
                };
                Ok(PyTrainer {
                    obj: obj.unbind(),
                    updates,
                    batch_size: setup.config.agent.batch_size,
                    obs_dim: setup.dims.noisy,
                    batch: Py::new(py, batch).map_err(|e| fail(e, "batch"))?,
                    failure: made_failure.clone(),
                })
            })
        })
    });
    if let Some(error) = failure.lock().unwrap_or_else(PoisonError::into_inner).take() {
        return Err(error);
    }
    let report = result.map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(format!("{e}")))?;
    report.log();
    let d = PyDict::new(py);
    d.set_item("transitions", report.transitions)?;
    d.set_item("rejected", report.rejected)?;
    d.set_item("updates", report.updates)?;
    d.set_item("completed", report.completed)?;
    Ok(d)
}
