//! Reading run folders: `config.json`, `eval.csv`, `connectivity.csv`, by column name.

use runconfig::TrainConfig;
use std::path::{Path, PathBuf};

/// A run folder could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// A file could not be read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A file's contents are not what anf writes.
    #[error("{path}, line {line}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// No run folder was found.
    #[error("no run folders (folders with config.json) or feature histogram files under {0}")]
    NoRuns(String),
    /// A feature histogram file is damaged.
    #[error(transparent)]
    Histogram(#[from] noise::HistogramError),
}

/// One evaluation row.
#[derive(Debug, Clone, PartialEq)]
pub struct Eval {
    /// Training steps done.
    pub train_step: u64,
    /// Env steps done (random phase included).
    pub env_step: u64,
    /// PENE permutation index in force.
    pub permutation: u32,
    /// Mean return of the episodes.
    pub mean_return: f64,
    /// The learner's wall-clock seconds when it reached this point (from `metrics.csv`'s
    /// clock, interpolated between its rows; `None` without one).
    pub wall_seconds: Option<f64>,
}

/// One connectivity row of an input layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Connectivity {
    /// Env steps when recorded.
    pub env_step: u64,
    /// Updates when recorded.
    pub update: u64,
    /// "actor", "critic1", "critic2".
    pub network: String,
    /// PENE permutation index in force.
    pub permutation: u32,
    /// Mean connections per original feature (critics: with the action inputs).
    pub mean_original: f64,
    /// Mean connections per noise feature (NaN without any).
    pub mean_noise: f64,
    /// Connections of every input neuron.
    pub per_input: Vec<u32>,
    /// Input positions of the original features.
    pub original_inputs: Vec<usize>,
}

/// A run folder's results.
#[derive(Debug, Clone)]
pub struct RunData {
    /// The folder.
    pub dir: PathBuf,
    /// Its config.
    pub config: TrainConfig,
    /// Its evaluations, in order.
    pub evals: Vec<Eval>,
    /// Its input-layer connectivity rows, in order.
    pub connectivity: Vec<Connectivity>,
    /// The learner binary of its first launch (`--learner-bin`: a learner of the user's own),
    /// by file name; `None`: anf's own learner.
    pub learner: Option<String>,
    /// The learner's clock at the last row of `metrics.csv` (`None` without one).
    pub clock: Option<LearnerClock>,
    /// Launches after the first (`None` without `run_state.json`: a copied folder cannot say).
    pub resumes: Option<usize>,
}

/// How far the learner's own clock went: the updates at its last `metrics.csv` row and the
/// wall seconds it had spent by then (carried across resumes by its checkpoint; the time
/// between launches not counted).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnerClock {
    /// Updates done.
    pub updates: u64,
    /// Wall-clock seconds.
    pub wall_seconds: f64,
}

impl LearnerClock {
    /// Mean updates per second over the run.
    pub fn updates_per_second(&self) -> Option<f64> {
        (self.wall_seconds > 0.0).then(|| self.updates as f64 / self.wall_seconds)
    }
}

impl RunData {
    /// Whether the run reached its last evaluation point.
    pub fn complete(&self) -> bool {
        let last = self.config.train_steps - self.config.train_steps % self.config.eval_every.max(1);
        self.evals.iter().any(|e| e.train_step == last)
    }

    /// The paper's headline metric: the mean evaluation return over the last 10% of
    /// training (evaluations at training steps of at least 0.9 x steps; the last one if
    /// none is). `None` for a run without evaluations.
    pub fn headline(&self) -> Option<f64> {
        let from = 0.9 * self.config.train_steps as f64;
        let tail: Vec<f64> = self.evals.iter().filter(|e| e.train_step as f64 >= from).map(|e| e.mean_return).collect();
        if tail.is_empty() {
            return self.evals.last().map(|e| e.mean_return);
        }
        Some(tail.iter().sum::<f64>() / tail.len() as f64)
    }
}

/// Every run folder at or under each of `inputs` (a folder with `config.json`, or one whose
/// descendants have one), sorted by path; the folders moved aside by an experiment
/// (`.incomplete-N`) are left out.
pub fn find_runs(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, LoadError> {
    let mut found = Vec::new();
    for input in inputs {
        let before = found.len();
        walk(input, &mut found).map_err(|e| LoadError::Io { path: input.clone(), message: e.to_string() })?;
        if found.len() == before {
            return Err(LoadError::NoRuns(input.display().to_string()));
        }
    }
    found.sort();
    found.dedup();
    Ok(found)
}

fn walk(dir: &Path, found: &mut Vec<PathBuf>) -> std::io::Result<()> {
    if dir.join("config.json").is_file() {
        found.push(dir.to_owned());
        return Ok(());
    }
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        let aside = path.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.contains(".incomplete-"));
        if path.is_dir() && !aside {
            walk(&path, found)?;
        }
    }
    Ok(())
}

/// Every feature histogram file (`anf env histogram`'s output, an experiment's recordings) at
/// or under `input`, sorted by path, outside run folders; other JSON files are passed over.
pub fn find_histograms(input: &Path) -> Result<Vec<(PathBuf, noise::FeatureHistograms)>, LoadError> {
    let mut files = Vec::new();
    collect_json(input, &mut files).map_err(|e| LoadError::Io { path: input.to_owned(), message: e.to_string() })?;
    files.sort();
    let mut found = Vec::new();
    for file in files {
        let bytes = std::fs::read(&file).map_err(|e| LoadError::Io { path: file.clone(), message: e.to_string() })?;
        // Only a file that says it is one must be one: a damaged recording is an error.
        if bytes.windows(HISTOGRAM_FORMAT.len()).any(|w| w == HISTOGRAM_FORMAT) {
            let histograms = noise::FeatureHistograms::load(&file)?;
            found.push((file, histograms));
        }
    }
    Ok(found)
}

/// What every histogram file holds in its `format` field.
const HISTOGRAM_FORMAT: &[u8] = b"\"anf-feature-histograms\"";

fn collect_json(path: &Path, found: &mut Vec<PathBuf>) -> std::io::Result<()> {
    if path.is_file() {
        if path.extension().is_some_and(|e| e == "json") {
            found.push(path.to_owned());
        }
        return Ok(());
    }
    if path.join("config.json").is_file() {
        return Ok(());
    }
    for entry in std::fs::read_dir(path)? {
        let path = entry?.path();
        let aside = path.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.contains(".incomplete-"));
        if !aside {
            collect_json(&path, found)?;
        }
    }
    Ok(())
}

/// Reads one run folder.
pub fn load_run(dir: &Path) -> Result<RunData, LoadError> {
    let config_path = dir.join("config.json");
    let config = runconfig::load(&config_path)
        .map_err(|e| LoadError::Io { path: config_path.clone(), message: e.to_string() })?;
    let eval_table = read_table(&dir.join("eval.csv"))?;
    let evals = eval_table
        .rows()
        .map(|row| {
            Ok(Eval {
                train_step: row.number("train_step")?,
                env_step: row.number("env_step")?,
                permutation: row.number_or("permutation", 0)?,
                mean_return: row.number("mean_return")?,
                wall_seconds: None,
            })
        })
        .collect::<Result<Vec<Eval>, LoadError>>()?;
    let (clock, last_clock) = wall_clock(&dir.join("metrics.csv"))?;
    let evals = evals.into_iter().map(|e| Eval { wall_seconds: at_env_step(&clock, e.env_step), ..e }).collect();
    let connectivity_path = dir.join("connectivity.csv");
    let connectivity = if connectivity_path.is_file() {
        read_table(&connectivity_path)?
            .rows()
            .filter(|row| row.text("layer") == Some("0"))
            .map(|row| {
                Ok(Connectivity {
                    env_step: row.number("env_step")?,
                    update: row.number("update")?,
                    network: row.text("network").unwrap_or_default().to_owned(),
                    permutation: row.number_or("permutation", 0)?,
                    mean_original: row.number("mean_original")?,
                    mean_noise: row.text("mean_noise").and_then(|v| v.parse().ok()).unwrap_or(f64::NAN),
                    per_input: row.list("per_input")?,
                    original_inputs: row.list("original_inputs").unwrap_or_default(),
                })
            })
            .collect::<Result<Vec<_>, LoadError>>()?
    } else {
        Vec::new()
    };
    let state = runconfig::RunState::load(dir)
        .map_err(|e| LoadError::Io { path: dir.join(runconfig::RUN_STATE_FILE), message: e.to_string() })?;
    let resumes = state.as_ref().map(|s| s.launches.len().saturating_sub(1));
    let learner = state
        .and_then(|s| s.launches.first().and_then(|l| l.learner_bin.clone()))
        .map(|bin| bin.file_name().map_or_else(|| bin.display().to_string(), |n| n.to_string_lossy().into_owned()));
    Ok(RunData { dir: dir.to_owned(), config, evals, connectivity, learner, clock: last_clock, resumes })
}

/// (env step, the learner's wall seconds) of `metrics.csv`'s rows.
type Clock = Vec<(u64, f64)>;

/// `metrics.csv`'s clock: (env step, the learner's wall seconds) of every row, after (0, 0) for
/// the learner's start, and the clock of its last row (if it counts updates). Empty without the
/// file or its `wall_seconds` column (runs of older versions, learners of the user's own).
fn wall_clock(path: &Path) -> Result<(Clock, Option<LearnerClock>), LoadError> {
    if !path.is_file() {
        return Ok((Vec::new(), None));
    }
    let table = read_table(path)?;
    if !table.header.iter().any(|h| h == "wall_seconds") {
        return Ok((Vec::new(), None));
    }
    let counts_updates = table.header.iter().any(|h| h == "update");
    let rows = table
        .rows()
        .map(|row| Ok((row.number("env_step")?, row.number_or("update", 0)?, row.number("wall_seconds")?)))
        .collect::<Result<Vec<(u64, u64, f64)>, LoadError>>()?;
    let last = rows
        .last()
        .filter(|_| counts_updates)
        .map(|&(_, updates, wall_seconds)| LearnerClock { updates, wall_seconds });
    Ok((std::iter::once((0, 0.0)).chain(rows.into_iter().map(|(step, _, wall)| (step, wall))).collect(), last))
}

/// The wall seconds at `env_step`, linear between the two clock rows around it (`None` past
/// the last row: no time is made up).
fn at_env_step(clock: &[(u64, f64)], env_step: u64) -> Option<f64> {
    let after = clock.iter().position(|&(step, _)| step >= env_step)?;
    let (step1, t1) = clock[after];
    if after == 0 || step1 == env_step {
        return Some(t1);
    }
    let (step0, t0) = clock[after - 1];
    Some(t0 + (t1 - t0) * (env_step - step0) as f64 / (step1 - step0) as f64)
}

/// One data row of a CSV file, with its header.
struct Row<'a> {
    path: &'a Path,
    line: usize,
    header: &'a [String],
    fields: Vec<String>,
}

impl Row<'_> {
    fn text(&self, column: &str) -> Option<&str> {
        let index = self.header.iter().position(|h| h == column)?;
        self.fields.get(index).map(String::as_str)
    }

    fn error(&self, message: String) -> LoadError {
        LoadError::Format { path: self.path.to_owned(), line: self.line, message }
    }

    fn number<T: std::str::FromStr>(&self, column: &str) -> Result<T, LoadError> {
        let text = self.text(column).ok_or_else(|| self.error(format!("no {column} column")))?;
        text.parse().map_err(|_| self.error(format!("{column} {text:?} is not a number")))
    }

    fn number_or<T: std::str::FromStr>(&self, column: &str, default: T) -> Result<T, LoadError> {
        if self.text(column).is_none() { Ok(default) } else { self.number(column) }
    }

    fn list<T: std::str::FromStr>(&self, column: &str) -> Result<Vec<T>, LoadError> {
        let text = self.text(column).ok_or_else(|| self.error(format!("no {column} column")))?;
        text.split_whitespace()
            .map(|v| v.parse().map_err(|_| self.error(format!("{column} holds {v:?}, not a number"))))
            .collect()
    }
}

/// A CSV file written by anf: a header line, no quoted commas.
struct Table {
    path: PathBuf,
    header: Vec<String>,
    /// (1-based line, fields).
    rows: Vec<(usize, Vec<String>)>,
}

impl Table {
    fn rows(&self) -> impl Iterator<Item = Row<'_>> {
        self.rows.iter().map(|(line, fields)| Row {
            path: &self.path,
            line: *line,
            header: &self.header,
            fields: fields.clone(),
        })
    }
}

/// Reads a CSV file written by anf; a half-written last line (no newline yet) is left out.
fn read_table(path: &Path) -> Result<Table, LoadError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| LoadError::Io { path: path.to_owned(), message: e.to_string() })?;
    let complete = &text[..text.rfind('\n').map_or(0, |end| end + 1)];
    let mut lines = complete.lines();
    let header = lines.next().unwrap_or_default().split(',').map(str::to_owned).collect();
    let rows = lines
        .enumerate()
        .filter(|(_, l)| !l.is_empty())
        .map(|(i, l)| (i + 2, l.split(',').map(str::to_owned).collect()))
        .collect();
    Ok(Table { path: path.to_owned(), header, rows })
}
