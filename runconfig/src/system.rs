//! How a run is spread over processes.

use crate::InvalidConfig;
use serde::{Deserialize, Serialize};

/// How far actors may run ahead of the learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SyncMode {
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
    pub sync: SyncMode,
    /// Publish params every this many updates.
    pub params_every: u64,
}

impl Default for SystemConfig {
    fn default() -> Self {
        SystemConfig { actors: 1, sync: SyncMode::Bounded { max_lead: 64 }, params_every: 1 }
    }
}

impl SystemConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        if !(1..=1024).contains(&self.actors) {
            return Err(InvalidConfig::Actors(self.actors));
        }
        if self.params_every == 0 {
            return Err(InvalidConfig::Zero { field: "params_every" });
        }
        let lockstep = |rule, found| Err(InvalidConfig::Lockstep { rule, found });
        match self.sync {
            SyncMode::Lockstep if self.actors != 1 => lockstep("exactly 1 actor", u64::from(self.actors)),
            SyncMode::Lockstep if self.params_every != 1 => lockstep("params_every = 1", self.params_every),
            SyncMode::Bounded { max_lead: 0 } => Err(InvalidConfig::Zero { field: "max_lead" }),
            _ => Ok(()),
        }
    }
}
