//! An agent's state machine: its actor processes, reconciled with the launcher's assignment.
//!
//! The agent starts each generation it is assigned once and never restarts one on its own (the
//! launcher decides the next generation from the exits it is told of); it stops every process
//! the assignment does not name as running; and when no assignment has come for the host
//! timeout (the launcher is unreachable) it stops them all, since a run it cannot reach would
//! count them as lost anyway.

use crate::{ActorReport, ActorStatus, AgentState, Assignment, StartKind, Wanted};
use std::time::{Duration, Instant};

/// How long a stopped actor may take to send what it holds before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(10);

/// The agent's actor processes.
pub trait Processes {
    /// A running process.
    type Child;
    /// Starts actor `actor_id` as `generation`.
    fn spawn(&mut self, actor_id: u32, generation: u32, start: StartKind) -> Result<Self::Child, String>;
    /// Its process id.
    fn pid(&self, child: &Self::Child) -> u32;
    /// Asks it to stop (SIGTERM).
    fn terminate(&mut self, child: &Self::Child);
    /// Kills it (SIGKILL).
    fn kill(&mut self, child: &Self::Child);
    /// Its exit `(code, signal)`, once it has exited.
    fn exited(&mut self, child: &mut Self::Child) -> Option<(Option<i32>, Option<i32>)>;
}

struct Proc<C> {
    actor_id: u32,
    generation: u32,
    pid: u32,
    /// `None` once it exited.
    child: Option<C>,
    status: ActorStatus,
    stop_sent: Option<Instant>,
}

/// An agent's actors.
pub struct AgentActors<P: Processes> {
    host: String,
    launch: u32,
    processes: P,
    procs: Vec<Proc<P::Child>>,
    host_timeout: Duration,
    last_assignment: Instant,
    orphaned: bool,
    superseded: bool,
    stopping: bool,
    notes: Vec<String>,
}

impl<P: Processes> AgentActors<P> {
    /// No actor yet; `host_timeout` without an assignment stops them all.
    pub fn new(host: &str, launch: u32, processes: P, host_timeout: Duration, now: Instant) -> AgentActors<P> {
        AgentActors {
            host: host.to_owned(),
            launch,
            processes,
            procs: Vec::new(),
            host_timeout,
            last_assignment: now,
            orphaned: false,
            superseded: false,
            stopping: false,
            notes: Vec::new(),
        }
    }

    fn stop(&mut self, i: usize, now: Instant) {
        let proc_ = &mut self.procs[i];
        if let Some(child) = &proc_.child
            && proc_.stop_sent.is_none()
        {
            self.processes.terminate(child);
            proc_.stop_sent = Some(now);
            proc_.status = ActorStatus::Stopping;
        }
    }

    /// Reconciles the processes with `assignment`. An assignment of a later launch of this
    /// host means another agent took over: every actor stops, and the agent then ends.
    pub fn assign(&mut self, assignment: &Assignment, now: Instant) -> Result<(), String> {
        if assignment.launch != self.launch {
            if assignment.launch > self.launch && !self.superseded {
                self.superseded = true;
                self.notes.push(format!(
                    "launch {} of this host took over: stopping every actor and ending",
                    assignment.launch
                ));
                self.stop_all(now);
            }
            return Ok(());
        }
        self.last_assignment = now;
        if self.orphaned {
            self.orphaned = false;
            self.notes.push("the launcher is back".to_owned());
        }
        if self.stopping {
            return Ok(());
        }
        for wanted in &assignment.actors {
            match *wanted {
                Wanted::Run { actor_id, generation, start } => {
                    let newest = self.procs.iter().filter(|p| p.actor_id == actor_id).map(|p| p.generation).max();
                    if newest.is_some_and(|g| g >= generation) {
                        continue;
                    }
                    // One generation of an actor steps at a time: older ones stop first.
                    for i in 0..self.procs.len() {
                        if self.procs[i].actor_id == actor_id {
                            self.stop(i, now);
                        }
                    }
                    let child = self.processes.spawn(actor_id, generation, start)?;
                    let pid = self.processes.pid(&child);
                    self.notes.push(format!("actor {actor_id} starts as generation {generation} (pid {pid})"));
                    self.procs.push(Proc {
                        actor_id,
                        generation,
                        pid,
                        child: Some(child),
                        status: ActorStatus::Running,
                        stop_sent: None,
                    });
                }
                Wanted::Stop { actor_id, generation } => {
                    for i in 0..self.procs.len() {
                        if self.procs[i].actor_id == actor_id && self.procs[i].generation <= generation {
                            self.stop(i, now);
                        }
                    }
                }
            }
        }
        for i in 0..self.procs.len() {
            let named = assignment.actors.iter().any(|w| match *w {
                Wanted::Run { actor_id, generation, .. } => {
                    actor_id == self.procs[i].actor_id && generation == self.procs[i].generation
                }
                Wanted::Stop { .. } => false,
            });
            if !named {
                self.stop(i, now);
            }
        }
        Ok(())
    }

    /// Stops every actor (the run ends, the lifeline closed or another agent took over).
    pub fn stop_all(&mut self, now: Instant) {
        self.stopping = true;
        for i in 0..self.procs.len() {
            self.stop(i, now);
        }
    }

    /// Reaps exits, kills what did not stop within [`STOP_GRACE`], and stops everything when
    /// the launcher has been silent for the host timeout. Returns whether the state changed.
    pub fn tick(&mut self, now: Instant) -> bool {
        if !self.orphaned && !self.stopping && now.saturating_duration_since(self.last_assignment) >= self.host_timeout
        {
            self.orphaned = true;
            self.notes
                .push(format!("no word from the launcher for {} s: stopping every actor", self.host_timeout.as_secs()));
            for i in 0..self.procs.len() {
                self.stop(i, now);
            }
        }
        let mut changed = false;
        for proc_ in &mut self.procs {
            let Some(child) = proc_.child.as_mut() else { continue };
            if let Some((code, signal)) = self.processes.exited(child) {
                proc_.child = None;
                proc_.status = ActorStatus::Exited { code, signal };
                let how = proc_.status.describe_end().unwrap_or_default();
                self.notes.push(format!("actor {} (generation {}) ended: {how}", proc_.actor_id, proc_.generation));
                changed = true;
            } else if proc_.stop_sent.is_some_and(|t| now.saturating_duration_since(t) >= STOP_GRACE) {
                self.processes.kill(child);
            }
        }
        // Of each actor, its newest generation is kept; older ones only while they run.
        let newest = |procs: &[Proc<P::Child>], actor_id: u32| {
            procs.iter().filter(|p| p.actor_id == actor_id).map(|p| p.generation).max()
        };
        let keep: Vec<bool> = self
            .procs
            .iter()
            .map(|p| p.child.is_some() || newest(&self.procs, p.actor_id) == Some(p.generation))
            .collect();
        let mut keep = keep.into_iter();
        self.procs.retain(|_| keep.next().unwrap_or(true));
        changed
    }

    /// What the agent reports.
    pub fn state(&self) -> AgentState {
        AgentState {
            host: self.host.clone(),
            launch: self.launch,
            actors: self
                .procs
                .iter()
                .map(|p| ActorReport { actor_id: p.actor_id, generation: p.generation, pid: p.pid, status: p.status })
                .collect(),
        }
    }

    /// Actor processes that have not exited.
    pub fn running(&self) -> usize {
        self.procs.iter().filter(|p| p.child.is_some()).count()
    }

    /// Whether the agent is done: it was told to stop (or was superseded) and nothing runs.
    pub fn done(&self) -> bool {
        (self.stopping || self.superseded) && self.running() == 0
    }

    /// What happened since the last look, to log.
    pub fn take_notes(&mut self) -> Vec<String> {
        std::mem::take(&mut self.notes)
    }

    /// The processes (for tests).
    pub fn processes(&mut self) -> &mut P {
        &mut self.processes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Processes that only record what is done to them; a test ends them by hand.
    #[derive(Default)]
    struct Fake {
        next_pid: u32,
        spawned: Vec<(u32, u32, StartKind)>,
        terminated: Vec<u32>,
        killed: Vec<u32>,
        exits: Vec<(u32, Option<i32>, Option<i32>)>,
    }

    impl Processes for Fake {
        type Child = u32;
        fn spawn(&mut self, actor_id: u32, generation: u32, start: StartKind) -> Result<u32, String> {
            self.next_pid += 1;
            self.spawned.push((actor_id, generation, start));
            Ok(100 + self.next_pid)
        }
        fn pid(&self, child: &u32) -> u32 {
            *child
        }
        fn terminate(&mut self, child: &u32) {
            self.terminated.push(*child);
        }
        fn kill(&mut self, child: &u32) {
            self.killed.push(*child);
        }
        fn exited(&mut self, child: &mut u32) -> Option<(Option<i32>, Option<i32>)> {
            let at = self.exits.iter().position(|e| e.0 == *child)?;
            let (_, code, signal) = self.exits.remove(at);
            Some((code, signal))
        }
    }

    fn run(actor_id: u32, generation: u32) -> Wanted {
        Wanted::Run { actor_id, generation, start: StartKind::Fresh }
    }

    fn assignment(launch: u32, actors: Vec<Wanted>) -> Assignment {
        Assignment { launch, actors }
    }

    fn agent(now: Instant) -> AgentActors<Fake> {
        AgentActors::new("b", 1, Fake::default(), Duration::from_secs(30), now)
    }

    #[test]
    fn an_assignment_repeated_starts_each_generation_once() {
        let t = Instant::now();
        let mut a = agent(t);
        for _ in 0..3 {
            a.assign(&assignment(1, vec![run(2, 0), run(3, 0)]), t).unwrap();
        }
        assert_eq!(a.processes().spawned, [(2, 0, StartKind::Fresh), (3, 0, StartKind::Fresh)]);
        let state = a.state();
        assert_eq!((state.host.as_str(), state.launch), ("b", 1));
        assert!(state.actors.iter().all(|r| r.status == ActorStatus::Running));
    }

    #[test]
    fn an_exited_generation_is_reported_and_not_restarted_until_a_newer_one_is_assigned() {
        let t = Instant::now();
        let mut a = agent(t);
        a.assign(&assignment(1, vec![run(2, 0)]), t).unwrap();
        a.processes().exits.push((101, None, Some(9)));
        assert!(a.tick(t));
        a.assign(&assignment(1, vec![run(2, 0)]), t).unwrap();
        assert_eq!(a.processes().spawned.len(), 1, "the agent never restarts on its own");
        assert_eq!(a.state().actors[0].status, ActorStatus::Exited { code: None, signal: Some(9) });
        a.assign(&assignment(1, vec![Wanted::Run { actor_id: 2, generation: 1, start: StartKind::Replacing }]), t)
            .unwrap();
        assert_eq!(a.processes().spawned[1], (2, 1, StartKind::Replacing));
        a.tick(t);
        // The exited generation 0 is gone from the report; generation 1 runs.
        assert_eq!(
            a.state().actors.iter().map(|r| (r.generation, r.status)).collect::<Vec<_>>(),
            [(1, ActorStatus::Running)]
        );
    }

    #[test]
    fn a_newer_generation_stops_the_older_and_an_unnamed_actor_stops() {
        let t = Instant::now();
        let mut a = agent(t);
        a.assign(&assignment(1, vec![run(2, 0), run(3, 0)]), t).unwrap();
        a.assign(&assignment(1, vec![run(2, 1)]), t).unwrap();
        // Generation 0 of actor 2 (pid 101) and actor 3 (pid 102), no longer assigned, stop.
        assert_eq!(a.processes().terminated, [101, 102]);
        assert_eq!(a.processes().spawned.last(), Some(&(2, 1, StartKind::Fresh)));
        let statuses: Vec<(u32, u32, ActorStatus)> =
            a.state().actors.iter().map(|r| (r.actor_id, r.generation, r.status)).collect();
        assert_eq!(
            statuses,
            [(2, 0, ActorStatus::Stopping), (3, 0, ActorStatus::Stopping), (2, 1, ActorStatus::Running)]
        );
        // What does not stop within the grace is killed.
        a.tick(t + STOP_GRACE);
        assert_eq!(a.processes().killed, [101, 102]);
    }

    #[test]
    fn a_stop_of_a_hung_generation_is_confirmed_by_its_exit() {
        let t = Instant::now();
        let mut a = agent(t);
        a.assign(&assignment(1, vec![run(4, 2)]), t).unwrap();
        a.assign(&assignment(1, vec![Wanted::Stop { actor_id: 4, generation: 2 }]), t).unwrap();
        assert_eq!(a.processes().terminated, [101]);
        assert_eq!(a.state().actors[0].status, ActorStatus::Stopping);
        a.processes().exits.push((101, None, Some(15)));
        a.tick(t);
        assert_eq!(a.state().actors[0].status, ActorStatus::Exited { code: None, signal: Some(15) });
    }

    #[test]
    fn a_silent_launcher_stops_every_actor_and_its_return_takes_up_the_assignment() {
        let t = Instant::now();
        let mut a = agent(t);
        a.assign(&assignment(1, vec![run(1, 0)]), t).unwrap();
        a.tick(t + Duration::from_secs(29));
        assert!(a.processes().terminated.is_empty());
        a.tick(t + Duration::from_secs(30));
        assert_eq!(a.processes().terminated, [101]);
        assert!(a.take_notes().iter().any(|n| n.contains("no word from the launcher for 30 s")));
        a.processes().exits.push((101, Some(0), None));
        a.tick(t + Duration::from_secs(31));
        // The launcher is back and, having seen the exit, assigns the next generation.
        a.assign(
            &assignment(1, vec![Wanted::Run { actor_id: 1, generation: 1, start: StartKind::Replacing }]),
            t + Duration::from_secs(40),
        )
        .unwrap();
        assert_eq!(a.processes().spawned.last(), Some(&(1, 1, StartKind::Replacing)));
        assert!(a.take_notes().iter().any(|n| n == "the launcher is back"));
    }

    #[test]
    fn a_later_launch_of_the_host_supersedes_this_agent() {
        let t = Instant::now();
        let mut a = agent(t);
        a.assign(&assignment(1, vec![run(1, 0)]), t).unwrap();
        a.assign(&assignment(2, vec![run(1, 1)]), t).unwrap();
        assert_eq!(a.processes().spawned.len(), 1, "another agent runs generation 1");
        assert_eq!(a.processes().terminated, [101]);
        assert!(!a.done());
        a.processes().exits.push((101, Some(0), None));
        a.tick(t);
        assert!(a.done());
    }

    #[test]
    fn a_stop_of_the_run_stops_everything_and_ignores_later_assignments() {
        let t = Instant::now();
        let mut a = agent(t);
        a.assign(&assignment(1, vec![run(1, 0), run(2, 0)]), t).unwrap();
        a.stop_all(t);
        a.assign(&assignment(1, vec![run(1, 1)]), t).unwrap();
        assert_eq!(a.processes().spawned.len(), 2);
        assert_eq!(a.processes().terminated, [101, 102]);
        a.processes().exits.extend([(101, Some(0), None), (102, Some(0), None)]);
        a.tick(t);
        assert!(a.done() && a.running() == 0);
    }
}
