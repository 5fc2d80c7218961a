//! A run's counts by the transitions the learner has taken in: the updates it has made by
//! then and whether it checkpoints there. The learner, the flow control, a lockstep actor's
//! saved states and the checkpoint's checks all read them from here.

use crate::replay_ratio::ReplayRatio;

/// The counts of one run ([`crate::TrainConfig::schedule`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// Env steps with random actions first (no updates).
    pub random_steps: u64,
    /// Training env steps after them.
    pub train_steps: u64,
    /// Updates per training env step.
    pub replay_ratio: ReplayRatio,
    /// Updates between checkpoints (0: none).
    pub checkpoint_every: u64,
}

impl Schedule {
    /// Env steps of the whole run.
    pub fn total(&self) -> u64 {
        self.random_steps + self.train_steps
    }

    /// Training steps once the learner took in `received` transitions.
    pub fn train_steps_after(&self, received: u64) -> u64 {
        received.saturating_sub(self.random_steps)
    }

    /// Updates the learner has made once it took in `received` transitions: none in the
    /// random phase, then floor(training transitions x R).
    pub fn updates_after(&self, received: u64) -> u64 {
        self.replay_ratio.updates_after(self.train_steps_after(received))
    }

    /// Whether the learner writes a checkpoint once it has taken in transition `received` (and
    /// made its updates): at the end of the random phase, and at the first transition whose
    /// updates reach each multiple of `checkpoint_every`.
    pub fn checkpoint_after(&self, received: u64) -> bool {
        let every = self.checkpoint_every;
        if every == 0 || received < self.random_steps {
            return false;
        }
        if received == self.random_steps {
            return true;
        }
        let (before, after) = (self.updates_after(received - 1), self.updates_after(received));
        after / every > before / every
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn schedule(ratio: &str, checkpoint_every: u64) -> Schedule {
        Schedule { random_steps: 100, train_steps: 1000, replay_ratio: ratio.parse().unwrap(), checkpoint_every }
    }

    /// Transitions after which a checkpoint falls, by hand.
    fn checkpoints(s: &Schedule) -> Vec<u64> {
        (0..=s.total()).filter(|&n| s.checkpoint_after(n)).collect()
    }

    #[test]
    fn updates_start_after_the_random_phase_and_follow_the_ratio() {
        let quarter = schedule("1/4", 50);
        assert_eq!([99, 100, 101, 103, 104, 107, 108].map(|n| quarter.updates_after(n)), [0, 0, 0, 0, 1, 1, 2]);
        let two = schedule("2", 50);
        assert_eq!([100, 101, 102].map(|n| two.updates_after(n)), [0, 2, 4]);
        assert_eq!(two.train_steps_after(40), 0);
        assert_eq!(two.total(), 1100);
    }

    #[test]
    fn checkpoints_fall_after_the_random_phase_and_where_the_updates_reach_each_multiple() {
        // R = 1: every 250 training steps.
        assert_eq!(checkpoints(&schedule("1", 250)), [100, 350, 600, 850, 1100]);
        // R = 1/4: update 50 comes with training transition 200, 100 with 400, ...
        assert_eq!(checkpoints(&schedule("1/4", 50)), [100, 300, 500, 700, 900, 1100]);
        // R = 2, every 3 updates: updates 2, 4, 6 at training transitions 1, 2, 3: a multiple of
        // 3 is reached at transitions 2 (update 3 within 3..=4), 3 (6), 5 (9 within 9..=10), ...
        let two = schedule("2", 3);
        assert_eq!(checkpoints(&two)[..5], [100, 102, 103, 105, 106]);
        // R = 2/3, every update: updates at training transitions 2, 3, 5, 6, ...
        assert_eq!(checkpoints(&schedule("2/3", 1))[..5], [100, 102, 103, 105, 106]);
        assert!(checkpoints(&schedule("1", 0)).is_empty(), "0: never");
    }
}
