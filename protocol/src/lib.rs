//! The contract between anf's processes, whatever carries it.
//!
//! **For**: the versioned `#[repr(C)]` payloads that cross process and host
//! boundaries ([`wire`]: plain old data, sent as their bytes), their encoders,
//! decoders and validation ([`TransitionView`], [`ParamsSnapshot`],
//! [`EnvSpec`] with the comparison every actor makes at start), the run's
//! name ([`RunId`]), and what the launcher and a remote host's agent tell each
//! other ([`agent`]: JSON states, reconciled on both sides).
//! **Not for**: moving them. The shared-memory transport (`transport-shm`,
//! iceoryx2) and the network one (`transport-zenoh`) carry these records;
//! this crate knows no transport, and nothing of learning, environments,
//! noise or process supervision beyond the shape of what they exchange.
//!
//! # Versioning
//!
//! Every payload starts with [`PROTOCOL_VERSION`]; receivers refuse other
//! versions with an error naming both. The env-spec record's layout is frozen
//! so the handshake always meets; a transport refuses to pair records whose
//! [`wire::Record::TYPE_NAME`] differs.

pub mod agent;
pub mod wire;

mod env_spec;
mod params;
mod run_id;
#[cfg(any(test, feature = "test-support"))]
pub mod testing;
mod transition;

pub use env_spec::{EnvSpec, SpecDifference, SpecError};
pub use params::{DecodeError, ParamsSnapshot, SnapshotLayer};
pub use run_id::{MAX_ACTORS, MAX_RUN_ID_LEN, RunId, RunIdError};
pub use transition::{Rejection, Transition, TransitionDims, TransitionError, TransitionView};
pub use wire::{
    Command, Control, EnvSpecWire, Head, Heartbeat, LayerDesc, LayerKind, MAX_ACTIONS, MAX_LAYERS, PROTOCOL_VERSION,
    ParamsHeader, PayloadError, Progress, Record, Role, RunState, TransitionHeader, WireNoiseKey,
};
