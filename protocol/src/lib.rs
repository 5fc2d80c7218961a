//! The contract between anf's processes, and the only crate that talks to
//! iceoryx2.
//!
//! **For**: the versioned `#[repr(C)]` zero-copy payloads that cross process
//! boundaries ([`wire`]), their encoders, decoders and validation
//! ([`TransitionView`], [`ParamsSnapshot`], [`EnvSpec`]), and small typed
//! endpoints over iceoryx2 shared-memory services that carry them.
//! **Not for**: learning, environments, noise or process supervision; this
//! crate moves and checks data and knows nothing of what it means beyond
//! its shape.
//!
//! # Processes and channels
//!
//! One learner, actors `0..max_actors`, evaluation actors
//! `0..max_eval_actors` and one launcher each open a [`ProcessNode`] for the
//! same [`RunId`] and [`Capacity`], then the endpoints they need:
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
//! 2. The learner opens its endpoints, publishes its [`EnvSpec`] and first
//!    params, and calls `refresh()` on its newest-wins publishers in its loop
//!    so that processes joining later get the current values.
//! 3. Each actor runs [`EnvSpecSubscriber::handshake`] first (a mismatch of
//!    protocol version or environment refuses to run), then
//!    [`TransitionPublisher::wait_for_subscriber`], then steps.
//! 4. After every process has exited, the launcher calls
//!    [`remove_run_resources`].
//!
//! # Versioning
//!
//! Every payload starts with [`PROTOCOL_VERSION`]; receivers refuse other
//! versions with an error naming both. The env-spec record's layout is frozen
//! so the handshake always meets; a service whose layout changed between
//! versions fails to open with [`OpenError::Incompatible`].

pub mod wire;

mod channel;
mod env_spec;
mod error;
mod params;
mod run;
mod transition;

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
pub use channel::transitions::{Incoming, Rejection, TransitionPublisher, TransitionSample, TransitionSubscriber};
pub use channel::{ATTACH_BOUND, BACKPRESSURE_BOUND, TRANSITION_BUFFER, shm_bytes_needed};
pub use env_spec::{EnvSpec, SpecDifference, SpecError};
pub use error::{OpenError, ReceiveError, SendError, WaitError};
pub use params::{DecodeError, ParamsSnapshot, SnapshotLayer};
pub use run::{
    Capacity, CleanupError, CleanupReport, MAX_ACTORS, MAX_RUN_ID_LEN, ProcessNode, RemovalReport, RunId, RunIdError,
    ShmError, StaleRunsReport, check_shm_space, cleanup_dead_nodes, remove_run_resources, remove_stale_runs,
    shm_available,
};
pub use transition::{Transition, TransitionDims, TransitionError, TransitionView};
pub use wire::{
    Command, Control, EnvSpecWire, Head, Heartbeat, LayerDesc, LayerKind, MAX_ACTIONS, MAX_LAYERS, PROTOCOL_VERSION,
    ParamsHeader, PayloadError, Progress, Role, RunState, TransitionHeader, WireNoiseKey,
};

#[cfg(test)]
mod tests;
