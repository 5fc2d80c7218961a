//! The single-process trainer (`anf train-local`): the same learner core,
//! actor steps and evaluation loop as a distributed run, in one process over
//! the in-process transport, in lockstep (the replay ratio's updates after each env step, each step
//! acted with the newest params): the actor steps on the learner's thread,
//! the evaluation loop has a thread of its own. It is the reference a
//! distributed run with one actor in lockstep reproduces bit for bit.
//!
//! Not for: anything of its own about learning or acting; a change to how
//! runs train belongs in `learner` or `actor`, so both ways of running get it.

use actor::{Actor, ActorError, ActorPlace, Start, Step};
use agents::Connectivity;
use learner::{CoreFiles, LearnerCore, LearnerError, LearnerLogs, Status};
use noise::NoiseSource;
use runconfig::{EVAL_ACTOR_ID, EvalRow, RunDir, SyncMode, SystemConfig, TrainConfig};
use std::path::Path;
use std::sync::{Arc, mpsc};
use std::time::Duration;
use tasks::{Assets, Environment, NoisyTask, Task};
use transport::inprocess::{InProcess, InProcessActor, InProcessLearner};
use transport::{ParamsSink, ParamsSnapshot, ProgressSink, Received, TransitionSource, TransportError};

/// A run could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A configuration value is invalid.
    #[error("invalid run configuration: {0}")]
    Config(#[from] runconfig::InvalidConfig),
    /// The run folder could not be created.
    #[error(transparent)]
    RunDir(#[from] runconfig::RunDirError),
    /// The task could not be created.
    #[error(transparent)]
    Task(#[from] tasks::TaskError),
    /// The run's env is one of one's own, which only `anf train` runs (its actors are Python
    /// processes).
    #[error("train-local runs anf's own tasks; {0} is an env of your own: train it with anf train --env")]
    NotATask(String),
    /// The noise settings are invalid.
    #[error(transparent)]
    Noise(#[from] noise::NoiseConfigError),
    /// The learner failed.
    #[error(transparent)]
    Learner(#[from] LearnerError),
    /// The actor or the evaluation failed.
    #[error(transparent)]
    Actor(#[from] ActorError),
    /// A thread of the run panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    /// The learner stopped before the run's last step.
    #[error("the run stopped early at env step {0}")]
    Incomplete(u64),
}

/// Where a run is, for a progress display.
#[derive(Debug, Clone, Default)]
pub struct LocalProgress {
    /// Env steps done.
    pub env_step: u64,
    /// Env steps the run will take.
    pub total_env_steps: u64,
    /// Updates done.
    pub updates: u64,
    /// Updates per second over the last block.
    pub updates_per_second: f64,
    /// Mean return of the newest evaluation.
    pub last_eval: Option<f64>,
}

/// What a finished run measured.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Every evaluation, in order.
    pub evals: Vec<EvalRow>,
    /// Env steps taken.
    pub env_steps: u64,
    /// Updates done.
    pub updates: u64,
    /// Input-layer connectivity at the end.
    pub connectivity: Vec<Connectivity>,
}

/// Runs `config` to the end. Logs go to `run_dir` if given (`config.json`, `metrics.csv`,
/// `eval.csv`, `connectivity.csv`, `final_policy.bin`); `on_progress` is called every 1,000
/// env steps, on the calling thread.
pub fn train_local(
    config: &TrainConfig,
    assets: &Assets,
    run_dir: Option<&Path>,
    on_progress: &mut dyn FnMut(&LocalProgress),
) -> Result<RunSummary, TrainError> {
    config.validate()?;
    // The loops run in lockstep with one actor whatever the saved config says about processes.
    let looped = TrainConfig {
        system: SystemConfig { actors: 1, sync: SyncMode::Lockstep, params_every: 1, remote: None },
        ..config.clone()
    };
    let task = config.task.task().ok_or_else(|| TrainError::NotATask(config.task.name().to_owned()))?;
    let mut env = NoisyTask::new(Task::new(task, assets)?, &config.noise, config.seed, 0)?;
    let mut eval_env = NoisyTask::new(Task::new(task, assets)?, &config.noise, config.seed, EVAL_ACTOR_ID)?;
    let spec = env.task_spec().clone();
    let noise = NoiseSource::new(&config.noise, spec.obs_dim, config.seed)?;
    let action_box = (spec.action_low.as_slice(), spec.action_high.as_slice());
    let state = learner::fresh_state(&looped, noise.clone(), action_box)?;
    let (files, mut eval_log) = match run_dir {
        Some(dir) => {
            let RunDir { metrics, eval, connectivity, .. } = RunDir::create(dir, config)?;
            let logs = LearnerLogs { metrics, connectivity };
            (Some(CoreFiles { run_dir: dir.to_owned(), logs, checkpoints: false }), Some(eval))
        }
        None => (None, None),
    };
    let mut core = LearnerCore::new(&looped, state, noise, action_box, files, false);
    let dims = protocol::TransitionDims { original_dim: spec.obs_dim as u32, action_dim: spec.action_dim as u32 };
    let channels = InProcess::new();
    let mut learner_end = ActorOnLearnerThread {
        learner: channels.learner(dims),
        actor_end: channels.actor(dims),
        env: &mut env,
        config: &looped,
        actor: None,
        failed: None,
        channels: channels.clone(),
    };
    let mut eval_end = channels.evaluation();
    // The evaluation thread computes like the calling one (its float mode: subnormals flushed or not).
    let float_mode = if nn::compute::thread_float().is(nn::compute::FloatMode::Flush) {
        nn::compute::FloatMode::Flush
    } else {
        nn::compute::FloatMode::Ieee
    };
    let (rows_tx, rows_rx) = mpsc::channel::<f64>();
    std::thread::scope(|scope| {
        let looped = &looped;
        let channels_for_eval = channels.clone();
        let evaluation = scope.spawn(move || {
            nn::compute::set_thread_float_mode(float_mode).expect("the calling thread runs in this mode");
            let mut evals = Vec::new();
            let mut on_row = |row: EvalRow| {
                let _ = rows_tx.send(row.returns.iter().sum::<f64>() / row.returns.len() as f64);
                evals.push(row);
            };
            let result =
                actor::evaluation_loop(looped, &mut eval_env, &mut eval_end, eval_log.as_mut(), &[], &mut on_row);
            if result.is_err() {
                channels_for_eval.stop();
            }
            result.map(|_| evals)
        });
        let mut last_eval = None;
        let mut on_status = |status: &Status| {
            last_eval = rows_rx.try_iter().last().or(last_eval);
            on_progress(&LocalProgress {
                env_step: status.env_step,
                total_env_steps: status.total_env_steps,
                updates: status.updates,
                updates_per_second: status.updates_per_second,
                last_eval,
            });
        };
        let learned = core.run(&mut learner_end, &mut channels.evaluation_points(), &mut on_status);
        if learned.is_err() {
            channels.stop();
        }
        let acted = learner_end.failed.take();
        let evaluated = evaluation.join().map_err(|_| TrainError::Panicked("evaluation"))?;
        // The first failure is the cause; the others stopped because of it.
        let report = learned?;
        if let Some(error) = acted {
            return Err(error.into());
        }
        let evals = evaluated?;
        if !report.completed {
            return Err(TrainError::Incomplete(report.transitions));
        }
        Ok(RunSummary {
            evals,
            env_steps: report.transitions,
            updates: report.updates,
            connectivity: core.connectivity(),
        })
    })
}

/// The learner's end of a train-local run that also drives its actor: when the learner looks
/// for a transition and none is queued, the actor takes its next step on the learner's thread.
/// In lockstep every step needs the params of the update before it, so an actor thread would
/// only hand each step back and forth (measured: some 5% of a run's time in wake-ups).
struct ActorOnLearnerThread<'a, 'c, E: Environment> {
    learner: InProcessLearner,
    actor_end: InProcessActor,
    env: &'a mut NoisyTask<E>,
    config: &'c TrainConfig,
    /// Started at the learner's first look, when its first progress is out.
    actor: Option<Actor<'c>>,
    /// Why the actor stopped, if it failed (the run is then stopped).
    failed: Option<ActorError>,
    channels: InProcess,
}

impl<E: Environment> ActorOnLearnerThread<'_, '_, E> {
    fn step_actor(&mut self) -> Result<Step, ActorError> {
        let actor = match &mut self.actor {
            Some(actor) => actor,
            None => {
                let place = ActorPlace { actor_id: 0, stream_id: 0, start: Start::Fresh };
                self.actor.insert(Actor::start(self.config, self.env, &mut self.actor_end, place, None)?)
            }
        };
        actor.step(self.env, &mut self.actor_end)
    }
}

impl<E: Environment> TransitionSource for ActorOnLearnerThread<'_, '_, E> {
    fn receive(&mut self) -> Result<Option<Received<'_>>, TransportError> {
        if self.failed.is_none() && self.learner.queued() == 0 {
            // A step that must wait (never in lockstep once the learner looks) or that finds
            // the run ending queues nothing, and the learner sees an empty queue.
            if let Err(error) = self.step_actor() {
                self.failed = Some(error);
                self.channels.stop();
            }
        }
        self.learner.receive()
    }

    fn has_queued(&mut self) -> Result<bool, TransportError> {
        self.learner.has_queued()
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.learner.wait(timeout)
    }

    fn rejected(&self) -> u64 {
        self.learner.rejected()
    }
}

impl<E: Environment> ParamsSink for ActorOnLearnerThread<'_, '_, E> {
    fn publish_params(&mut self, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        self.learner.publish_params(params)
    }
}

impl<E: Environment> ProgressSink for ActorOnLearnerThread<'_, '_, E> {
    fn publish_progress(&mut self, progress: &transport::Progress) -> Result<(), TransportError> {
        self.learner.publish_progress(progress)
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        self.learner.stop_requested()
    }

    fn keep_alive(&mut self) -> Result<(), TransportError> {
        self.learner.keep_alive()
    }
}
