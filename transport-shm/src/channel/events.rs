//! Wake-up events, so that waiting costs no CPU: "transitions available"
//! (actors -> learner) and "progress changed" (learner -> everyone).
//!
//! An event carries no data; after a wake-up (or a timeout) the waiter looks
//! at the data channel, which is the truth. Notifications collapse: many
//! notifies before a wait wake it once.

use core::marker::PhantomData;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;

use super::{EventQos, names, open_event, port_error};
use crate::error::{OpenError, SendError, WaitError};
use crate::run::{Capacity, Ipc, ProcessNode};

mod sealed {
    use super::{Capacity, EventQos};

    pub trait Sealed {
        /// Channel name.
        const CHANNEL: &'static str;
        /// Service limits.
        fn qos(c: &Capacity) -> EventQos;
    }
}

/// Which event an [`EventNotifier`] / [`EventListener`] pair carries:
/// [`TransitionsAvailable`] or [`ProgressChanged`].
pub trait EventKind: sealed::Sealed {}

impl EventKind for TransitionsAvailable {}

impl EventKind for ProgressChanged {}

/// Actors tell the learner that transitions are queued.
#[derive(Debug)]
pub struct TransitionsAvailable;

/// The learner tells everyone that [`crate::Progress`] changed.
#[derive(Debug)]
pub struct ProgressChanged;

impl sealed::Sealed for TransitionsAvailable {
    const CHANNEL: &'static str = names::TRANSITIONS_AVAILABLE;

    fn qos(c: &Capacity) -> EventQos {
        EventQos::transitions_available(c)
    }
}

impl sealed::Sealed for ProgressChanged {
    const CHANNEL: &'static str = names::PROGRESS_CHANGED;

    fn qos(c: &Capacity) -> EventQos {
        EventQos::progress_changed(c)
    }
}

/// Sends wake-ups.
#[derive(Debug)]
pub struct EventNotifier<K: EventKind> {
    service: String,
    notifier: Notifier<Ipc>,
    kind: PhantomData<K>,
}

/// Actors' "transitions available" notifier.
pub type TransitionNotifier = EventNotifier<TransitionsAvailable>;
/// The learner's "progress changed" notifier.
pub type ProgressNotifier = EventNotifier<ProgressChanged>;

impl<K: EventKind> EventNotifier<K> {
    /// Opens the event.
    pub fn open(node: &ProcessNode) -> Result<Self, OpenError> {
        let (service, factory) = open_event(node, K::CHANNEL, K::qos(&node.capacity()))?;
        let notifier = factory.notifier_builder().create().map_err(|e| port_error(&service, "notifier", e))?;
        Ok(Self { service, notifier, kind: PhantomData })
    }

    /// Wakes every listener (none listening is fine).
    pub fn notify(&self) -> Result<(), SendError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| SendError::Ipc { service: self.service.clone(), detail: format!("{e:?}") })
    }
}

/// Waits for wake-ups.
#[derive(Debug)]
pub struct EventListener<K: EventKind> {
    service: String,
    listener: Listener<Ipc>,
    kind: PhantomData<K>,
}

/// The learner's "transitions available" listener.
pub type TransitionListener = EventListener<TransitionsAvailable>;
/// The "progress changed" listener of actors and the launcher.
pub type ProgressListener = EventListener<ProgressChanged>;

impl<K: EventKind> EventListener<K> {
    /// Opens the event.
    pub fn open(node: &ProcessNode) -> Result<Self, OpenError> {
        let (service, factory) = open_event(node, K::CHANNEL, K::qos(&node.capacity()))?;
        let listener = factory.listener_builder().create().map_err(|e| port_error(&service, "listener", e))?;
        Ok(Self { service, listener, kind: PhantomData })
    }

    fn wait_error(&self, e: ListenerWaitError) -> WaitError {
        match e {
            ListenerWaitError::InterruptSignal => WaitError::Interrupted,
            other => WaitError::Ipc { service: self.service.clone(), detail: format!("{other:?}") },
        }
    }

    /// Blocks until a notification arrives (`Ok(true)`) or `timeout` has
    /// passed (`Ok(false)`). iceoryx2 may return early without an event; that
    /// is waited out here. Any signal ends the wait early with `Ok(false)`: the
    /// one that interrupted it may be SIGCONT after a stop (Ctrl-Z and `fg`, a
    /// debugger), which is no reason to shut down, so callers look at
    /// [`crate::ProcessNode::termination_requested`] instead. Either way, look
    /// at the data channel afterwards.
    pub fn wait(&self, timeout: Duration) -> Result<bool, WaitError> {
        let start = Instant::now();
        loop {
            let Some(remaining) = timeout.checked_sub(start.elapsed()).filter(|r| !r.is_zero()) else {
                return Ok(false);
            };
            let mut notified = false;
            match self.listener.timed_wait(|_| notified = true, remaining) {
                Ok(_) => {}
                Err(ListenerWaitError::InterruptSignal) => return Ok(false),
                Err(e) => return Err(self.wait_error(e)),
            }
            if notified {
                return Ok(true);
            }
        }
    }

    /// Takes pending notifications without blocking; whether there were any.
    pub fn try_take(&self) -> Result<bool, WaitError> {
        let mut notified = false;
        self.listener.try_wait(|_| notified = true).map_err(|e| self.wait_error(e))?;
        Ok(notified)
    }
}
