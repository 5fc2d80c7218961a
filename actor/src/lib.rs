//! The actor side of anf: the training actor loop ([`actor_loop`]), which
//! steps a noisy task with the newest params and sends every transition to
//! the learner within the allowed lead, and the evaluation loop
//! ([`evaluation_loop`]), each written once over `transport`'s traits; and
//! the actor processes that run them ([`run_actor_with`], [`run_eval_actor_with`]) over any
//! [`Environment`], with the command line every kind of actor process shares ([`cli`]).
//! anf's own actor (`anf-actor`) steps its MuJoCo tasks ([`own_task`]); the `python` crate's
//! steps a gymnasium env of the user's own.
//!
//! Not here: learning (`learner`), params conversion (`params`), the
//! transports (`transport`), the task itself (`tasks`), Python.

pub mod cli;
mod eval;
mod process;
mod state;

pub use eval::evaluation_loop;
pub use process::{
    Actor, ActorPlace, ActorReport, MAX_REFUSED_IN_A_ROW, STARTUP_TIMEOUT, Saving, Start, Step, actor_loop,
    random_share, replaced_count,
};
pub use state::{ActorState, StateFileError, StateFiles, load_state};

use protocol::RunId;
use runconfig::{EVAL_ACTOR_ID, EvalLog, TrainConfig};
use std::path::{Path, PathBuf};
use tasks::{Assets, Environment, NoisyTask, Task};
use transport::RunDims;

/// Why an actor or the evaluation loop stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The run config is unreadable.
    #[error(transparent)]
    Config(#[from] runconfig::ConfigFileError),
    /// The task could not be created.
    #[error(transparent)]
    Task(#[from] tasks::TaskError),
    /// The noise settings are invalid.
    #[error(transparent)]
    Noise(#[from] noise::NoiseConfigError),
    /// The env refused an action.
    #[error(transparent)]
    Step(#[from] tasks::StepError),
    /// Talking to the learner failed.
    #[error(transparent)]
    Transport(#[from] transport::TransportError),
    /// Published params do not fit this actor.
    #[error(transparent)]
    Snapshot(#[from] params::SnapshotError),
    /// `eval.csv` could not be written.
    #[error(transparent)]
    Log(#[from] runconfig::RunDirError),
    /// The policy of an evaluation point does not fit this run's environment.
    #[error(
        "the policy of evaluation point {train_step} has (obs_dim, action_dim) {found:?}, the run's environment has {expected:?}"
    )]
    PolicyShape {
        /// The evaluation point.
        train_step: u64,
        /// Its dimensions.
        found: (u32, u32),
        /// The environment's.
        expected: (u32, u32),
    },
    /// A saved actor state could not be read or written.
    #[error(transparent)]
    StateFile(#[from] StateFileError),
    /// A saved actor state does not fit this actor's environment.
    #[error("cannot continue from the saved actor state: {0}")]
    Restore(#[from] tasks::RestoreError),
    /// The run's env is not one of anf's tasks, so this kind of actor cannot step it.
    #[error(
        "this run's env is {name} ({entry}), an env of one's own: its actors are Python processes (python -m anf.actor), not anf-actor"
    )]
    NotATask {
        /// The env's name.
        name: String,
        /// Its entry point.
        entry: String,
    },
    /// The env could not be made, or is not the one the run was started with.
    #[error("{0}")]
    MakeEnv(String),
    /// The env returned values the run cannot take at every step of a row.
    #[error(
        "{count} steps in a row were refused, the last: {last}; fix the env (its observations and rewards must be finite and of the spec's shape)"
    )]
    Refusing {
        /// Refused steps in a row.
        count: u32,
        /// The last refusal.
        last: tasks::StepError,
    },
    /// The actor id is outside the run's actors.
    #[error("actor id {actor_id} is out of range: the run has {actors} actors (ids 0..{actors})")]
    ActorId {
        /// The id given.
        actor_id: u32,
        /// Actors of the run.
        actors: u32,
    },
}

/// Who an actor process is.
#[derive(Debug, Clone)]
pub struct ActorIdentity {
    /// The run folder (holds `config.json`).
    pub run_dir: PathBuf,
    /// How it reaches the learner (shared memory on the learner's host, or the network).
    pub link: links::Link,
    /// `0..actors`.
    pub actor_id: u32,
    /// Restarts of this actor so far (0 for the first start).
    pub generation: u32,
    /// Where its count of the run's steps starts.
    pub start: Start,
}

fn dims_of<E: Environment>(env: &NoisyTask<E>) -> RunDims {
    let spec = env.task_spec();
    RunDims { original: spec.obs_dim, noisy: env.obs_dim(), action: spec.action_dim }
}

/// The run's task, for anf's own actors (MuJoCo, from the assets folder of `ANF_ASSETS` or the
/// repository's); an env of one's own is refused.
pub fn own_task(config: &TrainConfig) -> Result<Task, ActorError> {
    match (config.task.task(), config.task.python()) {
        (Some(task), _) => Ok(Task::new(task, &Assets::locate(None))?),
        (None, python) => Err(ActorError::NotATask {
            name: config.task.name().to_owned(),
            entry: python.map_or_else(String::new, |p| p.entry.clone()),
        }),
    }
}

/// Runs a training actor process on the env `make` builds for the run, until the learner
/// stops the run.
pub fn run_actor_with<E: Environment>(
    who: &ActorIdentity,
    make: impl FnOnce(&TrainConfig) -> Result<E, ActorError>,
) -> Result<ActorReport, ActorError> {
    let config = runconfig::load(&who.run_dir.join("config.json"))?;
    let actors = config.system.actors;
    if who.actor_id >= actors {
        return Err(ActorError::ActorId { actor_id: who.actor_id, actors });
    }
    let mut stream_id = runconfig::actor_stream_id(who.actor_id, who.generation);
    let mut env = NoisyTask::new(make(&config)?, &config.noise, config.seed, stream_id)?;
    let mut link = links::open_actor(&who.link, &config, who.actor_id, who.generation, dims_of(&env))?;
    let saves = env.task().saves_state();
    let saving = if config.system.sync == runconfig::SyncMode::Lockstep && saves {
        let restore = if who.start == Start::Joining {
            // In lockstep the learner's count waits for this actor, so it is the checkpoint's.
            let count = link.wait_for_progress(STARTUP_TIMEOUT)?.transitions_received;
            let state = load_state(&who.run_dir, who.actor_id, count)?;
            let saved = state::saved_states(&who.run_dir, who.actor_id);
            let line = serde_json::json!({
                "event": "actor_state", "count": count, "restored": state.is_some(), "saved": saved,
            });
            runconfig::log_event(&line);
            state
        } else {
            None
        };
        if let Some(state) = &restore {
            // The saved stream goes on; the new generation's is not used.
            stream_id = state.stream_id;
            env = NoisyTask::new(env.into_task(), &config.noise, config.seed, stream_id)?;
        }
        Some(Saving { files: StateFiles::new(&who.run_dir, who.actor_id, &config), restore })
    } else {
        None
    };
    let place = ActorPlace { actor_id: who.actor_id, stream_id, start: who.start };
    actor_loop(&config, &mut env, link.as_mut(), place, saving)
}

/// Runs the evaluation actor process on the env `make` builds for the run, until every
/// evaluation point of the run is evaluated or the run stops. Returns the evaluations done.
/// With `resume`, it appends to `eval.csv` and skips the points it already has a row for.
pub fn run_eval_actor_with<E: Environment>(
    run_dir: &Path,
    run_id: &RunId,
    resume: bool,
    make: impl FnOnce(&TrainConfig) -> Result<E, ActorError>,
) -> Result<u64, ActorError> {
    let config = runconfig::load(&run_dir.join("config.json"))?;
    let mut env = NoisyTask::new(make(&config)?, &config.noise, config.seed, EVAL_ACTOR_ID)?;
    // The log first: a run whose learner finishes before this actor is up still gets its
    // evaluations.
    // A resumed or restarted one appends, unless the first one was stopped before it wrote the file.
    let (mut log, evaluated) = if resume && run_dir.join("eval.csv").is_file() {
        EvalLog::append(run_dir, config.eval_episodes)?
    } else {
        (EvalLog::create(run_dir, config.eval_episodes)?, Vec::new())
    };
    let mut source = links::open_evaluation(run_dir, run_id, &config)?;
    evaluation_loop(&config, &mut env, source.as_mut(), Some(&mut log), &evaluated, &mut |_| {})
}
