//! The training actor's loop: one noisy task, the newest params, every
//! transition to the learner, never more than the allowed lead ahead of it.
//! The same loop runs in an actor process (over shared memory) and in
//! `train-local` (in-process).

use crate::ActorError;
use agents::Policy;
use params::{ParamsSnapshot, policy_of};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use runconfig::{Streams, TrainConfig};
use std::time::Duration;
use tasks::{Environment, NoisyTask, TaskSpec};
use transport::{ActorEnd, FlowControl, Progress, RunState, Transition};

/// How long an actor waits for the learner at start before giving up.
pub use transport::shm::STARTUP_TIMEOUT;
/// How often a waiting actor looks again (progress events usually wake it sooner).
const POLL: Duration = Duration::from_millis(100);
/// Steps between reads of the learner's progress and the stop requests while the cached
/// progress allows stepping (a stop is then seen within a millisecond or so; reading them at
/// every step cost a few percent of the env rate).
const CHECK_EVERY: u64 = 32;

/// Where one actor stands in its run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorPlace {
    /// `0..actors`.
    pub actor_id: u32,
    /// Its noise and seed stream ([`runconfig::actor_stream_id`]).
    pub stream_id: u32,
    /// The actor joins a run resumed from a checkpoint: its step count starts at its share of
    /// the transitions the learner already has, so the random phase continues where the killed
    /// run left it.
    pub joining: bool,
}

/// What a finished actor did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorReport {
    /// Transitions sent.
    pub steps: u64,
    /// Episodes finished.
    pub episodes: u64,
}

/// This actor's share of the run's random-action steps: the shares of all actors add up to
/// `random_steps`.
pub fn random_share(random_steps: u64, actors: u32, actor_id: u32) -> u64 {
    let (base, extra) = (random_steps / u64::from(actors), random_steps % u64::from(actors));
    base + u64::from(u64::from(actor_id) < extra)
}

/// Steps `env` with the newest params from `link` and sends every transition to it, within
/// the flow control, until the learner or the launcher ends the run.
pub fn actor_loop<L: ActorEnd + ?Sized, E: Environment>(
    config: &TrainConfig,
    env: &mut NoisyTask<E>,
    link: &mut L,
    place: ActorPlace,
) -> Result<ActorReport, ActorError> {
    let actors = config.system.actors;
    let spec = env.task_spec().clone();
    let flow = FlowControl::new(&config.system, config.random_steps + config.train_steps);
    let streams = Streams::actor(config.seed, place.stream_id);
    let mut action_rng = Xoshiro256PlusPlus::seed_from_u64(streams.random_actions);
    let mut exploration_rng = Xoshiro256PlusPlus::seed_from_u64(streams.exploration);
    let random = random_share(config.random_steps, actors, place.actor_id);
    let mut policy: Option<(u64, Policy)> = None;
    let mut progress = link.wait_for_progress(STARTUP_TIMEOUT)?;
    // A joining actor counts the run's steps so far as if it had made its share of them (the
    // first progress holds the learner's count).
    let resumed_steps = if place.joining { progress.transitions_received / u64::from(actors) } else { 0 };
    let (mut obs, mut action_f32) = (vec![0.0f32; spec.obs_dim], vec![0.0f32; spec.action_dim]);
    let mut report = ActorReport { steps: 0, episodes: 0 };
    let wait_for_learner = |link: &mut L| -> Result<(), ActorError> {
        link.flush()?;
        link.wait(POLL)?;
        Ok(())
    };
    // A PENE's permutation is the run's: the one of the learner's training steps at each
    // episode start (in lockstep exactly train-local's count). Every change is logged as a
    // JSON line, for scripts and tests.
    let mut permutation: Option<u32> = None;
    let mut start_episode = |env: &mut NoisyTask<E>, progress: &Progress| {
        let index = env.permutation_for(progress.updates);
        if config.noise.permute_every.is_some() && permutation != Some(index) {
            let line = serde_json::json!({
                "event": "permutation", "actor": place.actor_id, "permutation": index, "train_step": progress.updates,
            });
            eprintln!("{line}");
            permutation = Some(index);
        }
        env.reset(index);
    };
    start_episode(env, &progress);
    let mut recheck = true;
    loop {
        let steps = resumed_steps + report.steps;
        if recheck || report.steps.is_multiple_of(CHECK_EVERY) || !flow.may_step(&progress, steps) {
            recheck = false;
            if let Some(latest) = link.latest_progress()? {
                progress = latest;
            }
            if link.stop_requested()? || progress.run_state() == Some(RunState::Stopping) {
                link.flush()?;
                return Ok(report);
            }
            if !flow.may_step(&progress, steps) {
                wait_for_learner(link)?;
                recheck = true;
                continue;
            }
        }
        let (action, policy_version) = if steps < random {
            let action: Vec<f64> =
                spec.action_low.iter().zip(&spec.action_high).map(|(l, h)| action_rng.random_range(*l..*h)).collect();
            (action, 0)
        } else {
            refresh_policy(&mut policy, link, config, &spec, &flow, &progress)?;
            let Some((version, policy)) = policy.as_mut() else {
                // Lockstep: the params of this step are not published yet.
                wait_for_learner(link)?;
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
        let wire = |k: noise::NoiseKey| protocol::WireNoiseKey::new(k.stream, k.obs_index, k.permutation);
        link.send(&Transition {
            env_step: steps,
            policy_version,
            obs_key: wire(obs_key),
            next_obs_key: wire(next_key),
            reward: step.reward as f32,
            terminated: step.terminated,
            truncated: step.truncated,
            obs: &obs,
            next_obs: env.original(),
            action: &action_f32,
        })?;
        report.steps += 1;
        if step.terminated || step.truncated {
            report.episodes += 1;
            start_episode(env, &progress);
        }
    }
}

/// Takes the newest params if they changed. In lockstep the policy must be exactly the one the
/// learner has after the transitions it took in, so an older one is dropped and the caller
/// waits.
fn refresh_policy<L: ActorEnd + ?Sized>(
    policy: &mut Option<(u64, Policy)>,
    link: &mut L,
    config: &TrainConfig,
    spec: &TaskSpec,
    flow: &FlowControl,
    progress: &Progress,
) -> Result<(), ActorError> {
    let build = |snapshot: &ParamsSnapshot| {
        policy_of(snapshot, config.agent.exploration_noise(), &spec.action_low, &spec.action_high)
            .map(|p| (snapshot.policy_version, p))
    };
    if policy.is_none() && !flow.is_lockstep() {
        *policy = Some(build(&link.wait_for_params(STARTUP_TIMEOUT)?)?);
    }
    if let Some(snapshot) = link.latest_params()?
        && policy.as_ref().is_none_or(|(v, _)| snapshot.policy_version != *v)
    {
        *policy = Some(build(&snapshot)?);
    }
    if flow.is_lockstep() && policy.as_ref().is_some_and(|(v, _)| *v != progress.policy_version) {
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
}
