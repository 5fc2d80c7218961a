//! How a run is spread over processes.

use serde::{Deserialize, Serialize};

/// How far actors may run ahead of the learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Sync {
    /// Each actor step waits for the learner to have taken in the previous
    /// one and updated on it: with one actor the run repeats the
    /// single-process trainer bit for bit.
    Lockstep,
    /// Actors together may run up to `max_lead` env steps ahead of the
    /// transitions the learner has taken in and trained on.
    Bounded {
        /// The lead in env steps over all actors.
        max_lead: u64,
    },
}

/// Processes and channels of a distributed run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemConfig {
    /// Training actors.
    pub actors: u32,
    /// Flow control between actors and learner.
    pub sync: Sync,
    /// Publish params every this many updates.
    pub params_every: u64,
}

impl Default for SystemConfig {
    fn default() -> Self {
        SystemConfig { actors: 1, sync: Sync::Bounded { max_lead: 64 }, params_every: 1 }
    }
}

impl SystemConfig {
    /// Checks the values; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=1024).contains(&self.actors) {
            return Err(format!("actors must be in 1..=1024, got {}", self.actors));
        }
        if self.params_every == 0 {
            return Err("params_every must be at least 1".to_owned());
        }
        match self.sync {
            Sync::Lockstep if self.actors != 1 => Err(format!(
                "lockstep needs exactly 1 actor (it repeats the single-process trainer), got {}",
                self.actors
            )),
            Sync::Lockstep if self.params_every != 1 => Err("lockstep needs params_every = 1".to_owned()),
            Sync::Bounded { max_lead: 0 } => Err("max_lead must be at least 1 env step".to_owned()),
            _ => Ok(()),
        }
    }
}
