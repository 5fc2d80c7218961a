//! The evaluation actor: evaluates every policy the learner saved at an
//! evaluation point, in order, with deterministic episodes on its own env
//! instance, and writes `eval.csv`. Training never waits for it.

use crate::params::policy_of;
use crate::policy_file::{load_policy, policy_path};
use crate::process::{ActorError, capacity};
use protocol::{
    Command, ControlSubscriber, HeartbeatPublisher, ProcessNode, ProgressListener, ProgressSubscriber, Role, RunId,
    RunState,
};
use rand::rngs::Xoshiro256PlusPlus;
use runconfig::{EVAL_ACTOR_ID, EvalLog, EvalRow};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tasks::{Assets, NoisyTask, Task};

/// Why the evaluation actor stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// As for a training actor.
    #[error(transparent)]
    Actor(#[from] ActorError),
    /// A policy file is damaged.
    #[error(transparent)]
    Policy(#[from] crate::policy_file::PolicyFileError),
    /// `eval.csv` could not be written.
    #[error(transparent)]
    Log(#[from] runconfig::RunDirError),
    /// A saved policy does not fit this run's environment.
    #[error("policy {path} has (obs_dim, action_dim) {found:?}, the run's environment has {expected:?}")]
    Mismatch {
        /// The policy file.
        path: PathBuf,
        /// Its dimensions.
        found: (u32, u32),
        /// The environment's.
        expected: (u32, u32),
    },
}

/// The folder of a run's saved policies.
pub fn policies_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("policies")
}

/// Runs the evaluation actor until every evaluation point of the run is
/// evaluated or the run stops. Returns the evaluations done. With `resume`,
/// it appends to `eval.csv` and skips the points it already has a row for.
pub fn run_eval_actor(run_dir: &Path, run_id: &RunId, resume: bool) -> Result<u64, EvalError> {
    let config = runconfig::load(&run_dir.join("config.json")).map_err(ActorError::from)?;
    let task = Task::new(config.task, &Assets::locate(None)).map_err(ActorError::from)?;
    let mut env = NoisyTask::new(task, &config.noise, config.seed, EVAL_ACTOR_ID).map_err(ActorError::from)?;
    let spec = env.task_spec().clone();
    // The log first: a run whose learner finishes before this actor is up
    // still gets its evaluations. No handshake with the learner: policies
    // come from files (checked against this env below), and the learner may
    // already have exited when the last ones are evaluated.
    let (mut log, evaluated) =
        if resume { EvalLog::append(run_dir)? } else { (EvalLog::create(run_dir, config.eval_episodes)?, Vec::new()) };
    let node = ProcessNode::new(run_id, Role::EvalActor, 0, capacity(&config)).map_err(ActorError::from)?;
    let mut progress = ProgressSubscriber::open(&node).map_err(ActorError::from)?;
    let listener = ProgressListener::open(&node).map_err(ActorError::from)?;
    let mut control = ControlSubscriber::open(&node).map_err(ActorError::from)?;
    let mut heartbeat = HeartbeatPublisher::open(&node, 0).map_err(ActorError::from)?;
    let dir = policies_dir(run_dir);
    let mut next = 0u64;
    let mut done = 0u64;
    while next <= config.train_steps && config.train_steps > 0 {
        if evaluated.contains(&next) {
            next += config.eval_every;
            continue;
        }
        let path = policy_path(&dir, next);
        if !path.exists() {
            let stopping =
                progress.latest().map_err(ActorError::from)?.is_some_and(|p| p.run_state() == Some(RunState::Stopping));
            let stop =
                matches!(control.latest().map_err(ActorError::from)?.and_then(|c| c.command()), Some(Command::Stop));
            if (stopping || stop || node.termination_requested()) && !path.exists() {
                break;
            }
            listener.wait(Duration::from_millis(200)).map_err(ActorError::from)?;
            continue;
        }
        let snapshot = load_policy(&path)?;
        if snapshot.obs_dim as usize != env.obs_dim() || snapshot.action_dim as usize != spec.action_dim {
            return Err(EvalError::Mismatch {
                path,
                found: (snapshot.obs_dim, snapshot.action_dim),
                expected: (env.obs_dim() as u32, spec.action_dim as u32),
            });
        }
        let mut policy = policy_of(&snapshot, config.agent.exploration_noise, &spec.action_low, &spec.action_high)
            .map_err(ActorError::from)?;
        let mut returns = Vec::with_capacity(config.eval_episodes as usize);
        // The permutation the run had at this evaluation point's training step.
        let permutation = env.permutation_for(next);
        for _ in 0..config.eval_episodes {
            env.reset(permutation);
            let mut episode_return = 0.0;
            loop {
                let action = policy.act(env.observation(), None::<&mut Xoshiro256PlusPlus>);
                let step = env.step(&action).map_err(ActorError::from)?;
                episode_return += step.reward;
                if step.terminated || step.truncated {
                    break;
                }
            }
            returns.push(episode_return);
        }
        log.write(&EvalRow {
            train_step: next,
            env_step: config.random_steps + next,
            update: snapshot.policy_version,
            permutation,
            returns,
        })?;
        heartbeat.beat().map_err(ActorError::from)?;
        done += 1;
        next += config.eval_every;
    }
    Ok(done)
}
