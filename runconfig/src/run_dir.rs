//! A run folder: `config.json`, `metrics.csv`, `eval.csv`,
//! `connectivity.csv`, and the same scalars as TensorBoard event files under
//! `tensorboard/`. Rows are flushed as they are written, so a killed run
//! keeps everything it logged. The CSV files are the record: a resumed run
//! rebuilds its event files from them.

use crate::TrainConfig;
use crate::tensorboard::{EventFile, csv_scalars};
use serde::Serialize;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A run folder could not be created or written.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// The folder already holds a run with results.
    #[error("run folder {0} already holds a run with results: `anf train --resume` it, or choose another --run-dir")]
    Exists(PathBuf),
    /// The folder holds files but no run config.
    #[error(
        "run folder {dir} is not empty but holds no config.json ({found}): it is not a run to resume and \
         starting one there would overwrite those files; choose another --run-dir or empty it"
    )]
    NotEmpty {
        /// The folder.
        dir: PathBuf,
        /// What is in it.
        found: String,
    },
    /// A file operation failed.
    #[error("run folder {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The learner logged a scalar that `metrics.csv` has no column for.
    #[error(
        "metrics.csv in {dir}: the learner logged {name:?}, but the file's user columns are {columns:?} \
         (fixed by its first row): log the same names in every block, or start a new run"
    )]
    UserColumn {
        /// The run folder.
        dir: PathBuf,
        /// The scalar's name.
        name: String,
        /// The user columns the file has.
        columns: Vec<String>,
    },
    /// A scalar's name cannot be a column.
    #[error(
        "the learner logged a scalar named {0:?}: names are letters, digits and '_' (1 to 64 of them), \
         as metrics.csv columns and TensorBoard tags take them"
    )]
    UserName(String),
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
#[derive(Debug, Clone, Default, Serialize)]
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
    /// The learner's wall-clock seconds since the run started, random phase included; a
    /// resumed run goes on from its checkpoint's row, so time lost to a kill is not counted.
    pub wall_seconds: f64,
    /// Mean policy lag of the block's transitions: updates done when a
    /// transition arrived minus the policy version that chose its action
    /// (0 in a single process).
    pub policy_lag: f64,
    /// Transitions of remote actors taken in, cumulative over the run, resumes included (empty
    /// without remote actors). With remote actors only, it equals `env_step`.
    pub remote_accepted: Option<u64>,
    /// Copies of remote transitions taken in before: dropped.
    pub remote_duplicates: Option<u64>,
    /// Remote transitions past a gap: dropped, and sent again.
    pub remote_out_of_order: Option<u64>,
    /// Malformed remote transitions and batches: refused.
    pub remote_rejected: Option<u64>,
    /// Remote batches dropped by a full queue (sent again).
    pub remote_queue_full: Option<u64>,
}

impl MetricsRow {
    /// Sets the remote columns from `delivery` (`None`: the run has no remote actors).
    pub fn set_delivery(&mut self, delivery: Option<crate::Delivery>) {
        self.remote_accepted = delivery.map(|d| d.accepted);
        self.remote_duplicates = delivery.map(|d| d.duplicates);
        self.remote_out_of_order = delivery.map(|d| d.out_of_order);
        self.remote_rejected = delivery.map(|d| d.rejected);
        self.remote_queue_full = delivery.map(|d| d.queue_full);
    }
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
    /// The PENE permutation index the episodes ran with (the run's at the
    /// training step before `train_step`, the one just trained on; 0 without PENE).
    pub permutation: u32,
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
    /// The PENE permutation index in force (0 without PENE).
    pub permutation: u32,
    /// Mean connections per original feature (critics: and per action input).
    pub mean_original: f64,
    /// Mean connections per noise feature.
    pub mean_noise: f64,
    /// Existing connections of every input neuron, space-separated. A
    /// connection exists from the topology update that grew it, while its
    /// weight is still exactly 0.
    pub per_input: String,
    /// Input layer: the input positions of the task's original features
    /// under `permutation`, space-separated, in feature order (empty for
    /// hidden layers).
    pub original_inputs: String,
}

/// A CSV log that only ever holds whole lines under its header: each write is one `write_all`
/// of complete rows (the header first while the file has none), and a write that fails (a full
/// disk) is cut back to the last whole row, so neither a failure nor a resume after one leaves
/// a torn line or a file without its header.
struct CsvFile {
    path: PathBuf,
    file: File,
    /// Bytes of whole lines.
    len: u64,
}

impl CsvFile {
    fn create(path: &Path) -> Result<CsvFile, RunDirError> {
        Ok(CsvFile { path: path.to_owned(), file: create_file(path)?, len: 0 })
    }

    /// Opens an existing log to add rows, cutting a torn last line (a kill or a full disk
    /// mid-write). Returns the complete text kept.
    fn append(path: &Path) -> Result<(CsvFile, String), RunDirError> {
        let io = |source| RunDirError::Io { path: path.to_owned(), source };
        let mut text = std::fs::read_to_string(path).map_err(io)?;
        let file = append_file(path)?;
        let keep = text.rfind('\n').map_or(0, |end| end + 1);
        if keep != text.len() {
            file.set_len(keep as u64).map_err(io)?;
            text.truncate(keep);
        }
        Ok((CsvFile { path: path.to_owned(), file, len: keep as u64 }, text))
    }

    /// Writes `header` (if the file has none yet) and `lines`, each ending in a newline.
    fn write(&mut self, header: impl FnOnce() -> String, lines: &str) -> Result<(), RunDirError> {
        let mut bytes = if self.len == 0 { header() } else { String::new() };
        bytes.push_str(lines);
        if let Err(source) = self.file.write_all(bytes.as_bytes()) {
            // Best effort: the error reported is the write's.
            let _ = self.file.set_len(self.len);
            return Err(RunDirError::Io { path: self.path.clone(), source });
        }
        self.len += bytes.len() as u64;
        Ok(())
    }

    /// Writes serialisable rows under the header their field names make.
    fn write_rows<R: Serialize>(&mut self, rows: &[R]) -> Result<(), RunDirError> {
        let csv_error = |source| RunDirError::Csv { path: self.path.clone(), source };
        let to_text = |with_header: bool| -> Result<String, csv::Error> {
            let mut w = csv::WriterBuilder::new().has_headers(with_header).from_writer(Vec::new());
            rows.iter().try_for_each(|row| w.serialize(row))?;
            let bytes = w.into_inner().map_err(|e| csv::Error::from(e.into_error()))?;
            Ok(String::from_utf8(bytes).expect("csv writes the UTF-8 it is given"))
        };
        let with_header = to_text(self.len == 0).map_err(csv_error)?;
        if self.len == 0 { self.write(|| with_header, "") } else { self.write(String::new, &with_header) }
    }
}

/// `metrics.csv`: averaged update metrics, then the user's scalars of a learner of their own
/// (columns `user/<name>`, fixed by the first row; TensorBoard tags `learner/user/<name>`).
pub struct MetricsLog {
    csv: CsvFile,
    events: EventFile,
    /// `wall_seconds` of the last row when the log was opened (0 for a new log).
    resumed_wall_seconds: f64,
    /// The user's columns, without their prefix (`None` until the header is written).
    user_columns: Option<Vec<String>>,
}

/// The prefix of the user's columns in `metrics.csv`.
const USER_PREFIX: &str = "user/";

/// Whether `name` can be a user column (and a TensorBoard tag).
pub fn valid_user_name(name: &str) -> bool {
    (1..=64).contains(&name.len()) && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// `eval.csv`: one row per evaluation.
pub struct EvalLog {
    csv: CsvFile,
    episodes: u32,
    events: EventFile,
}

/// `connectivity.csv`: connections per input neuron over time.
pub struct ConnectivityLog {
    csv: CsvFile,
    events: EventFile,
}

fn create_file(path: &Path) -> Result<File, RunDirError> {
    File::create(path).map_err(|source| RunDirError::Io { path: path.to_owned(), source })
}

/// The event file of log `name` (`dir/tensorboard/name/`), emptied.
fn create_events(dir: &Path, name: &str) -> Result<EventFile, RunDirError> {
    let folder = dir.join("tensorboard").join(name);
    EventFile::create(&folder).map_err(|source| RunDirError::Io { path: folder, source })
}

/// The event file of log `name`, rebuilt from the complete rows of `csv` (a resumed run's,
/// already cut back to its checkpoint): `scalars` turns (header, row) into (step, scalars).
fn rebuild_events(
    dir: &Path,
    name: &str,
    csv: &Path,
    scalars: impl Fn(&[&str], &[&str]) -> Option<(u64, Vec<(String, f64)>)>,
) -> Result<EventFile, RunDirError> {
    let mut events = create_events(dir, name)?;
    let text = std::fs::read_to_string(csv).map_err(|source| RunDirError::Io { path: csv.to_owned(), source })?;
    let complete = &text[..text.rfind('\n').map_or(0, |end| end + 1)];
    let mut lines = complete.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        if let Some((step, values)) = scalars(&header, &fields) {
            events.write(step, &values)?;
        }
    }
    Ok(events)
}

impl EventFile {
    fn write(&mut self, step: u64, values: &[(String, f64)]) -> Result<(), RunDirError> {
        self.scalars(step, values).map_err(|source| RunDirError::Io { path: self.path().to_owned(), source })
    }
}

/// The value of column `name` of a CSV row.
fn column<'a>(header: &[&str], fields: &[&'a str], name: &str) -> Option<&'a str> {
    header.iter().position(|h| *h == name).and_then(|i| fields.get(i).copied())
}

fn metrics_scalars(header: &[&str], fields: &[&str]) -> Option<(u64, Vec<(String, f64)>)> {
    let step = column(header, fields, "env_step")?.parse().ok()?;
    Some((step, csv_scalars("learner", header, fields, |c| c != "env_step")))
}

fn eval_scalars(header: &[&str], fields: &[&str]) -> Option<(u64, Vec<(String, f64)>)> {
    let step = column(header, fields, "env_step")?.parse().ok()?;
    Some((step, csv_scalars("eval", header, fields, |c| ["mean_return", "permutation", "train_step"].contains(&c))))
}

fn connectivity_scalars(header: &[&str], fields: &[&str]) -> Option<(u64, Vec<(String, f64)>)> {
    let step = column(header, fields, "env_step")?.parse().ok()?;
    let prefix = format!("{}/layer{}", column(header, fields, "network")?, column(header, fields, "layer")?);
    Some((step, csv_scalars(&prefix, header, fields, |c| c == "mean_original" || c == "mean_noise")))
}

/// An existing log, opened to add rows after its last one.
fn append_file(path: &Path) -> Result<File, RunDirError> {
    File::options().append(true).open(path).map_err(|source| RunDirError::Io { path: path.to_owned(), source })
}

impl MetricsLog {
    /// Creates `metrics.csv` in `dir`.
    pub fn create(dir: &Path) -> Result<MetricsLog, RunDirError> {
        Ok(MetricsLog {
            csv: CsvFile::create(&dir.join("metrics.csv"))?,
            events: create_events(dir, "learner")?,
            resumed_wall_seconds: 0.0,
            user_columns: None,
        })
    }

    /// Opens the existing `metrics.csv` in `dir` (a resumed run) to add rows. A log written by
    /// a build with other columns is rewritten under this build's header first (each value kept
    /// under its column's name, a column it lacked left empty), so every row fits the header.
    pub fn append(dir: &Path) -> Result<MetricsLog, RunDirError> {
        let path = dir.join("metrics.csv");
        let (_, text) = CsvFile::append(&path)?;
        let user: Vec<String> = text
            .lines()
            .next()
            .map(|h| h.split(',').filter_map(|c| c.strip_prefix(USER_PREFIX)).map(str::to_owned).collect())
            .unwrap_or_default();
        let header = with_user_columns(metrics_header(), &user);
        if text.lines().next().is_some_and(|old| old != header) {
            let io = |source| RunDirError::Io { path: path.clone(), source };
            let partial = path.with_extension("csv.partial");
            std::fs::write(&partial, under_header(&text, &header)).map_err(io)?;
            std::fs::rename(&partial, &path).map_err(io)?;
        }
        let (csv, text) = CsvFile::append(&path)?;
        let events = rebuild_events(dir, "learner", &path, metrics_scalars)?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        // A log written before the column existed has none: its time starts again at 0.
        let resumed_wall_seconds = lines
            .next_back()
            .and_then(|row| column(&header, &row.split(',').collect::<Vec<_>>(), "wall_seconds")?.parse().ok())
            .unwrap_or(0.0);
        let user_columns = (!header.is_empty() && !header[0].is_empty()).then_some(user);
        Ok(MetricsLog { csv, events, resumed_wall_seconds, user_columns })
    }

    /// The wall-clock seconds the run had taken at the last row kept (a resumed run's clock
    /// goes on from here; 0 for a new log).
    pub fn resumed_wall_seconds(&self) -> f64 {
        self.resumed_wall_seconds
    }

    /// Appends a row, with the user's scalars of its block (`user`: empty for anf's learner). The
    /// first row fixes the user columns; a later row may leave one empty, not add one.
    pub fn write(&mut self, row: &MetricsRow, user: &[(String, f64)]) -> Result<(), RunDirError> {
        if let Some((name, _)) = user.iter().find(|(name, _)| !valid_user_name(name)) {
            return Err(RunDirError::UserName(name.clone()));
        }
        let columns = self.user_columns.get_or_insert_with(|| user.iter().map(|(name, _)| name.clone()).collect());
        if let Some((name, _)) = user.iter().find(|(name, _)| !columns.contains(name)) {
            let dir = self.csv.path.parent().unwrap_or(Path::new(".")).to_owned();
            return Err(RunDirError::UserColumn { dir, name: name.clone(), columns: columns.clone() });
        }
        let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(Vec::new());
        w.serialize(row).map_err(|source| RunDirError::Csv { path: self.csv.path.clone(), source })?;
        let bytes = w.into_inner().expect("a Vec takes every byte");
        let mut line = String::from_utf8(bytes).expect("csv writes UTF-8").trim_end().to_owned();
        for column in columns.iter() {
            line.push(',');
            if let Some((_, value)) = user.iter().find(|(name, _)| name == column) {
                line.push_str(&value.to_string());
            }
        }
        line.push('\n');
        self.csv.write(|| with_user_columns(metrics_header(), columns) + "\n", &line)?;
        let value = serde_json::to_value(row).expect("metrics rows serialise");
        let values = value
            .as_object()
            .into_iter()
            .flatten()
            .filter(|(name, _)| *name != "env_step")
            .filter_map(|(name, v)| v.as_f64().map(|v| (format!("learner/{name}"), v)))
            .chain(user.iter().map(|(name, v)| (format!("learner/{USER_PREFIX}{name}"), *v)))
            .collect::<Vec<_>>();
        self.events.write(row.env_step, &values)
    }
}

/// `header` followed by the user's columns.
fn with_user_columns(mut header: String, user: &[String]) -> String {
    for name in user {
        header.push(',');
        header.push_str(USER_PREFIX);
        header.push_str(name);
    }
    header
}

/// `metrics.csv`'s header as this build writes it, without its newline.
fn metrics_header() -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(MetricsRow::default()).expect("metrics rows serialise");
    let bytes = w.into_inner().expect("a Vec takes every byte");
    String::from_utf8(bytes).expect("csv writes UTF-8").lines().next().expect("a header line").to_owned()
}

/// The complete lines of CSV `text` under `header` instead of their own: each value goes to its
/// column's name; a column `text` lacks is left empty, one `header` lacks is dropped. (The
/// values anf writes hold no commas or quotes.)
fn under_header(text: &str, header: &str) -> String {
    let mut lines = text.lines();
    let old: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let mut out = format!("{header}\n");
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        let row: Vec<&str> = header.split(',').map(|name| column(&old, &fields, name).unwrap_or("")).collect();
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// The header of `eval.csv` with `episodes` return columns, with its newline.
fn log_header(episodes: u32) -> String {
    let header: Vec<String> = ["train_step", "env_step", "update", "permutation", "mean_return"]
        .into_iter()
        .map(str::to_owned)
        .chain((0..episodes).map(|i| format!("return_{i}")))
        .collect();
    header.join(",") + "\n"
}

/// The training steps of the complete rows of an `eval.csv` text.
fn rows_evaluated(complete: &str) -> Vec<u64> {
    complete.lines().skip(1).filter_map(|l| l.split(',').next()?.parse().ok()).collect()
}

/// The training steps that `eval.csv` in `dir` has a complete row for (none if it is missing).
pub fn evaluated_points(dir: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(dir.join("eval.csv")).unwrap_or_default();
    rows_evaluated(&text[..text.rfind('\n').map_or(0, |end| end + 1)])
}

impl EvalLog {
    /// Creates `eval.csv` in `dir` with one return column per episode.
    pub fn create(dir: &Path, episodes: u32) -> Result<EvalLog, RunDirError> {
        let mut log =
            EvalLog { csv: CsvFile::create(&dir.join("eval.csv"))?, episodes, events: create_events(dir, "eval")? };
        // The header at once: the file says what it is before the first evaluation ends.
        log.csv.write(|| log_header(episodes), "")?;
        Ok(log)
    }

    /// Opens the existing `eval.csv` in `dir` (a resumed run, `episodes` per evaluation) to add
    /// rows, with the training steps it already has a row for.
    pub fn append(dir: &Path, episodes: u32) -> Result<(EvalLog, Vec<u64>), RunDirError> {
        let path = dir.join("eval.csv");
        let (csv, text) = CsvFile::append(&path)?;
        let done = rows_evaluated(&text);
        let events = rebuild_events(dir, "eval", &path, eval_scalars)?;
        let mut log = EvalLog { csv, episodes, events };
        log.csv.write(|| log_header(episodes), "")?;
        Ok((log, done))
    }

    /// Appends a row.
    pub fn write(&mut self, row: &EvalRow) -> Result<(), RunDirError> {
        let mean = row.returns.iter().sum::<f64>() / row.returns.len().max(1) as f64;
        let mut fields = vec![
            row.train_step.to_string(),
            row.env_step.to_string(),
            row.update.to_string(),
            row.permutation.to_string(),
        ];
        fields.push(mean.to_string());
        fields.extend(row.returns.iter().map(f64::to_string));
        let episodes = self.episodes;
        self.csv.write(|| log_header(episodes), &(fields.join(",") + "\n"))?;
        let values = [
            ("eval/train_step".to_owned(), row.train_step as f64),
            ("eval/permutation".to_owned(), f64::from(row.permutation)),
            ("eval/mean_return".to_owned(), mean),
        ];
        self.events.write(row.env_step, &values)
    }
}

impl ConnectivityLog {
    /// Creates `connectivity.csv` in `dir`.
    pub fn create(dir: &Path) -> Result<ConnectivityLog, RunDirError> {
        let events = create_events(dir, "connectivity")?;
        Ok(ConnectivityLog { csv: CsvFile::create(&dir.join("connectivity.csv"))?, events })
    }

    /// Opens the existing `connectivity.csv` in `dir` (a resumed run) to add rows.
    pub fn append(dir: &Path) -> Result<ConnectivityLog, RunDirError> {
        let path = dir.join("connectivity.csv");
        let (csv, _) = CsvFile::append(&path)?;
        let events = rebuild_events(dir, "connectivity", &path, connectivity_scalars)?;
        Ok(ConnectivityLog { csv, events })
    }

    /// Appends rows.
    pub fn write(&mut self, rows: &[ConnectivityRow<'_>]) -> Result<(), RunDirError> {
        self.csv.write_rows(rows)?;
        for row in rows {
            let prefix = format!("{}/layer{}", row.network, row.layer);
            let mut values = vec![(format!("{prefix}/mean_original"), row.mean_original)];
            if row.mean_noise.is_finite() {
                values.push((format!("{prefix}/mean_noise"), row.mean_noise));
            }
            self.events.write(row.env_step, &values)?;
        }
        Ok(())
    }
}

/// The logs cut back to a checkpoint when a run resumes; every row carries the env step
/// (transitions taken in) it was written at.
const RESUMED_LOGS: [&str; 3] = ["metrics.csv", "eval.csv", "connectivity.csv"];

/// Cuts `metrics.csv`, `eval.csv` and `connectivity.csv` in `dir` back to
/// the rows of env steps `0..=env_step` (and drops a half-written last line), so
/// a run resumed from the checkpoint after transition `env_step` does not repeat the rows
/// the killed run wrote after it. By env step, not update: at a replay ratio below 1 several
/// transitions share an update count. Each file is replaced atomically. Returns the rows
/// removed.
pub fn truncate_logs_after(dir: &Path, env_step: u64) -> Result<usize, RunDirError> {
    let mut removed = 0;
    for name in RESUMED_LOGS {
        let path = dir.join(name);
        let io = |source| RunDirError::Io { path: path.clone(), source };
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(io(e)),
        };
        let complete = &text[..text.rfind('\n').map_or(0, |end| end + 1)];
        let mut lines = complete.lines();
        let header = lines.next().unwrap_or_default();
        let column = header.split(',').position(|h| h == "env_step");
        let mut kept: String = if header.is_empty() { String::new() } else { format!("{header}\n") };
        for line in lines {
            let row_step = column.and_then(|c| line.split(',').nth(c)).and_then(|v| v.parse::<u64>().ok());
            if row_step.is_some_and(|step| step <= env_step) {
                kept.push_str(line);
                kept.push('\n');
            } else {
                removed += 1;
            }
        }
        if kept.len() != text.len() {
            let partial = path.with_extension("csv.partial");
            std::fs::write(&partial, &kept).map_err(io)?;
            std::fs::rename(&partial, &path).map_err(io)?;
        }
    }
    Ok(removed)
}

/// The files of a run folder that hold results: a run folder with none of them is one whose
/// start failed (or was killed in its random phase, before any checkpoint), and starting
/// afresh there loses nothing.
fn results_in(dir: &Path) -> Vec<&'static str> {
    let has_rows = |name: &str| {
        std::fs::read_to_string(dir.join(name)).is_ok_and(|text| text.lines().nth(1).is_some_and(|l| !l.is_empty()))
    };
    let files = ["checkpoint.bin", "final_policy.bin"].into_iter().filter(|f| dir.join(f).exists());
    let logs = ["metrics.csv", "eval.csv", "connectivity.csv"].into_iter().filter(|f| has_rows(f));
    files.chain(logs).collect()
}

/// Writes `config.json` into a new run folder (creating it), refusing a folder that holds a
/// run's results or files of another kind. What a failed start left (a config, empty logs,
/// the step-0 policy, process logs) is removed first; returns those names, for a note.
pub fn create_run_dir(dir: &Path, config: &TrainConfig) -> Result<Vec<String>, RunDirError> {
    let config_path = dir.join("config.json");
    let mut removed = Vec::new();
    if config_path.exists() {
        if !results_in(dir).is_empty() {
            return Err(RunDirError::Exists(dir.to_owned()));
        }
        removed = remove_all_but_locks(dir)?;
    }
    // Results without a config (a run whose config.json was deleted, another tool's folder)
    // would be overwritten: only the locks this launch just took may be there.
    if let Ok(entries) = std::fs::read_dir(dir) {
        let mut found: Vec<String> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|name| !matches!(name.as_str(), "run.lock" | "learner.lock"))
            .collect();
        if !found.is_empty() {
            found.sort();
            return Err(RunDirError::NotEmpty { dir: dir.to_owned(), found: found.join(", ") });
        }
    }
    std::fs::create_dir_all(dir).map_err(|source| RunDirError::Io { path: dir.to_owned(), source })?;
    let text = serde_json::to_string_pretty(config).expect("configs always serialise") + "\n";
    std::fs::write(&config_path, text).map_err(|source| RunDirError::Io { path: config_path, source })?;
    Ok(removed)
}

/// Removes everything in `dir` but the locks (this launch's own); returns the names, sorted.
fn remove_all_but_locks(dir: &Path) -> Result<Vec<String>, RunDirError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| RunDirError::Io { path, source }
    };
    let mut removed = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let entry = entry.map_err(io(dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if matches!(name.as_str(), "run.lock" | "learner.lock") {
            continue;
        }
        let path = entry.path();
        if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) }.map_err(io(&path))?;
        removed.push(name);
    }
    removed.sort();
    Ok(removed)
}

/// Starts the run in `dir` over with its `config`: for a run killed before its first
/// checkpoint (the end of the random phase), which has nothing to resume from. Everything it
/// wrote is removed; returns the names, for a note.
pub fn start_over(dir: &Path, config: &TrainConfig) -> Result<Vec<String>, RunDirError> {
    let removed = remove_all_but_locks(dir)?;
    let created = create_run_dir(dir, config)?;
    debug_assert!(created.is_empty(), "the folder was emptied");
    Ok(removed)
}

/// The note that a new run replaced what a failed start left in `dir` (an event line).
pub fn failed_start_note(dir: &Path, removed: &[String]) -> serde_json::Value {
    serde_json::json!({
        "event": "note",
        "message": format!(
            "{} held a run that never produced results (a failed start); removed its files ({}) and started afresh",
            dir.display(),
            removed.join(", ")
        ),
    })
}

/// A run folder with all its logs, as one process (the single-process
/// trainer) writes them.
pub struct RunDir {
    dir: PathBuf,
    /// `metrics.csv`.
    pub metrics: MetricsLog,
    /// `eval.csv`.
    pub eval: EvalLog,
    /// `connectivity.csv`.
    pub connectivity: ConnectivityLog,
}

impl RunDir {
    /// Creates the folder with `config.json` and every log.
    pub fn create(dir: &Path, config: &TrainConfig) -> Result<RunDir, RunDirError> {
        let removed = create_run_dir(dir, config)?;
        if !removed.is_empty() {
            crate::log_event(&failed_start_note(dir, &removed));
        }
        Ok(RunDir {
            dir: dir.to_owned(),
            metrics: MetricsLog::create(dir)?,
            eval: EvalLog::create(dir, config.eval_episodes)?,
            connectivity: ConnectivityLog::create(dir)?,
        })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_support::Tmpfs;

    #[test]
    fn a_new_run_refuses_a_folder_with_files_but_no_config() {
        let dir = tempfile::tempdir().unwrap();
        let config = TrainConfig::paper(
            taskspec::TaskConfig::new(taskspec::TaskName::Hopper),
            noise::NoiseSpec::default(),
            agents::AgentConfig::paper("SAC".parse().unwrap()),
            1,
        );
        let run = dir.path().join("run");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(run.join("run.lock"), "").unwrap();
        create_run_dir(&run, &config).expect("only the launch's own lock is there");
        let other = dir.path().join("other");
        std::fs::create_dir(&other).unwrap();
        for file in ["metrics.csv", "eval.csv"] {
            std::fs::write(other.join(file), "kept\n").unwrap();
        }
        let message = create_run_dir(&other, &config).unwrap_err().to_string();
        assert!(message.contains("is not empty but holds no config.json (eval.csv, metrics.csv)"), "{message}");
        assert_eq!(std::fs::read_to_string(other.join("metrics.csv")).unwrap(), "kept\n");
        assert!(!other.join("config.json").exists());
    }

    #[test]
    fn appended_logs_keep_one_header_and_drop_a_cut_row() {
        let dir = tempfile::tempdir().unwrap();
        let row = |update| MetricsRow {
            env_step: update,
            update,
            qf1_loss: 0.0,
            qf2_loss: 0.0,
            qf1_mean: 0.0,
            qf2_mean: 0.0,
            actor_loss: 0.0,
            alpha: None,
            log_prob: None,
            updates_per_second: 0.0,
            wall_seconds: update as f64 * 2.5,
            ..MetricsRow::default()
        };
        let mut log = MetricsLog::create(dir.path()).unwrap();
        assert_eq!(log.resumed_wall_seconds(), 0.0);
        log.write(&row(1), &[]).unwrap();
        let mut log = MetricsLog::append(dir.path()).unwrap();
        assert_eq!(log.resumed_wall_seconds(), 2.5, "the clock goes on from the last row");
        log.write(&row(2), &[]).unwrap();
        let metrics = std::fs::read_to_string(dir.path().join("metrics.csv")).unwrap();
        assert_eq!(metrics.lines().count(), 3, "{metrics}");
        assert_eq!(metrics.matches("env_step").count(), 1, "{metrics}");

        let eval = |train_step| EvalRow {
            train_step,
            env_step: train_step,
            update: train_step,
            permutation: 0,
            returns: vec![1.0],
        };
        let mut log = EvalLog::create(dir.path(), 1).unwrap();
        log.write(&eval(0)).unwrap();
        log.write(&eval(5)).unwrap();
        let path = dir.path().join("eval.csv");
        std::fs::write(&path, std::fs::read_to_string(&path).unwrap() + "10,10,1").unwrap();
        let (mut log, done) = EvalLog::append(dir.path(), 1).unwrap();
        assert_eq!(done, [0, 5], "the cut row is not an evaluation");
        log.write(&eval(10)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text.lines().map(|l| l.split(',').next().unwrap()).collect::<Vec<_>>(),
            ["train_step", "0", "5", "10"]
        );
    }

    fn metrics_row(update: u64) -> MetricsRow {
        MetricsRow {
            env_step: update,
            update,
            qf1_loss: 0.5,
            qf2_loss: 0.5,
            qf1_mean: 0.0,
            qf2_mean: 0.0,
            actor_loss: 0.0,
            alpha: None,
            log_prob: None,
            updates_per_second: 0.0,
            ..MetricsRow::default()
        }
    }

    #[test]
    fn a_metrics_log_of_an_older_build_is_rewritten_under_this_builds_header_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        // A build before policy_lag and the remote columns.
        std::fs::write(&path, "env_step,update,qf1_loss,wall_seconds\n5,1,0.25,3.5\n9,2,0.125,7\n").unwrap();
        let mut log = MetricsLog::append(dir.path()).unwrap();
        assert_eq!(log.resumed_wall_seconds(), 7.0);
        let mut row = metrics_row(3);
        row.set_delivery(Some(crate::Delivery { accepted: 11, duplicates: 4, ..Default::default() }));
        log.write(&row, &[]).unwrap();
        let mut reader = csv::Reader::from_path(&path).unwrap();
        let header = reader.headers().unwrap().clone();
        assert_eq!(header.iter().collect::<Vec<_>>().join(","), metrics_header());
        let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 3);
        let get = |row: usize, name: &str| rows[row][header.iter().position(|h| h == name).unwrap()].to_owned();
        assert_eq!(
            (get(0, "env_step"), get(0, "qf1_loss"), get(0, "wall_seconds")),
            ("5".into(), "0.25".into(), "3.5".into())
        );
        assert_eq!(
            (get(1, "update"), get(1, "policy_lag"), get(1, "remote_accepted")),
            ("2".into(), "".into(), "".into())
        );
        assert_eq!(
            (get(2, "remote_accepted"), get(2, "remote_duplicates"), get(2, "remote_queue_full")),
            ("11".into(), "4".into(), "0".into())
        );
        // A log of this build is left as it is.
        let before = std::fs::read_to_string(&path).unwrap();
        drop(MetricsLog::append(dir.path()).unwrap());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), before);
    }

    #[test]
    fn user_columns_are_fixed_by_the_first_row_and_kept_by_a_resume_and_a_rewrite() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        let user = |pairs: &[(&str, f64)]| pairs.iter().map(|(n, v)| ((*n).to_owned(), *v)).collect::<Vec<_>>();
        let mut log = MetricsLog::create(dir.path()).unwrap();
        log.write(&metrics_row(1), &user(&[("b", 2.0), ("a", 1.0)])).unwrap();
        // A block without `a`: its cell is empty.
        log.write(&metrics_row(2), &user(&[("b", 4.0)])).unwrap();
        let error = log.write(&metrics_row(3), &user(&[("c", 1.0)])).unwrap_err().to_string();
        assert!(error.contains(r#"logged "c", but the file's user columns are ["b", "a"]"#), "{error}");
        let error = log.write(&metrics_row(3), &user(&[("a,b", 1.0)])).unwrap_err().to_string();
        assert!(error.contains(r#"a scalar named "a,b": names are letters, digits and '_'"#), "{error}");
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "refused rows are not written: {text}");
        assert_eq!(lines[0], format!("{},user/b,user/a", metrics_header()));
        assert!(lines[1].ends_with(",2,1") && lines[2].ends_with(",4,"), "{text}");
        // Resumed, the file's user columns hold: `a` fits, `c` still does not.
        let mut log = MetricsLog::append(dir.path()).unwrap();
        assert!(log.write(&metrics_row(3), &user(&[("c", 1.0)])).is_err());
        log.write(&metrics_row(3), &user(&[("a", 8.0)])).unwrap();
        assert!(std::fs::read_to_string(&path).unwrap().ends_with(",,8\n"));
        // A file of an older build with user columns is rewritten with them kept.
        std::fs::write(&path, "env_step,update,user/a\n5,1,0.5\n").unwrap();
        let mut log = MetricsLog::append(dir.path()).unwrap();
        log.write(&metrics_row(2), &user(&[("a", 0.25)])).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], format!("{},user/a", metrics_header()));
        assert!(lines[1].starts_with("5,1,") && lines[1].ends_with(",0.5") && lines[2].ends_with(",0.25"), "{text}");
        // No user scalars (anf's own learner): no user column.
        let other = tempfile::tempdir().unwrap();
        MetricsLog::create(other.path()).unwrap().write(&metrics_row(1), &[]).unwrap();
        let text = std::fs::read_to_string(other.path().join("metrics.csv")).unwrap();
        assert_eq!(text.lines().next().unwrap(), metrics_header());
    }

    #[test]
    fn logs_left_empty_or_torn_by_a_failure_get_their_header_back_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let read = |name: &str| std::fs::read_to_string(dir.path().join(name)).unwrap();
        // A learner that failed before its first row (a full disk at the first checkpoint) left
        // metrics.csv empty, and eval.csv with half a header.
        std::fs::write(dir.path().join("metrics.csv"), "").unwrap();
        std::fs::write(dir.path().join("eval.csv"), "train_step,env_st").unwrap();
        std::fs::write(dir.path().join("connectivity.csv"), "env_step,update,net").unwrap();
        MetricsLog::append(dir.path()).unwrap().write(&metrics_row(7), &[]).unwrap();
        let metrics = read("metrics.csv");
        assert!(metrics.starts_with("env_step,update,qf1_loss,"), "{metrics}");
        assert_eq!(metrics.lines().nth(1).unwrap().split(',').take(3).collect::<Vec<_>>(), ["7", "7", "0.5"]);
        let (_, done) = EvalLog::append(dir.path(), 2).unwrap();
        assert!(done.is_empty());
        assert_eq!(read("eval.csv"), "train_step,env_step,update,permutation,mean_return,return_0,return_1\n");
        let row = ConnectivityRow {
            env_step: 3,
            update: 1,
            network: "actor",
            layer: 0,
            permutation: 0,
            mean_original: 2.0,
            mean_noise: 1.0,
            per_input: "2 1".to_owned(),
            original_inputs: "0".to_owned(),
        };
        ConnectivityLog::append(dir.path()).unwrap().write(&[row]).unwrap();
        let connectivity = read("connectivity.csv");
        assert_eq!(connectivity.lines().count(), 2, "{connectivity}");
        assert!(connectivity.starts_with("env_step,update,network,layer,"), "{connectivity}");
    }

    /// A real full disk: a 16 KiB tmpfs (mounting needs root, as CI has; elsewhere the test says
    /// so and checks nothing).
    #[test]
    fn a_write_that_fills_the_disk_leaves_only_whole_rows() {
        let dir = tempfile::tempdir().unwrap();
        let Some(_mounted) = Tmpfs::mount(dir.path(), "size=16k") else {
            println!("skipped: mounting a tmpfs needs root");
            return;
        };
        // Some room to free again afterwards.
        let filler = dir.path().join("filler");
        std::fs::write(&filler, vec![0u8; 8192]).unwrap();
        let path = dir.path().join("metrics.csv");
        let mut log = CsvFile::create(&path).unwrap();
        let mut written = 0;
        let error = loop {
            match log.write_rows(&[metrics_row(written)]) {
                Ok(()) => written += 1,
                Err(e) => break e,
            }
            assert!(written < 10_000, "16 KiB never filled");
        };
        assert!(error.to_string().contains("metrics.csv") && error.to_string().contains("No space"), "{error}");
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.ends_with('\n'), "no torn last line");
        assert_eq!(text.lines().count() as u64, written + 1, "the header and every row written");
        // Room again: the log goes on after its last whole row.
        std::fs::remove_file(&filler).unwrap();
        let (mut log, _) = CsvFile::append(&path).unwrap();
        log.write_rows(&[metrics_row(written)]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count() as u64, written + 2);
        assert_eq!(text.lines().last().unwrap().split(',').next(), Some(written.to_string().as_str()));
    }

    #[test]
    fn resumed_logs_are_cut_back_to_the_checkpoint_env_step() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
        write("metrics.csv", "env_step,update,x\n1010,10,0.5\n1020,20,0.5\n1030,30,0.5\n10");
        write("eval.csv", "train_step,env_step,update,mean_return\n0,1000,0,1.5\n20,1020,20,2.5\n");
        write("connectivity.csv", "env_step,update,network\n1000,0,actor\n1030,30,actor\n");
        assert_eq!(truncate_logs_after(dir.path(), 1020).unwrap(), 2);
        let read = |name: &str| std::fs::read_to_string(dir.path().join(name)).unwrap();
        assert_eq!(read("metrics.csv"), "env_step,update,x\n1010,10,0.5\n1020,20,0.5\n");
        assert_eq!(read("eval.csv"), "train_step,env_step,update,mean_return\n0,1000,0,1.5\n20,1020,20,2.5\n");
        assert_eq!(read("connectivity.csv"), "env_step,update,network\n1000,0,actor\n");
        assert_eq!(truncate_logs_after(dir.path(), 1000).unwrap(), 3);
        assert_eq!(read("metrics.csv"), "env_step,update,x\n");
        assert_eq!(read("connectivity.csv"), "env_step,update,network\n1000,0,actor\n");
        // A replay ratio of 1/4: transitions 1016..=1019 share update 4; a checkpoint after
        // transition 1017 keeps what came with 1016 and 1017 and nothing after.
        write("metrics.csv", "env_step,update,x\n1016,4,0.5\n1018,4,0.5\n");
        write("eval.csv", "train_step,env_step,update,mean_return\n16,1016,4,1.5\n17,1017,4,2.5\n18,1018,4,3.5\n");
        assert_eq!(truncate_logs_after(dir.path(), 1017).unwrap(), 2);
        assert_eq!(read("metrics.csv"), "env_step,update,x\n1016,4,0.5\n");
        assert_eq!(read("eval.csv"), "train_step,env_step,update,mean_return\n16,1016,4,1.5\n17,1017,4,2.5\n");
    }
}
