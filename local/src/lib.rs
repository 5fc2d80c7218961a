//! The single-process trainer (`anf train-local`): the same learner core,
//! actor loop and evaluation loop as a distributed run, as three threads of
//! one process over the in-process transport, in lockstep (one update per
//! env step, each step acted with the newest params). It is the reference a
//! distributed run with one actor in lockstep reproduces bit for bit.
//!
//! Not for: anything of its own about learning or acting; a change to how
//! runs train belongs in `learner` or `actor`, so both ways of running get it.

use agents::Connectivity;
use learner::{CoreFiles, LearnerCore, LearnerError, LearnerLogs, Status};
use noise::NoiseSource;
use runconfig::{EVAL_ACTOR_ID, EvalRow, RunDir, Sync, SystemConfig, TrainConfig};
use std::path::Path;
use std::sync::mpsc;
use tasks::{Assets, NoisyTask, Task};
use transport::inprocess::InProcess;

/// A run could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A configuration value is invalid.
    #[error("invalid run configuration: {0}")]
    Config(String),
    /// The run folder could not be created.
    #[error(transparent)]
    RunDir(#[from] runconfig::RunDirError),
    /// The task could not be created.
    #[error(transparent)]
    Task(#[from] tasks::TaskError),
    /// The noise settings are invalid.
    #[error(transparent)]
    Noise(#[from] noise::NoiseConfigError),
    /// The learner failed.
    #[error(transparent)]
    Learner(#[from] LearnerError),
    /// The actor or the evaluation failed.
    #[error(transparent)]
    Actor(#[from] actor::ActorError),
    /// A thread of the run panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    /// The learner stopped before the run's last step.
    #[error("the run stopped early at env step {0}")]
    Incomplete(u64),
}

/// Where a run is, for a progress display.
#[derive(Debug, Clone, Default)]
pub struct Progress {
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
    on_progress: &mut dyn FnMut(&Progress),
) -> Result<RunSummary, TrainError> {
    config.validate().map_err(TrainError::Config)?;
    // The loops run in lockstep with one actor whatever the saved config says about processes.
    let looped =
        TrainConfig { system: SystemConfig { actors: 1, sync: Sync::Lockstep, params_every: 1 }, ..config.clone() };
    let mut env = NoisyTask::new(Task::new(config.task, assets)?, &config.noise, config.seed, 0)?;
    let mut eval_env = NoisyTask::new(Task::new(config.task, assets)?, &config.noise, config.seed, EVAL_ACTOR_ID)?;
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
    let (mut learner_end, mut actor_end, mut eval_end) =
        (channels.learner(dims), channels.actor(dims), channels.evaluation());
    // The threads compute like the calling one (its float mode: subnormals flushed or not).
    let float_mode = if nn::compute::thread_float().is(nn::compute::FloatMode::Flush) {
        nn::compute::FloatMode::Flush
    } else {
        nn::compute::FloatMode::Ieee
    };
    let (rows_tx, rows_rx) = mpsc::channel::<f64>();
    std::thread::scope(|scope| {
        let looped = &looped;
        let channels_for_actor = channels.clone();
        let actor = scope.spawn(move || {
            nn::compute::set_thread_float_mode(float_mode).expect("the calling thread runs in this mode");
            let place = actor::ActorPlace { actor_id: 0, stream_id: 0, start: actor::Start::Fresh };
            let result = actor::actor_loop(looped, &mut env, &mut actor_end, place);
            if result.is_err() {
                channels_for_actor.stop();
            }
            result
        });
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
            on_progress(&Progress {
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
        let acted = actor.join().map_err(|_| TrainError::Panicked("actor"))?;
        let evaluated = evaluation.join().map_err(|_| TrainError::Panicked("evaluation"))?;
        // The first failure is the cause; the others stopped because of it.
        let report = learned?;
        acted?;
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
