//! The supervision of a run's training actors, on the learner's host and on remote hosts, as
//! state machines that only decide. [`Fleet`] is the launcher's: which generation of each
//! actor runs where, what each host is assigned, when a host is silent, lost, relaunched or
//! back, what is restarted and when the run must stop. [`agent::AgentActors`] is an agent's:
//! which of its actor processes to start and stop for the launcher's assignment.
//!
//! Each is driven by what its owner observes (process exits, the other side's states, launch
//! commands ending, hung actors, the time, always passed in) and acts through small traits
//! ([`Local`], [`Remote`], [`agent::Processes`]), so that every transition is tested here with
//! fakes, and the launcher and `anf agent` hold only the I/O.
//!
//! Not here: processes, files, networks (the traits' implementations), the learner and the
//! evaluation actor (the launcher supervises those itself).

pub mod agent;
mod fleet;

pub use fleet::{Fleet, FleetError, Note, Settings};
pub use protocol::agent::{ActorReport, ActorStatus, AgentCommand, AgentState, Assignment, StartKind, Wanted};

/// Actor processes on the launcher's host.
pub trait Local {
    /// Starts actor `actor_id` as `generation` (its count starting as `start` says). Its exit
    /// is reported back with [`Fleet::local_exited`].
    fn start(&mut self, actor_id: u32, generation: u32, start: StartKind) -> Result<(), String>;
    /// Asks the running actor to stop (SIGTERM: it sends what it holds and exits).
    fn terminate(&mut self, actor_id: u32);
    /// Kills it (SIGKILL: a hung one).
    fn kill(&mut self, actor_id: u32);
}

/// The agents of the remote hosts.
pub trait Remote {
    /// Sends `host`'s agent what it is to run (best effort: the fleet sends it again every
    /// second).
    fn assign(&mut self, host: &str, assignment: &Assignment);
    /// Starts `host`'s agent through the launch command, as launch number `launch` (the first
    /// is 1); its end is reported back with [`Fleet::launch_ended`].
    fn launch(&mut self, host: &str, launch: u32) -> Result<(), String>;
}
