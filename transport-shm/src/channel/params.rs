//! The params channel, learner -> actors and evaluation actors: newest
//! snapshot wins, late joiners get the newest one.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::AllocationStrategy;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::{PubSubQos, names, port_error, pubsub_builder, pubsub_open_error, receive_error};
use crate::error::{OpenError, ReceiveError, SendError, WaitError};
use crate::record::Shm;
use crate::run::{Ipc, ProcessNode};
use protocol::ParamsSnapshot;
use protocol::wire::{ParamsHeader, Role};

type Factory = PortFactory<Ipc, [u32], Shm<ParamsHeader>>;

fn open_service(node: &ProcessNode) -> Result<(String, Factory), OpenError> {
    let (service, builder) = pubsub_builder::<[u32]>(node, names::PARAMS, PubSubQos::params(&node.capacity()))?;
    let factory =
        builder.user_header::<Shm<ParamsHeader>>().open_or_create().map_err(|e| pubsub_open_error(&service, e))?;
    Ok((service, factory))
}

/// The learner's params publisher.
#[derive(Debug)]
pub struct ParamsPublisher {
    service: String,
    publisher: Publisher<Ipc, [u32], Shm<ParamsHeader>>,
    max_words: usize,
}

impl ParamsPublisher {
    /// Opens the channel with room for snapshots of up to `max_words`
    /// payload words ([`ParamsSnapshot::encoded_len`]), all allocated now.
    pub fn open(node: &ProcessNode, max_words: usize) -> Result<Self, OpenError> {
        if node.role() != Role::Learner {
            return Err(OpenError::Role {
                role: node.role(),
                id: node.id(),
                endpoint: "a ParamsPublisher",
                reason: "only the learner publishes params".into(),
            });
        }
        let (service, factory) = open_service(node)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(max_words.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_error(&service, "publisher", e))?;
        Ok(Self { service, publisher, max_words })
    }

    /// Encodes and publishes `snapshot`, replacing any snapshot subscribers
    /// have not read. Succeeds with no subscriber too (late joiners get it).
    pub fn publish(&self, snapshot: &ParamsSnapshot) -> Result<(), SendError> {
        let header = snapshot.header()?;
        let words = snapshot.encoded_len();
        if words > self.max_words {
            return Err(SendError::TooLarge { words, max: self.max_words });
        }
        let ipc = |e: &dyn core::fmt::Debug| SendError::Ipc { service: self.service.clone(), detail: format!("{e:?}") };
        let mut sample = self.publisher.loan_slice(words).map_err(|e| ipc(&e))?;
        *sample.user_header_mut() = Shm(header);
        snapshot.encode_into(sample.payload_mut())?;
        sample.send().map(|_| ()).map_err(|e| ipc(&e))
    }

    /// Hands the newest snapshot to subscribers that joined since the last
    /// publish.
    pub fn refresh(&self) -> Result<(), SendError> {
        self.publisher
            .update_connections()
            .map_err(|e| SendError::Ipc { service: self.service.clone(), detail: format!("{e:?}") })
    }
}

/// An actor's or evaluation actor's params subscriber.
#[derive(Debug)]
pub struct ParamsSubscriber {
    service: String,
    subscriber: Subscriber<Ipc, [u32], Shm<ParamsHeader>>,
}

impl ParamsSubscriber {
    /// Opens the channel.
    pub fn open(node: &ProcessNode) -> Result<Self, OpenError> {
        let (service, factory) = open_service(node)?;
        let subscriber = factory.subscriber_builder().create().map_err(|e| port_error(&service, "subscriber", e))?;
        Ok(Self { service, subscriber })
    }

    /// The newest snapshot if one arrived since the last call, decoded and
    /// validated. Older queued snapshots are skipped without decoding.
    pub fn receive_latest(&mut self) -> Result<Option<ParamsSnapshot>, ReceiveError> {
        let receive_error = |e| receive_error(&self.service, e);
        loop {
            let Some(sample) = self.subscriber.receive().map_err(receive_error)? else {
                return Ok(None);
            };
            if self.subscriber.has_samples().map_err(|e| receive_error(e.into()))? {
                continue;
            }
            return ParamsSnapshot::decode(&sample.user_header().0, sample.payload())
                .map(Some)
                .map_err(|error| ReceiveError::Params { service: self.service.clone(), error });
        }
    }

    /// Polls (every millisecond, for start-up) until a snapshot arrives.
    pub fn wait_for_params(&mut self, timeout: core::time::Duration) -> Result<ParamsSnapshot, WaitError> {
        let start = std::time::Instant::now();
        loop {
            if let Some(snapshot) = self.receive_latest()? {
                return Ok(snapshot);
            }
            if start.elapsed() >= timeout {
                return Err(WaitError::Timeout { what: "params", peer: "learner", waited: timeout });
            }
            std::thread::sleep(super::POLL_INTERVAL);
        }
    }
}
