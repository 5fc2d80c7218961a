//! When an actor sends its unacknowledged transitions again: after a timeout from the measured
//! round trip (RFC 6298's estimator: smoothed round trip plus four deviations, bounded), doubled
//! at each resend that brings no acknowledgement. Only batches sent once are timed (Karn's
//! rule: an acknowledgement after a resend could answer either copy), so a slow link has its
//! window sent again only when an acknowledgement is really late, not every 500 ms.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The timeout before any round trip is measured.
pub const FIRST_TIMEOUT: Duration = Duration::from_millis(500);
/// The bounds of the timeout.
pub const LEAST: Duration = Duration::from_millis(200);
pub const MOST: Duration = Duration::from_secs(8);

/// The actor's resend clock.
#[derive(Debug, Clone)]
pub struct ResendTimer {
    /// Batches sent once, not yet acknowledged: (the env step after the batch, when sent).
    timed: VecDeque<(u64, Instant)>,
    smoothed: Option<Duration>,
    deviation: Duration,
    /// Resends in a row without an acknowledgement moving (the timeout doubles with each).
    backoff: u32,
    /// Since when the acknowledgements stand still with transitions waiting.
    waiting_since: Option<Instant>,
}

impl Default for ResendTimer {
    fn default() -> ResendTimer {
        ResendTimer {
            timed: VecDeque::new(),
            smoothed: None,
            deviation: Duration::ZERO,
            backoff: 0,
            waiting_since: None,
        }
    }
}

impl ResendTimer {
    /// A batch ending before env step `end` was sent for the first time at `now`.
    pub fn sent(&mut self, end: u64, now: Instant) {
        self.timed.push_back((end, now));
        self.waiting_since.get_or_insert(now);
    }

    /// The acknowledgements moved to `acked` at `now`; `waiting` says whether transitions are
    /// still unacknowledged.
    pub fn acked(&mut self, acked: u64, waiting: bool, now: Instant) {
        let mut newest = None;
        while self.timed.front().is_some_and(|(end, _)| *end <= acked) {
            newest = self.timed.pop_front().map(|(_, at)| at);
        }
        // Karn: the backed-off timeout stays until a batch sent once is acknowledged (else a
        // round trip longer than the first timeout would never be measured).
        if let Some(at) = newest {
            self.sample(now.saturating_duration_since(at));
            self.backoff = 0;
        }
        self.waiting_since = waiting.then_some(now);
    }

    fn sample(&mut self, round_trip: Duration) {
        match self.smoothed {
            None => {
                self.smoothed = Some(round_trip);
                self.deviation = round_trip / 2;
            }
            Some(smoothed) => {
                let gap = smoothed.abs_diff(round_trip);
                self.deviation = (self.deviation * 3 + gap) / 4;
                self.smoothed = Some((smoothed * 7 + round_trip) / 8);
            }
        }
    }

    /// The timeout now: from the round trip (or [`FIRST_TIMEOUT`]), doubled per resend in a
    /// row, within [`LEAST`] and [`MOST`].
    pub fn timeout(&self) -> Duration {
        let base = self.smoothed.map_or(FIRST_TIMEOUT, |s| s + self.deviation * 4).clamp(LEAST, MOST);
        base.saturating_mul(1 << self.backoff.min(6)).min(MOST)
    }

    /// Whether the waiting transitions are due to be sent again at `now`; if so, the resend
    /// is counted (the next timeout doubles) and nothing sent before is timed any more.
    pub fn due(&mut self, now: Instant) -> bool {
        let Some(since) = self.waiting_since else { return false };
        if now.saturating_duration_since(since) < self.timeout() {
            return false;
        }
        self.backoff += 1;
        self.timed.clear();
        self.waiting_since = Some(now);
        true
    }

    /// Nothing waits for an acknowledgement.
    pub fn idle(&mut self) {
        self.waiting_since = None;
        self.timed.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn a_fast_link_resends_after_the_least_timeout_and_a_slow_one_after_its_round_trip() {
        let t = Instant::now();
        let mut fast = ResendTimer::default();
        assert_eq!(fast.timeout(), FIRST_TIMEOUT);
        for i in 0..20u32 {
            let at = t + MS * (10 * i);
            fast.sent(u64::from(i + 1) * 32, at);
            fast.acked(u64::from(i + 1) * 32, false, at + 2 * MS);
        }
        assert_eq!(fast.timeout(), LEAST, "2 ms round trips");
        // A link whose round trip is 1.5 s: the fixed 500 ms sent every window twice.
        let mut slow = ResendTimer::default();
        for i in 0..20u32 {
            let at = t + MS * (2000 * i);
            slow.sent(u64::from(i + 1) * 32, at);
            // Two rounds learn it (resent, and not timed); after, none is resent early.
            assert!(!slow.due(at + 1400 * MS) || i < 2, "round {i}: resent before its round trip");
            slow.acked(u64::from(i + 1) * 32, false, at + 1500 * MS);
        }
        let timeout = slow.timeout();
        assert!(timeout >= 1500 * MS && timeout < 2000 * MS, "{timeout:?}");
    }

    #[test]
    fn resends_without_an_acknowledgement_back_off_and_an_acknowledgement_resets() {
        let t = Instant::now();
        let mut timer = ResendTimer::default();
        timer.sent(32, t);
        assert!(!timer.due(t + 499 * MS));
        assert!(timer.due(t + 500 * MS));
        // Doubled: 1 s after the resend, then 2 s.
        assert!(!timer.due(t + 1499 * MS));
        assert!(timer.due(t + 1500 * MS));
        assert!(!timer.due(t + 3499 * MS));
        assert!(timer.due(t + 3500 * MS));
        // The acknowledgement after resends is not timed (either copy could have brought it),
        // so the backed-off timeout stays until one is.
        timer.acked(32, false, t + 3600 * MS);
        assert_eq!(timer.timeout(), 8 * FIRST_TIMEOUT);
        timer.sent(48, t + 4000 * MS);
        timer.acked(48, false, t + 4100 * MS);
        assert_eq!(timer.timeout(), LEAST.max(100 * MS + 4 * 50 * MS), "one 100 ms round trip measured");
        assert!(!timer.due(t + 10_000 * MS), "nothing waits");
        // Backoff is bounded.
        timer.sent(64, t + 10_000 * MS);
        assert!(!timer.due(t + 10_000 * MS + 299 * MS));
        let mut now = t + 10_000 * MS;
        for _ in 0..20 {
            now += MOST;
            assert!(timer.due(now));
        }
        assert_eq!(timer.timeout(), MOST);
    }
}
