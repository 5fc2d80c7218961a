//! Progress, control, heartbeats, the env-spec handshake, events, and the
//! isolation of runs.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::transitions::{DIMS, parts, transition};
use super::{PATIENCE, TestRun, watchdog};
use crate::{
    Command, Control, ControlPublisher, ControlSubscriber, EnvSpec, EnvSpecPublisher, EnvSpecSubscriber, EnvSpecWire,
    HandshakeError, Heartbeat, HeartbeatPublisher, HeartbeatSubscriber, Incoming, LatestPublisher, OpenError,
    PROTOCOL_VERSION, PayloadError, Progress, ProgressListener, ProgressNotifier, ProgressPublisher,
    ProgressSubscriber, ReceiveError, Role, RunState, TransitionPublisher, TransitionSubscriber, WaitError,
};
use protocol::testing::halfcheetah;

fn progress(updates: u64) -> Progress {
    Progress {
        updates,
        policy_version: updates / 2,
        transitions_received: updates * 3,
        env_steps_allowed: updates * 3 + 100,
        random_steps: 25_000,
        ..Progress::new(RunState::Running)
    }
}

#[test]
fn progress_and_control_round_trip_between_threads() {
    watchdog(|| {
        let run = TestRun::new("prog");
        let done = AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                let learner = run.node(Role::Learner, 0);
                let publisher = ProgressPublisher::open(&learner).unwrap();
                let notifier = ProgressNotifier::open(&learner).unwrap();
                publisher.publish(&progress(7)).unwrap();
                while !done.load(Ordering::Acquire) {
                    publisher.refresh().unwrap();
                    notifier.notify().unwrap();
                    std::thread::sleep(Duration::from_millis(1));
                }
            });
            s.spawn(|| {
                let launcher = run.node(Role::Launcher, 0);
                let publisher = ControlPublisher::open(&launcher).unwrap();
                publisher.publish(&Control::new(Command::Start)).unwrap();
                publisher.publish(&Control::new(Command::Stop)).unwrap();
                while !done.load(Ordering::Acquire) {
                    publisher.refresh().unwrap();
                    std::thread::sleep(Duration::from_millis(1));
                }
            });
            let actor = run.node(Role::Actor, 3);
            let listener = ProgressListener::open(&actor).unwrap();
            let mut progress_in = ProgressSubscriber::open(&actor).unwrap();
            let mut control_in = ControlSubscriber::open(&actor).unwrap();
            let got = loop {
                if let Some(p) = progress_in.latest().unwrap() {
                    break p;
                }
                listener.wait(PATIENCE).unwrap();
            };
            assert_eq!(got, progress(7));
            assert_eq!(got.run_state(), Some(RunState::Running));
            let control = control_in.wait_for_value(PATIENCE).unwrap();
            assert_eq!(control.command(), Some(Command::Stop));
            assert_eq!(control_in.latest().unwrap(), Some(control), "the newest value stays available");
            done.store(true, Ordering::Release);
        });
    });
}

#[test]
fn progress_from_another_protocol_version_is_refused_naming_both() {
    watchdog(|| {
        let run = TestRun::new("pver");
        let learner = run.node(Role::Learner, 0);
        let actor = run.node(Role::Actor, 0);
        let publisher = ProgressPublisher::open(&learner).unwrap();
        let mut subscriber = ProgressSubscriber::open(&actor).unwrap();
        publisher.publish(&Progress { protocol_version: PROTOCOL_VERSION + 1, ..progress(1) }).unwrap();
        let err = subscriber.latest().unwrap_err();
        let ReceiveError::Invalid { error, .. } = &err else { panic!("{err}") };
        assert_eq!(
            *error,
            PayloadError::ProtocolVersion { what: "progress", ours: PROTOCOL_VERSION, theirs: PROTOCOL_VERSION + 1 }
        );
        let message = err.to_string();
        assert!(message.contains(&format!("version {PROTOCOL_VERSION},")), "{message}");
        assert!(message.contains(&format!("version {}", PROTOCOL_VERSION + 1)), "{message}");
        publisher.publish(&Progress { state: 9, ..progress(2) }).unwrap();
        assert!(matches!(
            subscriber.changed(),
            Err(ReceiveError::Invalid { error: PayloadError::UnknownCode { field: "state", value: 9, .. }, .. })
        ));
        publisher.publish(&progress(3)).unwrap();
        assert_eq!(subscriber.changed().unwrap(), Some(progress(3)));
        assert_eq!(subscriber.changed().unwrap(), None);
    });
}

#[test]
fn only_the_owner_role_publishes_newest_wins_records() {
    watchdog(|| {
        let run = TestRun::new("owner");
        let actor = run.node(Role::Actor, 0);
        assert!(matches!(ProgressPublisher::open(&actor), Err(OpenError::Role { .. })));
        assert!(matches!(ControlPublisher::open(&actor), Err(OpenError::Role { .. })));
    });
}

#[test]
fn heartbeats_of_several_senders_reach_the_launcher() {
    watchdog(|| {
        let run = TestRun::new("hb");
        let launcher = run.node(Role::Launcher, 0);
        let mut subscriber = HeartbeatSubscriber::open(&launcher).unwrap();
        let senders = [(Role::Learner, 0), (Role::Actor, 1), (Role::EvalActor, 0)];
        let received = AtomicBool::new(false);
        let mut beats = Vec::new();
        std::thread::scope(|s| {
            for (role, id) in senders {
                let (run, received) = (&run, &received);
                s.spawn(move || {
                    let node = run.node(role, id);
                    let mut publisher = HeartbeatPublisher::open(&node, 2).unwrap();
                    for _ in 0..3 {
                        publisher.beat().unwrap();
                    }
                    while !received.load(Ordering::Acquire) {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                });
            }
            while beats.len() < 9 {
                match subscriber.receive().unwrap() {
                    Some(beat) => beats.push(beat),
                    None => std::thread::sleep(Duration::from_millis(1)),
                }
            }
            received.store(true, Ordering::Release);
        });
        beats.sort_by_key(|b| (b.role, b.id, b.counter));
        let expected: Vec<Heartbeat> = senders
            .iter()
            .flat_map(|&(role, id)| (1..=3).map(move |counter| Heartbeat::new(role, id, 2, counter)))
            .collect();
        assert_eq!(beats, expected);
        assert!(beats.iter().all(|b| b.pid == std::process::id()));
    });
}

#[test]
fn the_handshake_accepts_equal_specs_and_lists_every_difference() {
    watchdog(|| {
        let run = TestRun::new("hs");
        let learner = run.node(Role::Learner, 0);
        let publisher = EnvSpecPublisher::open(&learner, &halfcheetah()).unwrap();
        let served = AtomicBool::new(false);
        std::thread::scope(|s| {
            let (served, run) = (&served, &run);
            let actor = s.spawn(move || {
                let node = run.node(Role::Actor, 0);
                let mut subscriber = EnvSpecSubscriber::open(&node).unwrap();
                let result = subscriber.handshake(&halfcheetah(), PATIENCE);
                served.store(true, Ordering::Release);
                result
            });
            while !served.load(Ordering::Acquire) {
                publisher.refresh().unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
            assert_eq!(actor.join().unwrap().unwrap(), halfcheetah());
        });

        let eval = run.node(Role::EvalActor, 0);
        let mut subscriber = EnvSpecSubscriber::open(&eval).unwrap();
        publisher.refresh().unwrap();
        let ours = EnvSpec { noisy_dim: 340, task: "Hopper-v3".into(), ..halfcheetah() };
        let err = subscriber.handshake(&ours, PATIENCE).unwrap_err();
        let HandshakeError::Mismatch { role, differences } = &err else { panic!("{err}") };
        assert_eq!(*role, Role::EvalActor);
        assert_eq!(differences.iter().map(|d| d.field).collect::<Vec<_>>(), ["task", "noisy_dim"]);
        let message = err.to_string();
        assert!(message.contains(r#"task: learner "HalfCheetah-v3", eval_actor "Hopper-v3""#), "{message}");
        assert!(message.contains("noisy_dim: learner 170, eval_actor 340"), "{message}");
    });
}

#[test]
fn the_handshake_refuses_another_protocol_version_naming_both() {
    watchdog(|| {
        let run = TestRun::new("hsver");
        let learner = run.node(Role::Learner, 0);
        let actor = run.node(Role::Actor, 0);
        let publisher = LatestPublisher::<EnvSpecWire>::open(&learner).unwrap();
        let mut subscriber = EnvSpecSubscriber::open(&actor).unwrap();
        let wire = EnvSpecWire { protocol_version: PROTOCOL_VERSION + 3, ..halfcheetah().to_wire().unwrap() };
        publisher.publish(&wire).unwrap();
        let err = subscriber.handshake(&halfcheetah(), PATIENCE).unwrap_err();
        assert_eq!(
            err,
            HandshakeError::ProtocolVersion {
                learner: PROTOCOL_VERSION + 3,
                ours: PROTOCOL_VERSION,
                role: Role::Actor
            }
        );
        let message = err.to_string();
        assert!(message.contains(&format!("learner speaks version {}", PROTOCOL_VERSION + 3)), "{message}");
        assert!(message.contains(&format!("actor version {PROTOCOL_VERSION}")), "{message}");
    });
}

#[test]
fn waits_time_out_instead_of_hanging() {
    watchdog(|| {
        let run = TestRun::new("wait");
        let actor = run.node(Role::Actor, 0);
        let listener = ProgressListener::open(&actor).unwrap();
        assert!(!listener.wait(Duration::from_millis(20)).unwrap());
        assert!(!listener.try_take().unwrap());
        let learner = run.node(Role::Learner, 0);
        let notifier = ProgressNotifier::open(&learner).unwrap();
        notifier.notify().unwrap();
        notifier.notify().unwrap();
        assert!(listener.wait(PATIENCE).unwrap());
        assert!(!listener.try_take().unwrap(), "notifications collapse");
        let mut subscriber = EnvSpecSubscriber::open(&actor).unwrap();
        assert!(matches!(
            subscriber.handshake(&halfcheetah(), Duration::from_millis(20)),
            Err(HandshakeError::Wait(WaitError::Timeout { .. }))
        ));
        let publisher = TransitionPublisher::open(&actor, DIMS, 0).unwrap();
        assert!(matches!(publisher.wait_for_subscriber(Duration::from_millis(20)), Err(WaitError::Timeout { .. })));
    });
}

#[test]
fn two_runs_in_one_process_do_not_see_each_other() {
    watchdog(|| {
        let (a, b) = (TestRun::new("iso"), TestRun::new("iso"));
        let (learner_a, learner_b) = (a.node(Role::Learner, 0), b.node(Role::Learner, 0));
        let (actor_a, actor_b) = (a.node(Role::Actor, 0), b.node(Role::Actor, 0));
        let mut in_a = TransitionSubscriber::open(&learner_a, DIMS).unwrap();
        let mut in_b = TransitionSubscriber::open(&learner_b, DIMS).unwrap();
        let out_a = TransitionPublisher::open(&actor_a, DIMS, 0).unwrap();
        let out_b = TransitionPublisher::open(&actor_b, DIMS, 0).unwrap();
        out_a.wait_for_subscriber(PATIENCE).unwrap();
        out_b.wait_for_subscriber(PATIENCE).unwrap();
        let progress_a = ProgressPublisher::open(&learner_a).unwrap();
        let mut progress_in_b = ProgressSubscriber::open(&actor_b).unwrap();

        let p = parts(5);
        out_a.send(&transition(5, &p)).unwrap();
        progress_a.publish(&progress(1)).unwrap();
        let received = loop {
            match in_a.receive().unwrap() {
                Some(Incoming::Transition(sample)) => break sample.view().env_step(),
                Some(Incoming::Rejected(r)) => panic!("{}", r.error),
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        };
        assert_eq!(received, 5);
        std::thread::sleep(Duration::from_millis(50));
        assert!(in_b.receive().unwrap().is_none());
        assert_eq!(progress_in_b.latest().unwrap(), None);

        let p = parts(6);
        out_b.send(&transition(6, &p)).unwrap();
        assert!(matches!(in_b.receive().unwrap(), Some(Incoming::Transition(s)) if s.view().env_step() == 6));
        assert!(in_a.receive().unwrap().is_none());
    });
}
