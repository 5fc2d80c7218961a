//! A run folder: `config.json`, `metrics.csv`, `eval.csv`,
//! `connectivity.csv`. Rows are flushed as they are written, so a killed run
//! keeps everything it logged.

use crate::config::TrainConfig;
use serde::Serialize;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A run folder could not be created or written.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// The folder already holds a run.
    #[error("run folder {0} already holds a run (config.json exists): choose another --run-dir or remove it")]
    Exists(PathBuf),
    /// A file operation failed.
    #[error("run folder {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A CSV row could not be written.
    #[error("run folder {path}: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// The writer's error.
        source: csv::Error,
    },
}

/// One averaged block of update metrics.
#[derive(Debug, Clone, Serialize)]
pub struct MetricsRow {
    /// Env steps so far (random phase included).
    pub env_step: u64,
    /// Updates so far.
    pub update: u64,
    /// Mean of `qf1_loss` over the block.
    pub qf1_loss: f64,
    /// Mean of `qf2_loss`.
    pub qf2_loss: f64,
    /// Mean of the Q1 values.
    pub qf1_mean: f64,
    /// Mean of the Q2 values.
    pub qf2_mean: f64,
    /// Mean actor loss over the updates that stepped the actor.
    pub actor_loss: f64,
    /// SAC's temperature at the end of the block (empty for TD3).
    pub alpha: Option<f64>,
    /// SAC's mean log pi (empty for TD3).
    pub log_prob: Option<f64>,
    /// Updates per second over the block (wall clock, env steps included).
    pub updates_per_second: f64,
}

/// One evaluation: the mean and every episode's return.
#[derive(Debug, Clone)]
pub struct EvalRow {
    /// Training steps done (0 = before training).
    pub train_step: u64,
    /// Env steps so far.
    pub env_step: u64,
    /// Updates so far.
    pub update: u64,
    /// Episode returns.
    pub returns: Vec<f64>,
}

/// Connectivity of one network's input layer at one moment.
#[derive(Debug, Clone, Serialize)]
pub struct ConnectivityRow<'a> {
    /// Env steps so far.
    pub env_step: u64,
    /// Updates so far.
    pub update: u64,
    /// "actor", "critic1", "critic2".
    pub network: &'a str,
    /// Layer index (0 = input layer).
    pub layer: usize,
    /// Mean connections per original feature (critics: and per action input).
    pub mean_original: f64,
    /// Mean connections per noise feature.
    pub mean_noise: f64,
    /// Connections of every input neuron, space-separated.
    pub per_input: String,
}

/// An open run folder.
pub struct RunDir {
    dir: PathBuf,
    metrics: csv::Writer<File>,
    eval: File,
    connectivity: csv::Writer<File>,
}

impl RunDir {
    /// Creates `dir` (and parents), writes `config.json` and opens the logs.
    /// Refuses a folder that already holds a run.
    pub fn create(dir: &Path, config: &TrainConfig) -> Result<RunDir, RunDirError> {
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| RunDirError::Io { path, source }
        };
        let config_path = dir.join("config.json");
        if config_path.exists() {
            return Err(RunDirError::Exists(dir.to_owned()));
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let text = serde_json::to_string_pretty(config).expect("configs always serialise");
        std::fs::write(&config_path, text + "\n").map_err(io(&config_path))?;
        let open = |name: &str| {
            let path = dir.join(name);
            File::create(&path).map_err(io(&path))
        };
        let metrics = csv::Writer::from_writer(open("metrics.csv")?);
        let mut eval = open("eval.csv")?;
        let header: Vec<String> = ["train_step", "env_step", "update", "mean_return"]
            .into_iter()
            .map(str::to_owned)
            .chain((0..config.eval_episodes).map(|i| format!("return_{i}")))
            .collect();
        writeln!(eval, "{}", header.join(",")).map_err(io(&dir.join("eval.csv")))?;
        let connectivity = csv::Writer::from_writer(open("connectivity.csv")?);
        Ok(RunDir { dir: dir.to_owned(), metrics, eval, connectivity })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    fn csv_error(dir: &Path, name: &str) -> impl FnOnce(csv::Error) -> RunDirError + use<> {
        let path = dir.join(name);
        move |source| RunDirError::Csv { path, source }
    }

    /// Appends a metrics row.
    pub fn metrics(&mut self, row: &MetricsRow) -> Result<(), RunDirError> {
        let err = RunDir::csv_error(&self.dir, "metrics.csv");
        self.metrics.serialize(row).and_then(|()| self.metrics.flush().map_err(csv::Error::from)).map_err(err)
    }

    /// Appends an evaluation row.
    pub fn eval(&mut self, row: &EvalRow) -> Result<(), RunDirError> {
        let mean = row.returns.iter().sum::<f64>() / row.returns.len().max(1) as f64;
        let mut fields = vec![row.train_step.to_string(), row.env_step.to_string(), row.update.to_string()];
        fields.push(mean.to_string());
        fields.extend(row.returns.iter().map(f64::to_string));
        let path = self.dir.join("eval.csv");
        writeln!(self.eval, "{}", fields.join(","))
            .and_then(|()| self.eval.flush())
            .map_err(|source| RunDirError::Io { path, source })
    }

    /// Appends connectivity rows.
    pub fn connectivity(&mut self, rows: &[ConnectivityRow<'_>]) -> Result<(), RunDirError> {
        let err = RunDir::csv_error(&self.dir, "connectivity.csv");
        rows.iter()
            .try_for_each(|row| self.connectivity.serialize(row))
            .and_then(|()| self.connectivity.flush().map_err(csv::Error::from))
            .map_err(err)
    }
}
