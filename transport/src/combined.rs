//! One learner end over two transports: the learner takes transitions from local actors
//! (shared memory) and remote ones (the network) at once, and its params, progress and stop
//! reach both. The flow control is the learner core's, unchanged: it counts transitions, not
//! where they came from.

use crate::{ParamsSink, ParamsSnapshot, Progress, ProgressSink, Received, TransitionSource, TransportError};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The longest one end is waited on before the other is looked at: an idle learner notices a
/// transition on the other end within this.
const SLICE: Duration = Duration::from_millis(2);

/// `A` and `B` as one learner end.
pub struct Combined<A, B> {
    a: A,
    b: B,
    /// Which end `receive` looks at first: they take turns, so a busy end does not starve the
    /// other.
    b_first: bool,
}

impl<A, B> Combined<A, B> {
    /// The two ends as one.
    pub fn new(a: A, b: B) -> Combined<A, B> {
        Combined { a, b, b_first: false }
    }

    /// The first end.
    pub fn first(&mut self) -> &mut A {
        &mut self.a
    }

    /// The second end.
    pub fn second(&mut self) -> &mut B {
        &mut self.b
    }
}

impl<A: TransitionSource, B: TransitionSource> TransitionSource for Combined<A, B> {
    fn receive(&mut self) -> Result<Option<Received<'_>>, TransportError> {
        self.b_first = !self.b_first;
        // The borrow checker cannot see that a `None` from the first end holds no borrow, so
        // the queued check decides which end to read.
        let b_first = self.b_first;
        if b_first {
            if self.b.has_queued()? {
                return self.b.receive();
            }
            self.a.receive()
        } else {
            if self.a.has_queued()? {
                return self.a.receive();
            }
            self.b.receive()
        }
    }

    fn has_queued(&mut self) -> Result<bool, TransportError> {
        Ok(self.a.has_queued()? || self.b.has_queued()?)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.has_queued()? {
                return Ok(());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(());
            }
            self.a.wait(left.min(SLICE))?;
        }
    }

    fn rejected(&self) -> u64 {
        self.a.rejected() + self.b.rejected()
    }

    fn delivery(&self) -> Option<runconfig::Delivery> {
        match (self.a.delivery(), self.b.delivery()) {
            (Some(a), Some(b)) => Some(a + b),
            (a, b) => a.or(b),
        }
    }
}

impl<A: ParamsSink, B: ParamsSink> ParamsSink for Combined<A, B> {
    fn publish_params(&mut self, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        self.a.publish_params(params)?;
        self.b.publish_params(params)
    }
}

impl<A: ProgressSink, B: ProgressSink> ProgressSink for Combined<A, B> {
    fn publish_progress(&mut self, progress: &Progress) -> Result<(), TransportError> {
        self.a.publish_progress(progress)?;
        self.b.publish_progress(progress)
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        Ok(self.a.stop_requested()? || self.b.stop_requested()?)
    }

    fn keep_alive(&mut self) -> Result<(), TransportError> {
        self.a.keep_alive()?;
        self.b.keep_alive()
    }
}
