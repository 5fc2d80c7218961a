//! Policy files: a params snapshot on disk (`policies/policy-<version>.bin`
//! in a run folder). The learner writes one at every evaluation point, the
//! evaluation actor reads them in order, and they stay as the run's record.

use protocol::{ParamsSnapshot, SnapshotLayer, wire};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

const MAGIC: &str = "anf-policy";
const FORMAT_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct Stored {
    magic: String,
    format_version: u32,
    policy_version: u64,
    head: u32,
    obs_dim: u32,
    action_dim: u32,
    action_scale: Vec<f32>,
    action_offset: Vec<f32>,
    layers: Vec<StoredLayer>,
}

#[derive(Serialize, Deserialize)]
enum StoredLayer {
    Dense { n_in: u32, n_out: u32, weights: Vec<f32>, bias: Vec<f32> },
    Sparse { n_in: u32, n_out: u32, row_ptr: Vec<u32>, cols: Vec<u32>, values: Vec<f32>, bias: Vec<f32> },
}

/// A policy file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum PolicyFileError {
    /// A file operation failed.
    #[error("policy file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The bytes are not a policy file of this format.
    #[error("policy file {path} is not an anf policy file (format {FORMAT_VERSION}): {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
}

/// The folder of a run's saved policies.
pub fn policies_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("policies")
}

/// The file name of the policy with `version` (sorts by version).
pub fn policy_path(dir: &Path, version: u64) -> PathBuf {
    dir.join(format!("policy-{version:012}.bin"))
}

/// Writes `snapshot` to `path` atomically (a reader never sees half a file).
pub fn save_policy(snapshot: &ParamsSnapshot, path: &Path) -> Result<(), PolicyFileError> {
    let stored = Stored {
        magic: MAGIC.to_owned(),
        format_version: FORMAT_VERSION,
        policy_version: snapshot.policy_version,
        head: snapshot.head.code(),
        obs_dim: snapshot.obs_dim,
        action_dim: snapshot.action_dim,
        action_scale: snapshot.action_scale.clone(),
        action_offset: snapshot.action_offset.clone(),
        layers: snapshot
            .layers
            .iter()
            .map(|l| match l.clone() {
                SnapshotLayer::Dense { n_in, n_out, weights, bias } => {
                    StoredLayer::Dense { n_in, n_out, weights, bias }
                }
                SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias } => {
                    StoredLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias }
                }
            })
            .collect(),
    };
    let bytes = bincode::serde::encode_to_vec(&stored, bincode::config::standard()).expect("policies always encode");
    let io = |source| PolicyFileError::Io { path: path.to_owned(), source };
    let partial = path.with_extension("partial");
    std::fs::write(&partial, bytes).map_err(io)?;
    std::fs::rename(&partial, path).map_err(io)
}

/// Reads and fully validates a policy file.
pub fn load_policy(path: &Path) -> Result<ParamsSnapshot, PolicyFileError> {
    let bytes = std::fs::read(path).map_err(|source| PolicyFileError::Io { path: path.to_owned(), source })?;
    let format = |message: String| PolicyFileError::Format { path: path.to_owned(), message };
    let (stored, used): (Stored, usize) =
        bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).map_err(|e| format(e.to_string()))?;
    if used != bytes.len() {
        return Err(format(format!("{} trailing bytes", bytes.len() - used)));
    }
    if stored.magic != MAGIC || stored.format_version != FORMAT_VERSION {
        return Err(format(format!("magic {:?}, format version {}", stored.magic, stored.format_version)));
    }
    let head =
        wire::Head::from_code(stored.head).ok_or_else(|| format(format!("unknown head code {}", stored.head)))?;
    let snapshot = ParamsSnapshot {
        policy_version: stored.policy_version,
        head,
        obs_dim: stored.obs_dim,
        action_dim: stored.action_dim,
        action_scale: stored.action_scale,
        action_offset: stored.action_offset,
        layers: stored
            .layers
            .into_iter()
            .map(|l| match l {
                StoredLayer::Dense { n_in, n_out, weights, bias } => {
                    SnapshotLayer::Dense { n_in, n_out, weights, bias }
                }
                StoredLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias } => {
                    SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias }
                }
            })
            .collect(),
    };
    snapshot.validate().map_err(|e| format(e.to_string()))?;
    Ok(snapshot)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::snapshot_of;
    use agents::{Agent, AgentConfig};

    #[test]
    fn policies_round_trip_and_damaged_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let agent =
            Agent::<f32>::new(AgentConfig::paper("ANF-SAC".parse().unwrap()), 30, &[-1.0; 2], &[1.0; 2], 1).unwrap();
        let snapshot = snapshot_of(agent.actor(), agent.head(), 5000, &[-1.0; 2], &[1.0; 2]);
        let path = policy_path(dir.path(), 5000);
        assert!(path.ends_with("policy-000000005000.bin"));
        save_policy(&snapshot, &path).unwrap();
        assert_eq!(load_policy(&path).unwrap(), snapshot);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.truncate(bytes.len() / 2);
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(load_policy(&path), Err(PolicyFileError::Format { .. })));
        std::fs::write(&path, b"garbage").unwrap();
        let err = load_policy(&path).unwrap_err().to_string();
        assert!(err.contains("is not an anf policy file"), "{err}");
        assert!(matches!(load_policy(&dir.path().join("none.bin")), Err(PolicyFileError::Io { .. })));
    }
}
