//! The launcher's state machine of a run's training actors and remote hosts.
//!
//! Each actor has one place at a time: waiting for its home host to join, a process of this
//! host, or assigned to a host whose agent reports it. Each host is launching (its agent not
//! joined yet), joined (its states arrive), silent (none for a while) or lost (none for the host
//! timeout: its actors run here meanwhile, and move home when it is back). A generation that
//! may have run is never started again: a restart, a move or a host's loss starts the next one.

use crate::{ActorStatus, AgentState, Assignment, Local, Remote, StartKind, Wanted};
use std::time::{Duration, Instant};

/// How often every host's assignment is sent again.
const ASSIGN_EVERY: Duration = Duration::from_secs(1);
/// A joined host without a state this long is reported silent (not lost yet).
const SILENT_AFTER: Duration = Duration::from_secs(5);
/// The first relaunch of a host's agent waits this long; each failure doubles it, up to
/// [`RELAUNCH_AT_MOST`].
const RELAUNCH_FIRST: Duration = Duration::from_secs(2);
const RELAUNCH_AT_MOST: Duration = Duration::from_secs(60);
/// An actor whose generations fail this many times in a row, each within [`SHORT_LIFE`] of
/// its start, fails on something a restart cannot mend (a bad config, a missing library): the
/// run stops instead of restarting it for ever.
const CRASH_LOOP: u32 = 5;
const SHORT_LIFE: Duration = Duration::from_secs(30);

/// What the fleet is set up with.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Each actor's home host (`None`: the launcher's host), by actor id.
    pub homes: Vec<Option<String>>,
    /// The remote hosts.
    pub hosts: Vec<String>,
    /// Each actor's generation to start with (by actor id): one no earlier launch used.
    pub generations: Vec<u32>,
    /// The run resumes from a checkpoint: first starts join it.
    pub resume: bool,
    /// A host without a state this long is lost: its actors run here meanwhile.
    pub host_timeout: Duration,
    /// The user asked for the host timeout: a host whose every launch fails before joining has
    /// its actors run here too, instead of the run stopping.
    pub fall_back: bool,
}

/// Something to log (and, with `show`, to print on the terminal).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Note {
    /// The line.
    pub line: String,
    /// For the terminal as well as `launcher.log`.
    pub show: bool,
}

/// Why the fleet cannot go on.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FleetError {
    /// An actor process of this host could not be started.
    #[error("cannot start actor {actor_id} (generation {generation}): {message}")]
    Spawn {
        /// The actor.
        actor_id: u32,
        /// Its generation.
        generation: u32,
        /// Why.
        message: String,
    },
    /// An actor's generations failed [`CRASH_LOOP`] times in a row, each soon after its start.
    #[error(
        "actor {actor_id} failed {failures} times in a row, each within {} s of its start (the last, generation \
         {generation}{on}: {how}); a restart does not mend it: see its log, fix the cause and resume the run",
        SHORT_LIFE.as_secs(),
        on = host.as_ref().map(|h| format!(" on {h}")).unwrap_or_default()
    )]
    CrashLoop {
        /// The actor.
        actor_id: u32,
        /// Its last generation.
        generation: u32,
        /// The remote host it ran on (`None`: this host).
        host: Option<String>,
        /// Failures in a row.
        failures: u32,
        /// How the last one ended.
        how: String,
    },
    /// The agent of every remote host failed before it ever joined.
    #[error(
        "no remote host's agent could be started ({0}); fix the launch (the agents' logs say more), or give \
         --host-timeout to run their actors on this host meanwhile"
    )]
    EveryLaunchFailed(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
    /// Its home host has not joined yet: not started anywhere.
    Waiting,
    /// A process of this host; `moving_home` once asked to stop so that it can move back to
    /// its home host.
    Local { moving_home: bool },
    /// Assigned to host `host`; `stopping` once asked to be killed (hung), until its agent
    /// reports it exited.
    Remote { host: usize, start: StartKind, stopping: bool },
}

#[derive(Debug, Clone)]
struct Actor {
    id: u32,
    generation: u32,
    home: Option<usize>,
    place: Place,
    /// Some generation of it was started (locally or assigned): the next start is a new one.
    ran: bool,
    finished: bool,
    /// When its current generation was started (or assigned).
    started_at: Instant,
    /// Its generations that failed in a row, each within [`SHORT_LIFE`].
    quick_failures: u32,
}

#[derive(Debug, Clone)]
struct Host {
    name: String,
    /// The current launch of its agent (1, 2, ...).
    launch: u32,
    launched_at: Instant,
    /// The launch command of `launch` still runs.
    launch_running: bool,
    /// A state of the current launch arrived.
    joined: bool,
    ever_joined: bool,
    last_state: Option<Instant>,
    silent: bool,
    lost: bool,
    /// Launches in a row that ended before they joined (for the backoff).
    failures: u32,
    relaunch_at: Option<Instant>,
    last_assign: Option<Instant>,
    /// The newest state of the current launch.
    reports: Vec<crate::ActorReport>,
}

impl Host {
    /// Since when the host has given no sign: its last state, or its launch.
    fn quiet_since(&self) -> Instant {
        self.last_state.map_or(self.launched_at, |t| t.max(self.launched_at))
    }
}

/// The run's training actors and remote hosts, and what to do about them.
pub struct Fleet<L: Local, R: Remote> {
    local: L,
    remote: R,
    settings: Settings,
    actors: Vec<Actor>,
    hosts: Vec<Host>,
    notes: Vec<Note>,
    started: Vec<u32>,
    restarts: u32,
}

impl<L: Local, R: Remote> Fleet<L, R> {
    /// Starts the actors of this host and launches every host's agent; the others wait for
    /// their hosts.
    pub fn start(settings: Settings, local: L, remote: R, now: Instant) -> Result<Fleet<L, R>, FleetError> {
        let hosts = settings
            .hosts
            .iter()
            .map(|name| Host {
                name: name.clone(),
                launch: 0,
                launched_at: now,
                launch_running: false,
                joined: false,
                ever_joined: false,
                last_state: None,
                silent: false,
                lost: false,
                failures: 0,
                relaunch_at: Some(now),
                last_assign: None,
                reports: Vec::new(),
            })
            .collect();
        let actors = settings
            .homes
            .iter()
            .enumerate()
            .map(|(id, home)| Actor {
                id: id as u32,
                generation: settings.generations[id],
                home: home.as_ref().map(|h| settings.hosts.iter().position(|n| n == h).expect("a home is a host")),
                place: Place::Waiting,
                ran: false,
                finished: false,
                started_at: now,
                quick_failures: 0,
            })
            .collect();
        let mut fleet =
            Fleet { local, remote, settings, actors, hosts, notes: Vec::new(), started: Vec::new(), restarts: 0 };
        for i in 0..fleet.actors.len() {
            if fleet.actors[i].home.is_none() {
                fleet.start_local(i, now)?;
            }
        }
        fleet.tick(now)?;
        Ok(fleet)
    }

    fn note(&mut self, line: String, show: bool) {
        self.notes.push(Note { line, show });
    }

    fn first_start(&self) -> StartKind {
        if self.settings.resume { StartKind::Joining } else { StartKind::Fresh }
    }

    /// The next start of actor `i`: its next generation if one ran, else the one it has.
    fn next_start(&mut self, i: usize, now: Instant) -> StartKind {
        let first = self.first_start();
        let actor = &mut self.actors[i];
        actor.started_at = now;
        if actor.ran {
            actor.generation += 1;
            StartKind::Replacing
        } else {
            actor.ran = true;
            first
        }
    }

    /// Counts a failure of actor `i`'s current generation; fails on a crash loop.
    fn count_failure(&mut self, i: usize, host: Option<usize>, how: &str, now: Instant) -> Result<(), FleetError> {
        let actor = &mut self.actors[i];
        let lived = now.saturating_duration_since(actor.started_at);
        actor.quick_failures = if lived < SHORT_LIFE { actor.quick_failures + 1 } else { 0 };
        if actor.quick_failures >= CRASH_LOOP {
            return Err(FleetError::CrashLoop {
                actor_id: actor.id,
                generation: actor.generation,
                host: host.map(|h| self.hosts[h].name.clone()),
                failures: actor.quick_failures,
                how: how.to_owned(),
            });
        }
        self.restarts += 1;
        Ok(())
    }

    fn start_local(&mut self, i: usize, now: Instant) -> Result<(), FleetError> {
        let start = self.next_start(i, now);
        let actor = &mut self.actors[i];
        actor.place = Place::Local { moving_home: false };
        let (actor_id, generation) = (actor.id, actor.generation);
        self.local.start(actor_id, generation, start).map_err(|message| FleetError::Spawn {
            actor_id,
            generation,
            message,
        })?;
        self.started.push(actor_id);
        self.note(format!("actor {actor_id} starts here as generation {generation}"), false);
        Ok(())
    }

    fn assign_remote(&mut self, i: usize, host: usize, now: Instant) {
        let start = self.next_start(i, now);
        let actor = &mut self.actors[i];
        actor.place = Place::Remote { host, start, stopping: false };
        let line =
            format!("actor {} is assigned to {} as generation {}", actor.id, self.hosts[host].name, actor.generation);
        self.note(line, false);
        self.hosts[host].last_assign = None;
    }

    /// What `host` is to run.
    fn assignment(&self, host: usize) -> Assignment {
        let actors = self
            .actors
            .iter()
            .filter_map(|a| match a.place {
                Place::Remote { host: h, start, stopping } if h == host => Some(if stopping {
                    Wanted::Stop { actor_id: a.id, generation: a.generation }
                } else {
                    Wanted::Run { actor_id: a.id, generation: a.generation, start }
                }),
                _ => None,
            })
            .collect();
        Assignment { launch: self.hosts[host].launch, actors }
    }

    fn send_assignment(&mut self, host: usize, now: Instant) {
        let assignment = self.assignment(host);
        self.remote.assign(&self.hosts[host].name, &assignment);
        self.hosts[host].last_assign = Some(now);
    }

    /// The timers: launches and relaunches, silence and loss, assignments sent again. Fails
    /// when every host's agent failed before it ever joined (and the user did not ask to run
    /// their actors here instead).
    pub fn tick(&mut self, now: Instant) -> Result<(), FleetError> {
        for h in 0..self.hosts.len() {
            if let Some(at) = self.hosts[h].relaunch_at
                && at <= now
                && !self.hosts[h].launch_running
            {
                self.launch(h, now);
            }
            let host = &self.hosts[h];
            let quiet = now.saturating_duration_since(host.quiet_since());
            if host.joined && !host.silent && !host.lost && quiet >= SILENT_AFTER {
                let line = format!("no word from {} for {} s", host.name, quiet.as_secs());
                self.hosts[h].silent = true;
                self.note(line, true);
            }
            if !self.hosts[h].lost && quiet >= self.settings.host_timeout {
                self.lose(h, now)?;
            }
            if self.hosts[h].launch > 0 && self.hosts[h].last_assign.is_none_or(|t| now - t >= ASSIGN_EVERY) {
                self.send_assignment(h, now);
            }
        }
        let failed = self.hosts.iter().filter(|h| !h.ever_joined && h.failures > 0).count();
        if !self.hosts.is_empty() && failed == self.hosts.len() && !self.settings.fall_back {
            let names: Vec<&str> = self.hosts.iter().map(|h| h.name.as_str()).collect();
            return Err(FleetError::EveryLaunchFailed(names.join(", ")));
        }
        Ok(())
    }

    fn launch(&mut self, h: usize, now: Instant) {
        // The agent of the launch before may have run its actors: the new one starts their next
        // generations (the old agent, if it still runs, stops what it runs when it sees that it
        // is superseded).
        for i in 0..self.actors.len() {
            if matches!(self.actors[i].place, Place::Remote { host, .. } if host == h) && !self.actors[i].finished {
                self.restarts += 1;
                self.assign_remote(i, h, now);
                self.started.push(self.actors[i].id);
            }
        }
        let host = &mut self.hosts[h];
        host.launch += 1;
        host.launched_at = now;
        host.joined = false;
        host.relaunch_at = None;
        host.reports.clear();
        let (name, launch) = (host.name.clone(), host.launch);
        match self.remote.launch(&name, launch) {
            Ok(()) => {
                self.hosts[h].launch_running = true;
                self.note(format!("the agent of {name} is launched (launch {launch})"), launch > 1);
            }
            Err(message) => {
                // Counted as a launch that ended at once.
                self.launch_failed(h, &format!("its launch command could not be started: {message}"), "", now);
            }
        }
    }

    fn launch_failed(&mut self, h: usize, how: &str, log_tail: &str, now: Instant) {
        let host = &mut self.hosts[h];
        host.failures += 1;
        let wait = RELAUNCH_FIRST.saturating_mul(1 << (host.failures - 1).min(10)).min(RELAUNCH_AT_MOST);
        host.relaunch_at = Some(now + wait);
        let tail =
            if log_tail.trim().is_empty() { String::new() } else { format!("; its log ends: {}", log_tail.trim()) };
        let line =
            format!("the agent of {} did not join: {how}{tail}; launching it again in {} s", host.name, wait.as_secs());
        self.note(line, true);
    }

    /// `host`'s launch command `launch` ended (`how`: its exit status; `log_tail`: the end of
    /// the agent's log).
    pub fn launch_ended(&mut self, host: &str, launch: u32, how: &str, log_tail: &str, now: Instant) {
        let Some(h) = self.hosts.iter().position(|x| x.name == host) else { return };
        if self.hosts[h].launch != launch {
            return;
        }
        self.hosts[h].launch_running = false;
        if self.hosts[h].joined {
            // Its agent goes with it (the lifeline closed); the host is lost only if it does not
            // come back within the host timeout.
            self.hosts[h].joined = false;
            self.hosts[h].relaunch_at = Some(now + RELAUNCH_FIRST);
            let line = format!(
                "the launch command of {}'s agent ended with {how}; launching it again in {} s",
                host,
                RELAUNCH_FIRST.as_secs()
            );
            self.note(line, true);
        } else {
            self.launch_failed(h, &format!("its launch command ended with {how}"), log_tail, now);
        }
    }

    fn lose(&mut self, h: usize, now: Instant) -> Result<(), FleetError> {
        self.hosts[h].lost = true;
        let line = format!(
            "{} is lost (no word for {} s): its actors run on this host until it is back",
            self.hosts[h].name,
            self.settings.host_timeout.as_secs()
        );
        self.note(line, true);
        for i in 0..self.actors.len() {
            let actor = &self.actors[i];
            let here = match actor.place {
                Place::Remote { host, .. } => host == h,
                Place::Waiting => actor.home == Some(h),
                Place::Local { .. } => false,
            };
            if here && !actor.finished {
                if actor.ran {
                    self.restarts += 1;
                }
                self.start_local(i, now)?;
            }
        }
        Ok(())
    }

    /// `state` arrived from an agent.
    pub fn agent_state(&mut self, state: &AgentState, now: Instant) -> Result<(), FleetError> {
        let Some(h) = self.hosts.iter().position(|x| x.name == state.host) else {
            self.note(format!("a state from host {:?}, which is not one of the run's", state.host), false);
            return Ok(());
        };
        if state.launch != self.hosts[h].launch {
            // An agent of an earlier launch (its connection was cut, not its process): the next
            // assignment, of the current launch, tells it to stop.
            if !state.actors.is_empty() && state.launch < self.hosts[h].launch {
                let line =
                    format!("the agent of {}'s launch {} still runs; it is told to stop", state.host, state.launch);
                self.note(line, false);
            }
            return Ok(());
        }
        let host = &mut self.hosts[h];
        let quiet = host.last_state.map(|t| now.saturating_duration_since(t));
        host.last_state = Some(now);
        host.reports = state.actors.clone();
        if !host.joined {
            host.joined = true;
            host.ever_joined = true;
            host.failures = 0;
            let (line, again) =
                (format!("the agent of {} joined (launch {})", host.name, host.launch), host.launch > 1);
            self.note(line, again);
        }
        let host = &mut self.hosts[h];
        if host.lost {
            host.lost = false;
            host.silent = false;
            let line = format!("{} is back: its actors move back to it", host.name);
            self.note(line, true);
            self.bring_home(h);
        } else if host.silent {
            host.silent = false;
            let secs = quiet.map_or(0, |q| q.as_secs());
            let line = format!("{} is back after {secs} s without word", host.name);
            self.note(line, true);
        }
        for i in 0..self.actors.len() {
            if self.actors[i].home == Some(h) && self.actors[i].place == Place::Waiting && !self.actors[i].finished {
                self.assign_remote(i, h, now);
            }
        }
        self.reconcile(h, now)?;
        self.send_assignment(h, now);
        Ok(())
    }

    /// The actors of `h` that ran here while it was lost stop here; each moves back when it
    /// has exited.
    fn bring_home(&mut self, h: usize) {
        for i in 0..self.actors.len() {
            let actor = &mut self.actors[i];
            if actor.home == Some(h) && !actor.finished && actor.place == (Place::Local { moving_home: false }) {
                actor.place = Place::Local { moving_home: true };
                let id = actor.id;
                self.local.terminate(id);
                self.note(format!("actor {id} stops here to move back to {}", self.hosts[h].name), false);
            }
        }
    }

    /// What host `h`'s newest state says of the actors assigned to it.
    fn reconcile(&mut self, h: usize, now: Instant) -> Result<(), FleetError> {
        for i in 0..self.actors.len() {
            let actor = &self.actors[i];
            let Place::Remote { host, stopping, .. } = actor.place else { continue };
            if host != h || actor.finished {
                continue;
            }
            let report =
                self.hosts[h].reports.iter().find(|r| r.actor_id == actor.id && r.generation == actor.generation);
            let Some(status) = report.map(|r| r.status) else { continue };
            let Some(how) = status.describe_end() else { continue };
            let (id, generation, name) = (actor.id, actor.generation, self.hosts[h].name.clone());
            if status.finished() && !stopping {
                self.actors[i].finished = true;
                self.note(format!("actor {id} finished on {name}"), false);
                continue;
            }
            if stopping {
                self.restarts += 1;
            } else {
                self.count_failure(i, Some(h), &how, now)?;
            }
            let confirmed = if stopping { " (the kill of the hung actor is confirmed)" } else { "" };
            let line = format!(
                "actor {id} (generation {generation}) on {name} stopped with {how}{confirmed}; restarting it there as \
                 generation {}",
                generation + 1
            );
            self.note(line, true);
            self.assign_remote(i, h, now);
            self.started.push(id);
        }
        Ok(())
    }

    /// Actor `actor_id`'s process of this host, generation `generation`, exited with `status`.
    pub fn local_exited(
        &mut self,
        actor_id: u32,
        generation: u32,
        status: ActorStatus,
        now: Instant,
    ) -> Result<(), FleetError> {
        let Some(i) = self.actors.iter().position(|a| a.id == actor_id && a.generation == generation) else {
            return Ok(());
        };
        let Place::Local { moving_home } = self.actors[i].place else { return Ok(()) };
        let how = status.describe_end().unwrap_or_else(|| "an unknown status".to_owned());
        match self.actors[i].home {
            Some(h) if moving_home && !self.hosts[h].lost => {
                self.note(
                    format!("actor {actor_id} stopped here ({how}) and moves back to {}", self.hosts[h].name),
                    false,
                );
                self.assign_remote(i, h, now);
                self.send_assignment(h, now);
                return Ok(());
            }
            _ => {}
        }
        if status.finished() && !moving_home {
            self.actors[i].finished = true;
            self.note(format!("actor {actor_id} finished"), false);
            return Ok(());
        }
        self.count_failure(i, None, &how, now)?;
        let line = format!(
            "actor {actor_id} stopped with {how}; restarting it as generation {}",
            self.actors[i].generation + 1
        );
        self.note(line, true);
        match self.actors[i].home {
            Some(h) if self.hosts[h].joined && !self.hosts[h].lost => {
                self.assign_remote(i, h, now);
                self.send_assignment(h, now);
                self.started.push(actor_id);
            }
            _ => self.start_local(i, now)?,
        }
        Ok(())
    }

    /// Actor `actor_id` sent no heartbeat for the hang timeout: killed here, or through its
    /// agent (which confirms the kill by reporting the exit).
    pub fn hung(&mut self, actor_id: u32, now: Instant) {
        let Some(i) = self.actors.iter().position(|a| a.id == actor_id) else { return };
        match self.actors[i].place {
            Place::Local { .. } => self.local.kill(actor_id),
            Place::Remote { host, start, stopping: false } => {
                self.actors[i].place = Place::Remote { host, start, stopping: true };
                let line =
                    format!("actor {actor_id} on {} is hung: its agent is asked to kill it", self.hosts[host].name);
                self.note(line, true);
                self.send_assignment(host, now);
            }
            Place::Remote { .. } | Place::Waiting => {}
        }
    }

    /// The end of the run: every host is assigned nothing (its agent stops what runs).
    pub fn assign_nothing(&mut self) {
        for h in 0..self.hosts.len() {
            let assignment = Assignment { launch: self.hosts[h].launch, actors: Vec::new() };
            self.remote.assign(&self.hosts[h].name, &assignment);
        }
    }

    /// What happened since the last look, to log.
    pub fn take_notes(&mut self) -> Vec<Note> {
        std::mem::take(&mut self.notes)
    }

    /// The actors (re)started since the last look (their heartbeat clocks start again).
    pub fn take_started(&mut self) -> Vec<u32> {
        std::mem::take(&mut self.started)
    }

    /// The actors that should be beating: those of this host that run, and the remote ones
    /// their agent reports running.
    pub fn beating(&self) -> Vec<u32> {
        self.actors
            .iter()
            .filter(|a| !a.finished)
            .filter(|a| match a.place {
                Place::Local { .. } => true,
                Place::Remote { host, .. } => self.hosts[host]
                    .reports
                    .iter()
                    .any(|r| r.actor_id == a.id && r.generation == a.generation && r.status == ActorStatus::Running),
                Place::Waiting => false,
            })
            .map(|a| a.id)
            .collect()
    }

    /// Each actor's generation (what the run state records).
    pub fn generations(&self) -> Vec<u32> {
        self.actors.iter().map(|a| a.generation).collect()
    }

    /// Restarts so far (crashes, hangs, moves of actors that ran away from a lost host).
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    /// Where actor `actor_id` stands, in words (for "who holds the run back").
    pub fn describe(&self, actor_id: u32) -> String {
        let Some(actor) = self.actors.iter().find(|a| a.id == actor_id) else { return format!("actor {actor_id}") };
        let (id, generation) = (actor.id, actor.generation);
        match actor.place {
            _ if actor.finished => format!("actor {id} has finished"),
            Place::Waiting => {
                let host = actor.home.map_or("?", |h| self.hosts[h].name.as_str());
                format!("actor {id} waits for {host} to join")
            }
            Place::Local { moving_home: true } => format!("actor {id} (generation {generation}) moves home"),
            Place::Local { moving_home: false } => format!("actor {id} (generation {generation}) runs here"),
            Place::Remote { host, stopping, .. } => {
                let host = &self.hosts[host];
                let report = host.reports.iter().find(|r| r.actor_id == id && r.generation == generation);
                let status = match (stopping, report.map(|r| r.status)) {
                    (true, _) => "is being killed".to_owned(),
                    (false, Some(ActorStatus::Running)) => "runs".to_owned(),
                    (false, Some(ActorStatus::Stopping)) => "is stopping".to_owned(),
                    (false, Some(status)) => format!("ended with {}", status.describe_end().unwrap_or_default()),
                    (false, None) => "is not running yet".to_owned(),
                };
                format!("actor {id} (generation {generation}) {status} on {}", host.name)
            }
        }
    }

    /// The local processes (for the owner's own bookkeeping, and for tests).
    pub fn local(&mut self) -> &mut L {
        &mut self.local
    }

    /// The remote hosts (for the owner's own bookkeeping, and for tests).
    pub fn remote(&mut self) -> &mut R {
        &mut self.remote
    }
}

#[cfg(test)]
mod tests;
