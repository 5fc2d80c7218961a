//! The actor side of anf: turning published params snapshots into a policy
//! ([`params`]) and the actor process loop that steps a noisy task with it
//! and sends every transition to the learner.
//!
//! Not here: learning (the `learner` crate), the wire format and transport
//! (`protocol`), the task itself (`tasks`).

pub mod params;
