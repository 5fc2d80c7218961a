//! The training actor's loop: one noisy task, the newest params, every
//! transition to the learner, never more than the allowed lead ahead of it.
//! The same loop runs in an actor process (over shared memory) and in
//! `train-local` (in-process).

use crate::ActorError;
use crate::state::{ActorState, StateFiles};
use agents::Policy;
use params::{ParamsSnapshot, policy_of};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use runconfig::{Streams, TrainConfig};
use std::time::Duration;
use tasks::{Environment, NoisyTask, StepError, TaskSpec};
use transport::{ActorEnd, FlowControl, Progress, RunState, Transition, TransportError};

/// How long an actor waits for the learner at start before giving up.
pub use transport::STARTUP_TIMEOUT;
/// How often a waiting actor looks again (progress events usually wake it sooner).
const POLL: Duration = Duration::from_millis(100);
/// How long the learner may go without a new transition in the run's final window before an
/// actor that has sent its share tops the run up ([`TopUp`]).
const STARVED_AFTER: Duration = Duration::from_secs(5);
/// Steps between reads of the learner's progress and the stop requests while the cached
/// progress allows stepping (a stop is then seen within a millisecond or so; reading them at
/// every step cost a few percent of the env rate).
const CHECK_EVERY: u64 = 32;
/// Refused steps in a row after which an actor gives up (an env that returns NaN at every step
/// would otherwise spin); the launcher restarts it, and stops the run if it keeps failing.
pub const MAX_REFUSED_IN_A_ROW: u32 = 100;

/// Where one actor stands in its run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorPlace {
    /// `0..actors`.
    pub actor_id: u32,
    /// Its noise and seed stream ([`runconfig::actor_stream_id`]).
    pub stream_id: u32,
    /// Where its count of the run's steps starts.
    pub start: Start,
}

/// Where an actor's count of the run's steps starts, which decides its phase (random actions
/// or the policy) and how far it may go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// At 0: the run starts.
    Fresh,
    /// The run is resumed from a checkpoint and every actor starts now: at its share of the
    /// transitions the learner already has, so the random phase continues where the killed
    /// run left it.
    Joining,
    /// It replaces an actor of the same id that stopped while the others went on: at a count
    /// the dead actor surely reached ([`replaced_count`]).
    Replacing,
}

/// A count of env steps that the actor replaced under `progress` surely reached: the learner's
/// transitions less the most the other actors can have sent under the flow control (each at
/// most its share of the allowed count). Never above the true count, so the actors' counts
/// never promise the learner transitions nobody sends; below it by about the lead, which this
/// actor then sends on top of its share (the learner ends the run at its total either way).
pub fn replaced_count(progress: &Progress, actors: u32) -> u64 {
    let others = u64::from(actors) - 1;
    let most_each = progress.env_steps_allowed.div_ceil(u64::from(actors));
    progress.transitions_received.saturating_sub(others * most_each)
}

/// What a finished actor did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorReport {
    /// Transitions sent.
    pub steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Steps whose result the env returned was refused (NaN, a wrong shape): not sent.
    pub refused: u64,
    /// Wall time from the first step to the last.
    pub elapsed: Duration,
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
    saving: Option<Saving>,
) -> Result<ActorReport, ActorError> {
    let mut actor = Actor::start(config, env, link, place, saving)?;
    loop {
        match actor.step(env, link)? {
            Step::Sent | Step::Refused => {}
            Step::Wait => {
                link.flush()?;
                link.wait(POLL)?;
            }
            Step::Finished => return Ok(actor.report()),
        }
    }
}

/// A lockstep actor's saved states: where they go, and the one to continue from.
pub struct Saving {
    /// Where the states go.
    pub files: StateFiles,
    /// The state to continue from (a resumed run's, of the learner's count).
    pub restore: Option<ActorState>,
}

/// What one call of [`Actor::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// It stepped the env and sent the transition.
    Sent,
    /// The env returned values the run cannot take: nothing was sent, the episode restarted.
    Refused,
    /// It may not step yet: the learner must first take in transitions or publish params.
    Wait,
    /// The run needs no more steps from it.
    Finished,
}

/// A training actor between two env steps: [`actor_loop`]'s state, so that the same steps can
/// be driven by the actor's own loop or, in lockstep, by the learner's thread (`train-local`),
/// which then hands no step over between threads.
pub struct Actor<'c> {
    config: &'c TrainConfig,
    place: ActorPlace,
    spec: TaskSpec,
    flow: FlowControl,
    action_rng: Xoshiro256PlusPlus,
    exploration_rng: Xoshiro256PlusPlus,
    /// This actor's share of the random-action steps.
    random: u64,
    policy: Option<(u64, Policy)>,
    progress: Progress,
    /// Its count of the run's steps before this start.
    resumed_steps: u64,
    obs: Vec<f32>,
    action_f32: Vec<f32>,
    report: ActorReport,
    /// The PENE permutation of the current episode, once one was logged.
    permutation: Option<u32>,
    /// The cached progress must be read again before the next step.
    recheck: bool,
    top_up: TopUp,
    states: Option<StateFiles>,
    refused_in_a_row: u32,
    /// When this start's first step was taken.
    first_step: Option<std::time::Instant>,
}

impl<'c> Actor<'c> {
    /// Waits for the learner's first progress and starts the first episode.
    /// With `saving`, it saves its states for a resume and continues from the one given.
    pub fn start<L: ActorEnd + ?Sized, E: Environment>(
        config: &'c TrainConfig,
        env: &mut NoisyTask<E>,
        link: &mut L,
        place: ActorPlace,
        saving: Option<Saving>,
    ) -> Result<Actor<'c>, ActorError> {
        let actors = config.system.actors;
        let spec = env.task_spec().clone();
        let streams = Streams::actor(config.seed, place.stream_id);
        let progress = link.wait_for_progress(STARTUP_TIMEOUT)?;
        let resumed_steps = match place.start {
            Start::Fresh => 0,
            // As if it had made its share of the run's steps so far (the first progress holds
            // the learner's count).
            Start::Joining => progress.transitions_received / u64::from(actors),
            Start::Replacing => replaced_count(&progress, actors),
        };
        let mut actor = Actor {
            config,
            place,
            flow: FlowControl::new(config),
            action_rng: Xoshiro256PlusPlus::seed_from_u64(streams.random_actions),
            exploration_rng: Xoshiro256PlusPlus::seed_from_u64(streams.exploration),
            random: random_share(config.random_steps, actors, place.actor_id),
            policy: None,
            progress,
            resumed_steps,
            obs: vec![0.0f32; spec.obs_dim],
            action_f32: vec![0.0f32; spec.action_dim],
            spec,
            report: ActorReport { steps: 0, episodes: 0, refused: 0, elapsed: Duration::ZERO },
            permutation: None,
            recheck: true,
            top_up: TopUp::default(),
            states: None,
            refused_in_a_row: 0,
            first_step: None,
        };
        let (states, restore) = saving.map_or((None, None), |s| (Some(s.files), s.restore));
        actor.states = states;
        match restore {
            Some(state) => actor.restore(env, state)?,
            None => actor.start_episode(env),
        }
        Ok(actor)
    }

    /// Continues from a saved state: mid-episode, or with the episode start its last step
    /// led to.
    fn restore<E: Environment>(&mut self, env: &mut NoisyTask<E>, state: ActorState) -> Result<(), ActorError> {
        env.restore(&state.env)?;
        self.resumed_steps = state.steps;
        self.action_rng = state.action_rng;
        self.exploration_rng = state.exploration_rng;
        self.permutation = state.permutation;
        if let Some(permutation) = state.pending_reset {
            self.start_episode_with(env, permutation);
        }
        Ok(())
    }

    /// What it did so far.
    pub fn report(&self) -> ActorReport {
        self.report
    }

    /// A PENE's permutation is the run's: the one of the learner's training steps at each
    /// episode start (in lockstep exactly train-local's count). Every change is logged as a
    /// JSON line, for scripts and tests.
    fn start_episode<E: Environment>(&mut self, env: &mut NoisyTask<E>) {
        let index = env.permutation_for(self.progress.train_steps());
        self.start_episode_with(env, index);
    }

    fn start_episode_with<E: Environment>(&mut self, env: &mut NoisyTask<E>, index: u32) {
        if self.config.noise.permute_every.is_some() && self.permutation != Some(index) {
            let line = serde_json::json!({
                "event": "permutation", "actor": self.place.actor_id, "permutation": index,
                "train_step": self.progress.train_steps(),
            });
            runconfig::log_event(&line);
            self.permutation = Some(index);
        }
        env.reset(index);
    }

    /// The run needs no more steps: a saving actor writes its last states.
    fn finished(&mut self) -> Result<Step, ActorError> {
        if let Some(files) = self.states.as_mut() {
            files.at_stop()?;
        }
        Ok(Step::Finished)
    }

    /// The env's result was refused: counted and logged, and a new episode started (the
    /// refused one cannot go on); too many in a row end the actor.
    fn refused<E: Environment>(&mut self, env: &mut NoisyTask<E>, refusal: StepError) -> Result<Step, ActorError> {
        self.report.refused += 1;
        self.refused_in_a_row += 1;
        let line = serde_json::json!({
            "event": "refused_step", "actor": self.place.actor_id, "error": refusal.to_string(),
            "refused": self.report.refused,
        });
        runconfig::log_event(&line);
        if self.refused_in_a_row >= MAX_REFUSED_IN_A_ROW {
            return Err(ActorError::Refusing { count: self.refused_in_a_row, last: refusal });
        }
        self.start_episode(env);
        Ok(Step::Refused)
    }

    fn may_step(&mut self, steps: u64) -> bool {
        self.flow.may_step(&self.progress, steps) || self.top_up.allows(&self.flow, &self.progress, self.report.steps)
    }

    /// One env step with the newest params, its transition sent, if the flow control allows it.
    pub fn step<L: ActorEnd + ?Sized, E: Environment>(
        &mut self,
        env: &mut NoisyTask<E>,
        link: &mut L,
    ) -> Result<Step, ActorError> {
        let steps = self.resumed_steps + self.report.steps;
        if self.recheck || self.report.steps.is_multiple_of(CHECK_EVERY) || !self.may_step(steps) {
            self.recheck = false;
            if let Some(latest) = link.latest_progress()? {
                self.progress = latest;
            }
            if link.stop_requested()? || self.progress.run_state() == Some(RunState::Stopping) {
                link.flush()?;
                return self.finished();
            }
            if !self.may_step(steps) {
                self.recheck = true;
                return Ok(Step::Wait);
            }
        }
        self.first_step.get_or_insert_with(std::time::Instant::now);
        let spec = &self.spec;
        let (action, policy_version) = if steps < self.random {
            let action: Vec<f64> = spec
                .action_low
                .iter()
                .zip(&spec.action_high)
                .map(|(l, h)| self.action_rng.random_range(*l..*h))
                .collect();
            (action, 0)
        } else {
            let ready = refresh_policy(&mut self.policy, link, self.config, spec, &self.flow, &self.progress)?;
            let Some((version, policy)) = self.policy.as_mut().filter(|_| ready) else {
                // Lockstep: the params of this step are not published yet.
                self.recheck = true;
                return Ok(Step::Wait);
            };
            (policy.act(env.observation(), Some(&mut self.exploration_rng)), *version)
        };
        self.obs.copy_from_slice(env.original());
        let obs_key = env.key();
        let step = match env.step(&action) {
            Ok(step) => step,
            Err(refusal @ StepError::Refused { .. }) => return self.refused(env, refusal),
            Err(err) => return Err(err.into()),
        };
        self.refused_in_a_row = 0;
        for (dst, &v) in self.action_f32.iter_mut().zip(&action) {
            *dst = v as f32;
        }
        let next_key = env.key();
        if let Some(files) = self.states.as_mut() {
            // Before the send: once the learner has taken this transition in (and may have
            // checkpointed), its state is on disk.
            let ended = step.terminated || step.truncated;
            files.before_send(ActorState {
                steps: steps + 1,
                stream_id: self.place.stream_id,
                action_rng: self.action_rng.clone(),
                exploration_rng: self.exploration_rng.clone(),
                permutation: self.permutation,
                env: env.state(),
                pending_reset: ended.then(|| env.permutation_for(self.progress.train_steps())),
            })?;
        }
        let wire = |k: noise::NoiseKey| protocol::WireNoiseKey::new(k.stream, k.obs_index, k.permutation);
        let sent = link.send(&Transition {
            env_step: steps,
            policy_version,
            obs_key: wire(obs_key),
            next_obs_key: wire(next_key),
            reward: step.reward as f32,
            terminated: step.terminated,
            truncated: step.truncated,
            obs: &self.obs,
            next_obs: env.original(),
            action: &self.action_f32,
        });
        match sent {
            // Stopped while waiting for room in the learner's queue: the run needs no more.
            Err(TransportError::Stopped) => return self.finished(),
            other => other?,
        }
        self.report.steps += 1;
        self.report.elapsed = self.first_step.map_or(Duration::ZERO, |first| first.elapsed());
        if steps + 1 == self.random {
            // For env-rate benchmarks: the random phase has no learner updates to wait for.
            let line = serde_json::json!({
                "event": "random_phase_done", "actor": self.place.actor_id, "steps": self.report.steps,
                "seconds": self.report.elapsed.as_secs_f64(),
            });
            runconfig::log_event(&line);
        }
        if step.terminated || step.truncated {
            self.report.episodes += 1;
            self.start_episode(env);
        }
        Ok(Step::Sent)
    }
}

/// The way out of a run's end that waits in vain: in the final window (see
/// [`FlowControl::in_final_window`]), once the learner has gone [`STARVED_AFTER`] without a
/// new transition, this actor may send as many as the learner still lacks. Several actors
/// doing so at once send more than needed; the learner ends the run at its total and the
/// rest is never counted.
#[derive(Debug, Default)]
struct TopUp {
    /// The learner's count and when it was first seen.
    quiet: Option<(u64, std::time::Instant)>,
    /// This actor's sent count when topping up began, and what the learner lacked then.
    topping: Option<(u64, u64)>,
}

impl TopUp {
    fn allows(&mut self, flow: &FlowControl, progress: &Progress, sent: u64) -> bool {
        let received = progress.transitions_received;
        if !flow.in_final_window(progress) {
            *self = TopUp::default();
            return false;
        }
        if let Some((from, lacking)) = self.topping {
            return sent - from < lacking;
        }
        match self.quiet {
            Some((seen, since)) if seen == received => {
                if since.elapsed() >= STARVED_AFTER {
                    let lacking = progress.env_steps_allowed - received;
                    self.topping = Some((sent, lacking));
                    return true;
                }
            }
            _ => self.quiet = Some((received, std::time::Instant::now())),
        }
        false
    }
}

/// Takes the newest params if they changed (in place when their structure is the policy's) and
/// says whether the policy may act. In lockstep it must be exactly the one the learner has after
/// the transitions it took in: with an older one the caller waits.
fn refresh_policy<L: ActorEnd + ?Sized>(
    policy: &mut Option<(u64, Policy)>,
    link: &mut L,
    config: &TrainConfig,
    spec: &TaskSpec,
    flow: &FlowControl,
    progress: &Progress,
) -> Result<bool, ActorError> {
    let build = |snapshot: &ParamsSnapshot| {
        policy_of(snapshot, config.agent.exploration_noise(), &spec.action_low, &spec.action_high)
            .map(|p| (snapshot.policy_version, p))
    };
    if policy.is_none() && !flow.is_lockstep() {
        *policy = Some(build(&*link.wait_for_params(STARTUP_TIMEOUT)?)?);
    }
    if let Some(snapshot) = link.latest_params()?
        && policy.as_ref().is_none_or(|(v, _)| snapshot.policy_version != *v)
    {
        if let Some((version, current)) = policy.as_mut()
            && params::install(current, &snapshot)
        {
            *version = snapshot.policy_version;
        } else {
            *policy = Some(build(&snapshot)?);
        }
    }
    Ok(policy.as_ref().is_some_and(|(v, _)| !flow.is_lockstep() || *v == progress.policy_version))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replacing_actor_never_starts_above_the_count_the_dead_one_reached() {
        let seed: u64 = rand::random();
        println!("seed {seed}");
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        // Two actors, lead 64, by hand: the other sent at most ceil(3064 / 2) = 1532.
        let mut p = Progress::new(RunState::Running);
        (p.transitions_received, p.env_steps_allowed) = (3000, 3064);
        assert_eq!(replaced_count(&p, 2), 1468);
        assert_eq!(replaced_count(&p, 1), 3000, "a single actor's count is the learner's");
        p.transitions_received = 10;
        p.env_steps_allowed = 74;
        assert_eq!(replaced_count(&p, 4), 0, "early in a run: from 0");
        for _ in 0..1000 {
            let actors = rng.random_range(1..9u32);
            let allowed = rng.random_range(1..100_000u64);
            let most = allowed.div_ceil(u64::from(actors));
            // Counts the flow control permits: each actor below its share of the allowed count.
            let counts: Vec<u64> = (0..actors).map(|_| rng.random_range(0..=most)).collect();
            let dead = rng.random_range(0..actors) as usize;
            p.transitions_received = counts.iter().sum();
            p.env_steps_allowed = allowed;
            assert!(replaced_count(&p, actors) <= counts[dead], "{counts:?}, allowed {allowed}, dead {dead}");
        }
    }

    #[test]
    fn random_shares_add_up() {
        for (steps, actors) in [(25_000, 1), (25_000, 3), (10, 4), (0, 2)] {
            let total: u64 = (0..actors).map(|id| random_share(steps, actors, id)).sum();
            assert_eq!(total, steps);
        }
        assert_eq!(random_share(25_000, 1, 0), 25_000);
    }
}
