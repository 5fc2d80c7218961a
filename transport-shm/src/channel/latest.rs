//! Newest-value-wins channels for small fixed-size records: progress,
//! control and the env spec.
//!
//! A subscriber holds at most one queued value per publisher (safe overflow,
//! buffer 1) and a late joiner receives the newest value from the history as
//! soon as the publisher sends again or calls [`LatestPublisher::refresh`].

use core::fmt::Debug;
use std::time::Instant;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;

use super::{POLL_INTERVAL, PubSubQos, names, port_error, pubsub_builder, pubsub_open_error, receive_error};
use crate::error::{OpenError, ReceiveError, SendError, WaitError};
use crate::record::Shm;
use crate::run::{Ipc, ProcessNode};
use protocol::wire::{Control, EnvSpecWire, PayloadError, Progress, Role, check_version};

mod sealed {
    pub trait Sealed {}
    impl Sealed for protocol::wire::Progress {}
    impl Sealed for protocol::wire::Control {}
    impl Sealed for protocol::wire::EnvSpecWire {}
}

/// A record carried on a newest-value-wins channel.
pub trait LatestValue: sealed::Sealed + protocol::Record + Copy + Debug + Default + 'static {
    /// Channel name.
    #[doc(hidden)]
    const CHANNEL: &'static str;
    /// Name used in messages.
    #[doc(hidden)]
    const WHAT: &'static str;
    /// The role that publishes it.
    #[doc(hidden)]
    const PUBLISHER: Role;
    /// Checks a received record.
    #[doc(hidden)]
    fn check(&self) -> Result<(), PayloadError>;
}

impl LatestValue for Progress {
    const CHANNEL: &'static str = names::PROGRESS;
    const WHAT: &'static str = "progress";
    const PUBLISHER: Role = Role::Learner;

    fn check(&self) -> Result<(), PayloadError> {
        check_version(Self::WHAT, self.protocol_version)?;
        match self.run_state() {
            Some(_) => Ok(()),
            None => Err(PayloadError::UnknownCode { what: Self::WHAT, field: "state", value: self.state }),
        }
    }
}

impl LatestValue for Control {
    const CHANNEL: &'static str = names::CONTROL;
    const WHAT: &'static str = "control";
    const PUBLISHER: Role = Role::Launcher;

    fn check(&self) -> Result<(), PayloadError> {
        check_version(Self::WHAT, self.protocol_version)?;
        match self.command() {
            Some(_) => Ok(()),
            None => Err(PayloadError::UnknownCode { what: Self::WHAT, field: "command", value: self.command }),
        }
    }
}

impl LatestValue for EnvSpecWire {
    const CHANNEL: &'static str = names::ENV_SPEC;
    const WHAT: &'static str = "env spec";
    const PUBLISHER: Role = Role::Learner;

    fn check(&self) -> Result<(), PayloadError> {
        check_version(Self::WHAT, self.protocol_version)
    }
}

/// Publishes a newest-value-wins record.
#[derive(Debug)]
pub struct LatestPublisher<T: LatestValue> {
    service: String,
    publisher: Publisher<Ipc, Shm<T>, ()>,
}

/// The learner's progress publisher.
pub type ProgressPublisher = LatestPublisher<Progress>;
/// The launcher's control publisher.
pub type ControlPublisher = LatestPublisher<Control>;

impl<T: LatestValue> LatestPublisher<T> {
    /// Opens the channel; only the record's publishing role may do so.
    pub fn open(node: &ProcessNode) -> Result<Self, OpenError> {
        if node.role() != T::PUBLISHER {
            return Err(OpenError::Role {
                role: node.role(),
                id: node.id(),
                endpoint: "this publisher",
                reason: format!("only the {} publishes {}", T::PUBLISHER, T::WHAT),
            });
        }
        let (service, builder) = pubsub_builder::<Shm<T>>(node, T::CHANNEL, PubSubQos::latest(&node.capacity()))?;
        let factory = builder.open_or_create().map_err(|e| pubsub_open_error(&service, e))?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_error(&service, "publisher", e))?;
        Ok(Self { service, publisher })
    }

    /// Publishes `value`; it replaces any value subscribers have not read.
    /// Succeeds with no subscriber too: late joiners get it from the history.
    pub fn publish(&self, value: &T) -> Result<(), SendError> {
        self.publisher
            .send_copy(Shm(*value))
            .map(|_| ())
            .map_err(|e| SendError::Ipc { service: self.service.clone(), detail: format!("{e:?}") })
    }

    /// Hands the newest value to subscribers that joined since the last
    /// publish; call it regularly (e.g. every loop iteration) when values
    /// change rarely.
    pub fn refresh(&self) -> Result<(), SendError> {
        self.publisher
            .update_connections()
            .map_err(|e| SendError::Ipc { service: self.service.clone(), detail: format!("{e:?}") })
    }
}

/// Reads a newest-value-wins record.
#[derive(Debug)]
pub struct LatestSubscriber<T: LatestValue> {
    service: String,
    subscriber: Subscriber<Ipc, Shm<T>, ()>,
    newest: Option<T>,
}

/// Progress, for actors, evaluation actors and the launcher.
pub type ProgressSubscriber = LatestSubscriber<Progress>;
/// Control, for every process but the launcher.
pub type ControlSubscriber = LatestSubscriber<Control>;

impl<T: LatestValue> LatestSubscriber<T> {
    /// Opens the channel.
    pub fn open(node: &ProcessNode) -> Result<Self, OpenError> {
        let (service, builder) = pubsub_builder::<Shm<T>>(node, T::CHANNEL, PubSubQos::latest(&node.capacity()))?;
        let factory = builder.open_or_create().map_err(|e| pubsub_open_error(&service, e))?;
        let subscriber = factory.subscriber_builder().create().map_err(|e| port_error(&service, "subscriber", e))?;
        Ok(Self { service, subscriber, newest: None })
    }

    /// Takes every queued value and keeps the newest, without checking it.
    /// Returns whether anything arrived.
    pub(crate) fn drain_unchecked(&mut self) -> Result<bool, ReceiveError> {
        let mut arrived = false;
        while let Some(sample) = self.subscriber.receive().map_err(|e| receive_error(&self.service, e))? {
            self.newest = Some(sample.payload().0);
            arrived = true;
        }
        Ok(arrived)
    }

    pub(crate) fn newest_unchecked(&self) -> Option<T> {
        self.newest
    }

    /// The newest value if one arrived since the last call.
    pub fn changed(&mut self) -> Result<Option<T>, ReceiveError> {
        if !self.drain_unchecked()? {
            return Ok(None);
        }
        self.checked_newest()
    }

    /// The newest value received so far (checking for new ones first), or
    /// `None` before the first one.
    pub fn latest(&mut self) -> Result<Option<T>, ReceiveError> {
        self.drain_unchecked()?;
        self.checked_newest()
    }

    fn checked_newest(&self) -> Result<Option<T>, ReceiveError> {
        match self.newest {
            Some(value) => match value.check() {
                Ok(()) => Ok(Some(value)),
                Err(error) => Err(ReceiveError::Invalid { service: self.service.clone(), error }),
            },
            None => Ok(None),
        }
    }

    /// Polls (every millisecond, for start-up) until a value is there.
    pub fn wait_for_value(&mut self, timeout: core::time::Duration) -> Result<T, WaitError> {
        let start = Instant::now();
        loop {
            if let Some(value) = self.latest()? {
                return Ok(value);
            }
            if start.elapsed() >= timeout {
                return Err(WaitError::Timeout { what: T::WHAT, peer: T::PUBLISHER.name(), waited: timeout });
            }
            std::thread::sleep(POLL_INTERVAL);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use protocol::wire::{Command, PROTOCOL_VERSION, RunState};

    fn version() -> impl Strategy<Value = u32> {
        prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()]
    }

    fn code() -> impl Strategy<Value = u32> {
        prop_oneof![0u32..4, any::<u32>()]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// The version is checked first, then the state code; the counters are any value.
        #[test]
        fn progress_is_accepted_exactly_with_our_version_and_a_known_state(
            protocol_version in version(),
            state in code(),
            counters in any::<[u64; 5]>(),
        ) {
            let [updates, policy_version, transitions_received, env_steps_allowed, random_steps] = counters;
            let progress = Progress {
                protocol_version,
                state,
                updates,
                policy_version,
                transitions_received,
                env_steps_allowed,
                random_steps,
            };
            let expected = if protocol_version != PROTOCOL_VERSION {
                Err(PayloadError::ProtocolVersion { what: "progress", ours: PROTOCOL_VERSION, theirs: protocol_version })
            } else if RunState::from_code(state).is_none() {
                Err(PayloadError::UnknownCode { what: "progress", field: "state", value: state })
            } else {
                Ok(())
            };
            prop_assert_eq!(progress.check(), expected);
            prop_assert_eq!(progress.run_state().is_some(), matches!(state, 1 | 2));
        }

        #[test]
        fn control_is_accepted_exactly_with_our_version_and_a_known_command(
            protocol_version in version(),
            command in code(),
        ) {
            let control = Control { protocol_version, command };
            let expected = if protocol_version != PROTOCOL_VERSION {
                Err(PayloadError::ProtocolVersion { what: "control", ours: PROTOCOL_VERSION, theirs: protocol_version })
            } else if Command::from_code(command).is_none() {
                Err(PayloadError::UnknownCode { what: "control", field: "command", value: command })
            } else {
                Ok(())
            };
            prop_assert_eq!(control.check(), expected);
            prop_assert_eq!(control.command().is_some(), matches!(command, 0 | 2));
        }

        #[test]
        fn an_env_spec_record_is_accepted_exactly_with_our_version(protocol_version in version()) {
            let wire = EnvSpecWire { protocol_version, ..EnvSpecWire::default() };
            prop_assert_eq!(wire.check().is_ok(), protocol_version == PROTOCOL_VERSION);
        }
    }
}
