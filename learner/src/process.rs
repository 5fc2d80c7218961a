//! The learner process: takes in transitions from every actor, trains at
//! one update per training transition, publishes params and progress, and
//! saves a policy file at every evaluation point for the evaluation actor.

use crate::checkpoint::{self, CheckpointError, LearnerState};
use crate::logs::{ConnectivityRecorder, MetricsBlock};
use actor::params::snapshot_of;
use actor::policy_file::{policy_path, save_policy};
use agents::Agent;
use noise::{NoiseKey, NoiseSource};
use protocol::{
    Command, ControlSubscriber, EnvSpecPublisher, HeartbeatPublisher, Incoming, ParamsPublisher, ProcessNode, Progress,
    ProgressNotifier, ProgressPublisher, Role, RunId, RunState, TransitionDims, TransitionListener,
    TransitionSubscriber,
};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use replay::{Batch, ReplayBuffer, TransitionRef};
use runconfig::{ConnectivityLog, MetricsLog, Streams, Sync, TrainConfig};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tasks::{Assets, Task};

/// How long a learner with nothing to do sleeps before looking again
/// (a transition event wakes it sooner).
const IDLE_WAIT: Duration = Duration::from_millis(50);

/// Why the learner stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The run config is unreadable.
    #[error(transparent)]
    Config(#[from] runconfig::ConfigFileError),
    /// Training failed.
    #[error(transparent)]
    Train(#[from] crate::TrainError),
    /// A channel could not be opened.
    #[error("cannot open a channel: {0}")]
    Open(#[from] protocol::OpenError),
    /// The env-spec record could not be published.
    #[error(transparent)]
    Handshake(#[from] protocol::HandshakeError),
    /// Publishing failed.
    #[error("publishing to the actors: {0}")]
    Send(#[from] protocol::SendError),
    /// Receiving failed.
    #[error("receiving from the actors: {0}")]
    Receive(#[from] protocol::ReceiveError),
    /// Waiting failed.
    #[error("waiting for actors: {0}")]
    Wait(#[from] protocol::WaitError),
    /// A log could not be written.
    #[error(transparent)]
    Log(#[from] runconfig::RunDirError),
    /// A policy file could not be written.
    #[error(transparent)]
    Policy(#[from] actor::policy_file::PolicyFileError),
    /// The checkpoint could not be written, or the one to resume from is refused.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

/// What a learner run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnerReport {
    /// Transitions taken in over the whole run (a resumed run: including
    /// those of its checkpoint).
    pub transitions: u64,
    /// Transitions and updates of this process alone (a resumed run: after
    /// its checkpoint).
    pub this_process: (u64, u64),
    /// Transitions refused as malformed.
    pub rejected: u64,
    /// Updates done.
    pub updates: u64,
    /// Whether the run reached its last step (false: stopped early).
    pub completed: bool,
    /// Seconds from the first transition taken in to the last.
    pub seconds: f64,
}

/// The folder of a run's saved policies.
pub fn policies_dir(run_dir: &Path) -> PathBuf {
    actor::policies_dir(run_dir)
}

/// Runs the learner of the run in `run_dir` until every env step of the run
/// has been trained on, or the launcher stops it. With `resume`, it continues
/// from the run's `checkpoint.bin` (counters, agent, replay, streams), cuts
/// the logs back to the checkpoint's update and appends to them; the
/// launcher starts the other processes only after the first progress record,
/// so nobody reads the logs or policy files before that.
pub fn run_learner(run_dir: &Path, run_id: &RunId, resume: bool) -> Result<LearnerReport, LearnerError> {
    let config: TrainConfig = runconfig::load(&run_dir.join("config.json"))?;
    let task = Task::new(config.task, &Assets::locate(None)).map_err(crate::TrainError::from)?;
    let spec = task.spec().clone();
    let noise = NoiseSource::new(&config.noise, spec.obs_dim, config.seed).map_err(crate::TrainError::from)?;
    if let noise::NoiseDistribution::Imitated { histograms, .. } = &config.noise.distribution {
        noise.check_task(spec.name.id(), histograms).map_err(crate::TrainError::from)?;
    }
    let (d_og, d_ene, a) = (spec.obs_dim, noise.noisy_dim(), spec.action_dim);
    let streams = Streams::of(config.seed);
    let positions = noise.clone();
    let policies = policies_dir(run_dir);
    let mut state = if resume {
        let started = Instant::now();
        let state = checkpoint::load(run_dir, &config, d_ene, (&spec.action_low, &spec.action_high), noise)?;
        remove_policies_after(&policies, state.agent.updates())?;
        let cut = runconfig::truncate_logs_after(run_dir, state.agent.updates())?;
        eprintln!(
            "learner: resumed from {} at update {} ({} transitions) in {:.2} s; removed {cut} log rows written after it",
            checkpoint::CHECKPOINT_FILE,
            state.agent.updates(),
            state.transitions_received,
            started.elapsed().as_secs_f64()
        );
        state
    } else {
        LearnerState {
            agent: Agent::new(config.agent.clone(), d_ene, &spec.action_low, &spec.action_high, streams.agent)
                .map_err(crate::TrainError::from)?,
            replay: ReplayBuffer::new(config.replay, noise, a).map_err(|e| crate::TrainError::Replay(e.to_string()))?,
            sample_rng: Xoshiro256PlusPlus::seed_from_u64(streams.sampling),
            transitions_received: 0,
            permutation: 0,
        }
    };
    let resumed_at = (state.transitions_received, state.agent.updates());
    let mut connectivity = ConnectivityRecorder::new(positions, resume.then_some(resumed_at.1));
    let mut batch = crate::update::new_batch(config.agent.batch_size, d_ene, a);
    let (mut metrics_log, mut connectivity_log) = if resume {
        (MetricsLog::append(run_dir)?, ConnectivityLog::append(run_dir)?)
    } else {
        (MetricsLog::create(run_dir)?, ConnectivityLog::create(run_dir)?)
    };
    std::fs::create_dir_all(&policies)
        .map_err(|source| runconfig::RunDirError::Io { path: policies.clone(), source })?;

    let node = ProcessNode::new(run_id, Role::Learner, 0, actor::capacity(&config))?;
    let env_spec = actor::env_spec(&config, d_og, d_ene, a);
    let spec_publisher = EnvSpecPublisher::open(&node, &env_spec)?;
    let dims = TransitionDims { original_dim: d_og as u32, action_dim: a as u32 };
    let mut transitions = TransitionSubscriber::open(&node, dims)?;
    let listener = TransitionListener::open(&node)?;
    let snapshot = |agent: &Agent<f32>| {
        snapshot_of(agent.actor(), agent.head(), agent.updates(), &spec.action_low, &spec.action_high)
    };
    let first = snapshot(&state.agent);
    let params = ParamsPublisher::open(&node, first.encoded_len())?;
    let progress_publisher = ProgressPublisher::open(&node)?;
    let progress_notifier = ProgressNotifier::open(&node)?;
    let mut control = ControlSubscriber::open(&node)?;
    let mut heartbeat = HeartbeatPublisher::open(&node, 0)?;

    let total = config.random_steps + config.train_steps;
    let mut progress = Progress::new(RunState::Running);
    progress.random_steps = config.random_steps;
    progress.transitions_received = state.transitions_received;
    progress.updates = state.agent.updates();
    progress.policy_version = state.agent.updates();
    let allowed = |received: u64| match config.system.sync {
        Sync::Lockstep => received + 1,
        Sync::Bounded { max_lead } => received + max_lead,
    };
    // Progress goes out once per quarter of the allowed lead (a wake-up is a
    // syscall, and every publish moves shared cache lines between the cores),
    // which frees a blocked actor long before it would starve, and once more
    // before the learner itself sleeps.
    let notify_every = match config.system.sync {
        Sync::Lockstep => 1,
        Sync::Bounded { max_lead } => (max_lead / 4).max(1),
    };
    let mut unannounced = 0u64;
    params.publish(&first)?;
    if !resume {
        if config.train_steps > 0 {
            save_policy(&first, &policy_path(&policies, 0))?;
        }
        connectivity.record(&state.agent, 0, 0, Some(&mut connectivity_log))?;
    }
    progress.env_steps_allowed = allowed(progress.transitions_received).min(total);
    progress_publisher.publish(&progress)?;
    progress_notifier.notify()?;

    let mut block = MetricsBlock::new();
    let mut lag_sum = 0u64;
    let mut lag_count = 0u64;
    let mut last_refresh = Instant::now();
    let mut completed = false;
    let mut first_transition: Option<Instant> = None;
    let mut last_transition: Option<Instant> = None;
    loop {
        let stop = matches!(control.latest()?.and_then(|c| c.command()), Some(Command::Stop));
        if stop || node.termination_requested() {
            break;
        }
        let mut took_any = false;
        while progress.transitions_received < total {
            let Some(incoming) = transitions.receive()? else { break };
            let sample = match incoming {
                Incoming::Transition(sample) => sample,
                Incoming::Rejected(rejection) => {
                    eprintln!(
                        "learner: rejected a transition (claimed actor {}): {}",
                        rejection.actor_id, rejection.error
                    );
                    continue;
                }
            };
            took_any = true;
            first_transition.get_or_insert_with(Instant::now);
            let view = sample.view();
            let header = view.header();
            let key = |k: &protocol::WireNoiseKey| NoiseKey {
                stream: k.stream,
                obs_index: k.obs_index,
                permutation: k.permutation,
            };
            let (obs_key, next_obs_key) = (key(&header.obs_key), key(&header.next_obs_key));
            state
                .replay
                .push(TransitionRef {
                    obs: view.obs(),
                    obs_key,
                    action: view.action(),
                    reward: header.reward,
                    terminated: header.terminated != 0,
                    next_obs: view.next_obs(),
                    next_obs_key,
                })
                .map_err(|e| crate::TrainError::Replay(e.to_string()))?;
            if next_obs_key.permutation > state.permutation {
                state.permutation = next_obs_key.permutation;
                state.replay.set_current_permutation(state.permutation);
            }
            progress.transitions_received += 1;
            last_transition = Some(Instant::now());
            if progress.transitions_received > config.random_steps {
                lag_sum += state.agent.updates().saturating_sub(header.policy_version);
                lag_count += 1;
                update(&mut state, &mut batch, &mut block)?;
                let updates = state.agent.updates();
                if updates % config.system.params_every == 0 {
                    params.publish(&snapshot(&state.agent))?;
                    progress.policy_version = updates;
                }
                let eval_point = updates.is_multiple_of(config.eval_every);
                if eval_point {
                    save_policy(&snapshot(&state.agent), &policy_path(&policies, updates))?;
                }
                if eval_point || block.topology_updated {
                    connectivity.record(
                        &state.agent,
                        state.permutation,
                        progress.transitions_received,
                        Some(&mut connectivity_log),
                    )?;
                    block.topology_updated = false;
                }
                if updates % config.log_every == 0 {
                    let mut row = block.finish(progress.transitions_received, updates);
                    row.policy_lag = lag_sum as f64 / lag_count.max(1) as f64;
                    (lag_sum, lag_count) = (0, 0);
                    metrics_log.write(&row)?;
                }
                if config.checkpoint_every > 0 && updates % config.checkpoint_every == 0 {
                    save_checkpoint(run_dir, &config, &mut state, progress.transitions_received)?;
                }
            } else if progress.transitions_received == config.random_steps && config.checkpoint_every > 0 {
                // A run killed during training resumes without redoing the
                // random phase.
                save_checkpoint(run_dir, &config, &mut state, progress.transitions_received)?;
            }
            progress.updates = state.agent.updates();
            progress.env_steps_allowed = allowed(progress.transitions_received).min(total);
            unannounced += 1;
            if unannounced >= notify_every {
                progress_publisher.publish(&progress)?;
                progress_notifier.notify()?;
                unannounced = 0;
            }
            if progress.transitions_received.is_multiple_of(1000) {
                heartbeat.beat()?;
            }
        }
        if progress.transitions_received >= total {
            completed = true;
            break;
        }
        if last_refresh.elapsed() > Duration::from_secs(1) {
            spec_publisher.refresh()?;
            params.refresh()?;
            progress_publisher.refresh()?;
            heartbeat.beat()?;
            last_refresh = Instant::now();
        }
        if !took_any {
            if unannounced > 0 {
                progress_publisher.publish(&progress)?;
                progress_notifier.notify()?;
                unannounced = 0;
            }
            listener.wait(IDLE_WAIT)?;
        }
    }
    connectivity.record(&state.agent, state.permutation, progress.transitions_received, Some(&mut connectivity_log))?;
    save_policy(&snapshot(&state.agent), &run_dir.join("final_policy.bin"))?;
    // Unless the last update's checkpoint already holds every transition.
    if config.checkpoint_every > 0 && state.transitions_received != progress.transitions_received {
        save_checkpoint(run_dir, &config, &mut state, progress.transitions_received)?;
    }
    progress.state = RunState::Stopping.code();
    progress_publisher.publish(&progress)?;
    progress_notifier.notify()?;
    Ok(LearnerReport {
        transitions: progress.transitions_received,
        this_process: (progress.transitions_received - resumed_at.0, state.agent.updates() - resumed_at.1),
        rejected: transitions.rejected(),
        updates: state.agent.updates(),
        completed,
        // Not to the end of the run: the final saves (and a checkpoint after the last random
        // step) are no part of the rates printed from this.
        seconds: match (first_transition, last_transition) {
            (Some(first), Some(last)) => (last - first).as_secs_f64(),
            _ => 0.0,
        },
    })
}

fn update(state: &mut LearnerState, batch: &mut Batch, block: &mut MetricsBlock) -> Result<(), LearnerError> {
    let LearnerState { agent, replay, sample_rng, .. } = state;
    block.add(&crate::update::sample_and_update(agent, replay, sample_rng, batch)?);
    Ok(())
}

/// Writes the checkpoint after `received` transitions and logs its size and
/// duration.
fn save_checkpoint(
    run_dir: &Path,
    config: &TrainConfig,
    state: &mut LearnerState,
    received: u64,
) -> Result<(), LearnerError> {
    let started = Instant::now();
    state.transitions_received = received;
    let bytes = checkpoint::save(run_dir, config, state)?;
    eprintln!(
        "learner: checkpoint at update {}: {:.1} MB in {:.2} s",
        state.agent.updates(),
        bytes as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Removes the policy files of evaluation points after update `updates`: a
/// killed run wrote them after its last checkpoint, and the resumed run
/// writes its own.
fn remove_policies_after(policies: &Path, updates: u64) -> Result<(), LearnerError> {
    let io = |source| runconfig::RunDirError::Io { path: policies.to_owned(), source };
    let Ok(entries) = std::fs::read_dir(policies) else { return Ok(()) };
    for entry in entries {
        let path = entry.map_err(io)?.path();
        let name = path.file_name().and_then(|s| s.to_str()).unwrap_or_default();
        let update =
            name.strip_prefix("policy-").and_then(|n| n.strip_suffix(".bin")).and_then(|n| n.parse::<u64>().ok());
        if update.is_some_and(|u| u > updates) {
            std::fs::remove_file(&path).map_err(io)?;
        }
    }
    Ok(())
}
