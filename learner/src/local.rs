//! The single-process trainer: one process steps the noisy task, fills the
//! replay buffer and updates the agent, one update per training step. It is
//! the reference the distributed system reproduces.

use crate::logs::{ConnectivityRecorder, MetricsBlock};
use agents::{Agent, AgentError, Connectivity};
use noise::NoiseConfigError;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use replay::ReplayBuffer;
use runconfig::{EVAL_ACTOR_ID, EvalRow, RunDir, RunDirError, Streams, TrainConfig};
use std::path::Path;
use tasks::{Assets, NoisyTask, StepError, Task, TaskError};

/// A run could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A configuration value is invalid.
    #[error("invalid run configuration: {0}")]
    Config(String),
    /// The task could not be created.
    #[error(transparent)]
    Task(#[from] TaskError),
    /// The noise settings are invalid.
    #[error(transparent)]
    Noise(#[from] NoiseConfigError),
    /// The agent could not be built or updated.
    #[error(transparent)]
    Agent(#[from] AgentError),
    /// The replay buffer refused a setting or a transition.
    #[error("replay buffer: {0}")]
    Replay(String),
    /// The run folder could not be written.
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    /// The environment refused an action.
    #[error(transparent)]
    Step(#[from] StepError),
    /// The final policy could not be saved.
    #[error(transparent)]
    Policy(#[from] actor::policy_file::PolicyFileError),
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

/// Runs `config` to the end. Logs go to `run_dir` if given; `on_progress`
/// is called every 1,000 env steps and after every evaluation.
pub fn train_local(
    config: &TrainConfig,
    assets: &Assets,
    run_dir: Option<&Path>,
    on_progress: &mut dyn FnMut(&Progress),
) -> Result<RunSummary, TrainError> {
    config.validate().map_err(TrainError::Config)?;
    let streams = Streams::of(config.seed);
    let mut env = NoisyTask::new(Task::new(config.task, assets)?, &config.noise, config.seed, 0)?;
    let mut eval_env = NoisyTask::new(Task::new(config.task, assets)?, &config.noise, config.seed, EVAL_ACTOR_ID)?;
    let spec = env.task_spec().clone();
    let (d_og, d_ene, a) = (spec.obs_dim, env.obs_dim(), spec.action_dim);
    let mut agent = Agent::<f32>::new(config.agent.clone(), d_ene, &spec.action_low, &spec.action_high, streams.agent)?;
    let mut replay = ReplayBuffer::new(config.replay, env.noise_source().clone(), a)
        .map_err(|e| TrainError::Replay(e.to_string()))?;
    let mut connectivity = ConnectivityRecorder::new(env.noise_source().clone(), None);
    let mut run_dir = run_dir.map(|dir| RunDir::create(dir, config)).transpose()?;
    let actor_streams = Streams::actor(config.seed, 0);
    let mut action_rng = Xoshiro256PlusPlus::seed_from_u64(actor_streams.random_actions);
    let mut exploration_rng = Xoshiro256PlusPlus::seed_from_u64(actor_streams.exploration);
    let mut sample_rng = Xoshiro256PlusPlus::seed_from_u64(streams.sampling);
    let mut batch = crate::update::new_batch(config.agent.batch_size, d_ene, a);

    let total = config.random_steps + config.train_steps;
    let mut progress = Progress { total_env_steps: total, ..Progress::default() };
    let mut evals = Vec::new();
    let mut block = MetricsBlock::new();
    let mut obs_original = vec![0.0f32; d_og];
    let mut action_f32 = vec![0.0f32; a];
    // A PENE's permutation follows the run's training steps (updates done), read at every
    // episode start.
    env.reset(env.permutation_for(agent.updates()));
    for env_step in 0..total {
        let training = env_step >= config.random_steps;
        let train_step = env_step.saturating_sub(config.random_steps);
        if training && train_step % config.eval_every == 0 {
            let row = evaluate(&mut agent, &mut eval_env, config, train_step, env_step)?;
            connectivity.record(
                &agent,
                replay.current_permutation(),
                env_step,
                run_dir.as_mut().map(|d| &mut d.connectivity),
            )?;
            finish_eval(row, &mut evals, &mut progress, run_dir.as_mut(), on_progress)?;
        }
        // The run's current permutation is the one of the newest transition, as the learner
        // process takes it from every transition it receives: a switch at a reset counts from
        // the first transition of the new episode on.
        replay.set_current_permutation(env.key().permutation);
        let action: Vec<f64> = if training {
            agent.act(env.observation(), Some(&mut exploration_rng))?
        } else {
            spec.action_low.iter().zip(&spec.action_high).map(|(l, h)| action_rng.random_range(*l..*h)).collect()
        };
        obs_original.copy_from_slice(env.original());
        let obs_key = env.key();
        let step = env.step(&action)?;
        for (dst, &v) in action_f32.iter_mut().zip(&action) {
            *dst = v as f32;
        }
        let transition = replay::TransitionRef {
            obs: &obs_original,
            obs_key,
            action: &action_f32,
            reward: step.reward as f32,
            terminated: step.terminated,
            next_obs: env.original(),
            next_obs_key: env.key(),
        };
        replay.push(transition).map_err(|e| TrainError::Replay(e.to_string()))?;
        if step.terminated || step.truncated {
            env.reset(env.permutation_for(agent.updates()));
        }
        if training {
            let metrics = crate::update::sample_and_update(&mut agent, &mut replay, &mut sample_rng, &mut batch)?;
            block.add(&metrics);
            if metrics.topology_updated {
                connectivity.record(
                    &agent,
                    replay.current_permutation(),
                    env_step + 1,
                    run_dir.as_mut().map(|d| &mut d.connectivity),
                )?;
            }
            if agent.updates() % config.log_every == 0 {
                let row = block.finish(env_step + 1, agent.updates());
                progress.updates_per_second = row.updates_per_second;
                if let Some(dir) = run_dir.as_mut() {
                    dir.metrics.write(&row)?;
                }
            }
        }
        if (env_step + 1) % 1000 == 0 {
            progress.env_step = env_step + 1;
            progress.updates = agent.updates();
            on_progress(&progress);
        }
    }
    if config.train_steps > 0 && config.train_steps.is_multiple_of(config.eval_every) {
        let row = evaluate(&mut agent, &mut eval_env, config, config.train_steps, total)?;
        finish_eval(row, &mut evals, &mut progress, run_dir.as_mut(), on_progress)?;
    }
    connectivity.record(&agent, replay.current_permutation(), total, run_dir.as_mut().map(|d| &mut d.connectivity))?;
    if let Some(dir) = &run_dir {
        let final_policy = actor::params::snapshot_of(
            agent.actor(),
            agent.head(),
            agent.updates(),
            &spec.action_low,
            &spec.action_high,
        );
        actor::policy_file::save_policy(&final_policy, &dir.path().join("final_policy.bin"))?;
    }
    let connectivity = agent.connectivity(&connectivity.original_positions(replay.current_permutation()));
    Ok(RunSummary { evals, env_steps: total, updates: agent.updates(), connectivity })
}

fn finish_eval(
    row: EvalRow,
    evals: &mut Vec<EvalRow>,
    progress: &mut Progress,
    run_dir: Option<&mut RunDir>,
    on_progress: &mut dyn FnMut(&Progress),
) -> Result<(), TrainError> {
    if let Some(dir) = run_dir {
        dir.eval.write(&row)?;
    }
    progress.last_eval = Some(row.returns.iter().sum::<f64>() / row.returns.len() as f64);
    on_progress(progress);
    evals.push(row);
    Ok(())
}

/// `episodes` deterministic episodes on the evaluation environment, with the
/// permutation of training step `train_step`.
pub fn evaluate(
    agent: &mut Agent<f32>,
    env: &mut NoisyTask,
    config: &TrainConfig,
    train_step: u64,
    env_step: u64,
) -> Result<EvalRow, TrainError> {
    let mut returns = Vec::with_capacity(config.eval_episodes as usize);
    let permutation = env.permutation_for(train_step);
    for _ in 0..config.eval_episodes {
        env.reset(permutation);
        let mut episode_return = 0.0;
        loop {
            let action = agent.act(env.observation(), None::<&mut Xoshiro256PlusPlus>)?;
            let step = env.step(&action)?;
            episode_return += step.reward;
            if step.terminated || step.truncated {
                break;
            }
        }
        returns.push(episode_return);
    }
    Ok(EvalRow { train_step, env_step, update: agent.updates(), permutation, returns })
}
