//! The typed iceoryx2 endpoints, and the one place where service limits
//! ("QoS") are derived from the run's [`Capacity`].
//!
//! Every process opens every service with `open_or_create` and exactly the
//! settings computed here, so whoever comes first creates it and the others
//! open it with matching settings.

pub(crate) mod events;
pub(crate) mod handshake;
pub(crate) mod heartbeat;
pub(crate) mod latest;
pub(crate) mod params;
pub(crate) mod transitions;

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::prelude::{IceoryxSend, ZeroCopySend};
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    Builder, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;

use crate::error::{OpenError, ReceiveError};
use crate::run::{Capacity, Ipc, ProcessNode};
use protocol::TransitionDims;
use protocol::wire::{ParamsHeader, TransitionHeader};

/// Channel names (the part after `anf/<run_id>/`).
pub(crate) mod names {
    pub(crate) const TRANSITIONS: &str = "transitions";
    pub(crate) const TRANSITIONS_AVAILABLE: &str = "transitions_available";
    pub(crate) const PARAMS: &str = "params";
    pub(crate) const PROGRESS: &str = "progress";
    pub(crate) const PROGRESS_CHANGED: &str = "progress_changed";
    pub(crate) const CONTROL: &str = "control";
    pub(crate) const ENV_SPEC: &str = "env_spec";
    pub(crate) const HEARTBEAT: &str = "heartbeat";
}

/// Queue length per actor on the lossless transition channel. With 4 KB
/// transitions this is 1 MB per actor and lets the learner pause for about
/// a second of actor stepping before backpressure starts.
pub const TRANSITION_BUFFER: usize = 256;

/// How long a transition send waits for room in a full learner queue before
/// it fails with [`crate::SendError::Backpressure`].
pub const BACKPRESSURE_BOUND: Duration = Duration::from_millis(50);

/// How long a transition send waits for an existing subscriber to attach to
/// a new publisher (subscribers attach when they next receive) before it
/// fails with [`crate::SendError::NotDelivered`].
pub const ATTACH_BOUND: Duration = Duration::from_secs(1);

/// Sleep between checks while polling for a first value or a subscriber.
pub(crate) const POLL_INTERVAL: Duration = Duration::from_millis(1);

/// Limits of a publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PubSubQos {
    pub(crate) publishers: usize,
    pub(crate) subscribers: usize,
    pub(crate) nodes: usize,
    pub(crate) buffer: usize,
    pub(crate) history: usize,
    pub(crate) borrowed: usize,
    pub(crate) safe_overflow: bool,
}

/// Limits of an event service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventQos {
    pub(crate) notifiers: usize,
    pub(crate) listeners: usize,
    pub(crate) nodes: usize,
}

/// Every node count leaves room for each process plus a restarted
/// replacement whose dead predecessor is not cleaned yet.
fn nodes(c: &Capacity) -> usize {
    2 * c.processes()
}

/// Spare ports on services with one port per process, for the same reason.
const SPARE_PORTS: usize = 2;

impl PubSubQos {
    /// Actors -> learner: lossless, one queue of [`TRANSITION_BUFFER`] per
    /// actor, no history.
    pub(crate) fn transitions(c: &Capacity) -> Self {
        Self {
            publishers: c.max_actors as usize + SPARE_PORTS,
            subscribers: 1 + SPARE_PORTS,
            nodes: nodes(c),
            buffer: TRANSITION_BUFFER,
            history: 0,
            borrowed: 4,
            safe_overflow: false,
        }
    }

    /// Learner -> actors and evaluation actors: newest wins (safe overflow,
    /// buffer 1, history 1 for late joiners), one borrowed sample, because
    /// every queued sample costs a full snapshot of shared memory.
    pub(crate) fn params(c: &Capacity) -> Self {
        Self {
            publishers: 1 + SPARE_PORTS,
            subscribers: c.max_actors as usize + c.max_eval_actors as usize + SPARE_PORTS,
            nodes: nodes(c),
            buffer: 1,
            history: 1,
            borrowed: 1,
            safe_overflow: true,
        }
    }

    /// Small newest-wins records (progress, control, env spec): every process
    /// may subscribe.
    pub(crate) fn latest(c: &Capacity) -> Self {
        Self {
            publishers: 1 + SPARE_PORTS,
            subscribers: c.processes() + SPARE_PORTS,
            nodes: nodes(c),
            buffer: 1,
            history: 1,
            borrowed: 2,
            safe_overflow: true,
        }
    }

    /// Every process -> launcher: lossy (safe overflow), a few beats queued
    /// per sender.
    pub(crate) fn heartbeats(c: &Capacity) -> Self {
        Self {
            publishers: c.processes() + SPARE_PORTS,
            subscribers: 1 + SPARE_PORTS,
            nodes: nodes(c),
            buffer: 4,
            history: 0,
            borrowed: 2,
            safe_overflow: true,
        }
    }

    fn apply<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
        self,
        builder: Builder<P, H, Ipc>,
    ) -> Builder<P, H, Ipc> {
        builder
            .max_publishers(self.publishers)
            .max_subscribers(self.subscribers)
            .max_nodes(self.nodes)
            .subscriber_max_buffer_size(self.buffer)
            .history_size(self.history)
            .subscriber_max_borrowed_samples(self.borrowed)
            .enable_safe_overflow(self.safe_overflow)
    }
}

impl EventQos {
    /// Actors notify the learner that transitions are queued.
    pub(crate) fn transitions_available(c: &Capacity) -> Self {
        Self { notifiers: c.max_actors as usize + SPARE_PORTS, listeners: 1 + SPARE_PORTS, nodes: nodes(c) }
    }

    /// The learner notifies everyone that progress changed.
    pub(crate) fn progress_changed(c: &Capacity) -> Self {
        Self { notifiers: 1 + SPARE_PORTS, listeners: c.processes() + SPARE_PORTS, nodes: nodes(c) }
    }
}

/// Estimated bytes of /dev/shm a run needs (for [`crate::check_shm_space`]):
/// the transition segments of all actors and the learner's params segment,
/// sized as iceoryx2 sizes them (every subscriber's queue and borrows, the
/// history and the publisher's loans), plus a margin for the small channels
/// and management files.
pub fn shm_bytes_needed(capacity: &Capacity, dims: TransitionDims, params_words: usize) -> u64 {
    const SAMPLE_OVERHEAD: u64 = 64;
    const MARGIN: u64 = 16 << 20;
    let segment = |q: PubSubQos, chunk: u64| (q.subscribers * (q.buffer + q.borrowed) + q.history + 1) as u64 * chunk;
    let transition = SAMPLE_OVERHEAD + size_of::<TransitionHeader>() as u64 + 4 * dims.slice_len() as u64;
    let params = SAMPLE_OVERHEAD + size_of::<ParamsHeader>() as u64 + 4 * params_words as u64;
    let transitions = u64::from(capacity.max_actors) * segment(PubSubQos::transitions(capacity), transition);
    let params = segment(PubSubQos::params(capacity), params);
    transitions + params + MARGIN
}

/// The service builder for `channel` of the node's run, with `qos` applied.
pub(crate) fn pubsub_builder<P: Debug + IceoryxSend + ?Sized>(
    node: &ProcessNode,
    channel: &str,
    qos: PubSubQos,
) -> Result<(String, Builder<P, (), Ipc>), OpenError> {
    let service = node.service_name(channel);
    let name = service_name(&service)?;
    let builder = node.node().service_builder(&name).publish_subscribe::<P>();
    Ok((service, qos.apply(builder)))
}

fn service_name(service: &str) -> Result<iceoryx2::prelude::ServiceName, OpenError> {
    iceoryx2::prelude::ServiceName::new(service)
        .map_err(|e| OpenError::Service { service: service.to_owned(), detail: format!("invalid name: {e:?}") })
}

/// Maps a publish-subscribe open error, singling out incompatible services.
pub(crate) fn pubsub_open_error(service: &str, e: PublishSubscribeOpenOrCreateError) -> OpenError {
    use PublishSubscribeOpenError as O;
    let detail = format!("{e:?}");
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            O::IncompatibleTypes
            | O::IncompatibleMessagingPattern
            | O::IncompatibleAttributes
            | O::IncompatibleOverflowBehavior
            | O::DoesNotSupportRequestedMinBufferSize
            | O::DoesNotSupportRequestedMinHistorySize
            | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | O::DoesNotSupportRequestedAmountOfPublishers
            | O::DoesNotSupportRequestedAmountOfSubscribers
            | O::DoesNotSupportRequestedAmountOfNodes
            | O::VersionMismatch,
        ) => OpenError::Incompatible { service: service.to_owned(), detail },
        _ => OpenError::Service { service: service.to_owned(), detail },
    }
}

/// Opens (or creates) the event service `channel` with `qos`.
pub(crate) fn open_event(
    node: &ProcessNode,
    channel: &str,
    qos: EventQos,
) -> Result<(String, EventFactory<Ipc>), OpenError> {
    use EventOpenError as O;
    let service = node.service_name(channel);
    let name = service_name(&service)?;
    let factory = node
        .node()
        .service_builder(&name)
        .event()
        .max_notifiers(qos.notifiers)
        .max_listeners(qos.listeners)
        .max_nodes(qos.nodes)
        .open_or_create()
        .map_err(|e| {
            let detail = format!("{e:?}");
            match e {
                EventOpenOrCreateError::EventOpenError(
                    O::IncompatibleMessagingPattern
                    | O::IncompatibleAttributes
                    | O::IncompatibleDeadline
                    | O::IncompatibleNotifierCreatedEvent
                    | O::IncompatibleNotifierDroppedEvent
                    | O::IncompatibleNotifierDeadEvent
                    | O::DoesNotSupportRequestedAmountOfNotifiers
                    | O::DoesNotSupportRequestedAmountOfListeners
                    | O::DoesNotSupportRequestedMaxEventId
                    | O::DoesNotSupportRequestedAmountOfNodes
                    | O::VersionMismatch,
                ) => OpenError::Incompatible { service: service.clone(), detail },
                _ => OpenError::Service { service: service.clone(), detail },
            }
        })?;
    Ok((service, factory))
}

/// Maps an iceoryx2 receive error.
pub(crate) fn receive_error(service: &str, e: iceoryx2::port::ReceiveError) -> ReceiveError {
    match e {
        iceoryx2::port::ReceiveError::ExceedsMaxBorrows => ReceiveError::TooManyHeld { service: service.to_owned() },
        other => ReceiveError::Ipc { service: service.to_owned(), detail: format!("{other:?}") },
    }
}

/// Maps a port creation error.
pub(crate) fn port_error(service: &str, port: &'static str, e: impl Debug) -> OpenError {
    OpenError::Port { service: service.to_owned(), port, detail: format!("{e:?}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_grow_with_the_actor_count() {
        let small = Capacity { max_actors: 1, max_eval_actors: 1 };
        let large = Capacity { max_actors: 32, max_eval_actors: 2 };
        assert_eq!(PubSubQos::transitions(&small).publishers, 3);
        assert_eq!(PubSubQos::transitions(&large).publishers, 34);
        assert_eq!(PubSubQos::params(&large).subscribers, 36);
        assert_eq!(PubSubQos::latest(&large).subscribers, 38);
        assert_eq!(PubSubQos::heartbeats(&large).publishers, 38);
        assert_eq!(EventQos::progress_changed(&large).listeners, 38);
        assert_eq!(PubSubQos::latest(&large).nodes, 72);
        assert!(!PubSubQos::transitions(&large).safe_overflow);
        assert!(PubSubQos::params(&large).safe_overflow);
    }
}
