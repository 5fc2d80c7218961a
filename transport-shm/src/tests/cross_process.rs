//! Tests across processes: the test binary re-executes itself as an actor.
//!
//! The child runs [`child_process_entry`] (a no-op in a normal test run)
//! selected with `--exact`, told what to do through an environment variable.

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use super::cleanup::files_of;
use super::transitions::{DIMS, assert_is, parts, transition};
use super::{CAPACITY, PATIENCE, TestRun, watchdog};
use crate::{
    EnvSpecPublisher, EnvSpecSubscriber, HeartbeatPublisher, Incoming, ProcessNode, Progress, ProgressPublisher,
    ProgressSubscriber, Role, RunId, RunState, TransitionListener, TransitionNotifier, TransitionPublisher,
    TransitionSubscriber, cleanup_dead_nodes, remove_run_resources,
};
use protocol::testing::halfcheetah;

const CHILD_ENV: &str = "ANF_PROTOCOL_TEST_CHILD";
const TRANSITIONS: u64 = 2000;
const GENERATION: u32 = 5;

pub(crate) fn spawn_child(mode: &str, run: &RunId) -> Child {
    Command::new(std::env::current_exe().expect("the test binary knows its path"))
        .args(["--exact", "tests::cross_process::child_process_entry", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, format!("{mode}:{run}"))
        .stdout(Stdio::null())
        .spawn()
        .expect("the test binary can re-execute itself")
}

/// The child's side; does nothing unless started by [`spawn_child`].
#[test]
fn child_process_entry() {
    let Ok(task) = std::env::var(CHILD_ENV) else { return };
    std::thread::spawn(|| {
        std::thread::sleep(Duration::from_secs(50));
        eprintln!("child: giving up after 50 s");
        std::process::exit(3);
    });
    let (mode, run) = task.split_once(':').expect("mode:run");
    let run = RunId::new(run).unwrap();
    let node = ProcessNode::new(&run, Role::Actor, 1, CAPACITY).unwrap();
    match mode {
        "actor" => run_actor(&node),
        "crash" => {
            let publisher = TransitionPublisher::open(&node, DIMS, 0).unwrap();
            let beat = HeartbeatPublisher::open(&node, 0).unwrap();
            std::mem::forget((node, publisher, beat));
            std::process::exit(0);
        }
        other => panic!("unknown child mode {other}"),
    }
}

fn run_actor(node: &ProcessNode) {
    let mut spec = EnvSpecSubscriber::open(node).unwrap();
    spec.handshake(&halfcheetah(), PATIENCE).unwrap();
    let publisher = TransitionPublisher::open(node, DIMS, GENERATION).unwrap();
    let notifier = TransitionNotifier::open(node).unwrap();
    let mut progress = ProgressSubscriber::open(node).unwrap();
    publisher.wait_for_subscriber(PATIENCE).unwrap();
    for k in 0..TRANSITIONS {
        let p = parts(k);
        publisher.send(&transition(k, &p)).unwrap();
        notifier.notify().unwrap();
    }
    while progress.latest().unwrap().is_none_or(|p| p.transitions_received < TRANSITIONS) {
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn an_actor_process_streams_transitions_to_the_learner() {
    watchdog(|| {
        let run = TestRun::new("xproc");
        let learner = run.node(Role::Learner, 0);
        let spec = EnvSpecPublisher::open(&learner, &halfcheetah()).unwrap();
        let progress = ProgressPublisher::open(&learner).unwrap();
        let listener = TransitionListener::open(&learner).unwrap();
        let mut subscriber = TransitionSubscriber::open(&learner, DIMS).unwrap();
        let mut child = spawn_child("actor", &run.id);
        let mut next = 0;
        let status = loop {
            spec.refresh().unwrap();
            while let Some(incoming) = subscriber.receive().unwrap() {
                match incoming {
                    Incoming::Transition(sample) => assert_is(&sample.view(), next, 1, GENERATION),
                    Incoming::Rejected(r) => panic!("valid transition rejected: {}", r.error),
                }
                next += 1;
            }
            progress.publish(&Progress { transitions_received: next, ..Progress::new(RunState::Running) }).unwrap();
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            listener.wait(Duration::from_millis(10)).unwrap();
        };
        assert!(status.success(), "the actor process failed");
        assert_eq!((next, subscriber.rejected()), (TRANSITIONS, 0));
    });
}

#[test]
fn a_crashed_process_is_cleaned_up() {
    watchdog(|| {
        let run = TestRun::new("crash");
        let status = spawn_child("crash", &run.id).wait().unwrap();
        assert!(status.success());
        assert!(!files_of(&run.id).is_empty(), "the crash left files behind");
        let report = cleanup_dead_nodes(&run.id).unwrap();
        // Cleaned here, or by another test's node of this run being created at the same moment.
        assert!(report.cleaned <= 1 && report.failed == 0, "{report:?}");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while cleanup_dead_nodes(&run.id).unwrap() != Default::default() {
            assert!(std::time::Instant::now() < deadline, "the dead node is never cleaned up");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        remove_run_resources(&run.id).unwrap();
        assert_eq!(files_of(&run.id), Vec::<String>::new());
    });
}
