//! Where each run of an experiment stands, read from its files alone (so the local runner,
//! Slurm tasks on other nodes and `anf experiment status` agree).

use crate::plan::{Run, Work};
use serde::Serialize;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The state of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum RunState {
    /// Every evaluation point has its row and the final policy is saved (a recording: its
    /// file exists).
    Done,
    /// Started, not finished: `env_steps` of `total` taken (from `metrics.csv`), and whether
    /// a checkpoint exists to resume from.
    Partial {
        /// Env steps the newest metrics row reports.
        env_steps: u64,
        /// Env steps of the whole run.
        total: u64,
        /// `checkpoint.bin` exists.
        checkpoint: bool,
    },
    /// Nothing written yet.
    Queued,
}

/// The state of `run` in the experiment folder `dir`.
pub fn run_state(dir: &Path, run: &Run) -> RunState {
    match &run.work {
        Work::Record { .. } => {
            if dir.join(format!("{}.json", run.id)).is_file() {
                RunState::Done
            } else {
                RunState::Queued
            }
        }
        Work::Train { .. } => train_state(&dir.join(&run.id)),
    }
}

/// The state of a training run folder.
pub fn train_state(run_dir: &Path) -> RunState {
    let Ok(config) = runconfig::load(&run_dir.join("config.json")) else {
        return if run_dir.exists() {
            RunState::Partial { env_steps: 0, total: 0, checkpoint: false }
        } else {
            RunState::Queued
        };
    };
    let total = config.random_steps + config.train_steps;
    let evaluated = runconfig::evaluated_points(run_dir);
    let all_evaluated = config.evaluation_points().all(|p| evaluated.contains(&p));
    if all_evaluated && run_dir.join("final_policy.bin").is_file() {
        return RunState::Done;
    }
    RunState::Partial {
        env_steps: last_env_step(&run_dir.join("metrics.csv")).unwrap_or(0),
        total,
        checkpoint: run_dir.join("checkpoint.bin").is_file(),
    }
}

/// The env step of the newest complete row of `metrics.csv`, reading only its end.
pub fn last_env_step(path: &Path) -> Option<u64> {
    let mut file = std::fs::File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    let start = len.saturating_sub(4096);
    file.seek(SeekFrom::Start(start)).ok()?;
    let mut tail = String::new();
    file.read_to_string(&mut tail).ok()?;
    let complete = &tail[..tail.rfind('\n')? + 1];
    complete.lines().rev().find_map(|l| l.split(',').next()?.parse().ok())
}
