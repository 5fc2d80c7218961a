//! A run's configuration and folder: the typed config saved as `config.json`
//! and read back by every process of the run (what is learned,
//! [`TrainConfig`], and how it is spread over processes, [`SystemConfig`]),
//! the run's random streams, its schedule of updates and checkpoints by
//! transition count ([`ReplayRatio`], [`Schedule`]), and the
//! writers of its logs ([`RunDir`]), CSV, TensorBoard and the JSON event lines on stderr
//! ([`log_event`]).
//!
//! Only types, validation and files; no process or learning code.

mod actor_states;
mod delivery;
mod events;
mod invalid;
mod lock;
mod replay_ratio;
mod run_dir;
mod run_state;
mod schedule;
mod streams;
mod system;
pub mod tensorboard;
#[cfg(any(test, feature = "test-support"))]
pub mod test_support;
mod train;

pub use actor_states::{actor_state_path, actor_states_dir, remove_actor_states_below, saved_actor_states};
pub use delivery::Delivery;
pub use events::log_event;
pub use invalid::InvalidConfig;
pub use lock::{LockError, LockKind, RunLock};
pub use replay_ratio::{InvalidReplayRatio, ReplayRatio};
pub use run_dir::{
    ConnectivityLog, ConnectivityRow, EvalLog, EvalRow, MetricsLog, MetricsRow, RunDir, RunDirError, create_run_dir,
    evaluated_points, failed_start_note, start_over, truncate_logs_after, valid_user_name,
};
pub use run_state::{Launch, RUN_STATE_FILE, RunPhase, RunState, RunStateError};
pub use schedule::Schedule;
pub use streams::{ActorStreams, EVAL_ACTOR_ID, Streams, actor_stream_id};
pub use system::{RemoteConfig, RemoteHost, SyncMode, SystemConfig};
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
    // Bytes, not text: a file that is not UTF-8 is no run config, rather than unreadable.
    let bytes = std::fs::read(path).map_err(|source| ConfigFileError::Io { path: path.to_owned(), source })?;
    let config: TrainConfig = serde_json::from_slice(&bytes)
        .map_err(|e| ConfigFileError::Parse { path: path.to_owned(), message: e.to_string() })?;
    config.validate().map_err(|source| ConfigFileError::Invalid { path: path.to_owned(), source })?;
    Ok(config)
}

/// Writes a config file (pretty JSON).
pub fn save(config: &TrainConfig, path: &Path) -> Result<(), ConfigFileError> {
    let text = serde_json::to_string_pretty(config).expect("configs always serialise") + "\n";
    std::fs::write(path, text).map_err(|source| ConfigFileError::Io { path: path.to_owned(), source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::AgentConfig;
    use noise::{NoiseFraction, NoiseSpec};
    use proptest::prelude::*;
    use serde_json::Value;
    use taskspec::{TaskConfig, TaskName};

    const VARIANTS: [&str; 7] = ["SAC", "TD3", "ANF-SAC", "ANF-TD3", "DS-SAC", "Static-ANF-SAC", "Sparser-ANF-TD3"];
    const TASKS: [TaskName; 4] = [TaskName::HalfCheetah, TaskName::Hopper, TaskName::Walker2d, TaskName::Humanoid];

    fn configs() -> impl Strategy<Value = TrainConfig> {
        (0..TASKS.len(), 0..VARIANTS.len(), 0.0f64..0.99, any::<u64>(), 0u64..100_000, 1u64..10_000_000).prop_map(
            |(task, variant, noise_fraction, seed, random_steps, train_steps)| {
                let noise =
                    NoiseSpec { noise_fraction: NoiseFraction::new(noise_fraction).unwrap(), ..NoiseSpec::default() };
                let agent = AgentConfig::paper(VARIANTS[variant].parse().unwrap());
                let mut config = TrainConfig::paper(TaskConfig::new(TASKS[task]), noise, agent, seed);
                (config.random_steps, config.train_steps) = (random_steps, train_steps);
                config
            },
        )
    }

    /// JSON values of every kind, edge numbers included.
    fn json_values() -> impl Strategy<Value = Value> {
        prop_oneof![
            Just(Value::Null),
            any::<bool>().prop_map(Value::from),
            prop_oneof![Just(0i64), Just(-1), Just(i64::MIN), 0i64..100].prop_map(Value::from),
            prop_oneof![Just(u64::MAX), any::<u64>()].prop_map(Value::from),
            prop_oneof![Just(0.5f64), Just(1.0), Just(-0.0), Just(1e300), any::<f64>()].prop_map(Value::from),
            "[a-z_-]{0,12}".prop_map(Value::from),
            Just(Value::Array(vec![])),
            Just(Value::Object(serde_json::Map::new())),
        ]
    }

    /// Pointers to every leaf of `value`.
    fn leaves(value: &Value, at: String, out: &mut Vec<String>) {
        match value {
            Value::Object(map) if !map.is_empty() => map
                .iter()
                .for_each(|(k, v)| leaves(v, format!("{at}/{}", k.replace('~', "~0").replace('/', "~1")), out)),
            Value::Array(items) if !items.is_empty() => {
                items.iter().enumerate().for_each(|(i, v)| leaves(v, format!("{at}/{i}"), out))
            }
            _ => out.push(at),
        }
    }

    fn load_bytes(bytes: &[u8]) -> Result<TrainConfig, ConfigFileError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.json");
        std::fs::write(&path, bytes).unwrap();
        load(&path)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn saved_configs_load_equal(config in configs()) {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("config.json");
            save(&config, &path).unwrap();
            prop_assert_eq!(load(&path).unwrap(), config);
        }

        #[test]
        fn random_bytes_are_not_a_run_config(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            let error = load_bytes(&bytes).unwrap_err();
            prop_assert!(matches!(error, ConfigFileError::Parse { .. }), "{error}");
        }

        /// Any field set to any JSON value: the config loads (and then is valid and saves back
        /// to itself), or is refused as unparsable or as invalid, each exactly when it is.
        #[test]
        fn a_changed_field_loads_or_is_refused_with_its_kind(
            config in configs(),
            at in any::<prop::sample::Index>(),
            value in json_values(),
        ) {
            let mut json = serde_json::to_value(&config).unwrap();
            let mut pointers = Vec::new();
            leaves(&json, String::new(), &mut pointers);
            *json.pointer_mut(&pointers[at.index(pointers.len())]).unwrap() = value;
            let text = json.to_string();
            let parsed = serde_json::from_str::<TrainConfig>(&text);
            match load_bytes(text.as_bytes()) {
                Ok(loaded) => {
                    prop_assert_eq!(loaded.validate(), Ok(()));
                    prop_assert_eq!(load_bytes(serde_json::to_string(&loaded).unwrap().as_bytes()).unwrap(), loaded);
                }
                Err(ConfigFileError::Parse { .. }) => prop_assert!(parsed.is_err()),
                Err(ConfigFileError::Invalid { source, .. }) => {
                    prop_assert_eq!(parsed.map(|c| c.validate()).ok(), Some(Err(source)));
                }
                Err(e) => prop_assert!(false, "{e}"),
            }
        }
    }

    /// Internally tagged enums buffer any value they meet: nesting is bounded by the parser's
    /// recursion limit, not by the stack.
    #[test]
    fn deeply_nested_values_are_refused_by_the_parser() {
        let agent = AgentConfig::paper("SAC".parse().unwrap());
        let config = TrainConfig::paper(TaskConfig::new(TaskName::Hopper), NoiseSpec::default(), agent, 0);
        let mut json = serde_json::to_value(&config).unwrap();
        json["noise"]["distribution"]["deep"] = Value::from("nested");
        let nested = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        let text = json.to_string().replace("\"nested\"", &nested);
        let error = load_bytes(text.as_bytes()).unwrap_err();
        assert!(
            matches!(&error, ConfigFileError::Parse { message, .. } if message.contains("recursion limit exceeded")),
            "{error}"
        );
    }
}
