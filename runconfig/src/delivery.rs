//! What a transport that can lose, repeat or reorder transitions (zenoh to other hosts) did
//! with them: the counts `metrics.csv` carries and `checkpoint.bin` keeps.

use serde::{Deserialize, Serialize};

/// Transitions of remote actors, counted by the learner's end, cumulative over the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Delivery {
    /// Taken in: each (actor, generation, env step) once, in order.
    pub accepted: u64,
    /// Copies of transitions taken in before (an actor sent them again): dropped.
    pub duplicates: u64,
    /// Past a gap (an earlier batch was lost): dropped, and sent again by the actor.
    pub out_of_order: u64,
    /// Malformed transitions and batches: refused.
    pub rejected: u64,
    /// Batches dropped because the learner's queue was full (their actors sent them again).
    pub queue_full: u64,
}

impl std::ops::Add for Delivery {
    type Output = Delivery;

    fn add(self, other: Delivery) -> Delivery {
        Delivery {
            accepted: self.accepted + other.accepted,
            duplicates: self.duplicates + other.duplicates,
            out_of_order: self.out_of_order + other.out_of_order,
            rejected: self.rejected + other.rejected,
            queue_full: self.queue_full + other.queue_full,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_add_field_by_field() {
        let a = Delivery { accepted: 1, duplicates: 2, out_of_order: 3, rejected: 4, queue_full: 5 };
        let b = Delivery { accepted: 10, duplicates: 20, out_of_order: 30, rejected: 40, queue_full: 50 };
        assert_eq!(a + b, Delivery { accepted: 11, duplicates: 22, out_of_order: 33, rejected: 44, queue_full: 55 });
        assert_eq!(a + Delivery::default(), a);
    }
}
