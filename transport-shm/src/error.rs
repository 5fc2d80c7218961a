//! Errors of the channel operations shared by all endpoints.

use core::time::Duration;

use protocol::DecodeError;
use protocol::TransitionError;
use protocol::wire::{PROTOCOL_VERSION, PayloadError, Role};

/// A node or endpoint could not be opened.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OpenError {
    /// The capacity is unusable.
    #[error("invalid capacity: {reason}")]
    Capacity {
        /// What is wrong.
        reason: String,
    },
    /// This process's role or id cannot open this endpoint.
    #[error("a {role} with id {id} cannot open {endpoint}: {reason}")]
    Role {
        /// Role of the node.
        role: Role,
        /// Id of the node.
        id: u32,
        /// The endpoint type.
        endpoint: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// iceoryx2 refused to create the node.
    #[error(
        "cannot create the iceoryx2 node {name}: {detail}; check that /tmp/iceoryx2 and /dev/shm are writable by this user"
    )]
    Node {
        /// The node name.
        name: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The service exists with another payload layout or other settings.
    #[error(
        "service {service} exists with another payload layout or other settings ({detail}); it was made by a process \
         built from another protocol version (this one speaks version {PROTOCOL_VERSION}) or started with another \
         capacity: stop every process of the run and start them all from one build with one config"
    )]
    Incompatible {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The service could not be opened or created for another reason.
    #[error("cannot open service {service}: {detail}; if a crashed run left it behind, remove the run's resources")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The port (publisher, subscriber, notifier, listener) could not be created.
    #[error(
        "cannot create a {port} on {service}: {detail}; more processes than the capacity allows, or /dev/shm is full"
    )]
    Port {
        /// The service name.
        service: String,
        /// Port kind.
        port: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
}

/// A sample or notification could not be sent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// No subscriber took the sample.
    #[error(
        "no subscriber received the sample on {service}: keep the data, call wait_for_subscriber and send it again"
    )]
    NotDelivered {
        /// The service name.
        service: String,
    },
    /// The subscriber's buffer stayed full for the whole backpressure bound.
    #[error(
        "the subscriber of {service} took nothing for {waited:?} and its buffer is full: it is stalled or dead; \
         call ProcessNode::cleanup_dead_nodes, then send again"
    )]
    Backpressure {
        /// The service name.
        service: String,
        /// The bound that expired.
        waited: Duration,
    },
    /// The transition is invalid; nothing was sent.
    #[error("refusing to send: {0}")]
    Transition(#[from] TransitionError),
    /// The params snapshot is invalid; nothing was sent.
    #[error("refusing to send params: {0}")]
    Params(#[from] DecodeError),
    /// The params snapshot is larger than the publisher was opened for.
    #[error(
        "params snapshot needs {words} words but the publisher was opened for {max}; open it with the snapshot's encoded_len()"
    )]
    TooLarge {
        /// Words needed.
        words: usize,
        /// Words allocated.
        max: usize,
    },
    /// iceoryx2 failed.
    #[error("sending on {service} failed: {detail}")]
    Ipc {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
}

/// Something could not be received.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReceiveError {
    /// The received record is invalid (e.g. another protocol version).
    #[error("invalid sample on {service}: {error}")]
    Invalid {
        /// The service name.
        service: String,
        /// What is wrong.
        error: PayloadError,
    },
    /// The received params snapshot is invalid.
    #[error("invalid params on {service}: {error}")]
    Params {
        /// The service name.
        service: String,
        /// What is wrong.
        error: DecodeError,
    },
    /// More samples are held than the service allows.
    #[error("too many samples of {service} are held at once: drop received samples before receiving more")]
    TooManyHeld {
        /// The service name.
        service: String,
    },
    /// iceoryx2 failed.
    #[error("receiving on {service} failed: {detail}")]
    Ipc {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
}

/// A wait ended without what was waited for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WaitError {
    /// Nothing arrived in time.
    #[error("waited {waited:?} for {what} in vain; is the {peer} running?")]
    Timeout {
        /// What was waited for.
        what: &'static str,
        /// Who should have provided it.
        peer: &'static str,
        /// How long.
        waited: Duration,
    },
    /// A signal (SIGINT/SIGTERM) interrupted the wait: shut down.
    #[error("interrupted by a termination signal")]
    Interrupted,
    /// Receiving failed while waiting.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// iceoryx2 failed.
    #[error("waiting on {service} failed: {detail}")]
    Ipc {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
}
