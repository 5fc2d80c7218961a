//! `transport`'s traits over the endpoints: every process of a run opens its endpoints over
//! iceoryx2, namespaced by the run id; the evaluation actor reads the learner's evaluation
//! points from policy files (`transport::PolicyFiles`) and the run's end from progress.

use crate::{
    Capacity, ControlSubscriber, EnvSpecPublisher, EnvSpecSubscriber, HeartbeatPublisher, Incoming, ParamsPublisher,
    ParamsSubscriber, ProcessNode, ProgressListener, ProgressNotifier, ProgressPublisher, ProgressSubscriber,
    TransitionListener, TransitionNotifier, TransitionPublisher, TransitionSample, TransitionSubscriber,
};
use protocol::{Command, ParamsSnapshot, Progress, Role, RunId, Transition};
use runconfig::TrainConfig;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use transport::{
    EvaluationSource, ParamsSink, ParamsSource, PolicyFiles, ProgressSink, ProgressSource, Received, RunDims,
    STARTUP_TIMEOUT, TransitionSink, TransitionSource, TransportError, env_spec,
};

/// Transitions an actor sends per wake-up of the learner. A wake-up is a syscall that costs
/// about a fifth of a HalfCheetah step; the learner polls while it trains, and an actor flushes
/// before every wait, so nobody sleeps on unannounced transitions.
const NOTIFY_EVERY: u64 = 32;
/// Heartbeats and refreshes of the newest-wins values for late joiners.
const KEEP_ALIVE_EVERY: Duration = Duration::from_secs(1);
/// Heartbeats of the learner while it takes in transitions, in transitions.
const BEAT_EVERY: u64 = 1000;

/// The processes a run's channels are sized for.
pub fn capacity(config: &TrainConfig) -> Capacity {
    Capacity { max_actors: config.system.actors, max_eval_actors: 1 }
}

/// The learner's endpoints.
pub struct ShmLearner {
    node: ProcessNode,
    spec: EnvSpecPublisher,
    transitions: TransitionSubscriber,
    listener: TransitionListener,
    params: ParamsPublisher,
    progress: ProgressPublisher,
    notifier: ProgressNotifier,
    control: ControlSubscriber,
    heartbeat: HeartbeatPublisher,
    current: Option<TransitionSample>,
    received: u64,
    last_keep_alive: Instant,
}

impl ShmLearner {
    /// Opens the learner's endpoints of run `run_id` and publishes its env spec; params up to
    /// `params_words` words fit.
    pub fn open(
        run_id: &RunId,
        config: &TrainConfig,
        dims: RunDims,
        params_words: usize,
    ) -> Result<ShmLearner, TransportError> {
        let node = ProcessNode::new(run_id, Role::Learner, 0, capacity(config))?;
        Ok(ShmLearner {
            spec: EnvSpecPublisher::open(&node, &env_spec(config, dims))?,
            transitions: TransitionSubscriber::open(&node, dims.transitions())?,
            listener: TransitionListener::open(&node)?,
            params: ParamsPublisher::open(&node, params_words)?,
            progress: ProgressPublisher::open(&node)?,
            notifier: ProgressNotifier::open(&node)?,
            control: ControlSubscriber::open(&node)?,
            heartbeat: HeartbeatPublisher::open(&node, 0)?,
            node,
            current: None,
            received: 0,
            last_keep_alive: Instant::now(),
        })
    }
}

impl TransitionSource for ShmLearner {
    fn receive(&mut self) -> Result<Option<Received<'_>>, TransportError> {
        // The previous sample goes back to its actor's pool here.
        self.current = None;
        match self.transitions.receive()? {
            None => Ok(None),
            Some(Incoming::Rejected(rejection)) => Ok(Some(Received::Rejected(rejection))),
            Some(Incoming::Transition(sample)) => {
                self.received += 1;
                if self.received.is_multiple_of(BEAT_EVERY) {
                    self.heartbeat.beat()?;
                }
                Ok(Some(Received::Transition(self.current.insert(sample).view())))
            }
        }
    }

    fn has_queued(&mut self) -> Result<bool, TransportError> {
        Ok(self.transitions.has_queued()?)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.listener.wait(timeout)?;
        Ok(())
    }

    fn rejected(&self) -> u64 {
        self.transitions.rejected()
    }
}

impl ParamsSink for ShmLearner {
    fn publish_params(&mut self, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        Ok(self.params.publish(params)?)
    }
}

impl ProgressSink for ShmLearner {
    fn publish_progress(&mut self, progress: &Progress) -> Result<(), TransportError> {
        self.progress.publish(progress)?;
        Ok(self.notifier.notify()?)
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        let stop = matches!(self.control.latest()?.and_then(|c| c.command()), Some(Command::Stop));
        Ok(stop || self.node.termination_requested())
    }

    fn keep_alive(&mut self) -> Result<(), TransportError> {
        if self.last_keep_alive.elapsed() > KEEP_ALIVE_EVERY {
            self.spec.refresh()?;
            self.params.refresh()?;
            self.progress.refresh()?;
            self.heartbeat.beat()?;
            self.last_keep_alive = Instant::now();
        }
        Ok(())
    }
}

/// A training actor's endpoints.
pub struct ShmActor {
    node: ProcessNode,
    transitions: TransitionPublisher,
    notifier: TransitionNotifier,
    params: ParamsSubscriber,
    progress: ProgressSubscriber,
    listener: ProgressListener,
    control: ControlSubscriber,
    heartbeat: HeartbeatPublisher,
    unannounced: u64,
    last_beat: Instant,
}

impl ShmActor {
    /// Opens actor `actor_id`'s endpoints (its `generation`-th start), checks its env spec
    /// against the learner's and waits until the learner takes transitions.
    pub fn open(
        run_id: &RunId,
        config: &TrainConfig,
        actor_id: u32,
        generation: u32,
        dims: RunDims,
    ) -> Result<ShmActor, TransportError> {
        let node = ProcessNode::new(run_id, Role::Actor, actor_id, capacity(config))?;
        EnvSpecSubscriber::open(&node)?.handshake(&env_spec(config, dims), STARTUP_TIMEOUT)?;
        let transitions = TransitionPublisher::open(&node, dims.transitions(), generation)?;
        transitions.wait_for_subscriber(STARTUP_TIMEOUT)?;
        Ok(ShmActor {
            notifier: TransitionNotifier::open(&node)?,
            params: ParamsSubscriber::open(&node)?,
            progress: ProgressSubscriber::open(&node)?,
            listener: ProgressListener::open(&node)?,
            control: ControlSubscriber::open(&node)?,
            heartbeat: HeartbeatPublisher::open(&node, generation)?,
            node,
            transitions,
            unannounced: 0,
            last_beat: Instant::now(),
        })
    }
}

impl ShmActor {
    /// A heartbeat a second, stepping or waiting, so the launcher can tell a stalled actor.
    fn beat_if_due(&mut self) -> Result<(), TransportError> {
        if self.last_beat.elapsed() > KEEP_ALIVE_EVERY {
            self.heartbeat.beat()?;
            self.last_beat = Instant::now();
        }
        Ok(())
    }
}

impl TransitionSink for ShmActor {
    /// Sends `transition`, waiting as long as the learner's queue stays full: a learner that
    /// writes a checkpoint, sits in a debugger or was stopped (SIGSTOP) takes nothing for a
    /// while, and its actors wait for it (beating, so the launcher sees them alive) instead of
    /// failing. A stop request ends the wait with [`TransportError::Stopped`]; a learner that
    /// died leaves no subscriber once its node is cleaned up, which ends it with an error.
    fn send(&mut self, transition: &Transition<'_>) -> Result<(), TransportError> {
        loop {
            match self.transitions.send(transition) {
                Ok(()) => break,
                Err(crate::SendError::Backpressure { .. }) => {
                    if self.stop_requested()? {
                        return Err(TransportError::Stopped);
                    }
                    self.node.cleanup_dead_nodes();
                    self.flush()?;
                    self.beat_if_due()?;
                }
                Err(other) => return Err(other.into()),
            }
        }
        self.unannounced += 1;
        if self.unannounced == NOTIFY_EVERY {
            self.flush()?;
            self.beat_if_due()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), TransportError> {
        if self.unannounced > 0 {
            self.notifier.notify()?;
            self.unannounced = 0;
        }
        Ok(())
    }
}

impl ParamsSource for ShmActor {
    fn latest_params(&mut self) -> Result<Option<Arc<ParamsSnapshot>>, TransportError> {
        Ok(self.params.receive_latest()?.map(Arc::new))
    }

    fn wait_for_params(&mut self, timeout: Duration) -> Result<Arc<ParamsSnapshot>, TransportError> {
        Ok(Arc::new(self.params.wait_for_params(timeout)?))
    }
}

impl ProgressSource for ShmActor {
    fn latest_progress(&mut self) -> Result<Option<Progress>, TransportError> {
        Ok(self.progress.latest()?)
    }

    fn wait_for_progress(&mut self, timeout: Duration) -> Result<Progress, TransportError> {
        Ok(self.progress.wait_for_value(timeout)?)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.beat_if_due()?;
        self.listener.wait(timeout)?;
        Ok(())
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        let stop = matches!(self.control.latest()?.and_then(|c| c.command()), Some(Command::Stop));
        Ok(stop || self.node.termination_requested())
    }
}

/// The evaluation actor's side: policy files, and the learner's progress to know when the run
/// ends. No handshake with the learner: policies come from files, and the learner may already
/// have exited when the last ones are evaluated.
pub struct ShmEvaluation {
    files: PolicyFiles,
    node: ProcessNode,
    progress: ProgressSubscriber,
    listener: ProgressListener,
    control: ControlSubscriber,
    heartbeat: HeartbeatPublisher,
    last_beat: Instant,
}

impl ShmEvaluation {
    /// Opens the evaluation actor's endpoints of the run in `run_dir`.
    pub fn open(run_dir: &Path, run_id: &RunId, config: &TrainConfig) -> Result<ShmEvaluation, TransportError> {
        let node = ProcessNode::new(run_id, Role::EvalActor, 0, capacity(config))?;
        Ok(ShmEvaluation {
            files: PolicyFiles::open(run_dir),
            progress: ProgressSubscriber::open(&node)?,
            listener: ProgressListener::open(&node)?,
            control: ControlSubscriber::open(&node)?,
            heartbeat: HeartbeatPublisher::open(&node, 0)?,
            node,
            last_beat: Instant::now(),
        })
    }
}

impl EvaluationSource for ShmEvaluation {
    fn policy_at(&mut self, train_step: u64) -> Result<Option<Arc<ParamsSnapshot>>, TransportError> {
        self.files.at(train_step)
    }

    fn run_ending(&mut self) -> Result<bool, TransportError> {
        let stopping = self.progress.latest()?.is_some_and(|p| p.run_state() == Some(protocol::RunState::Stopping));
        let stop = matches!(self.control.latest()?.and_then(|c| c.command()), Some(Command::Stop));
        Ok(stopping || stop || self.node.termination_requested())
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.heartbeat.beat()?;
        self.listener.wait(timeout)?;
        Ok(())
    }

    fn episode_done(&mut self) -> Result<(), TransportError> {
        if self.last_beat.elapsed() > KEEP_ALIVE_EVERY {
            self.heartbeat.beat()?;
            self.last_beat = Instant::now();
        }
        Ok(())
    }
}
