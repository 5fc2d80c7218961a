//! The learner core: the one training loop of anf. It takes in transitions
//! from a [`LearnerEnd`] and does everything the learner does with them:
//! replay, the updates the replay ratio owes, topology updates, params
//! publication, evaluation points, connectivity and metrics logs, checkpoints
//! and flow control. The learner process runs it over shared memory,
//! `train-local` over the in-process transport.

use crate::checkpoint::{self, LearnerState};
use crate::logs::{ConnectivityRecorder, MetricsBlock};
use crate::{LearnerError, Trainer};
use agents::{Agent, Connectivity};
use noise::{NoiseKey, NoiseSource};
use params::ParamsSnapshot;
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use replay::{Batch, ReplayBuffer, TransitionRef};
use runconfig::{ConnectivityLog, MetricsLog, Streams, TrainConfig};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use transport::{EvaluationSink, FlowControl, LearnerEnd, Progress, Received, RunState, TransitionView};

/// How long a learner with nothing to do sleeps before looking again (a transition wakes it
/// sooner).
const IDLE_WAIT: Duration = Duration::from_millis(50);
/// Transitions between two calls of the status callback.
const STATUS_EVERY: u64 = 1000;

/// The learner's logs in the run folder.
pub struct LearnerLogs {
    /// `metrics.csv`.
    pub metrics: MetricsLog,
    /// `connectivity.csv`.
    pub connectivity: ConnectivityLog,
}

impl LearnerLogs {
    /// New logs in `run_dir`, or (`append`) the resumed run's, already cut back to its
    /// checkpoint.
    pub fn open(run_dir: &Path, append: bool) -> Result<LearnerLogs, runconfig::RunDirError> {
        Ok(if append {
            LearnerLogs { metrics: MetricsLog::append(run_dir)?, connectivity: ConnectivityLog::append(run_dir)? }
        } else {
            LearnerLogs { metrics: MetricsLog::create(run_dir)?, connectivity: ConnectivityLog::create(run_dir)? }
        })
    }
}

/// Where a run is, for a progress display (every 1,000 transitions).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Status {
    /// Transitions taken in (env steps of the run done).
    pub env_step: u64,
    /// Env steps the run will take.
    pub total_env_steps: u64,
    /// Updates done.
    pub updates: u64,
    /// Updates per second over the last metrics block.
    pub updates_per_second: f64,
}

/// Transitions taken in and updates done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// Transitions taken in.
    pub transitions: u64,
    /// Updates done.
    pub updates: u64,
}

/// The transitions one actor generation delivered to this process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamCounts {
    /// The actor.
    pub actor_id: u32,
    /// Its generation.
    pub generation: u32,
    /// Transitions taken in.
    pub transitions: u64,
    /// The actor's env step of the first and the last of them.
    pub env_steps: (u64, u64),
    /// The newest params version that chose an action among them: above 0 once the
    /// learner's params reached the actor.
    pub newest_policy_version: u64,
}

/// What a learner run did.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerReport {
    /// Transitions taken in over the whole run (a resumed run: including those of its
    /// checkpoint).
    pub transitions: u64,
    /// This process alone (a resumed run: after its checkpoint).
    pub this_process: Counts,
    /// Transitions refused as malformed.
    pub rejected: u64,
    /// Updates done.
    pub updates: u64,
    /// Whether the run reached its last step (false: stopped early).
    pub completed: bool,
    /// Seconds from the first transition taken in to the last.
    pub seconds: f64,
    /// This process's transitions per actor generation, by actor id and generation.
    pub streams: Vec<StreamCounts>,
}

impl LearnerReport {
    /// Says on stderr what the run did, for people and (as the `learner_summary` JSON line)
    /// for the launcher, scripts and tests.
    pub fn log(&self) {
        eprintln!(
            "learner: {:.1} s, {:.0} env steps/s, {:.1} updates/s",
            self.seconds,
            self.this_process.transitions as f64 / self.seconds.max(1e-9),
            self.this_process.updates as f64 / self.seconds.max(1e-9)
        );
        eprintln!(
            "learner: {} transitions ({} rejected), {} updates, {}",
            self.transitions,
            self.rejected,
            self.updates,
            if self.completed { "run complete" } else { "stopped early" }
        );
        runconfig::log_event(&serde_json::json!({
            "event": "learner_summary",
            "transitions": self.transitions,
            "rejected": self.rejected,
            "updates": self.updates,
            "completed": self.completed,
            "this_process": {"transitions": self.this_process.transitions, "updates": self.this_process.updates},
            "seconds": self.seconds,
            "streams": self.streams.iter().map(|s| serde_json::json!({
                "actor_id": s.actor_id, "generation": s.generation, "transitions": s.transitions,
                "first_env_step": s.env_steps.0, "last_env_step": s.env_steps.1,
                "newest_policy_version": s.newest_policy_version,
            })).collect::<Vec<_>>(),
        }));
    }
}

/// A fresh learner state for `config`: a new agent and an empty replay buffer.
pub fn fresh_state(
    config: &TrainConfig,
    noise: NoiseSource,
    action_box: (&[f64], &[f64]),
) -> Result<LearnerState, LearnerError> {
    let (low, high) = action_box;
    let agent = Agent::new(config.agent.clone(), noise.noisy_dim(), low, high, Streams::of(config.seed).agent)?;
    fresh_state_with(config, noise, low.len(), agent)
}

/// A fresh learner state of `trainer` (new, no updates done) and an empty replay buffer.
pub fn fresh_state_with<T: Trainer>(
    config: &TrainConfig,
    noise: NoiseSource,
    action_dim: usize,
    trainer: T,
) -> Result<LearnerState<T>, LearnerError> {
    Ok(LearnerState {
        agent: trainer,
        replay: ReplayBuffer::new(config.replay, noise, action_dim)?,
        sample_rng: Xoshiro256PlusPlus::seed_from_u64(Streams::of(config.seed).sampling),
        transitions_received: 0,
        permutation: 0,
        delivery: runconfig::Delivery::default(),
    })
}

/// The learner of one run, from its state to the end of the run, whatever its trainer.
pub struct LearnerCore<T: Trainer = Agent<f32>> {
    config: TrainConfig,
    low: Vec<f64>,
    high: Vec<f64>,
    state: LearnerState<T>,
    logs: Option<LearnerLogs>,
    /// Final policy and checkpoints go here; `None` writes neither.
    run_dir: Option<PathBuf>,
    checkpoints: bool,
    resumed_at: Option<Counts>,
    flow: FlowControl,
    batch: Batch,
    block: MetricsBlock,
    connectivity: ConnectivityRecorder,
    progress: Progress,
    unannounced: u64,
    lag: (u64, u64),
    updates_per_second: f64,
    window: Option<(Instant, Instant)>,
    /// The run's wall clock: when this process's core was made, and the seconds the run had
    /// taken before (a resumed run's).
    clock: (Instant, f64),
    /// Remote delivery up to the checkpoint this process resumed from (zero for a new run), and
    /// the link's own counts since it opened, as of the newest transition.
    delivery: (runconfig::Delivery, Option<runconfig::Delivery>),
    /// This process's transitions by (actor id, generation).
    streams: BTreeMap<(u32, u32), StreamCounts>,
}

/// How a [`LearnerCore`] writes to its run folder.
pub struct CoreFiles {
    /// The run folder: `final_policy.bin` and (with `checkpoints`) `checkpoint.bin`.
    pub run_dir: PathBuf,
    /// Metrics and connectivity logs.
    pub logs: LearnerLogs,
    /// Write checkpoints every `checkpoint_every` updates, at the end of the random phase and
    /// at the end.
    pub checkpoints: bool,
}

impl<T: Trainer> LearnerCore<T> {
    /// The learner of `config` from `state`: fresh, or (`resumed`) restored from a checkpoint.
    /// `positions` is the run's noise source (it locates the original features for the
    /// connectivity log). Without `files` it writes nothing.
    pub fn new(
        config: &TrainConfig,
        state: LearnerState<T>,
        positions: NoiseSource,
        action_box: (&[f64], &[f64]),
        files: Option<CoreFiles>,
        resumed: bool,
    ) -> LearnerCore<T> {
        let resumed_at =
            resumed.then_some(Counts { transitions: state.transitions_received, updates: state.agent.updates() });
        let mut progress = Progress::new(RunState::Running);
        progress.random_steps = config.random_steps;
        progress.transitions_received = state.transitions_received;
        progress.updates = state.agent.updates();
        progress.policy_version = state.agent.updates();
        let (run_dir, logs, checkpoints) = match files {
            Some(f) => (Some(f.run_dir), Some(f.logs), f.checkpoints),
            None => (None, None, false),
        };
        let clock = (Instant::now(), logs.as_ref().map_or(0.0, |l| l.metrics.resumed_wall_seconds()));
        let state_delivery = state.delivery;
        LearnerCore {
            batch: crate::update::new_batch(config.agent.batch_size, positions.noisy_dim(), action_box.0.len()),
            connectivity: ConnectivityRecorder::new(positions, resumed_at.map(|at| at.updates)),
            flow: FlowControl::new(config),
            config: config.clone(),
            low: action_box.0.to_vec(),
            high: action_box.1.to_vec(),
            state,
            logs,
            run_dir,
            checkpoints,
            resumed_at,
            block: MetricsBlock::new(),
            progress,
            unannounced: 0,
            lag: (0, 0),
            updates_per_second: 0.0,
            window: None,
            clock,
            delivery: (state_delivery, None),
            streams: BTreeMap::new(),
        }
    }

    /// The trainer.
    pub fn agent(&self) -> &T {
        &self.state.agent
    }

    /// Input-layer connectivity now, with the original features located through the current
    /// permutation.
    pub fn connectivity(&mut self) -> Vec<Connectivity> {
        let positions = self.connectivity.original_positions(self.state.permutation);
        self.state.agent.connectivity(&positions)
    }

    /// The actor's params now, shared between publication and the evaluation point.
    fn snapshot(&self) -> Result<std::sync::Arc<ParamsSnapshot>, LearnerError> {
        Ok(std::sync::Arc::new(self.state.agent.snapshot(&self.low, &self.high)?))
    }

    fn total(&self) -> u64 {
        self.config.random_steps + self.config.train_steps
    }

    /// Runs until every env step of the run has been trained on, or `link` asks to stop.
    /// Evaluation points go to `evaluations`; `on_status` hears where the run is.
    pub fn run<L: LearnerEnd + ?Sized>(
        &mut self,
        link: &mut L,
        evaluations: &mut dyn EvaluationSink,
        on_status: &mut dyn FnMut(&Status),
    ) -> Result<LearnerReport, LearnerError> {
        let first = self.snapshot()?;
        link.publish_params(&first)?;
        if self.resumed_at.is_none() {
            if self.config.train_steps > 0 {
                evaluations.evaluation_point(0, &first)?;
            }
            self.record_connectivity(0)?;
        }
        self.progress.env_steps_allowed = self.flow.allowed(self.progress.transitions_received);
        link.publish_progress(&self.progress)?;
        let total = self.total();
        let mut completed = false;
        loop {
            if link.stop_requested()? {
                break;
            }
            let mut took_any = false;
            while self.progress.transitions_received < total {
                let policy_version = match link.receive()? {
                    None => break,
                    Some(Received::Rejected(rejection)) => {
                        eprintln!(
                            "learner: rejected a transition (claimed actor {}): {}",
                            rejection.actor_id, rejection.error
                        );
                        continue;
                    }
                    Some(Received::Transition(view)) => self.push(&view)?,
                };
                took_any = true;
                self.train_on_newest(policy_version, link, evaluations, on_status)?;
                // While actors keep the queue full this loop runs on: the heartbeat (about one a
                // second; a look at the clock otherwise) must not wait for it to drain.
                link.keep_alive()?;
            }
            if self.progress.transitions_received >= total {
                completed = true;
                break;
            }
            link.keep_alive()?;
            if !took_any {
                self.announce(link)?;
                link.wait(IDLE_WAIT)?;
            }
        }
        self.finish(link, completed)
    }

    /// Puts one transition into the replay buffer; returns the params version that acted.
    fn push(&mut self, view: &TransitionView<'_>) -> Result<u64, LearnerError> {
        let header = view.header();
        let key = |k: &protocol::WireNoiseKey| NoiseKey {
            stream: k.stream,
            obs_index: k.obs_index,
            permutation: k.permutation,
        };
        let (obs_key, next_obs_key) = (key(&header.obs_key), key(&header.next_obs_key));
        self.state.replay.push(TransitionRef {
            obs: view.obs(),
            obs_key,
            action: view.action(),
            reward: header.reward,
            terminated: header.terminated != 0,
            next_obs: view.next_obs(),
            next_obs_key,
        })?;
        // The run's current permutation is the one of the newest transition.
        if next_obs_key.permutation > self.state.permutation {
            self.state.permutation = next_obs_key.permutation;
            self.state.replay.set_current_permutation(self.state.permutation);
        }
        let now = Instant::now();
        self.window = Some((self.window.map_or(now, |(first, _)| first), now));
        let (actor_id, generation) = (header.actor_id, header.actor_generation);
        let stream = self.streams.entry((actor_id, generation)).or_insert(StreamCounts {
            actor_id,
            generation,
            transitions: 0,
            env_steps: (header.env_step, header.env_step),
            newest_policy_version: 0,
        });
        stream.transitions += 1;
        stream.env_steps.1 = header.env_step;
        stream.newest_policy_version = stream.newest_policy_version.max(header.policy_version);
        Ok(header.policy_version)
    }

    /// Says loudly when actors act with params far older than the flow control allows (ten
    /// times the lead in updates, lead x R, plus the publishing interval): the run then trains
    /// on data of a stale policy, which the paper's setting does not have.
    fn warn_if_lagging(&self, policy_lag: f64, update: u64) {
        let lead = match self.config.system.sync {
            runconfig::SyncMode::Lockstep => 1,
            runconfig::SyncMode::Bounded { max_lead } => max_lead,
        };
        let lead_updates = (lead as f64 * self.config.replay_ratio.as_f64()).max(1.0);
        let bound = 10.0 * (lead_updates + self.config.system.params_every as f64);
        if policy_lag > bound {
            let line = serde_json::json!({
                "event": "policy_lag_warning", "update": update, "policy_lag": policy_lag, "bound": bound,
                "message": "actors act with params far older than the lead allows: are they receiving params?",
            });
            runconfig::log_event(&line);
        }
    }

    /// Everything that follows the newest transition: the updates it is owed (after the random
    /// phase, floor(training transitions x R) in all) and what falls due with them, then flow
    /// control.
    fn train_on_newest<L: LearnerEnd + ?Sized>(
        &mut self,
        policy_version: u64,
        link: &mut L,
        evaluations: &mut dyn EvaluationSink,
        on_status: &mut dyn FnMut(&Status),
    ) -> Result<(), LearnerError> {
        self.progress.transitions_received += 1;
        self.delivery.1 = link.delivery();
        let received = self.progress.transitions_received;
        let schedule = self.config.schedule();
        let before = self.state.agent.updates();
        if received > schedule.random_steps {
            self.lag.0 += before.saturating_sub(policy_version);
            self.lag.1 += 1;
            self.update_until(self.flow.updates_due(received), received)?;
            let updates = self.state.agent.updates();
            // Some multiple of `every` among the updates this transition brought.
            let reached = |every: u64| updates / every > before / every;
            let publish = reached(self.config.system.params_every);
            let train_step = schedule.train_steps_after(received);
            let eval_point = train_step.is_multiple_of(self.config.eval_every);
            if publish || eval_point {
                let snapshot = self.snapshot()?;
                if publish {
                    link.publish_params(&snapshot)?;
                    self.progress.policy_version = updates;
                }
                if eval_point {
                    evaluations.evaluation_point(train_step, &snapshot)?;
                }
            }
            if eval_point || self.block.topology_updated {
                self.record_connectivity(received)?;
                self.block.topology_updated = false;
            }
        }
        // After the random phase, and where the updates reach a multiple of checkpoint_every: a
        // run killed during training resumes without redoing the random phase.
        if schedule.checkpoint_after(received) {
            self.checkpoint()?;
        }
        self.progress.updates = self.state.agent.updates();
        self.progress.env_steps_allowed = self.flow.allowed(received);
        self.unannounced += 1;
        if self.unannounced >= self.flow.announce_every() {
            self.announce(link)?;
        }
        if received.is_multiple_of(STATUS_EVERY) {
            on_status(&Status {
                env_step: received,
                total_env_steps: self.total(),
                updates: self.progress.updates,
                updates_per_second: self.updates_per_second,
            });
        }
        Ok(())
    }

    /// Updates until the agent has made `due` updates, writing a metrics row at every
    /// `log_every`-th (its env step: `received`).
    fn update_until(&mut self, due: u64, received: u64) -> Result<(), LearnerError> {
        while self.state.agent.updates() < due {
            let LearnerState { agent, replay, sample_rng, .. } = &mut self.state;
            self.block.add(&agent.update(replay, sample_rng, &mut self.batch)?);
            let updates = self.state.agent.updates();
            if updates.is_multiple_of(self.config.log_every) {
                let mut row = self.block.finish(received, updates);
                row.wall_seconds = self.clock.1 + self.clock.0.elapsed().as_secs_f64();
                row.policy_lag = self.lag.0 as f64 / self.lag.1.max(1) as f64;
                row.set_delivery(self.run_delivery());
                self.lag = (0, 0);
                self.warn_if_lagging(row.policy_lag, updates);
                self.updates_per_second = row.updates_per_second;
                let user = self.state.agent.user_scalars();
                if let Some(logs) = self.logs.as_mut() {
                    logs.metrics.write(&row, &user)?;
                }
            }
        }
        Ok(())
    }

    /// Remote delivery over the whole run, resumes included (`None`: no remote actors).
    fn run_delivery(&self) -> Option<runconfig::Delivery> {
        self.delivery.1.map(|link| self.delivery.0 + link)
    }

    fn announce<L: LearnerEnd + ?Sized>(&mut self, link: &mut L) -> Result<(), LearnerError> {
        if self.unannounced > 0 {
            link.publish_progress(&self.progress)?;
            self.unannounced = 0;
        }
        Ok(())
    }

    fn record_connectivity(&mut self, env_step: u64) -> Result<(), LearnerError> {
        let log = self.logs.as_mut().map(|l| &mut l.connectivity);
        self.connectivity.record(&self.state.agent, self.state.permutation, env_step, log)?;
        Ok(())
    }

    /// Writes the checkpoint after the transitions taken in so far and logs its size and
    /// duration.
    fn checkpoint(&mut self) -> Result<(), LearnerError> {
        let Some(run_dir) = self.run_dir.as_deref().filter(|_| self.checkpoints) else { return Ok(()) };
        let started = Instant::now();
        self.state.transitions_received = self.progress.transitions_received;
        self.state.delivery = self.run_delivery().unwrap_or_default();
        let bytes = checkpoint::save(run_dir, &self.config, &self.state)?;
        eprintln!(
            "learner: checkpoint at update {}: {:.1} MB in {:.2} s",
            self.state.agent.updates(),
            bytes as f64 / 1e6,
            started.elapsed().as_secs_f64()
        );
        // Only the learner knows that this checkpoint is whole, so it, not the actor, retires
        // the lockstep actor states no resume can need any more.
        if let Err(e) = runconfig::remove_actor_states_below(run_dir, self.state.transitions_received) {
            let message = format!("cannot remove old actor states in {}: {e}", run_dir.display());
            runconfig::log_event(&serde_json::json!({"event": "warning", "message": message}));
        }
        Ok(())
    }

    fn finish<L: LearnerEnd + ?Sized>(&mut self, link: &mut L, completed: bool) -> Result<LearnerReport, LearnerError> {
        let received = self.progress.transitions_received;
        self.record_connectivity(received)?;
        if let Some(dir) = &self.run_dir {
            params::save_policy(&*self.snapshot()?, &dir.join("final_policy.bin"))?;
        }
        // Unless the last update's checkpoint already holds every transition.
        if self.config.checkpoint_every > 0 && self.state.transitions_received != received {
            self.checkpoint()?;
        }
        self.progress.state = RunState::Stopping.code();
        link.publish_progress(&self.progress)?;
        let resumed_at = self.resumed_at.unwrap_or_default();
        Ok(LearnerReport {
            transitions: received,
            this_process: Counts {
                transitions: received - resumed_at.transitions,
                updates: self.state.agent.updates() - resumed_at.updates,
            },
            rejected: link.rejected(),
            updates: self.state.agent.updates(),
            completed,
            // Not to the end of the run: the final saves (and a checkpoint after the last random
            // step) are no part of the rates printed from this.
            seconds: self.window.map_or(0.0, |(first, last)| (last - first).as_secs_f64()),
            streams: self.streams.values().copied().collect(),
        })
    }
}
