//! How the learner and its actors reach each other, in the spirit of Acme's
//! Actor / Learner / VariableSource: small traits for each direction
//! (transitions in, params out, progress and control, evaluation points),
//! the flow control both sides apply ([`FlowControl`]), evaluation points as
//! policy files ([`PolicyFiles`]), the in-process implementation
//! ([`inprocess`], threads of one process: `anf train-local`) and
//! [`Combined`], one learner end over two transports (local and remote
//! actors at once).
//!
//! Not here: what is learned or acted (`learner`, `actor`), the wire format
//! (`protocol`), and the transports between processes: `transport-shm`
//! (iceoryx2, one host) and `transport-zenoh` (other hosts) implement these
//! traits; the learner core and the actor loop stay as they are.

mod combined;
mod flow;
pub mod inprocess;
mod policy_files;
mod spec;

pub use combined::Combined;
pub use flow::FlowControl;
pub use policy_files::PolicyFiles;
pub use protocol::{Command, ParamsSnapshot, Progress, Rejection, RunState, Transition, TransitionView};
pub use spec::{RunDims, STARTUP_TIMEOUT, env_spec};

use std::sync::Arc;
use std::time::Duration;

/// The reason a transport's own error gives (its crate's error types, boxed).
pub type LinkError = Box<dyn std::error::Error + Send + Sync>;

/// A transport could not move a message.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The link failed: opening, handshake, sending, receiving or waiting, as the transport
    /// says.
    #[error(transparent)]
    Link(LinkError),
    /// A transition handed to a transport is malformed.
    #[error(transparent)]
    Transition(#[from] protocol::TransitionError),
    /// A policy file could not be written or read.
    #[error(transparent)]
    PolicyFile(#[from] params::PolicyFileError),
    /// The run is stopping: what was being sent or waited for is no longer needed.
    #[error("the run is stopping")]
    Stopped,
    /// Nothing arrived in time.
    #[error("nothing from the {peer} for {waited:?}")]
    Timeout {
        /// Who was waited for.
        peer: &'static str,
        /// How long.
        waited: Duration,
    },
}

impl TransportError {
    /// A transport's own error.
    pub fn link(error: impl std::error::Error + Send + Sync + 'static) -> TransportError {
        TransportError::Link(Box::new(error))
    }
}

/// What a [`TransitionSource`] took off its queue.
#[derive(Debug)]
pub enum Received<'a> {
    /// A transition that passed every check.
    Transition(TransitionView<'a>),
    /// A malformed one, counted and dropped.
    Rejected(Rejection),
}

/// The learner's side: transitions from every actor come in here.
pub trait TransitionSource {
    /// The next queued transition, or `None` when nothing is queued. The view lives until the
    /// next call.
    fn receive(&mut self) -> Result<Option<Received<'_>>, TransportError>;
    /// Whether a transition (or a malformed one) is queued, without taking it.
    fn has_queued(&mut self) -> Result<bool, TransportError>;
    /// Sleeps until transitions may have arrived or `timeout` has passed.
    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError>;
    /// Malformed transitions refused so far.
    fn rejected(&self) -> u64;
    /// What this end did with remote actors' transitions since it was opened (`None`: it
    /// serves none, and cannot lose, repeat or reorder them).
    fn delivery(&self) -> Option<runconfig::Delivery> {
        None
    }
}

/// The learner's side of the variable source: params out to the actors.
pub trait ParamsSink {
    /// Makes `params` the newest params every actor sees (shared, so that a transport in
    /// one address space hands them on without copying).
    fn publish_params(&mut self, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError>;
}

/// The learner's side: progress (with flow control) out, stop requests in.
pub trait ProgressSink {
    /// Makes `progress` the newest and wakes every waiting actor.
    fn publish_progress(&mut self, progress: &Progress) -> Result<(), TransportError>;
    /// Whether the learner was asked to stop (by the launcher or a signal).
    fn stop_requested(&mut self) -> Result<bool, TransportError>;
    /// Called often from the learner's loop: lets processes that join late see the newest values
    /// and tells a supervisor the learner is alive (rate-limited by the implementation).
    fn keep_alive(&mut self) -> Result<(), TransportError>;
}

/// Everything the learner core needs from its actors.
pub trait LearnerEnd: TransitionSource + ParamsSink + ProgressSink {}
impl<T: TransitionSource + ParamsSink + ProgressSink + ?Sized> LearnerEnd for T {}

/// The actor's side: every transition goes out here, in order.
pub trait TransitionSink {
    /// Sends one transition (batched wake-ups are the implementation's business).
    fn send(&mut self, transition: &Transition<'_>) -> Result<(), TransportError>;
    /// Makes sure the learner knows about every transition sent (before the actor waits).
    fn flush(&mut self) -> Result<(), TransportError>;
}

/// The actor's side of the variable source: the newest params.
pub trait ParamsSource {
    /// The newest params if they arrived since the last call.
    fn latest_params(&mut self) -> Result<Option<Arc<ParamsSnapshot>>, TransportError>;
    /// Waits until some params exist.
    fn wait_for_params(&mut self, timeout: Duration) -> Result<Arc<ParamsSnapshot>, TransportError>;
}

/// The actor's side: the learner's progress and the run's stop requests.
pub trait ProgressSource {
    /// The newest progress so far (`None` before the learner's first).
    fn latest_progress(&mut self) -> Result<Option<Progress>, TransportError>;
    /// Waits until the learner has published progress at least once.
    fn wait_for_progress(&mut self, timeout: Duration) -> Result<Progress, TransportError>;
    /// Sleeps until the progress may have changed or `timeout` has passed.
    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError>;
    /// Whether this actor was asked to stop (by the launcher or a signal).
    fn stop_requested(&mut self) -> Result<bool, TransportError>;
}

/// Everything an actor loop needs from the learner.
pub trait ActorEnd: TransitionSink + ParamsSource + ProgressSource {}
impl<T: TransitionSink + ParamsSource + ProgressSource + ?Sized> ActorEnd for T {}

/// The learner's side of evaluation: the policy of every evaluation point goes out here.
pub trait EvaluationSink {
    /// Hands over the params the agent has at evaluation point `train_step`.
    fn evaluation_point(&mut self, train_step: u64, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError>;
}

/// The evaluation actor's side: the policy of each evaluation point, in order.
pub trait EvaluationSource {
    /// The params of evaluation point `train_step` once the learner has handed them over.
    fn policy_at(&mut self, train_step: u64) -> Result<Option<Arc<ParamsSnapshot>>, TransportError>;
    /// Whether the run is ending: a point without params by now will not get any.
    fn run_ending(&mut self) -> Result<bool, TransportError>;
    /// Sleeps until a new point may be there or `timeout` has passed.
    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError>;
    /// Called after each evaluation episode (a supervisor's liveness signal: an evaluation of
    /// many long episodes can take minutes).
    fn episode_done(&mut self) -> Result<(), TransportError>;
}
