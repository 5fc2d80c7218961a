//! Every transition of the fleet, driven with fakes and a hand-moved clock.

use super::*;
use crate::{ActorReport, AgentState};

#[derive(Default)]
struct FakeLocal {
    started: Vec<(u32, u32, StartKind)>,
    terminated: Vec<u32>,
    killed: Vec<u32>,
}

impl Local for FakeLocal {
    fn start(&mut self, actor_id: u32, generation: u32, start: StartKind) -> Result<(), String> {
        self.started.push((actor_id, generation, start));
        Ok(())
    }
    fn terminate(&mut self, actor_id: u32) {
        self.terminated.push(actor_id);
    }
    fn kill(&mut self, actor_id: u32) {
        self.killed.push(actor_id);
    }
}

#[derive(Default)]
struct FakeRemote {
    assigned: Vec<(String, Assignment)>,
    launches: Vec<(String, u32)>,
    refuse_launch: bool,
}

impl FakeRemote {
    fn last(&self, host: &str) -> Assignment {
        self.assigned.iter().rev().find(|(h, _)| h == host).map(|(_, a)| a.clone()).expect("an assignment was sent")
    }
}

impl Remote for FakeRemote {
    fn assign(&mut self, host: &str, assignment: &Assignment) {
        self.assigned.push((host.to_owned(), assignment.clone()));
    }
    fn launch(&mut self, host: &str, launch: u32) -> Result<(), String> {
        if self.refuse_launch {
            return Err("no such file".to_owned());
        }
        self.launches.push((host.to_owned(), launch));
        Ok(())
    }
}

const SECOND: Duration = Duration::from_secs(1);

/// Actors 0 (here), 1 and 2 (on host b); a host timeout of 30 s.
fn settings() -> Settings {
    Settings {
        homes: vec![None, Some("b".into()), Some("b".into())],
        hosts: vec!["b".into()],
        generations: vec![0, 0, 0],
        resume: false,
        host_timeout: Duration::from_secs(30),
        fall_back: false,
    }
}

type TestFleet = Fleet<FakeLocal, FakeRemote>;

fn fleet(t: Instant) -> TestFleet {
    Fleet::start(settings(), FakeLocal::default(), FakeRemote::default(), t).unwrap()
}

fn report(actor_id: u32, generation: u32, status: ActorStatus) -> ActorReport {
    ActorReport { actor_id, generation, pid: 1000 + actor_id, status }
}

fn state(launch: u32, actors: Vec<ActorReport>) -> AgentState {
    AgentState { host: "b".into(), launch, actors }
}

fn run(actor_id: u32, generation: u32, start: StartKind) -> Wanted {
    Wanted::Run { actor_id, generation, start }
}

fn shown(fleet: &mut TestFleet) -> Vec<String> {
    fleet.take_notes().into_iter().filter(|n| n.show).map(|n| n.line).collect()
}

/// The fleet after b joined and reported its two actors running.
fn joined(t: Instant) -> TestFleet {
    let mut f = fleet(t);
    f.agent_state(&state(1, vec![]), t).unwrap();
    f.agent_state(&state(1, vec![report(1, 0, ActorStatus::Running), report(2, 0, ActorStatus::Running)]), t).unwrap();
    f.take_notes();
    f.take_started();
    f
}

#[test]
fn the_start_runs_local_actors_and_launches_the_agents_and_remote_actors_wait() {
    let t = Instant::now();
    let mut f = fleet(t);
    assert_eq!(f.local().started, [(0, 0, StartKind::Fresh)]);
    assert_eq!(f.remote().launches, [("b".to_owned(), 1)]);
    assert_eq!(f.remote().last("b"), Assignment { launch: 1, actors: vec![] }, "nothing before b joins");
    assert_eq!(f.beating(), [0]);
    assert_eq!(f.describe(1), "actor 1 waits for b to join");
    let resumed = Fleet::start(
        Settings { resume: true, generations: vec![3, 1, 2], ..settings() },
        FakeLocal::default(),
        FakeRemote::default(),
        t,
    );
    assert_eq!(resumed.unwrap().local().started, [(0, 3, StartKind::Joining)]);
}

#[test]
fn a_joining_agent_is_assigned_its_actors_and_they_beat_once_reported_running() {
    let t = Instant::now();
    let mut f = fleet(t);
    f.agent_state(&state(1, vec![]), t).unwrap();
    let expected = vec![run(1, 0, StartKind::Fresh), run(2, 0, StartKind::Fresh)];
    assert_eq!(f.remote().last("b"), Assignment { launch: 1, actors: expected });
    assert_eq!(f.beating(), [0], "not reported running yet");
    f.agent_state(&state(1, vec![report(1, 0, ActorStatus::Running), report(2, 0, ActorStatus::Running)]), t).unwrap();
    assert_eq!(f.beating(), [0, 1, 2]);
    assert_eq!(f.describe(2), "actor 2 (generation 0) runs on b");
}

#[test]
fn assignments_are_sent_again_every_second() {
    let t = Instant::now();
    let mut f = joined(t);
    let sent = f.remote().assigned.len();
    f.tick(t + SECOND / 2).unwrap();
    assert_eq!(f.remote().assigned.len(), sent);
    f.tick(t + SECOND).unwrap();
    assert_eq!(f.remote().assigned.len(), sent + 1);
}

#[test]
fn a_remote_actor_that_failed_is_restarted_once_on_its_host_whatever_the_repeats() {
    let t = Instant::now();
    let mut f = joined(t);
    let failed = state(
        1,
        vec![report(1, 0, ActorStatus::Exited { code: None, signal: Some(9) }), report(2, 0, ActorStatus::Running)],
    );
    for _ in 0..3 {
        f.agent_state(&failed, t).unwrap();
    }
    assert_eq!(f.restarts(), 1);
    assert_eq!(f.generations(), [0, 1, 0]);
    assert_eq!(f.remote().last("b").actors, [run(1, 1, StartKind::Replacing), run(2, 0, StartKind::Fresh)]);
    assert_eq!(f.take_started(), [1]);
    let lines = shown(&mut f);
    assert!(
        lines
            .iter()
            .any(|l| l
                .contains("actor 1 (generation 0) on b stopped with signal 9; restarting it there as generation 1")),
        "{lines:?}"
    );
}

#[test]
fn a_remote_actor_that_saw_the_run_end_is_finished() {
    let t = Instant::now();
    let mut f = joined(t);
    f.agent_state(
        &state(
            1,
            vec![report(1, 0, ActorStatus::Exited { code: Some(0), signal: None }), report(2, 0, ActorStatus::Running)],
        ),
        t,
    )
    .unwrap();
    assert_eq!((f.restarts(), f.generations()), (0, vec![0, 0, 0]));
    assert_eq!(f.beating(), [0, 2]);
    assert_eq!(f.describe(1), "actor 1 has finished");
}

/// The stall of issue 33: the link down for 12 s while an actor of b is killed. Its exit,
/// reported when the link is back, restarts it once; the silence and the return are logged.
#[test]
fn an_exit_during_an_outage_is_seen_when_the_link_is_back() {
    let t = Instant::now();
    let mut f = joined(t);
    for s in 1..=12 {
        f.tick(t + s * SECOND).unwrap();
    }
    assert_eq!(shown(&mut f), ["no word from b for 5 s"]);
    let back = t + 13 * SECOND;
    f.agent_state(
        &state(
            1,
            vec![report(1, 0, ActorStatus::Exited { code: None, signal: Some(9) }), report(2, 0, ActorStatus::Running)],
        ),
        back,
    )
    .unwrap();
    let lines = shown(&mut f);
    assert!(lines[0] == "b is back after 13 s without word", "{lines:?}");
    assert_eq!(f.restarts(), 1);
    assert_eq!(f.remote().last("b").actors[0], run(1, 1, StartKind::Replacing));
}

#[test]
fn a_lost_host_has_its_actors_run_here_and_they_move_back_when_it_returns() {
    let t = Instant::now();
    let mut f = joined(t);
    f.tick(t + 29 * SECOND).unwrap();
    assert!(f.local().started.len() == 1);
    f.tick(t + 30 * SECOND).unwrap();
    // Both ran on b: here they are their next generations.
    assert_eq!(f.local().started[1..], [(1, 1, StartKind::Replacing), (2, 1, StartKind::Replacing)]);
    assert_eq!(f.restarts(), 2);
    assert!(
        shown(&mut f).iter().any(|l| l == "b is lost (no word for 30 s): its actors run on this host until it is back")
    );
    assert_eq!(f.remote().last("b").actors, [], "b is to stop what it still runs");
    // b is back: the actors stop here, and each moves home when it has exited.
    let back = t + 40 * SECOND;
    f.agent_state(&state(1, vec![report(1, 0, ActorStatus::Running), report(2, 0, ActorStatus::Running)]), back)
        .unwrap();
    assert_eq!(f.local().terminated, [1, 2]);
    assert!(shown(&mut f).iter().any(|l| l == "b is back: its actors move back to it"));
    f.local_exited(1, 1, ActorStatus::Exited { code: Some(0), signal: None }, back).unwrap();
    assert_eq!(f.remote().last("b").actors, [run(1, 2, StartKind::Replacing)]);
    assert_eq!(f.describe(2), "actor 2 (generation 1) moves home");
}

#[test]
fn a_host_that_never_joins_within_the_timeout_has_its_actors_start_here_fresh() {
    let t = Instant::now();
    let mut f = fleet(t);
    f.tick(t + 30 * SECOND).unwrap();
    assert_eq!(f.local().started, [(0, 0, StartKind::Fresh), (1, 0, StartKind::Fresh), (2, 0, StartKind::Fresh)]);
    assert_eq!(f.restarts(), 0, "nothing ran before");
}

#[test]
fn a_hung_remote_actor_is_killed_through_its_agent_and_restarted_once_the_kill_is_confirmed() {
    let t = Instant::now();
    let mut f = joined(t);
    f.hung(2, t);
    assert_eq!(f.remote().last("b").actors[1], Wanted::Stop { actor_id: 2, generation: 0 });
    assert!(shown(&mut f).iter().any(|l| l == "actor 2 on b is hung: its agent is asked to kill it"));
    assert_eq!(f.describe(2), "actor 2 (generation 0) is being killed on b");
    f.agent_state(&state(1, vec![report(1, 0, ActorStatus::Running), report(2, 0, ActorStatus::Stopping)]), t).unwrap();
    assert_eq!(f.restarts(), 0);
    assert_eq!(f.beating(), [0, 1]);
    // A hung actor terminated cleanly exits 0: still a kill, not a finish.
    f.agent_state(
        &state(
            1,
            vec![report(1, 0, ActorStatus::Running), report(2, 0, ActorStatus::Exited { code: Some(0), signal: None })],
        ),
        t,
    )
    .unwrap();
    assert_eq!(f.restarts(), 1);
    assert_eq!(f.remote().last("b").actors[1], run(2, 1, StartKind::Replacing));
    assert!(shown(&mut f).iter().any(|l| l.contains("(the kill of the hung actor is confirmed)")));
}

#[test]
fn a_local_actor_is_killed_when_hung_and_restarted_when_it_fails_and_finishes_on_exit_0() {
    let t = Instant::now();
    let mut f = joined(t);
    f.hung(0, t);
    assert_eq!(f.local().killed, [0]);
    f.local_exited(0, 0, ActorStatus::Exited { code: None, signal: Some(9) }, t).unwrap();
    assert_eq!(f.local().started.last(), Some(&(0, 1, StartKind::Replacing)));
    // An exit of a generation already replaced changes nothing.
    f.local_exited(0, 0, ActorStatus::Exited { code: Some(1), signal: None }, t).unwrap();
    assert_eq!(f.restarts(), 1);
    f.local_exited(0, 1, ActorStatus::Exited { code: Some(0), signal: None }, t).unwrap();
    assert_eq!(f.beating(), [1, 2]);
}

#[test]
fn a_launch_that_fails_at_once_is_reported_and_stops_the_run_without_host_timeout() {
    let t = Instant::now();
    let mut f = fleet(t);
    f.launch_ended("b", 1, "exit status 1", "ssh: connect to host b port 22: No route to host", t);
    let lines = shown(&mut f);
    assert_eq!(
        lines,
        ["the agent of b did not join: its launch command ended with exit status 1; its log ends: ssh: connect to \
          host b port 22: No route to host; launching it again in 2 s"]
    );
    let error = f.tick(t).unwrap_err();
    assert_eq!(error, FleetError::EveryLaunchFailed("b".into()));
    assert!(error.to_string().contains("give --host-timeout to run their actors on this host"));
}

#[test]
fn with_host_timeout_a_failing_launch_is_retried_with_backoff_and_its_actors_run_here() {
    let t = Instant::now();
    let mut f =
        Fleet::start(Settings { fall_back: true, ..settings() }, FakeLocal::default(), FakeRemote::default(), t)
            .unwrap();
    f.launch_ended("b", 1, "exit status 255", "", t);
    f.tick(t + SECOND).unwrap();
    assert_eq!(f.remote().launches.len(), 1, "not before 2 s");
    f.tick(t + 2 * SECOND).unwrap();
    assert_eq!(f.remote().launches.last(), Some(&("b".to_owned(), 2)));
    f.launch_ended("b", 2, "exit status 255", "", t + 2 * SECOND);
    f.tick(t + 5 * SECOND).unwrap();
    assert_eq!(f.remote().launches.len(), 2, "the second wait is 4 s");
    f.tick(t + 6 * SECOND).unwrap();
    assert_eq!(f.remote().launches.len(), 3);
    // The launch of a moment ago restarted the host's clock, but its first launch was at t.
    f.tick(t + 36 * SECOND).unwrap();
    assert_eq!(f.local().started.len(), 3, "b is lost: its actors run here");
    // A launch command that cannot even be started counts as a failed launch.
    f.remote().refuse_launch = true;
    f.launch_ended("b", 3, "exit status 255", "", t + 36 * SECOND);
    f.tick(t + 60 * SECOND).unwrap();
    assert!(shown(&mut f).iter().any(|l| l.contains("its launch command could not be started: no such file")));
}

/// The ssh blip of issue 33: ssh ends after the link is back, taking the agent with it. The
/// agent is launched again and its actors run there again, as their next generations.
#[test]
fn an_agent_whose_launch_ended_after_it_joined_is_launched_again() {
    let t = Instant::now();
    let mut f = joined(t);
    f.launch_ended("b", 1, "exit status 255", "", t);
    assert!(
        shown(&mut f)
            .iter()
            .any(|l| l == "the launch command of b's agent ended with exit status 255; launching it again in 2 s")
    );
    f.tick(t + 2 * SECOND).unwrap();
    assert_eq!(f.remote().launches.last(), Some(&("b".to_owned(), 2)));
    assert_eq!(
        f.remote().last("b"),
        Assignment { launch: 2, actors: vec![run(1, 1, StartKind::Replacing), run(2, 1, StartKind::Replacing)] }
    );
    // The agent of launch 1 (its process survived the cut) reports in: it is not the host's.
    f.agent_state(&state(1, vec![report(1, 0, ActorStatus::Running)]), t + 3 * SECOND).unwrap();
    assert_eq!(f.beating(), [0]);
    f.agent_state(
        &state(2, vec![report(1, 1, ActorStatus::Running), report(2, 1, ActorStatus::Running)]),
        t + 4 * SECOND,
    )
    .unwrap();
    assert!(shown(&mut f).iter().any(|l| l == "the agent of b joined (launch 2)"));
    assert_eq!(f.beating(), [0, 1, 2]);
    assert_eq!(f.restarts(), 2);
    // A stale end of launch 1 changes nothing.
    f.launch_ended("b", 1, "exit status 0", "", t + 5 * SECOND);
    assert_eq!(f.remote().launches.len(), 2);
}

#[test]
fn the_end_assigns_every_host_nothing_and_a_state_of_an_unknown_host_is_noted() {
    let t = Instant::now();
    let mut f = joined(t);
    f.assign_nothing();
    assert_eq!(f.remote().last("b"), Assignment { launch: 1, actors: vec![] });
    f.agent_state(&AgentState { host: "z".into(), launch: 1, actors: vec![] }, t).unwrap();
    assert!(f.take_notes().iter().any(|n| n.line.contains("\"z\", which is not one of the run's")));
}

#[test]
fn an_actor_that_fails_soon_after_every_start_stops_the_run_after_five_in_a_row() {
    let t = Instant::now();
    let mut f = joined(t);
    // A generation that lived long resets the count: 4 quick failures, a long life, 4 more.
    let mut now = t;
    for generation in 0..4 {
        now += SECOND;
        f.local_exited(0, generation, ActorStatus::Exited { code: Some(1), signal: None }, now).unwrap();
    }
    now += SHORT_LIFE;
    f.local_exited(0, 4, ActorStatus::Exited { code: Some(1), signal: None }, now).unwrap();
    for generation in 5..9 {
        now += SECOND;
        f.local_exited(0, generation, ActorStatus::Exited { code: Some(1), signal: None }, now).unwrap();
    }
    assert_eq!(f.restarts(), 9);
    now += SECOND;
    let error = f.local_exited(0, 9, ActorStatus::Exited { code: Some(1), signal: None }, now).unwrap_err();
    assert_eq!(
        error,
        FleetError::CrashLoop { actor_id: 0, generation: 9, host: None, failures: 5, how: "exit code 1".into() }
    );
    assert!(error.to_string().contains("failed 5 times in a row, each within 30 s"), "{error}");
    // The same for a remote actor, told through its agent's states.
    let mut f = joined(t);
    let mut now = t;
    for generation in 0..5 {
        now += SECOND;
        let failed = state(1, vec![report(1, generation, ActorStatus::Exited { code: Some(2), signal: None })]);
        let outcome = f.agent_state(&failed, now);
        if generation < 4 {
            outcome.unwrap();
        } else {
            let error = outcome.unwrap_err();
            assert!(matches!(&error, FleetError::CrashLoop { actor_id: 1, host: Some(h), .. } if h == "b"), "{error}");
            assert!(error.to_string().contains("generation 4 on b: exit code 2"), "{error}");
        }
    }
}
