//! A lockstep actor's saved states: what a resumed run needs to continue the actor exactly
//! where the learner's checkpoint left it, so that a lockstep run killed and resumed ends with
//! the params of an uninterrupted one, bit for bit.
//!
//! In lockstep the learner's count equals the actor's, and the learner checkpoints after
//! taking in transition N. The actor writes its state after step N *before* sending it at the
//! learner's periodic checkpoint counts, so a checkpoint at N always has its actor state; at a
//! stop (the learner then checkpoints at its count, which is the actor's or one less) it
//! writes its last two states. The learner removes the states below each checkpoint it has
//! written (it alone knows which checkpoint is the newest whole one). Without a state of the
//! checkpoint's count (a run that was not in lockstep, files removed), a resumed actor starts
//! a new stream as before.

use crate::ActorError;
use rand::rngs::Xoshiro256PlusPlus;
use runconfig::TrainConfig;
use runconfig::{actor_state_path, actor_states_dir};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use tasks::NoisyState;

/// A training actor's state after its `steps`-th step of the run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActorState {
    /// The run's steps this actor had made.
    pub steps: u64,
    /// Its noise and seed stream.
    pub stream_id: u32,
    /// The random-action generator.
    pub action_rng: Xoshiro256PlusPlus,
    /// The exploration-noise generator.
    pub exploration_rng: Xoshiro256PlusPlus,
    /// The PENE permutation last logged.
    pub permutation: Option<u32>,
    /// The environment after the step.
    pub env: NoisyState,
    /// The step ended its episode: the next one starts with this permutation (decided, as the
    /// actor does, from the learner's count it had seen).
    pub pending_reset: Option<u32>,
}

/// Why a saved actor state could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum StateFileError {
    /// Reading, writing or listing failed.
    #[error("actor state {path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not an actor state of this version.
    #[error("actor state {path} is damaged: {detail}; remove it (the resumed actor then starts a new stream)")]
    Format {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        detail: String,
    },
}

/// Saves a lockstep actor's states ([`crate::Actor`] calls it before every send).
pub struct StateFiles {
    run_dir: PathBuf,
    actor_id: u32,
    schedule: runconfig::Schedule,
    last: VecDeque<ActorState>,
}

impl StateFiles {
    /// The state files of actor `actor_id` of the run in `run_dir`.
    pub fn new(run_dir: &Path, actor_id: u32, config: &TrainConfig) -> StateFiles {
        StateFiles {
            run_dir: run_dir.to_owned(),
            actor_id,
            schedule: config.schedule(),
            last: VecDeque::with_capacity(2),
        }
    }

    /// Takes the state after a step, before its transition is sent.
    pub fn before_send(&mut self, state: ActorState) -> Result<(), ActorError> {
        // The learner checkpoints after taking in exactly these transition counts.
        if self.schedule.checkpoint_after(state.steps) {
            self.write(&state)?;
        }
        if self.last.len() == 2 {
            self.last.pop_front();
        }
        self.last.push_back(state);
        Ok(())
    }

    /// At a stop: the learner checkpoints at the count it took in, which is this actor's last
    /// one or the one before.
    pub fn at_stop(&mut self) -> Result<(), ActorError> {
        for state in &self.last {
            self.write(state)?;
        }
        Ok(())
    }

    fn write(&self, state: &ActorState) -> Result<(), StateFileError> {
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| StateFileError::Io { path, source }
        };
        let dir = actor_states_dir(&self.run_dir);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let path = actor_state_path(&self.run_dir, self.actor_id, state.steps);
        let partial = path.with_extension("partial");
        let text = serde_json::to_vec(state).expect("an actor state serializes");
        std::fs::write(&partial, text).map_err(io(&partial))?;
        std::fs::rename(&partial, &path).map_err(io(&path))
    }
}

/// The counts of actor `actor_id`'s saved states in the run in `run_dir` (none without the
/// folder), sorted.
pub fn saved_states(run_dir: &Path, actor_id: u32) -> Vec<u64> {
    let saved = runconfig::saved_actor_states(run_dir).unwrap_or_default();
    saved.into_iter().filter(|(a, _)| *a == actor_id).map(|(_, steps)| steps).collect()
}

/// Actor `actor_id`'s saved state at count `steps`, if there is one.
pub fn load_state(run_dir: &Path, actor_id: u32, steps: u64) -> Result<Option<ActorState>, StateFileError> {
    let path = actor_state_path(run_dir, actor_id, steps);
    let text = match std::fs::read(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(StateFileError::Io { path, source }),
    };
    let state: ActorState = serde_json::from_slice(&text)
        .map_err(|e| StateFileError::Format { path: path.clone(), detail: e.to_string() })?;
    if state.steps != steps {
        return Err(StateFileError::Format { path, detail: format!("it holds count {}", state.steps) });
    }
    Ok(Some(state))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_are_written_at_the_learners_checkpoint_counts_and_at_a_stop() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = TrainConfig::paper(
            tasks::TaskConfig::new(tasks::TaskName::Hopper),
            noise::NoiseSpec::default(),
            agents::AgentConfig::paper("ANF-SAC".parse().unwrap()),
            7,
        );
        (config.random_steps, config.checkpoint_every) = (100, 50);
        let mut files = StateFiles::new(dir.path(), 0, &config);
        let counts =
            |files: &StateFiles| (1..=400).filter(|s| files.schedule.checkpoint_after(*s)).collect::<Vec<u64>>();
        assert_eq!(
            counts(&files),
            [100, 150, 200, 250, 300, 350, 400],
            "the random phase's end, then every 50 updates"
        );
        let mut quarter = config.clone();
        quarter.replay_ratio = "1/4".parse().unwrap();
        assert_eq!(counts(&StateFiles::new(dir.path(), 0, &quarter)), [100, 300], "50 updates are 200 steps at R 1/4");
        let mut none = config.clone();
        none.checkpoint_every = 0;
        assert!(counts(&StateFiles::new(dir.path(), 0, &none)).is_empty(), "no checkpoints, no states");
        let task =
            tasks::Task::new(tasks::TaskConfig::new(tasks::TaskName::Hopper), &tasks::Assets::locate(None)).unwrap();
        let mut env = tasks::NoisyTask::new(task, &noise::NoiseSpec::default(), 1, 0).unwrap();
        env.reset(0);
        let state = |steps| ActorState {
            steps,
            stream_id: 0,
            action_rng: rand::SeedableRng::seed_from_u64(1),
            exploration_rng: rand::SeedableRng::seed_from_u64(2),
            permutation: None,
            env: env.state(),
            pending_reset: None,
        };
        for steps in 90..=260 {
            files.before_send(state(steps)).unwrap();
        }
        assert_eq!(
            saved_states(dir.path(), 0),
            [100, 150, 200, 250],
            "every checkpoint count (the learner removes them)"
        );
        files.at_stop().unwrap();
        assert_eq!(saved_states(dir.path(), 0), [100, 150, 200, 250, 259, 260], "a stop adds the last two");
        assert_eq!(load_state(dir.path(), 0, 259).unwrap(), Some(state(259)));
        assert_eq!(load_state(dir.path(), 0, 120).unwrap(), None, "never written");
        assert_eq!(saved_states(dir.path(), 1), Vec::<u64>::new(), "another actor's");
        std::fs::write(actor_state_path(dir.path(), 0, 7), b"{").unwrap();
        assert!(matches!(load_state(dir.path(), 0, 7), Err(StateFileError::Format { .. })));
    }
}
