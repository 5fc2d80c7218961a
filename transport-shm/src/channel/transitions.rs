//! The lossless transition channel, actors -> learner.

use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::{AllocationStrategy, BackpressureStrategy, PortFactory as _};
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use super::{
    ATTACH_BOUND, BACKPRESSURE_BOUND, POLL_INTERVAL, PubSubQos, names, port_error, pubsub_builder, pubsub_open_error,
    receive_error,
};
use crate::error::{OpenError, ReceiveError, SendError, WaitError};
use crate::record::Shm;
use crate::run::{Ipc, ProcessNode};
#[cfg(feature = "fault-injection")]
use protocol::TransitionError;
use protocol::wire::{Role, TransitionHeader};
use protocol::{Rejection, Transition, TransitionDims, TransitionView};

type Factory = PortFactory<Ipc, [f32], Shm<TransitionHeader>>;

fn open_service(node: &ProcessNode) -> Result<(String, Factory), OpenError> {
    let (service, builder) =
        pubsub_builder::<[f32]>(node, names::TRANSITIONS, PubSubQos::transitions(&node.capacity()))?;
    let factory =
        builder.user_header::<Shm<TransitionHeader>>().open_or_create().map_err(|e| pubsub_open_error(&service, e))?;
    Ok((service, factory))
}

/// An actor's sending end. Lossless: a sample is either queued for the
/// learner or [`Self::send`] says why not.
///
/// Queued samples stay readable after the publisher is dropped, provided the
/// learner's subscriber had attached to this publisher (it does on its next
/// receive after the publisher appeared); samples queued before that are lost
/// if the actor exits first, which only matters for an actor that exits
/// moments after starting.
#[derive(Debug)]
pub struct TransitionPublisher {
    service: String,
    factory: Factory,
    publisher: Publisher<Ipc, [f32], Shm<TransitionHeader>>,
    actor_id: u32,
    generation: u32,
    max_actors: u32,
    dims: TransitionDims,
}

impl TransitionPublisher {
    /// Opens the channel for the actor `node` (restart `generation`) with the
    /// run's `dims`; the whole slice is allocated up front.
    pub fn open(node: &ProcessNode, dims: TransitionDims, generation: u32) -> Result<Self, OpenError> {
        if node.role() != Role::Actor {
            return Err(OpenError::Role {
                role: node.role(),
                id: node.id(),
                endpoint: "a TransitionPublisher",
                reason: "only training actors send transitions".into(),
            });
        }
        let (service, factory) = open_service(node)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(dims.slice_len())
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(|info: &BackpressureInfo| {
                if info.elapsed_time < BACKPRESSURE_BOUND {
                    BackpressureAction::Retry
                } else {
                    BackpressureAction::DiscardDataAndFail
                }
            })
            .create()
            .map_err(|e| port_error(&service, "publisher", e))?;
        Ok(Self {
            service,
            factory,
            publisher,
            actor_id: node.id(),
            generation,
            max_actors: node.capacity().max_actors,
            dims,
        })
    }

    /// The run's dims this publisher sends.
    pub fn dims(&self) -> TransitionDims {
        self.dims
    }

    /// Waits until the learner's subscriber exists and this publisher has
    /// connected to it, so that [`Self::send`] reaches it.
    pub fn wait_for_subscriber(&self, timeout: Duration) -> Result<(), WaitError> {
        let start = Instant::now();
        loop {
            self.publisher
                .update_connections()
                .map_err(|e| WaitError::Ipc { service: self.service.clone(), detail: format!("{e:?}") })?;
            if self.factory.dynamic_config().number_of_subscribers() > 0 {
                return Ok(());
            }
            if start.elapsed() >= timeout {
                return Err(WaitError::Timeout { what: "the transition subscriber", peer: "learner", waited: timeout });
            }
            std::thread::sleep(POLL_INTERVAL);
        }
    }

    /// Checks `t` and queues it for the learner. `Ok` means it was delivered
    /// to the learner's queue; on [`SendError::NotDelivered`] and
    /// [`SendError::Backpressure`] nothing was delivered and the same
    /// transition may be sent again.
    ///
    /// A subscriber that exists but has not attached to this publisher yet
    /// (it attaches on its next receive) queues up to [`crate::TRANSITION_BUFFER`]
    /// samples, after which iceoryx2 drops them; this send then retries for
    /// up to [`ATTACH_BOUND`] before reporting `NotDelivered`.
    pub fn send(&self, t: &Transition<'_>) -> Result<(), SendError> {
        let header = t.header(self.actor_id, self.generation, self.dims, self.max_actors)?;
        let (obs, next_obs, action) = (t.obs, t.next_obs, t.action);
        let d = obs.len();
        let start = Instant::now();
        loop {
            let sent = self.send_raw(header, self.dims.slice_len(), |i| {
                if i < d {
                    obs[i]
                } else if i < 2 * d {
                    next_obs[i - d]
                } else {
                    action[i - 2 * d]
                }
            });
            let attaching = || self.factory.dynamic_config().number_of_subscribers() > 0;
            match sent {
                Err(SendError::NotDelivered { .. }) if start.elapsed() < ATTACH_BOUND && attaching() => {
                    std::thread::sleep(POLL_INTERVAL);
                }
                other => return other,
            }
        }
    }

    /// The header [`Self::send`] builds for `t`, for a test to corrupt and
    /// send with [`Self::send_unchecked`].
    #[cfg(feature = "fault-injection")]
    pub fn header_of(&self, t: &Transition<'_>) -> Result<TransitionHeader, TransitionError> {
        t.header(self.actor_id, self.generation, self.dims, self.max_actors)
    }

    /// Sends `header` and a payload of `len` values without any checks, so
    /// a test can show that the learner refuses malformed transitions.
    #[cfg(feature = "fault-injection")]
    pub fn send_unchecked(
        &self,
        header: TransitionHeader,
        len: usize,
        value: impl FnMut(usize) -> f32,
    ) -> Result<(), SendError> {
        self.send_raw(header, len, value)
    }

    /// Sends a header and payload without any checks (also used by tests to
    /// put malformed samples on the channel).
    pub(crate) fn send_raw(
        &self,
        header: TransitionHeader,
        len: usize,
        value: impl FnMut(usize) -> f32,
    ) -> Result<(), SendError> {
        let ipc = |e: &dyn core::fmt::Debug| SendError::Ipc { service: self.service.clone(), detail: format!("{e:?}") };
        let mut sample = self.publisher.loan_slice_uninit(len).map_err(|e| ipc(&e))?;
        *sample.user_header_mut() = Shm(header);
        match sample.write_from_fn(value).send() {
            Ok(0) => Err(SendError::NotDelivered { service: self.service.clone() }),
            Ok(_) => Ok(()),
            Err(iceoryx2::port::SendError::UnableToDeliver) => {
                Err(SendError::Backpressure { service: self.service.clone(), waited: BACKPRESSURE_BOUND })
            }
            Err(e) => Err(ipc(&e)),
        }
    }
}

/// A received transition that passed every check; holds the shared-memory
/// sample until dropped.
#[derive(Debug)]
pub struct TransitionSample {
    sample: Sample<Ipc, [f32], Shm<TransitionHeader>>,
}

impl TransitionSample {
    /// Typed access.
    pub fn view(&self) -> TransitionView<'_> {
        TransitionView::new(&self.sample.user_header().0, self.sample.payload())
            .expect("the shape was checked when the sample was received")
    }
}

/// What [`TransitionSubscriber::receive`] took off the channel.
#[derive(Debug)]
pub enum Incoming {
    /// A valid transition.
    Transition(TransitionSample),
    /// A refused sample (already counted).
    Rejected(Rejection),
}

/// The learner's receiving end.
#[derive(Debug)]
pub struct TransitionSubscriber {
    service: String,
    subscriber: Subscriber<Ipc, [f32], Shm<TransitionHeader>>,
    dims: TransitionDims,
    max_actors: u32,
    accepted: u64,
    rejected: u64,
}

impl TransitionSubscriber {
    /// Opens the channel for the learner, accepting only transitions of `dims`.
    pub fn open(node: &ProcessNode, dims: TransitionDims) -> Result<Self, OpenError> {
        if node.role() != Role::Learner {
            return Err(OpenError::Role {
                role: node.role(),
                id: node.id(),
                endpoint: "a TransitionSubscriber",
                reason: "only the learner receives transitions".into(),
            });
        }
        let (service, factory) = open_service(node)?;
        let subscriber = factory.subscriber_builder().create().map_err(|e| port_error(&service, "subscriber", e))?;
        Ok(Self { service, subscriber, dims, max_actors: node.capacity().max_actors, accepted: 0, rejected: 0 })
    }

    /// The next queued sample, checked; `None` when the queue is empty.
    pub fn receive(&mut self) -> Result<Option<Incoming>, ReceiveError> {
        let Some(sample) = self.subscriber.receive().map_err(|e| receive_error(&self.service, e))? else {
            return Ok(None);
        };
        let actor_id = sample.user_header().0.actor_id;
        let checked = TransitionView::new(&sample.user_header().0, sample.payload())
            .and_then(|view| view.validate(self.dims, self.max_actors));
        Ok(Some(match checked {
            Ok(()) => {
                self.accepted += 1;
                Incoming::Transition(TransitionSample { sample })
            }
            Err(error) => {
                self.rejected += 1;
                Incoming::Rejected(Rejection { actor_id, error })
            }
        }))
    }

    /// Whether a sample is queued.
    pub fn has_queued(&self) -> Result<bool, ReceiveError> {
        self.subscriber
            .has_samples()
            .map_err(|e| ReceiveError::Ipc { service: self.service.clone(), detail: format!("{e:?}") })
    }

    /// Valid transitions received so far.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Samples refused so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}
