//! The experiment file: TOML, a grid of training runs (or several stages of them) and a budget.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One value of a grid or fixed setting: what a TOML value can be.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Value {
    /// `true` passes the flag, `false` leaves it out.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A number.
    Float(f64),
    /// A string (task and algorithm names, paths, modes).
    Text(String),
}

impl Value {
    /// The value as a command-line argument (`None` for a boolean, which is a bare flag).
    pub fn argument(&self) -> Option<String> {
        match self {
            Value::Bool(_) => None,
            Value::Int(i) => Some(i.to_string()),
            Value::Float(f) => Some(f.to_string()),
            Value::Text(s) => Some(s.clone()),
        }
    }

    /// The value as written in run names, reports and `--only`.
    pub fn label(&self) -> String {
        match self {
            Value::Bool(b) => b.to_string(),
            other => other.argument().unwrap_or_default(),
        }
    }
}

/// Settings by name, in the order the file gives them.
pub type Settings = toml::Table;

/// A stage as written in the file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StageFile {
    /// Unique within the experiment; names the stage's folder.
    pub name: String,
    /// Every combination of these `anf train` options is a cell (one run per seed).
    #[serde(default)]
    pub grid: Settings,
    /// `anf train` options every run of the stage gets.
    #[serde(default)]
    pub fixed: Settings,
    /// A recording stage: records feature histograms with the final policy of every run of
    /// this (earlier) stage, acting deterministically (the paper's imitated noise).
    pub record_from: Option<String>,
    /// Env steps a recording stage records (the paper: 10,000).
    pub record_steps: Option<u64>,
    /// A training stage whose runs use, as imitated noise, the histograms the named
    /// recording stage made from the run of the same task and seed.
    pub noise_histograms_from: Option<String>,
    /// Seeds 0..seeds for this stage instead of the experiment's.
    pub seeds: Option<u32>,
}

/// An experiment file (see `experiments/` for the paper's).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// The experiment's name (its folder's, by default).
    pub name: String,
    /// What it reproduces, for `anf experiment list` and the report.
    #[serde(default)]
    pub description: String,
    /// Seeds 0..seeds for every cell (the paper: 5).
    pub seeds: u32,
    /// Training steps after the random phase (the paper: 1,000,000).
    pub steps: u64,
    /// Env steps with random actions first (the paper: 25,000).
    #[serde(default = "default_random_steps")]
    pub random_steps: u64,
    /// A single stage: its grid.
    pub grid: Option<Settings>,
    /// A single stage: its fixed options.
    pub fixed: Option<Settings>,
    /// Several stages, run in order.
    #[serde(default, rename = "stage")]
    pub stages: Vec<StageFile>,
}

fn default_random_steps() -> u64 {
    25_000
}

/// An experiment file could not be read or is not well formed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FileError {
    /// The file could not be read.
    #[error("cannot read experiment file {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's message.
        message: String,
    },
    /// The file is not valid TOML of an experiment.
    #[error("experiment file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the field and line).
        message: String,
    },
    /// A field has a value that cannot work.
    #[error("experiment file {path}: {field} = {value}: {accepted}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `stage[2].grid.noise_fraction`.
        field: String,
        /// Its value as written.
        value: String,
        /// What is accepted instead.
        accepted: String,
    },
}

impl ExperimentFile {
    /// Reads and parses `path` (the structure only; [`crate::Plan::new`] checks the values).
    pub fn load(path: &Path) -> Result<ExperimentFile, FileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| FileError::Io { path: path.to_owned(), message: e.to_string() })?;
        ExperimentFile::parse(&text, path)
    }

    /// Parses the text of an experiment file; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<ExperimentFile, FileError> {
        toml::from_str(text).map_err(|e| FileError::Parse { path: path.to_owned(), message: e.to_string() })
    }

    /// The stages, the single-stage form as one stage named "main".
    pub fn stage_list(&self, path: &Path) -> Result<Vec<StageFile>, FileError> {
        let field = |field: &str, value: &str, accepted: &str| FileError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            value: value.to_owned(),
            accepted: accepted.to_owned(),
        };
        let single = self.grid.is_some() || self.fixed.is_some();
        match (single, self.stages.is_empty()) {
            (true, false) => Err(field(
                "grid",
                "(given with [[stage]])",
                "give either a top-level [grid] / [fixed] or [[stage]] sections, not both",
            )),
            (false, true) => Err(field("grid", "(missing)", "give a [grid] (and [fixed]) or [[stage]] sections")),
            (true, true) => Ok(vec![StageFile {
                name: "main".to_owned(),
                grid: self.grid.clone().unwrap_or_default(),
                fixed: self.fixed.clone().unwrap_or_default(),
                record_from: None,
                record_steps: None,
                noise_histograms_from: None,
                seeds: None,
            }]),
            (false, false) => Ok(self.stages.clone()),
        }
    }
}
