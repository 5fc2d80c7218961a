//! The paper's experiments as files (`experiments/*.toml`): a grid of `anf train` runs (or
//! several stages of them, e.g. train, record histograms, train with imitated noise) and a
//! budget, expanded into runs, each with its own folder inside the experiment's folder.
//!
//! It runs them `jobs` at a time on this machine or as Slurm job arrays, and tells where each
//! stands from its files alone, so an interrupted experiment resumes where it stopped. It does
//! not train (each run is an `anf train` process) and does not report (see `report`).
//!
//! An experiment folder holds `plan.json` (the expanded runs), `experiment.toml` (the file
//! it came from), one folder per training run (`<stage>/<cell>,seed=<s>/`), one `.json` per
//! recording, `logs/` (each run's output) and, with Slurm, `slurm/`.

mod exec;
mod file;
mod plan;
mod slurm;
mod status;

pub use exec::{RunError, Runner, Started, Tick, end_with_parent};
pub use file::{ExperimentFile, FileError, Settings, StageFile, Value};
pub use plan::{Overrides, Plan, Run, Stage, TrainOptions, Work, run_dir};
pub use slurm::{SlurmError, SlurmOptions, array_script, check_time, shell_quote, submit};
pub use status::{RunState, last_env_step, run_state, train_state};

use std::path::Path;

/// `plan.json` could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum PlanFileError {
    /// A file operation failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What failed.
        message: String,
    },
    /// The folder holds another experiment's plan.
    #[error(
        "{path} holds another plan (experiment {found}, or runs that differ from this one's): choose another --out folder, or run the experiment it holds"
    )]
    Other {
        /// The plan file.
        path: std::path::PathBuf,
        /// The name in it.
        found: String,
    },
}

/// Writes `plan` (and the experiment file's text) into experiment folder `dir`. A folder that
/// already holds a plan takes this one only if every run it had is unchanged in this one (so
/// more seeds or cells extend an experiment, and nothing it holds is reinterpreted).
pub fn save_plan(dir: &Path, plan: &Plan, file_text: &str) -> Result<(), PlanFileError> {
    let path = dir.join("plan.json");
    let io = |path: &Path, e: std::io::Error| PlanFileError::Io { path: path.to_owned(), message: e.to_string() };
    if let Ok(old) = load_plan(dir) {
        let kept = old.runs().all(|r| plan.run(&r.id) == Some(r));
        if old.name != plan.name || !kept {
            return Err(PlanFileError::Other { path, found: old.name });
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let text = serde_json::to_string_pretty(plan).expect("plans serialise") + "\n";
    let partial = dir.join("plan.json.partial");
    std::fs::write(&partial, text).map_err(|e| io(&partial, e))?;
    std::fs::rename(&partial, &path).map_err(|e| io(&path, e))?;
    std::fs::write(dir.join("experiment.toml"), file_text).map_err(|e| io(&dir.join("experiment.toml"), e))
}

/// Reads the plan of experiment folder `dir`.
pub fn load_plan(dir: &Path) -> Result<Plan, PlanFileError> {
    let path = dir.join("plan.json");
    let text =
        std::fs::read_to_string(&path).map_err(|e| PlanFileError::Io { path: path.clone(), message: e.to_string() })?;
    serde_json::from_str(&text).map_err(|e| PlanFileError::Io { path, message: format!("not an experiment plan: {e}") })
}
