//! What the launcher and the agent of a remote host tell each other (small JSON documents).
//!
//! Both directions are *states*, not events, and each is sent again every second: the
//! launcher's [`Assignment`] is everything a host is to run, the agent's [`AgentState`]
//! everything it runs or ran. A lost message, a cut link or a reconnect therefore loses
//! nothing: the next message says it all again, and each side reconciles to it.

use serde::{Deserialize, Serialize};

/// Where an actor's count of the run's steps starts (as `actor::Start`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartKind {
    /// At 0: the run starts.
    Fresh,
    /// The run resumes from a checkpoint.
    Joining,
    /// It replaces an earlier generation of the same actor.
    Replacing,
}

/// What the launcher wants of one actor on a host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "want", rename_all = "snake_case", deny_unknown_fields)]
pub enum Wanted {
    /// Generation `generation` runs (started once, with `start`; never restarted by the agent).
    Run {
        /// The actor.
        actor_id: u32,
        /// The generation the launcher issued.
        generation: u32,
        /// Where its count starts.
        start: StartKind,
    },
    /// Generation `generation` (and any older one) stops, and nothing of the actor runs.
    Stop {
        /// The actor.
        actor_id: u32,
        /// The generation to stop.
        generation: u32,
    },
}

impl Wanted {
    /// The actor it is about.
    pub fn actor_id(&self) -> u32 {
        match *self {
            Wanted::Run { actor_id, .. } | Wanted::Stop { actor_id, .. } => actor_id,
        }
    }
}

/// Everything the launcher wants a host to run. An actor process of that host that it does
/// not name as running is stopped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Assignment {
    /// The launch of the agent it is for: an agent of an earlier launch of the same host (left
    /// over from a cut connection) learns from it that it is superseded.
    pub launch: u32,
    /// One entry per actor the host is to run or to stop.
    pub actors: Vec<Wanted>,
}

/// What the launcher tells an agent.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "command", rename_all = "snake_case", deny_unknown_fields)]
pub enum AgentCommand {
    /// Run exactly this (sent again every second).
    Assign(Assignment),
    /// The run ends: stop every actor and exit.
    Stop,
}

/// How an actor process of a host stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case", deny_unknown_fields)]
pub enum ActorStatus {
    /// It runs.
    Running,
    /// It was asked to stop and has not exited yet.
    Stopping,
    /// It exited: with `code`, or killed by `signal`.
    Exited {
        /// Its exit code (`None`: killed by a signal).
        code: Option<i32>,
        /// The signal that ended it.
        signal: Option<i32>,
    },
}

impl ActorStatus {
    /// Exit code 0: the actor saw the run end.
    pub fn finished(&self) -> bool {
        matches!(self, ActorStatus::Exited { code: Some(0), .. })
    }

    /// How it ended, for a log line (`None` while it runs).
    pub fn describe_end(&self) -> Option<String> {
        match *self {
            ActorStatus::Exited { code: Some(code), .. } => Some(format!("exit code {code}")),
            ActorStatus::Exited { signal: Some(signal), .. } => Some(format!("signal {signal}")),
            ActorStatus::Exited { .. } => Some("an unknown status".to_owned()),
            ActorStatus::Running | ActorStatus::Stopping => None,
        }
    }
}

/// One actor process of a host: the newest generation of each actor the agent started, and
/// older ones until they have exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorReport {
    /// The actor.
    pub actor_id: u32,
    /// Its generation.
    pub generation: u32,
    /// Its process id on the host.
    pub pid: u32,
    /// How it stands.
    pub status: ActorStatus,
}

/// Everything an agent runs or ran (sent every second and at every change).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentState {
    /// Its host.
    pub host: String,
    /// Its launch (see [`Assignment::launch`]).
    pub launch: u32,
    /// Its actor processes.
    pub actors: Vec<ActorReport>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_read_back_and_unknown_ones_are_refused() {
        let command = AgentCommand::Assign(Assignment {
            launch: 2,
            actors: vec![
                Wanted::Run { actor_id: 3, generation: 2, start: StartKind::Replacing },
                Wanted::Stop { actor_id: 4, generation: 1 },
            ],
        });
        let text = serde_json::to_string(&command).unwrap();
        assert_eq!(
            text,
            r#"{"command":"assign","launch":2,"actors":[{"want":"run","actor_id":3,"generation":2,"start":"replacing"},{"want":"stop","actor_id":4,"generation":1}]}"#
        );
        assert_eq!(serde_json::from_str::<AgentCommand>(&text).unwrap(), command);
        assert!(serde_json::from_str::<AgentCommand>(r#"{"command":"reboot"}"#).is_err());
        assert!(serde_json::from_str::<AgentCommand>(r#"{"command":"assign","launch":1}"#).is_err());
        let state = AgentState {
            host: "b".into(),
            launch: 1,
            actors: vec![ActorReport {
                actor_id: 1,
                generation: 0,
                pid: 77,
                status: ActorStatus::Exited { code: None, signal: Some(9) },
            }],
        };
        let text = serde_json::to_string(&state).unwrap();
        assert_eq!(serde_json::from_str::<AgentState>(&text).unwrap(), state);
        assert_eq!(state.actors[0].status.describe_end().as_deref(), Some("signal 9"));
        assert!(!state.actors[0].status.finished());
        assert!(ActorStatus::Exited { code: Some(0), signal: None }.finished());
    }
}
