//! Heartbeats, every process -> launcher. Lossy by design: a subscriber
//! keeps only the newest few beats of each sender.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::{PubSubQos, names, port_error, pubsub_builder, pubsub_open_error, receive_error};
use crate::error::{OpenError, ReceiveError, SendError};
use crate::record::Shm;
use crate::run::{Ipc, ProcessNode};
use protocol::wire::{Heartbeat, PayloadError, Role, check_version};

type Factory = PortFactory<Ipc, Shm<Heartbeat>, ()>;

fn open_service(node: &ProcessNode) -> Result<(String, Factory), OpenError> {
    let (service, builder) =
        pubsub_builder::<Shm<Heartbeat>>(node, names::HEARTBEAT, PubSubQos::heartbeats(&node.capacity()))?;
    let factory = builder.open_or_create().map_err(|e| pubsub_open_error(&service, e))?;
    Ok((service, factory))
}

/// One process's heartbeat sender.
#[derive(Debug)]
pub struct HeartbeatPublisher {
    service: String,
    publisher: Publisher<Ipc, Shm<Heartbeat>, ()>,
    role: Role,
    id: u32,
    generation: u32,
    counter: u64,
}

impl HeartbeatPublisher {
    /// Opens the channel for the process `node` in restart `generation`.
    pub fn open(node: &ProcessNode, generation: u32) -> Result<Self, OpenError> {
        let (service, factory) = open_service(node)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_error(&service, "publisher", e))?;
        Ok(Self { service, publisher, role: node.role(), id: node.id(), generation, counter: 0 })
    }

    /// Sends the next beat (counter 1, 2, ...). Succeeds without a listening
    /// launcher too.
    pub fn beat(&mut self) -> Result<Heartbeat, SendError> {
        self.counter += 1;
        let beat = Heartbeat::new(self.role, self.id, self.generation, self.counter);
        self.publisher
            .send_copy(Shm(beat))
            .map(|_| beat)
            .map_err(|e| SendError::Ipc { service: self.service.clone(), detail: format!("{e:?}") })
    }
}

/// The launcher's heartbeat receiver.
#[derive(Debug)]
pub struct HeartbeatSubscriber {
    service: String,
    subscriber: Subscriber<Ipc, Shm<Heartbeat>, ()>,
}

impl HeartbeatSubscriber {
    /// Opens the channel.
    pub fn open(node: &ProcessNode) -> Result<Self, OpenError> {
        let (service, factory) = open_service(node)?;
        let subscriber = factory.subscriber_builder().create().map_err(|e| port_error(&service, "subscriber", e))?;
        Ok(Self { service, subscriber })
    }

    /// The next queued beat, checked; `None` when none is queued.
    pub fn receive(&mut self) -> Result<Option<Heartbeat>, ReceiveError> {
        let Some(sample) = self.subscriber.receive().map_err(|e| receive_error(&self.service, e))? else {
            return Ok(None);
        };
        checked(sample.payload().0)
            .map(Some)
            .map_err(|error| ReceiveError::Invalid { service: self.service.clone(), error })
    }
}

/// A received beat, if its version is ours and its role code known.
fn checked(beat: Heartbeat) -> Result<Heartbeat, PayloadError> {
    check_version("heartbeat", beat.protocol_version)?;
    match beat.sender_role() {
        Some(_) => Ok(beat),
        None => Err(PayloadError::UnknownCode { what: "heartbeat", field: "role", value: beat.role }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use protocol::wire::PROTOCOL_VERSION;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// The version is checked first, then the role code; ids, pids and counters are any value.
        #[test]
        fn a_beat_is_accepted_exactly_with_our_version_and_a_known_role(
            protocol_version in prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()],
            role in prop_oneof![0u32..5, any::<u32>()],
            fields in any::<(u32, u32, u32, u32, u64)>(),
        ) {
            let (id, generation, pid, reserved, counter) = fields;
            let beat = Heartbeat { protocol_version, role, id, generation, pid, reserved, counter };
            let expected = if protocol_version != PROTOCOL_VERSION {
                Err(PayloadError::ProtocolVersion { what: "heartbeat", ours: PROTOCOL_VERSION, theirs: protocol_version })
            } else if role > 3 {
                Err(PayloadError::UnknownCode { what: "heartbeat", field: "role", value: role })
            } else {
                Ok(beat)
            };
            prop_assert_eq!(checked(beat), expected);
        }
    }
}
