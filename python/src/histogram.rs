//! `anf._anf.record_histograms`: the feature histograms of an env of one's own (the input of
//! imitated noise), recorded by `tasks::record_env_histograms` over [`PyEnv`], as
//! `anf env histogram --env ...` asks (through `python -m anf.histogram`).

use crate::actor_end::make_in;
use crate::errors::value_error;
use pyo3::prelude::*;
use std::path::PathBuf;
use tasks::RecordingPolicy;
use taskspec::PythonEnv;

/// Records `steps` env steps of the env `spec` (a `PythonEnv` as JSON, as `config.json` keeps
/// it) acting with `policy` (`random` or `zero`) and writes the histograms to `out`.
#[pyfunction]
pub fn record_histograms(
    py: Python<'_>,
    spec: &str,
    policy: &str,
    steps: u64,
    bins: usize,
    seed: u64,
    out: PathBuf,
) -> PyResult<()> {
    let env: PythonEnv = serde_json::from_str(spec).map_err(|e| value_error(format!("the env spec: {e}")))?;
    env.validate().map_err(value_error)?;
    let policy = match policy {
        "random" => RecordingPolicy::Random,
        "zero" => RecordingPolicy::Zero,
        other => return Err(value_error(format!("policy must be random or zero, got {other:?}"))),
    };
    if steps == 0 || bins == 0 {
        return Err(value_error(format!("steps and bins must be at least 1, got {steps} and {bins}")));
    }
    let mut made = make_in(py, &env).map_err(value_error)?;
    let mut act = tasks::recording_actions(policy, seed);
    let histograms =
        tasks::record_env_histograms(&mut made, policy.name(), steps, bins, seed, &mut act).map_err(value_error)?;
    histograms.save(&out).map_err(value_error)
}
