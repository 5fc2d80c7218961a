//! The training actor's loop: one noisy task, the newest params, every
//! transition to the learner, never more than the allowed lead ahead of it.

use crate::params::{SnapshotError, policy_of};
use agents::Policy;
use protocol::{
    Capacity, Command, ControlSubscriber, EnvSpec, EnvSpecSubscriber, HeartbeatPublisher, ParamsSubscriber,
    ProcessNode, Progress, ProgressListener, ProgressSubscriber, Role, RunId, RunState, Transition, TransitionDims,
    TransitionNotifier, TransitionPublisher, WireNoiseKey,
};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use runconfig::{Streams, Sync, TrainConfig};
use std::path::PathBuf;
use std::time::Duration;
use tasks::{Assets, NoisyTask, Task};

/// How long to wait for the learner at start before giving up.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(120);
/// How often a waiting actor looks again (events usually wake it sooner).
const POLL: Duration = Duration::from_millis(100);
/// Transitions sent per wake-up of the learner. A wake-up is a syscall that
/// costs about a fifth of a HalfCheetah step; the learner polls while it
/// trains, and every wait of this actor is preceded by a wake-up, so nobody
/// sleeps on unannounced transitions.
const NOTIFY_EVERY: u64 = 32;
/// Steps between reads of the learner's progress and the launcher's control
/// while the cached progress allows stepping.
const CHECK_EVERY: u64 = 32;

/// Who this actor is.
#[derive(Debug, Clone)]
pub struct ActorIdentity {
    /// The run folder (holds `config.json`).
    pub run_dir: PathBuf,
    /// The run's shared-memory namespace.
    pub run_id: RunId,
    /// `0..actors`.
    pub actor_id: u32,
    /// Restarts of this actor so far (0 for the first start).
    pub generation: u32,
    /// The run is resumed from a checkpoint: this actor's step count starts
    /// at its share of the transitions the learner already has, so the
    /// random phase continues where the killed run left it.
    pub resume: bool,
}

/// Why an actor stopped with an error.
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
    /// A channel could not be opened.
    #[error("cannot open a channel: {0}")]
    Open(#[from] protocol::OpenError),
    /// The learner's environment or protocol differs from this actor's.
    #[error(transparent)]
    Handshake(#[from] protocol::HandshakeError),
    /// Waiting for the learner failed or timed out.
    #[error("waiting for the learner: {0}")]
    Wait(#[from] protocol::WaitError),
    /// Sending failed (e.g. the learner stopped taking transitions).
    #[error("sending a transition: {0}")]
    Send(#[from] protocol::SendError),
    /// Receiving params or progress failed.
    #[error("receiving from the learner: {0}")]
    Receive(#[from] protocol::ReceiveError),
    /// Published params do not fit this actor.
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    /// The actor id is outside the run's actors.
    #[error("actor id {actor_id} is out of range: the run has {actors} actors (ids 0..{actors})")]
    ActorId {
        /// The id given.
        actor_id: u32,
        /// Actors of the run.
        actors: u32,
    },
}

/// What a finished actor did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorReport {
    /// Transitions sent.
    pub steps: u64,
    /// Episodes finished.
    pub episodes: u64,
}

/// The env-spec record of a run, as every process of it must agree on.
pub fn env_spec(config: &TrainConfig, original_dim: usize, noisy_dim: usize, action_dim: usize) -> EnvSpec {
    let (noise_kind, noise_mean, noise_std) = match &config.noise.distribution {
        noise::NoiseDistribution::Gaussian { mean, std } => (0, *mean, *std),
        noise::NoiseDistribution::Imitated { .. } => (1, 0.0, 0.0),
    };
    EnvSpec {
        task: config.task.name.id().to_owned(),
        original_dim: original_dim as u32,
        noisy_dim: noisy_dim as u32,
        action_dim: action_dim as u32,
        noise_fraction: config.noise.noise_fraction.get(),
        noise_mean,
        noise_std,
        noise_kind,
        permute_every: config.noise.permute_every.unwrap_or(0),
        run_seed: config.seed,
    }
}

/// The processes a run's channels are sized for.
pub fn capacity(config: &TrainConfig) -> Capacity {
    Capacity { max_actors: config.system.actors, max_eval_actors: 1 }
}

/// This actor's share of the run's random-action steps: the shares of all
/// actors add up to `random_steps`.
pub fn random_share(random_steps: u64, actors: u32, actor_id: u32) -> u64 {
    let (base, extra) = (random_steps / u64::from(actors), random_steps % u64::from(actors));
    base + u64::from(u64::from(actor_id) < extra)
}

/// Whether an actor that has sent `steps` transitions may send another.
fn may_step(sync: Sync, progress: &Progress, steps: u64, actors: u32) -> bool {
    match sync {
        Sync::Lockstep => steps <= progress.transitions_received && progress.env_steps_allowed > steps,
        Sync::Bounded { .. } => steps * u64::from(actors) < progress.env_steps_allowed,
    }
}

/// Runs a training actor until the learner stops the run.
pub fn run_actor(who: &ActorIdentity) -> Result<ActorReport, ActorError> {
    let config = runconfig::load(&who.run_dir.join("config.json"))?;
    let actors = config.system.actors;
    if who.actor_id >= actors {
        return Err(ActorError::ActorId { actor_id: who.actor_id, actors });
    }
    let stream_id = runconfig::actor_stream_id(who.actor_id, who.generation);
    let task = Task::new(config.task, &Assets::locate(None))?;
    let mut env = NoisyTask::new(task, &config.noise, config.seed, stream_id)?;
    let spec = env.task_spec().clone();
    let (d_og, a) = (spec.obs_dim, spec.action_dim);

    let node = ProcessNode::new(&who.run_id, Role::Actor, who.actor_id, capacity(&config))?;
    EnvSpecSubscriber::open(&node)?.handshake(&env_spec(&config, d_og, env.obs_dim(), a), STARTUP_TIMEOUT)?;
    let dims = TransitionDims { original_dim: d_og as u32, action_dim: a as u32 };
    let publisher = TransitionPublisher::open(&node, dims, who.generation)?;
    publisher.wait_for_subscriber(STARTUP_TIMEOUT)?;
    let notifier = TransitionNotifier::open(&node)?;
    let mut params = ParamsSubscriber::open(&node)?;
    let mut progress_sub = ProgressSubscriber::open(&node)?;
    let progress_listener = ProgressListener::open(&node)?;
    let mut control = ControlSubscriber::open(&node)?;
    let mut heartbeat = HeartbeatPublisher::open(&node, who.generation)?;

    let streams = Streams::actor(config.seed, stream_id);
    let mut action_rng = Xoshiro256PlusPlus::seed_from_u64(streams.random_actions);
    let mut exploration_rng = Xoshiro256PlusPlus::seed_from_u64(streams.exploration);
    let random = random_share(config.random_steps, actors, who.actor_id);
    let mut policy: Option<(u64, Policy)> = None;
    let mut progress = progress_sub.wait_for_value(STARTUP_TIMEOUT)?;
    // A resumed actor counts the steps before the checkpoint as if it had
    // made its share of them (the first progress holds the learner's count).
    let resumed_steps = if who.resume { progress.transitions_received / u64::from(actors) } else { 0 };
    let (mut obs, mut action_f32) = (vec![0.0f32; d_og], vec![0.0f32; a]);
    let mut report = ActorReport { steps: 0, episodes: 0 };
    let mut unannounced = 0u64;
    let wait_for_learner = |unannounced: &mut u64| -> Result<(), ActorError> {
        if *unannounced > 0 {
            notifier.notify()?;
            *unannounced = 0;
        }
        progress_listener.wait(POLL)?;
        Ok(())
    };
    // A PENE's permutation is the run's: the one of the learner's training steps at each
    // episode start (in lockstep exactly train-local's count). Every change is logged as a
    // JSON line, for scripts and tests.
    let mut permutation: Option<u32> = None;
    let mut start_episode = |env: &mut NoisyTask, progress: &Progress| {
        let index = env.permutation_for(progress.updates);
        if config.noise.permute_every.is_some() && permutation != Some(index) {
            let line = serde_json::json!({
                "event": "permutation", "actor": who.actor_id, "permutation": index, "train_step": progress.updates,
            });
            eprintln!("{line}");
            permutation = Some(index);
        }
        env.reset(index);
    };
    start_episode(&mut env, &progress);
    // The learner's progress and the launcher's control are read again
    // whenever the cached progress forbids a step, after every wait, and
    // every CHECK_EVERY steps (a stop is then seen within a millisecond or
    // so); reading them at every step cost a few percent of the env rate.
    let mut recheck = true;
    loop {
        let steps = resumed_steps + report.steps;
        if recheck
            || report.steps.is_multiple_of(CHECK_EVERY)
            || !may_step(config.system.sync, &progress, steps, actors)
        {
            recheck = false;
            if let Some(latest) = progress_sub.latest()? {
                progress = latest;
            }
            let stop_requested = matches!(control.latest()?.and_then(|c| c.command()), Some(Command::Stop));
            if node.termination_requested() || stop_requested || progress.run_state() == Some(RunState::Stopping) {
                return Ok(report);
            }
            if !may_step(config.system.sync, &progress, steps, actors) {
                wait_for_learner(&mut unannounced)?;
                recheck = true;
                continue;
            }
        }
        let (action, policy_version) = if steps < random {
            let action: Vec<f64> =
                spec.action_low.iter().zip(&spec.action_high).map(|(l, h)| action_rng.random_range(*l..*h)).collect();
            (action, 0)
        } else {
            refresh_policy(&mut policy, &mut params, &config, &spec, &progress)?;
            let Some((version, policy)) = policy.as_mut() else {
                // Lockstep: the params of this step are not published yet.
                wait_for_learner(&mut unannounced)?;
                recheck = true;
                continue;
            };
            (policy.act(env.observation(), Some(&mut exploration_rng)), *version)
        };
        obs.copy_from_slice(env.original());
        let obs_key = env.key();
        let step = env.step(&action)?;
        for (dst, &v) in action_f32.iter_mut().zip(&action) {
            *dst = v as f32;
        }
        let next_key = env.key();
        publisher.send(&Transition {
            env_step: steps,
            policy_version,
            obs_key: WireNoiseKey::new(obs_key.stream, obs_key.obs_index, obs_key.permutation),
            next_obs_key: WireNoiseKey::new(next_key.stream, next_key.obs_index, next_key.permutation),
            reward: step.reward as f32,
            terminated: step.terminated,
            truncated: step.truncated,
            obs: &obs,
            next_obs: env.original(),
            action: &action_f32,
        })?;
        unannounced += 1;
        if unannounced == NOTIFY_EVERY {
            notifier.notify()?;
            unannounced = 0;
        }
        report.steps += 1;
        if step.terminated || step.truncated {
            report.episodes += 1;
            start_episode(&mut env, &progress);
        }
        if report.steps.is_multiple_of(1000) {
            heartbeat.beat()?;
        }
    }
}

/// Takes the newest params if they changed. In lockstep the policy must be
/// exactly the one the learner has after the transitions it took in, so an
/// older one is dropped and the caller waits.
fn refresh_policy(
    policy: &mut Option<(u64, Policy)>,
    params: &mut ParamsSubscriber,
    config: &TrainConfig,
    spec: &tasks::TaskSpec,
    progress: &Progress,
) -> Result<(), ActorError> {
    let exploration = config.agent.exploration_noise;
    if policy.is_none() && config.system.sync != Sync::Lockstep {
        let snapshot = params.wait_for_params(STARTUP_TIMEOUT)?;
        *policy =
            Some((snapshot.policy_version, policy_of(&snapshot, exploration, &spec.action_low, &spec.action_high)?));
    }
    if let Some(snapshot) = params.receive_latest()? {
        let newer = policy.as_ref().is_none_or(|(v, _)| snapshot.policy_version != *v);
        if newer {
            let built = policy_of(&snapshot, exploration, &spec.action_low, &spec.action_high)?;
            *policy = Some((snapshot.policy_version, built));
        }
    }
    if config.system.sync == Sync::Lockstep && policy.as_ref().is_some_and(|(v, _)| *v != progress.policy_version) {
        *policy = None;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_shares_add_up() {
        for (steps, actors) in [(25_000, 1), (25_000, 3), (10, 4), (0, 2)] {
            let total: u64 = (0..actors).map(|id| random_share(steps, actors, id)).sum();
            assert_eq!(total, steps);
        }
        assert_eq!(random_share(25_000, 1, 0), 25_000);
    }

    #[test]
    fn flow_control() {
        let mut p = Progress::new(RunState::Running);
        p.env_steps_allowed = 64;
        assert!(may_step(Sync::Bounded { max_lead: 64 }, &p, 31, 2));
        assert!(!may_step(Sync::Bounded { max_lead: 64 }, &p, 32, 2));
        p.transitions_received = 5;
        p.env_steps_allowed = 6;
        assert!(may_step(Sync::Lockstep, &p, 5, 1));
        assert!(!may_step(Sync::Lockstep, &p, 6, 1));
    }
}
