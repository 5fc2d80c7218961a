//! `run_state.json`: the launcher's record of a run (launches, their run ids,
//! every actor's newest generation, where the run stands), written
//! atomically so a reader never sees half of it and a kill never leaves a
//! torn file. Resumes and scripts read this, not the human-readable log.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file's name in the run folder.
pub const RUN_STATE_FILE: &str = "run_state.json";

/// Where a launch of the run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunPhase {
    /// The launcher started the learner and waits for its first progress.
    Starting,
    /// The learner trains; actors and the evaluation actor run.
    Running,
    /// The learner trained on every env step of the run.
    Finished,
    /// A process failed; the message says which.
    Failed,
    /// Stopped by a signal before the end; `anf train --resume` continues.
    Interrupted,
}

/// One `anf train` of the run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Launch {
    /// Its shared-memory namespace.
    pub run_id: String,
    /// Seconds since the Unix epoch when it started.
    pub started_unix: u64,
    /// It resumed from `checkpoint.bin`.
    pub resumed: bool,
    /// The learner binary it ran, when not anf's own (`--learner-bin`): a resume runs it again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learner_bin: Option<std::path::PathBuf>,
    /// The Python interpreter of its actors, for an env of one's own: a resume uses it again
    /// unless told otherwise (`--python`, `ANF_PYTHON`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub python: Option<std::path::PathBuf>,
}

/// The launcher's record of a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunState {
    /// Where the newest launch stands.
    pub phase: RunPhase,
    /// What went wrong (phase `failed` or `interrupted`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// Every launch, oldest first.
    pub launches: Vec<Launch>,
    /// The newest generation each training actor ran as (index: actor id).
    pub actor_generations: Vec<u32>,
    /// Training actors restarted after a crash, over every launch.
    pub actor_restarts: u32,
    /// Evaluation actors restarted after a crash, over every launch.
    #[serde(default)]
    pub eval_restarts: u32,
}

/// `run_state.json` could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum RunStateError {
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file is not a run state.
    #[error(
        "{path} is not an anf run state ({message}); it is rewritten by the next `anf train --resume` only if removed"
    )]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The file parses, but a counter a resume or a restart adds to is at its maximum.
    #[error(
        "{path}: {field} is {}, the largest value, so the run cannot go on without reusing a value; the file is \
         corrupt: remove it, and the next `anf train --resume` rebuilds it from logs/launcher.log",
        u32::MAX
    )]
    Exhausted {
        /// The file.
        path: PathBuf,
        /// The counter, e.g. `actor_generations[3]`.
        field: String,
    },
}

impl RunState {
    /// The state of a run whose first launch is `run_id`, with `actors` actors at generation 0.
    pub fn new(run_id: &str, started_unix: u64, actors: u32) -> RunState {
        RunState {
            phase: RunPhase::Starting,
            message: None,
            launches: vec![Launch {
                run_id: run_id.to_owned(),
                started_unix,
                resumed: false,
                learner_bin: None,
                python: None,
            }],
            actor_generations: vec![0; actors as usize],
            actor_restarts: 0,
            eval_restarts: 0,
        }
    }

    /// A resumed launch: every actor starts one generation past the newest any launch used
    /// (so a noise and seed stream no launch used).
    pub fn resume(&mut self, run_id: &str, started_unix: u64, actors: u32) {
        self.phase = RunPhase::Starting;
        self.message = None;
        self.launches.push(Launch {
            run_id: run_id.to_owned(),
            started_unix,
            resumed: true,
            learner_bin: None,
            python: None,
        });
        self.actor_generations.resize(actors as usize, 0);
        for generation in &mut self.actor_generations {
            *generation += 1;
        }
    }

    /// Reads the run state of `run_dir`; `None` if the run has none (written by an older
    /// version, or never launched as processes).
    pub fn load(run_dir: &Path) -> Result<Option<RunState>, RunStateError> {
        let path = run_dir.join(RUN_STATE_FILE);
        // Bytes, not text: a file that is not UTF-8 is no run state, rather than unreadable.
        let bytes = match std::fs::read(&path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(RunStateError::Io { path, source }),
        };
        let state: RunState = serde_json::from_slice(&bytes)
            .map_err(|e| RunStateError::Parse { path: path.clone(), message: e.to_string() })?;
        // A resume adds one to every generation and a restart to actor_restarts: at u32::MAX
        // that wraps, and a wrapped generation reuses an actor's noise and seed streams.
        let exhausted = state
            .actor_generations
            .iter()
            .position(|&g| g == u32::MAX)
            .map(|id| format!("actor_generations[{id}]"))
            .or_else(|| (state.actor_restarts == u32::MAX).then(|| "actor_restarts".to_owned()));
        match exhausted {
            Some(field) => Err(RunStateError::Exhausted { path, field }),
            None => Ok(Some(state)),
        }
    }

    /// Writes it to `run_dir` atomically: a temporary file, synced, renamed over the old one.
    pub fn save(&self, run_dir: &Path) -> Result<(), RunStateError> {
        let path = run_dir.join(RUN_STATE_FILE);
        let partial = run_dir.join(format!("{RUN_STATE_FILE}.partial"));
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| RunStateError::Io { path, source }
        };
        let text = serde_json::to_string_pretty(self).expect("run states serialise") + "\n";
        {
            use std::io::Write;
            let mut file = std::fs::File::create(&partial).map_err(io(&partial))?;
            file.write_all(text.as_bytes()).map_err(io(&partial))?;
            file.sync_all().map_err(io(&partial))?;
        }
        std::fs::rename(&partial, &path).map_err(io(&path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_run_state_round_trips_and_a_resume_moves_every_actor_to_an_unused_generation() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(RunState::load(dir.path()).unwrap(), None);
        let mut state = RunState::new("r1", 100, 2);
        state.actor_generations[1] = 3;
        state.actor_restarts = 3;
        state.phase = RunPhase::Interrupted;
        state.save(dir.path()).unwrap();
        assert_eq!(RunState::load(dir.path()).unwrap().as_ref(), Some(&state));
        assert!(!dir.path().join("run_state.json.partial").exists());
        state.resume("r2", 200, 2);
        assert_eq!(state.actor_generations, [1, 4]);
        assert_eq!(state.phase, RunPhase::Starting);
        assert_eq!(state.launches.iter().map(|l| l.run_id.as_str()).collect::<Vec<_>>(), ["r1", "r2"]);
        assert!(state.launches[1].resumed);
        std::fs::write(dir.path().join(RUN_STATE_FILE), "{\"phase\": \"sleeping\"}").unwrap();
        let err = RunState::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("run_state.json is not an anf run state") && err.contains("sleeping"), "{err}");
        // Found by a property test: the resume wrapped this generation to 0, a used one.
        state.actor_generations[1] = u32::MAX;
        state.save(dir.path()).unwrap();
        let err = RunState::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("actor_generations[1] is 4294967295, the largest value"), "{err}");
    }

    /// Counters near the ends of their range, and small ones.
    fn count() -> impl Strategy<Value = u32> {
        prop_oneof![0u32..5, Just(u32::MAX - 1), Just(u32::MAX), any::<u32>()]
    }

    fn states() -> impl Strategy<Value = RunState> {
        let phase = prop::sample::select(vec![
            RunPhase::Starting,
            RunPhase::Running,
            RunPhase::Finished,
            RunPhase::Failed,
            RunPhase::Interrupted,
        ]);
        let launch = ("[a-z0-9-]{1,12}", any::<u64>(), any::<bool>()).prop_map(|(run_id, started_unix, resumed)| {
            Launch { run_id, started_unix, resumed, learner_bin: None, python: None }
        });
        (
            phase,
            prop::option::of(".{0,20}"),
            prop::collection::vec(launch, 1..4),
            prop::collection::vec(count(), 0..6),
            count(),
            count(),
        )
            .prop_map(|(phase, message, launches, actor_generations, actor_restarts, eval_restarts)| {
                RunState { phase, message, launches, actor_generations, actor_restarts, eval_restarts }
            })
    }

    fn load_bytes(bytes: &[u8]) -> Result<Option<RunState>, RunStateError> {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(RUN_STATE_FILE), bytes).unwrap();
        RunState::load(dir.path())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// A saved state loads equal, or is refused because a resume could not move one of its
        /// actors to an unused generation; a loaded one resumes with every actor past the
        /// newest generation it ran as.
        #[test]
        fn saved_states_load_equal_and_resume_to_unused_generations(state in states(), actors in 0u32..8) {
            let dir = tempfile::tempdir().unwrap();
            state.save(dir.path()).unwrap();
            match RunState::load(dir.path()) {
                Ok(loaded) => {
                    let mut loaded = loaded.unwrap();
                    prop_assert_eq!(&loaded, &state);
                    loaded.resume("next", 1, actors);
                    prop_assert_eq!(loaded.actor_generations.len(), actors as usize);
                    for (id, generation) in loaded.actor_generations.iter().enumerate() {
                        let newest = state.actor_generations.get(id).copied();
                        prop_assert!(newest.is_none_or(|g| *generation > g), "actor {}: {} after {:?}", id, generation, newest);
                    }
                }
                Err(RunStateError::Exhausted { field, .. }) => {
                    let first = state.actor_generations.iter().position(|&g| g == u32::MAX);
                    let expected = match first {
                        Some(id) => format!("actor_generations[{id}]"),
                        None => "actor_restarts".to_owned(),
                    };
                    prop_assert!(first.is_some() || state.actor_restarts == u32::MAX);
                    prop_assert_eq!(field, expected);
                }
                Err(e) => prop_assert!(false, "{e}"),
            }
        }

        #[test]
        fn random_bytes_are_not_a_run_state(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            let error = load_bytes(&bytes).unwrap_err();
            prop_assert!(matches!(error, RunStateError::Parse { .. }), "{error}");
        }
    }
}
