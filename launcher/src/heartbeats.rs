//! The launcher's view of the heartbeats of the run's processes: which fell silent, which
//! beat again, which are hung.

use protocol::Role;
use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};
use transport_shm::{HeartbeatSubscriber, ProcessNode};

/// A process of the run, as heartbeats name it.
pub type Who = (Role, u32);

pub fn name((role, id): Who) -> String {
    match role {
        Role::Actor => format!("actor {id}"),
        Role::EvalActor => "the evaluation actor".to_owned(),
        Role::Learner => "the learner".to_owned(),
        Role::Launcher => "the launcher".to_owned(),
    }
}

/// A process beats about once a second; silence this long is reported when no hang timeout
/// is set (the longest silence of a healthy process is a checkpoint write of a large replay).
const SILENCE: Duration = Duration::from_secs(60);

/// A process that has not beaten yet is starting (process start, model load, handshake with
/// the learner, which may be writing a checkpoint): it gets at least this long.
const STARTUP_GRACE: Duration = Duration::from_secs(30);

/// A gap this long between two looks means the launcher itself was not running (stopped with
/// the whole process group, say): silences it did not watch are not the processes' fault.
const LAUNCHER_GAP: Duration = Duration::from_secs(5);

/// What a look at the heartbeats found.
#[derive(Debug, PartialEq)]
pub enum Liveness {
    /// Sent nothing for `secs` seconds; not hung yet.
    Silent { who: Who, secs: u64 },
    /// Beats again after being reported silent.
    BeatsAgain(Who),
    /// Sent nothing for the whole hang timeout: stopped (SIGSTOP), in a debugger or stalled.
    Hung { who: Who, secs: u64 },
    /// The launcher was not running for `secs` seconds; every clock starts again.
    LauncherPaused { secs: u64 },
    /// A beat that failed its checks, and why.
    Refused(String),
}

pub struct HeartbeatWatch {
    subscriber: HeartbeatSubscriber,
    last: HashMap<Who, Instant>,
    /// Processes that beat since they started.
    seen: HashSet<Who>,
    silent: HashSet<Who>,
    hung: HashSet<Who>,
    started: Instant,
    last_look: Instant,
    report_after: Duration,
    hang_timeout: Option<Duration>,
    /// Processes reported silent that beat again since the last look.
    beats_again: Vec<Liveness>,
}

impl HeartbeatWatch {
    /// Watches the run of `node`; a process silent for `hang_timeout` is hung (`None`: never,
    /// silence is only reported).
    pub fn new(node: &ProcessNode, hang_timeout: Option<Duration>) -> Result<HeartbeatWatch, transport_shm::OpenError> {
        let now = Instant::now();
        Ok(HeartbeatWatch {
            subscriber: HeartbeatSubscriber::open(node)?,
            last: HashMap::new(),
            seen: HashSet::new(),
            silent: HashSet::new(),
            hung: HashSet::new(),
            started: now,
            last_look: now,
            report_after: hang_timeout.map_or(SILENCE, |t| t / 2),
            hang_timeout,
            beats_again: Vec::new(),
        })
    }

    /// A beat of `who` that came another way (a remote process's, over the network).
    pub fn beat(&mut self, who: Who) {
        if self.silent.remove(&who) {
            self.beats_again.push(Liveness::BeatsAgain(who));
        }
        self.last.insert(who, Instant::now());
        self.seen.insert(who);
    }

    /// A new process took `who`'s place: its clock starts now.
    pub fn replaced(&mut self, who: Who) {
        self.last.insert(who, Instant::now());
        self.seen.remove(&who);
        self.silent.remove(&who);
        self.hung.remove(&who);
    }

    /// Takes every queued beat and looks at the processes in `expected`.
    pub fn check(&mut self, expected: &[Who]) -> Result<Vec<Liveness>, transport_shm::ReceiveError> {
        let mut found = Vec::new();
        let now = Instant::now();
        let gap = now - self.last_look;
        self.last_look = now;
        if gap > LAUNCHER_GAP {
            self.started = now;
            self.last.values_mut().for_each(|t| *t = now);
            found.push(Liveness::LauncherPaused { secs: gap.as_secs() });
        }
        loop {
            let beat = match self.subscriber.receive() {
                Ok(Some(beat)) => beat,
                Ok(None) => break,
                // A garbled beat (another version, a stray writer) is not a reason to end the run.
                Err(error @ transport_shm::ReceiveError::Invalid { .. }) => {
                    found.push(Liveness::Refused(error.to_string()));
                    continue;
                }
                Err(error) => return Err(error),
            };
            let Some(role) = beat.sender_role() else { continue };
            self.beat((role, beat.id));
        }
        found.append(&mut self.beats_again);
        for &who in expected {
            let since = now - self.last.get(&who).copied().unwrap_or(self.started);
            let secs = since.as_secs();
            let (report_after, hang_timeout) = if self.seen.contains(&who) {
                (self.report_after, self.hang_timeout)
            } else {
                (self.report_after.max(STARTUP_GRACE / 2), self.hang_timeout.map(|t| t.max(STARTUP_GRACE)))
            };
            if hang_timeout.is_some_and(|t| since > t) {
                if self.hung.insert(who) {
                    found.push(Liveness::Hung { who, secs });
                }
            } else if since > report_after && self.silent.insert(who) {
                found.push(Liveness::Silent { who, secs });
            }
        }
        Ok(found)
    }
}

impl Liveness {
    /// The line for the launcher's log and the terminal.
    pub fn line(&self, hang_timeout: Option<Duration>) -> String {
        match self {
            Liveness::Silent { who, secs } => {
                let then = hang_timeout.map_or(String::new(), |t| format!("; it is replaced after {} s", t.as_secs()));
                format!(
                    "{} has sent no heartbeat for {secs} s: stopped (SIGSTOP, a debugger) or stalled{then}",
                    name(*who)
                )
            }
            Liveness::BeatsAgain(who) => format!("{} sends heartbeats again", name(*who)),
            Liveness::Hung { who, secs } => {
                format!("{} has sent no heartbeat for {secs} s: hung, killing it", name(*who))
            }
            Liveness::LauncherPaused { secs } => {
                format!("the launcher itself did not run for {secs} s (stopped?); heartbeat clocks start again")
            }
            Liveness::Refused(error) => format!("ignored a heartbeat: {error}"),
        }
    }
}
