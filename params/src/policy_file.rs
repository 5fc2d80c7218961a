//! Policy files: a params snapshot on disk (`policies/policy-<version>.bin`
//! in a run folder). The learner writes one at every evaluation point, the
//! evaluation actor reads them in order, and they stay as the run's record.

use protocol::{ParamsSnapshot, SnapshotLayer, wire};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

const MAGIC: &str = "anf-policy";
const FORMAT_VERSION: u32 = 1;

/// The magic is borrowed from the file's bytes: bincode allocates an owned string's claimed
/// length before reading it, so a corrupt length would abort the process.
#[derive(Serialize, Deserialize)]
struct Stored<'a> {
    magic: &'a str,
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
        magic: MAGIC,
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
    let (stored, used): (Stored, usize) = bincode::serde::borrow_decode_from_slice(&bytes, bincode::config::standard())
        .map_err(|e| format(e.to_string()))?;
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
    use proptest::prelude::*;
    use protocol::wire::Head;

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

    /// A valid snapshot: 1 to 3 layers, dense or sparse, small shapes, values from `seed`.
    fn snapshots() -> impl Strategy<Value = ParamsSnapshot> {
        let hidden = prop::collection::vec((1u32..10, any::<bool>()), 0..3);
        (1u32..16, hidden, any::<bool>(), any::<bool>(), 1u32..=8, any::<u64>()).prop_map(
            |(obs_dim, hidden, last_sparse, gaussian, action_dim, seed)| {
                let mut state = seed;
                let mut next = move || {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
                };
                let head = if gaussian { Head::TanhGaussian } else { Head::DeterministicTanh };
                let out = (head.output_dim(action_dim) as u32, last_sparse);
                let (mut n_in, mut layers) = (obs_dim, Vec::new());
                for (n_out, sparse) in hidden.into_iter().chain([out]) {
                    let bias = (0..n_out).map(|_| next()).collect();
                    layers.push(if sparse {
                        let (mut row_ptr, mut cols) = (vec![0], Vec::new());
                        for _ in 0..n_out {
                            cols.extend((0..n_in).filter(|_| next() > 0.0));
                            row_ptr.push(cols.len() as u32);
                        }
                        let values = cols.iter().map(|_| next()).collect();
                        SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias }
                    } else {
                        SnapshotLayer::Dense { n_in, n_out, weights: (0..n_in * n_out).map(|_| next()).collect(), bias }
                    });
                    n_in = n_out;
                }
                ParamsSnapshot {
                    policy_version: seed,
                    head,
                    obs_dim,
                    action_dim,
                    action_scale: (0..action_dim).map(|_| next()).collect(),
                    action_offset: (0..action_dim).map(|_| next()).collect(),
                    layers,
                }
            },
        )
    }

    /// The bytes `save_policy` writes for `snapshot`.
    fn file_bytes(dir: &Path, snapshot: &ParamsSnapshot) -> Vec<u8> {
        let path = dir.join("policy.bin");
        save_policy(snapshot, &path).unwrap();
        std::fs::read(&path).unwrap()
    }

    fn load_bytes(dir: &Path, bytes: &[u8]) -> Result<ParamsSnapshot, PolicyFileError> {
        let path = dir.join("policy.bin");
        std::fs::write(&path, bytes).unwrap();
        load_policy(&path)
    }

    fn format_message(result: Result<ParamsSnapshot, PolicyFileError>) -> Result<String, TestCaseError> {
        match result {
            Err(PolicyFileError::Format { message, .. }) => Ok(message),
            other => Err(TestCaseError::fail(format!("expected a format error, got {other:?}"))),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn saved_policies_load_equal(snapshot in snapshots()) {
            let dir = tempfile::tempdir().unwrap();
            let bytes = file_bytes(dir.path(), &snapshot);
            prop_assert_eq!(load_bytes(dir.path(), &bytes).unwrap(), snapshot);
        }

        #[test]
        fn random_bytes_are_not_a_policy_file(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
            let dir = tempfile::tempdir().unwrap();
            format_message(load_bytes(dir.path(), &bytes))?;
        }

        #[test]
        fn a_truncated_policy_file_is_refused(snapshot in snapshots(), cut in any::<prop::sample::Index>()) {
            let dir = tempfile::tempdir().unwrap();
            let bytes = file_bytes(dir.path(), &snapshot);
            format_message(load_bytes(dir.path(), &bytes[..cut.index(bytes.len())]))?;
        }

        #[test]
        fn bytes_after_a_policy_are_refused(snapshot in snapshots(), extra in prop::collection::vec(any::<u8>(), 1..64)) {
            let dir = tempfile::tempdir().unwrap();
            let mut bytes = file_bytes(dir.path(), &snapshot);
            bytes.extend(&extra);
            let message = format_message(load_bytes(dir.path(), &bytes))?;
            prop_assert_eq!(message, format!("{} trailing bytes", extra.len()));
        }

        /// A changed byte is refused, or (a changed weight, say) reads as another valid
        /// policy, which saves back to exactly these bytes.
        #[test]
        fn a_changed_policy_file_is_refused_or_reads_as_a_valid_policy(
            snapshot in snapshots(),
            changes in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..4),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let mut bytes = file_bytes(dir.path(), &snapshot);
            let len = bytes.len();
            for (at, value) in changes {
                bytes[at.index(len)] = value;
            }
            match load_bytes(dir.path(), &bytes) {
                Ok(changed) => prop_assert_eq!(file_bytes(dir.path(), &changed), bytes),
                other => drop(format_message(other)?),
            }
        }
    }

    /// bincode prefixes strings and sequences with their length: a file claiming 2^60 (or
    /// 2^64 - 1) elements must be refused by the bytes it lacks, not by an allocation failure.
    #[test]
    fn huge_claimed_lengths_are_refused_before_allocating() {
        #[derive(Serialize)]
        struct Prefix<'a> {
            magic: &'a str,
            format_version: u32,
            policy_version: u64,
            head: u32,
            obs_dim: u32,
            action_dim: u32,
            action_scale: Vec<f32>,
            action_offset: Vec<f32>,
            then: (u64, u32, u32, u32, u64),
        }
        let dir = tempfile::tempdir().unwrap();
        for claimed in [1u64 << 60, u64::MAX] {
            let mut magic = vec![0xfd];
            magic.extend(claimed.to_le_bytes());
            magic.extend(MAGIC.as_bytes());
            let message = format_message(load_bytes(dir.path(), &magic)).unwrap();
            assert!(message.contains("UnexpectedEnd"), "magic length {claimed}: {message}");
            // The number of layers, then the weights of a dense first layer.
            for then in [(claimed, 0, 0, 0, 0), (1, 0, 3, 2, claimed)] {
                let prefix = Prefix {
                    magic: MAGIC,
                    format_version: FORMAT_VERSION,
                    policy_version: 1,
                    head: 1,
                    obs_dim: 3,
                    action_dim: 2,
                    action_scale: vec![1.0; 2],
                    action_offset: vec![0.0; 2],
                    then,
                };
                let mut bytes = bincode::serde::encode_to_vec(&prefix, bincode::config::standard()).unwrap();
                if then.0 == claimed {
                    bytes.truncate(bytes.len() - 4);
                }
                let message = format_message(load_bytes(dir.path(), &bytes)).unwrap();
                assert!(message.contains("UnexpectedEnd"), "{then:?}: {message}");
            }
        }
    }
}
