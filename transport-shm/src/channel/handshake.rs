//! The start-up handshake: the learner publishes its [`EnvSpec`]; every
//! actor and evaluation actor compares its own with it before doing anything
//! else, and refuses to run on any difference.

use core::time::Duration;

use super::latest::{LatestPublisher, LatestSubscriber};
use crate::error::{OpenError, SendError, WaitError};
use crate::run::ProcessNode;
use protocol::wire::{EnvSpecWire, PROTOCOL_VERSION, Role};
use protocol::{EnvSpec, SpecDifference, SpecError};

/// The handshake failed: this process must not run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HandshakeError {
    /// Learner and this process were built from different protocol versions.
    #[error(
        "protocol version mismatch: the learner speaks version {learner}, this {role} version {ours}; \
         rebuild every binary of the run from one commit"
    )]
    ProtocolVersion {
        /// The learner's version.
        learner: u32,
        /// [`PROTOCOL_VERSION`] of this process.
        ours: u32,
        /// This process's role.
        role: Role,
    },
    /// The environments differ.
    #[error("the learner and this {role} are configured for different environments: {}", describe(*.role, .differences))]
    Mismatch {
        /// This process's role.
        role: Role,
        /// Every differing field.
        differences: Vec<SpecDifference>,
    },
    /// A spec cannot be encoded or decoded.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// Opening the channel failed.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// Publishing the spec failed.
    #[error(transparent)]
    Send(#[from] SendError),
    /// No spec arrived.
    #[error(transparent)]
    Wait(#[from] WaitError),
}

fn describe(role: Role, differences: &[SpecDifference]) -> String {
    differences.iter().map(|d| d.describe(role)).collect::<Vec<_>>().join("; ")
}

/// The learner's side: publishes its spec and keeps serving late joiners.
#[derive(Debug)]
pub struct EnvSpecPublisher {
    inner: LatestPublisher<EnvSpecWire>,
}

impl EnvSpecPublisher {
    /// Opens the channel and publishes `spec`.
    pub fn open(node: &ProcessNode, spec: &EnvSpec) -> Result<Self, HandshakeError> {
        let wire = spec.to_wire()?;
        let inner = LatestPublisher::open(node)?;
        inner.publish(&wire)?;
        Ok(Self { inner })
    }

    /// Hands the spec to processes that joined since; call it in the
    /// learner's loop.
    pub fn refresh(&self) -> Result<(), SendError> {
        self.inner.refresh()
    }
}

/// An actor's or evaluation actor's side.
#[derive(Debug)]
pub struct EnvSpecSubscriber {
    inner: LatestSubscriber<EnvSpecWire>,
    role: Role,
}

impl EnvSpecSubscriber {
    /// Opens the channel.
    pub fn open(node: &ProcessNode) -> Result<Self, OpenError> {
        Ok(Self { inner: LatestSubscriber::open(node)?, role: node.role() })
    }

    /// Waits up to `timeout` for the learner's spec and compares `ours` with
    /// it. Returns the learner's spec when they are equal.
    pub fn handshake(&mut self, ours: &EnvSpec, timeout: Duration) -> Result<EnvSpec, HandshakeError> {
        let start = std::time::Instant::now();
        let wire = loop {
            self.inner.drain_unchecked().map_err(WaitError::from)?;
            if let Some(wire) = self.inner.newest_unchecked() {
                break wire;
            }
            if start.elapsed() >= timeout {
                return Err(
                    WaitError::Timeout { what: "the learner's env spec", peer: "learner", waited: timeout }.into()
                );
            }
            std::thread::sleep(super::POLL_INTERVAL);
        };
        if wire.protocol_version != PROTOCOL_VERSION {
            return Err(HandshakeError::ProtocolVersion {
                learner: wire.protocol_version,
                ours: PROTOCOL_VERSION,
                role: self.role,
            });
        }
        let learner = EnvSpec::from_wire(&wire)?;
        let differences = ours.differences(&learner);
        if differences.is_empty() {
            Ok(learner)
        } else {
            Err(HandshakeError::Mismatch { role: self.role, differences })
        }
    }
}
