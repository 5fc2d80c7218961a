//! The control plane between the launcher and the agents on other hosts: the launcher's stop,
//! what it asks an agent to run, what an agent reports, remote heartbeats and liveliness
//! (which processes of the run are up, by zenoh liveliness tokens). Messages are small JSON
//! documents, checked on receipt; every callback hands them to a bounded queue.

use crate::keys::Keys;
use crate::net::{self, NetError, TlsFiles};
use crate::records;
use protocol::agent::{AgentCommand, AgentState};
use protocol::wire::{Control, Heartbeat, PROTOCOL_VERSION, check_version};
use protocol::{Command, RunId};
use std::net::SocketAddr;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::time::Duration;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;

/// Messages a control queue holds before the newest are dropped (counted by the queue's
/// owner); far more than a run produces between two looks.
const QUEUE: usize = 4096;

/// A remote process coming up or going away.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Liveness {
    /// Who (`agent/host-b`, `actor/3/1`, `learner`).
    pub who: String,
    /// Up (a token appeared) or gone (it vanished: the process ended or its link was lost).
    pub alive: bool,
}

/// Something that arrived on the control plane.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    /// A remote process's heartbeat (its key says who: `actor/3`, `agent/host-b`).
    Heartbeat(String, Heartbeat),
    /// A liveliness change.
    Liveness(Liveness),
    /// An agent's state.
    Agent(AgentState),
    /// The launcher's stop.
    Stop,
    /// A command for this agent.
    Command(AgentCommand),
    /// A message that failed its checks (named, with why).
    Refused(String),
}

fn queue() -> (SyncSender<Incoming>, Receiver<Incoming>) {
    std::sync::mpsc::sync_channel(QUEUE)
}

fn hand_over(sender: &SyncSender<Incoming>, message: Incoming) {
    match sender.try_send(message) {
        // The owner stopped listening: the process is ending.
        Ok(()) | Err(TrySendError::Disconnected(_)) => {}
        // Never wait in a callback; a heartbeat or liveliness change more or less is repeated.
        Err(TrySendError::Full(_)) => {}
    }
}

/// Subscribes to `key`, whose messages are JSON of `T`: each becomes `wrap(T, its key)`, or a
/// refusal naming `what` when it does not parse.
fn json_subscriber<T: serde::de::DeserializeOwned + 'static>(
    session: &zenoh::Session,
    key: String,
    sender: SyncSender<Incoming>,
    wrap: impl Fn(T, &str) -> Incoming + Send + Sync + 'static,
    what: &'static str,
) -> Result<zenoh::pubsub::Subscriber<()>, NetError> {
    session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let message = match serde_json::from_slice::<T>(&sample.payload().to_bytes()) {
                Ok(value) => wrap(value, sample.key_expr().as_str()),
                Err(e) => Incoming::Refused(format!("{what} that does not parse: {e}")),
            };
            hand_over(&sender, message);
        })
        .wait()
        .map_err(|e| zenoh_error(&format!("cannot subscribe to {key}"), e))
}

fn zenoh_error(what: &str, e: impl std::fmt::Display) -> NetError {
    NetError::zenoh(what, e)
}

/// The launcher's side of the control plane.
pub struct LauncherControl {
    session: zenoh::Session,
    keys: Keys,
    control: zenoh::pubsub::Publisher<'static>,
    incoming: Receiver<Incoming>,
    stopped: bool,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl LauncherControl {
    /// Joins run `run_id` at the learner's router `endpoint` with the launcher's certificate.
    pub fn open(run_id: &RunId, endpoint: SocketAddr, tls: &TlsFiles) -> Result<LauncherControl, NetError> {
        let session = net::connect(endpoint, tls, "launcher")?;
        let keys = Keys::new(run_id);
        let (sender, incoming) = queue();
        let mut subscribers = Vec::new();
        let heartbeats = {
            let (sender, prefix) = (sender.clone(), format!("{}/", keys.heartbeat("").trim_end_matches('/')));
            session
                .declare_subscriber(keys.all_heartbeats())
                .callback(move |sample| {
                    let who = sample.key_expr().as_str().strip_prefix(&prefix).unwrap_or_default().to_owned();
                    let bytes = sample.payload().to_bytes();
                    let message = match records::read::<Heartbeat>(&bytes) {
                        Some(beat) if check_version("heartbeat", beat.protocol_version).is_ok() => {
                            Incoming::Heartbeat(who, beat)
                        }
                        _ => Incoming::Refused(format!("a heartbeat from {who} that is not one of this version")),
                    };
                    hand_over(&sender, message);
                })
                .wait()
                .map_err(|e| zenoh_error("cannot subscribe to heartbeats", e))?
        };
        subscribers.push(heartbeats);
        let agents = keys.clone();
        let agent_state = move |state: AgentState, key: &str| {
            // The ACL lets a host publish under its own name only; a state naming another host
            // is refused too.
            if agents.agent_events(&state.host) == key {
                Incoming::Agent(state)
            } else {
                Incoming::Refused(format!("a state of host {:?} sent on {key}", state.host))
            }
        };
        subscribers.push(json_subscriber(
            &session,
            keys.all_agent_events(),
            sender.clone(),
            agent_state,
            "an agent state",
        )?);
        let liveliness = {
            let (sender, prefix) = (sender.clone(), format!("{}/", keys.alive("").trim_end_matches('/')));
            session
                .liveliness()
                .declare_subscriber(keys.all_alive())
                .history(true)
                .callback(move |sample| {
                    let who = sample.key_expr().as_str().strip_prefix(&prefix).unwrap_or_default().to_owned();
                    let alive = sample.kind() == SampleKind::Put;
                    hand_over(&sender, Incoming::Liveness(Liveness { who, alive }));
                })
                .wait()
                .map_err(|e| zenoh_error("cannot watch liveliness", e))?
        };
        subscribers.push(liveliness);
        let control = session
            .declare_publisher(keys.control())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .wait()
            .map_err(|e| zenoh_error("cannot publish control", e))?;
        Ok(LauncherControl { session, keys, control, incoming, stopped: false, _subscribers: subscribers })
    }

    /// Asks every remote process to stop (repeated by [`Self::refresh`]).
    pub fn stop(&mut self) -> Result<(), NetError> {
        self.stopped = true;
        self.refresh()
    }

    /// Sends the stop again if one was asked (a process that joined since sees it).
    pub fn refresh(&mut self) -> Result<(), NetError> {
        if self.stopped {
            let control = Control::new(Command::Stop);
            self.control.put(records::bytes_of(&control).to_vec()).wait().map_err(|e| zenoh_error("stop", e))?;
        }
        Ok(())
    }

    /// Sends `command` to the agent of `host` (never waiting on a congested link: assignments
    /// are sent again every second).
    pub fn command(&self, host: &str, command: &AgentCommand) -> Result<(), NetError> {
        let text = serde_json::to_vec(command).expect("commands serialise");
        self.session
            .put(self.keys.agent_commands(host), text)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .wait()
            .map_err(|e| zenoh_error("agent command", e))
    }

    /// What arrived since the last look, waiting up to `timeout` for a first message.
    pub fn receive(&self, timeout: Duration) -> Vec<Incoming> {
        let mut out: Vec<Incoming> = self.incoming.recv_timeout(timeout).into_iter().collect();
        out.extend(self.incoming.try_iter());
        out
    }
}

/// An agent's side of the control plane.
pub struct AgentControl {
    session: zenoh::Session,
    keys: Keys,
    host: String,
    heartbeats: zenoh::pubsub::Publisher<'static>,
    incoming: Receiver<Incoming>,
    beats: u64,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
}

impl AgentControl {
    /// Joins run `run_id` at `endpoint` as the agent of `host`.
    pub fn open(run_id: &RunId, endpoint: SocketAddr, tls: &TlsFiles, host: &str) -> Result<AgentControl, NetError> {
        let session = net::connect(endpoint, tls, "agent")?;
        let keys = Keys::new(run_id);
        let (sender, incoming) = queue();
        let mut subscribers = Vec::new();
        subscribers.push(json_subscriber(
            &session,
            keys.agent_commands(host),
            sender.clone(),
            |command, _: &str| Incoming::Command(command),
            "a command",
        )?);
        let control = session
            .declare_subscriber(keys.control())
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                if let Some(control) = records::read::<Control>(&bytes)
                    && control.protocol_version == PROTOCOL_VERSION
                    && control.command() == Some(Command::Stop)
                {
                    hand_over(&sender, Incoming::Stop);
                }
            })
            .wait()
            .map_err(|e| zenoh_error("cannot subscribe to control", e))?;
        subscribers.push(control);
        let heartbeats = session
            .declare_publisher(keys.heartbeat(&format!("agent/{host}")))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .wait()
            .map_err(|e| zenoh_error("cannot publish heartbeats", e))?;
        let token = session
            .liveliness()
            .declare_token(keys.alive(&format!("agent/{host}")))
            .wait()
            .map_err(|e| zenoh_error("cannot declare liveliness", e))?;
        Ok(AgentControl {
            session,
            keys,
            host: host.to_owned(),
            heartbeats,
            incoming,
            beats: 0,
            _subscribers: subscribers,
            _token: token,
        })
    }

    /// Reports `state` to the launcher (never waiting on a congested link: the state is sent
    /// again every second).
    pub fn report(&self, state: &AgentState) -> Result<(), NetError> {
        let text = serde_json::to_vec(state).expect("states serialise");
        self.session
            .put(self.keys.agent_events(&self.host), text)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .wait()
            .map_err(|e| zenoh_error("agent report", e))
    }

    /// A heartbeat of the agent.
    pub fn beat(&mut self) -> Result<(), NetError> {
        self.beats += 1;
        let beat = Heartbeat::new(protocol::Role::Launcher, 0, 0, self.beats);
        self.heartbeats.put(records::bytes_of(&beat).to_vec()).wait().map_err(|e| zenoh_error("heartbeat", e))
    }

    /// What arrived since the last look, waiting up to `timeout` for a first message.
    pub fn receive(&self, timeout: Duration) -> Vec<Incoming> {
        let mut out: Vec<Incoming> = self.incoming.recv_timeout(timeout).into_iter().collect();
        out.extend(self.incoming.try_iter());
        out
    }
}
