//! A run's configuration and folder: the typed config saved as `config.json`
//! and read back by every process of the run (what is learned,
//! [`TrainConfig`], and how it is spread over processes, [`SystemConfig`]),
//! the run's random streams, and the writers of its logs ([`RunDir`]), CSV and
//! TensorBoard.
//!
//! Only types, validation and files; no process or learning code.

mod invalid;
mod lock;
mod run_dir;
mod run_state;
mod streams;
mod system;
pub mod tensorboard;
mod train;

pub use invalid::InvalidConfig;
pub use lock::{LockError, LockKind, RunLock};
pub use run_dir::{
    ConnectivityLog, ConnectivityRow, EvalLog, EvalRow, MetricsLog, MetricsRow, RunDir, RunDirError, create_run_dir,
    evaluated_points, failed_start_note, start_over, truncate_logs_after,
};
pub use run_state::{Launch, RUN_STATE_FILE, RunPhase, RunState, RunStateError};
pub use streams::{ActorStreams, EVAL_ACTOR_ID, Streams, actor_stream_id};
pub use system::{SyncMode, SystemConfig};
pub use train::TrainConfig;

use std::path::{Path, PathBuf};

/// A config file is missing, unreadable or invalid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file cannot be read or written.
    #[error("run config {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file is not a run config.
    #[error("run config {path} is not a valid anf run config: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A value is out of range.
    #[error("run config {path}: {source}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: InvalidConfig,
    },
}

/// Reads and validates a config file.
pub fn load(path: &Path) -> Result<TrainConfig, ConfigFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigFileError::Io { path: path.to_owned(), source })?;
    let config: TrainConfig = serde_json::from_str(&text)
        .map_err(|e| ConfigFileError::Parse { path: path.to_owned(), message: e.to_string() })?;
    config.validate().map_err(|source| ConfigFileError::Invalid { path: path.to_owned(), source })?;
    Ok(config)
}

/// Writes a config file (pretty JSON).
pub fn save(config: &TrainConfig, path: &Path) -> Result<(), ConfigFileError> {
    let text = serde_json::to_string_pretty(config).expect("configs always serialise") + "\n";
    std::fs::write(path, text).map_err(|source| ConfigFileError::Io { path: path.to_owned(), source })
}
