//! The key expressions of a run: everything lives under `anf/<run_id>/`, so the ACL admits a
//! run's members to their run's keys only (and to the learner's hello).

use protocol::RunId;

/// The keys of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    /// The keys of run `run_id` (a run id is a valid key chunk: `[A-Za-z0-9_-]`).
    pub fn new(run_id: &RunId) -> Keys {
        Keys { prefix: format!("anf/{}", run_id.as_str()) }
    }

    /// Every key of the run.
    pub fn everything(&self) -> String {
        format!("{}/**", self.prefix)
    }

    /// Transition batches of actor `actor_id`.
    pub fn transitions(&self, actor_id: u32) -> String {
        format!("{}/transitions/{actor_id}", self.prefix)
    }

    /// Every actor's transitions.
    pub fn all_transitions(&self) -> String {
        format!("{}/transitions/*", self.prefix)
    }

    /// The learner's acknowledgements for actor `actor_id`.
    pub fn acks(&self, actor_id: u32) -> String {
        format!("{}/acks/{actor_id}", self.prefix)
    }

    /// The newest params (published and queryable).
    pub fn params(&self) -> String {
        format!("{}/params", self.prefix)
    }

    /// The learner's progress.
    pub fn progress(&self) -> String {
        format!("{}/progress", self.prefix)
    }

    /// The launcher's control record.
    pub fn control(&self) -> String {
        format!("{}/control", self.prefix)
    }

    /// The learner's hello (queryable): its env spec and run id. The one key outside the
    /// run's prefix, so that a peer of another run (with certificates the run admits) learns
    /// which run it reached instead of meeting silence.
    pub fn hello() -> &'static str {
        "anf/hello"
    }

    /// Heartbeats of remote process `who` (`actor/3`, `agent/host-b`).
    pub fn heartbeat(&self, who: &str) -> String {
        format!("{}/heartbeat/{who}", self.prefix)
    }

    /// Every remote heartbeat.
    pub fn all_heartbeats(&self) -> String {
        format!("{}/heartbeat/**", self.prefix)
    }

    /// The liveliness token of remote process `who`.
    pub fn alive(&self, who: &str) -> String {
        format!("{}/alive/{who}", self.prefix)
    }

    /// Every liveliness token of the run.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/**", self.prefix)
    }

    /// Commands to the agent of `host`.
    pub fn agent_commands(&self, host: &str) -> String {
        format!("{}/agent/{host}/commands", self.prefix)
    }

    /// What the agent of `host` reports.
    pub fn agent_events(&self, host: &str) -> String {
        format!("{}/agent/{host}/events", self.prefix)
    }

    /// What every agent reports.
    pub fn all_agent_events(&self) -> String {
        format!("{}/agent/*/events", self.prefix)
    }
}
