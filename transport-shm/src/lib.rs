//! anf's transport on one host: protocol's records over iceoryx2 zero-copy
//! shared memory, and `transport`'s traits over them ([`ShmLearner`],
//! [`ShmActor`], [`ShmEvaluation`]).
//!
//! **For**: the typed iceoryx2 endpoints of a run (namespaced by its run id,
//! sized from its [`Capacity`]), the run's nodes and the clean-up of what a
//! crash leaves in `/dev/shm`, and the endpoints the launcher uses (control,
//! progress, heartbeats). The only crate that talks to iceoryx2.
//! **Not for**: the records themselves and their checks (`protocol`), other
//! hosts (`transport-zenoh`), what the processes do with what they receive.
//!
//! # Processes and channels
//!
//! One learner, actors `0..max_actors`, evaluation actors
//! `0..max_eval_actors` and one launcher each open a [`ProcessNode`] for the
//! same run id and [`Capacity`], then the endpoints they need:
//!
//! | channel | from -> to | semantics | endpoints |
//! |---|---|---|---|
//! | env spec | learner -> actors, eval actors | newest wins; handshake | [`EnvSpecPublisher`], [`EnvSpecSubscriber`] |
//! | transitions | actors -> learner | lossless, bounded backpressure | [`TransitionPublisher`], [`TransitionSubscriber`] |
//! | transitions available | actors -> learner | wake-up event | [`TransitionNotifier`], [`TransitionListener`] |
//! | params | learner -> actors, eval actors | newest wins, late joiners served | [`ParamsPublisher`], [`ParamsSubscriber`] |
//! | progress | learner -> all | newest wins | [`ProgressPublisher`], [`ProgressSubscriber`] |
//! | progress changed | learner -> all | wake-up event | [`ProgressNotifier`], [`ProgressListener`] |
//! | control | launcher -> all | newest wins | [`ControlPublisher`], [`ControlSubscriber`] |
//! | heartbeat | all -> launcher | lossy, newest few per sender | [`HeartbeatPublisher`], [`HeartbeatSubscriber`] |
//!
//! # Start-up sequence
//!
//! 1. The launcher checks /dev/shm ([`check_shm_space`] with
//!    [`shm_bytes_needed`]), cleans a previous crash of the run
//!    ([`cleanup_dead_nodes`]) and starts the learner.
//! 2. The learner opens its endpoints, publishes its env spec and first
//!    params, and calls `refresh()` on its newest-wins publishers in its loop
//!    so that processes joining later get the current values.
//! 3. Each actor runs [`EnvSpecSubscriber::handshake`] first (a mismatch of
//!    protocol version or environment refuses to run), then
//!    [`TransitionPublisher::wait_for_subscriber`], then steps.
//! 4. After every process has exited, the launcher calls
//!    [`remove_run_resources`].

mod channel;
mod error;
mod link;
mod record;
mod run;

pub use channel::events::{
    EventKind, EventListener, EventNotifier, ProgressChanged, ProgressListener, ProgressNotifier, TransitionListener,
    TransitionNotifier, TransitionsAvailable,
};
pub use channel::handshake::{EnvSpecPublisher, EnvSpecSubscriber, HandshakeError};
pub use channel::heartbeat::{HeartbeatPublisher, HeartbeatSubscriber};
pub use channel::latest::{
    ControlPublisher, ControlSubscriber, LatestPublisher, LatestSubscriber, LatestValue, ProgressPublisher,
    ProgressSubscriber,
};
pub use channel::params::{ParamsPublisher, ParamsSubscriber};
pub use channel::transitions::{Incoming, TransitionPublisher, TransitionSample, TransitionSubscriber};
pub use channel::{ATTACH_BOUND, BACKPRESSURE_BOUND, TRANSITION_BUFFER, shm_bytes_needed};
pub use error::{OpenError, ReceiveError, SendError, WaitError};
pub use link::{ShmActor, ShmEvaluation, ShmLearner, capacity};
pub use record::Shm;
pub use run::{
    Capacity, CleanupError, CleanupReport, ProcessNode, RemovalReport, ShmError, StaleRunsReport, check_shm_space,
    cleanup_dead_nodes, remove_run_resources, remove_stale_runs, shm_available,
};

/// Every error of this crate is a link error to `transport`'s users.
macro_rules! link_errors {
    ($($error:ty),+) => {
        $(impl From<$error> for transport::TransportError {
            fn from(error: $error) -> Self {
                transport::TransportError::link(error)
            }
        })+
    };
}
link_errors!(OpenError, HandshakeError, SendError, ReceiveError, WaitError);

// The tests name protocol's records as the crate's own.
#[cfg(test)]
use protocol::{
    Command, Control, EnvSpec, EnvSpecWire, Head, Heartbeat, PROTOCOL_VERSION, ParamsSnapshot, PayloadError, Progress,
    Role, RunId, RunState, SnapshotLayer, Transition, TransitionDims, TransitionError, TransitionView, WireNoiseKey,
};
#[cfg(test)]
mod tests;
