//! The transition channel: round trip, rejection of garbage, delivery
//! accounting and backpressure.

use super::{PATIENCE, TestRun, watchdog};
use crate::{
    Incoming, OpenError, PROTOCOL_VERSION, Role, SendError, TRANSITION_BUFFER, Transition, TransitionDims,
    TransitionError, TransitionListener, TransitionNotifier, TransitionPublisher, TransitionSubscriber, TransitionView,
    WireNoiseKey,
};
use protocol::wire::TransitionHeader;

pub(crate) const DIMS: TransitionDims = TransitionDims { original_dim: 17, action_dim: 6 };

/// Deterministic parts of transition `k`.
pub(crate) struct Parts {
    pub(crate) obs: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    pub(crate) action: Vec<f32>,
}

pub(crate) fn parts(k: u64) -> Parts {
    let d = DIMS.original_dim as usize;
    Parts {
        obs: (0..d).map(|i| k as f32 + i as f32 / 100.0).collect(),
        next_obs: (0..d).map(|i| -(k as f32) - i as f32 / 100.0).collect(),
        action: (0..DIMS.action_dim as usize).map(|i| (k % 7) as f32 / 10.0 - i as f32 / 20.0).collect(),
    }
}

pub(crate) fn transition(k: u64, p: &Parts) -> Transition<'_> {
    Transition {
        env_step: k,
        policy_version: k / 10,
        obs_key: WireNoiseKey::new(11, k, (k % 3) as u32),
        next_obs_key: WireNoiseKey::new(11, k + 1, (k % 3) as u32),
        reward: k as f32 * 0.5,
        terminated: k.is_multiple_of(5),
        truncated: k.is_multiple_of(7),
        obs: &p.obs,
        next_obs: &p.next_obs,
        action: &p.action,
    }
}

/// Checks that `view` is transition `k` of actor `actor` in `generation`.
pub(crate) fn assert_is(view: &TransitionView<'_>, k: u64, actor: u32, generation: u32) {
    let p = parts(k);
    assert_eq!(view.actor_id(), actor);
    assert_eq!(view.actor_generation(), generation);
    assert_eq!(view.env_step(), k);
    assert_eq!(view.policy_version(), k / 10);
    assert_eq!(view.obs_key(), WireNoiseKey::new(11, k, (k % 3) as u32));
    assert_eq!(view.next_obs_key(), WireNoiseKey::new(11, k + 1, (k % 3) as u32));
    assert_eq!(view.reward(), k as f32 * 0.5);
    assert_eq!(view.terminated(), k.is_multiple_of(5));
    assert_eq!(view.truncated(), k.is_multiple_of(7));
    assert_eq!(view.obs(), p.obs);
    assert_eq!(view.next_obs(), p.next_obs);
    assert_eq!(view.action(), p.action);
}

/// Receives `n` valid transitions, waiting on `listener` in between.
pub(crate) fn receive_n(
    subscriber: &mut TransitionSubscriber,
    listener: &TransitionListener,
    n: u64,
    mut check: impl FnMut(&TransitionView<'_>),
) {
    let mut got = 0;
    while got < n {
        match subscriber.receive().unwrap() {
            Some(Incoming::Transition(sample)) => {
                check(&sample.view());
                got += 1;
            }
            Some(Incoming::Rejected(r)) => panic!("valid transition rejected: {}", r.error),
            None => {
                listener.wait(PATIENCE).unwrap();
            }
        }
    }
}

#[test]
fn transitions_round_trip_between_threads() {
    watchdog(|| {
        let run = TestRun::new("tr");
        const N: u64 = 500;
        let received = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                let node = run.node(Role::Actor, 2);
                let publisher = TransitionPublisher::open(&node, DIMS, 3).unwrap();
                let notifier = TransitionNotifier::open(&node).unwrap();
                publisher.wait_for_subscriber(PATIENCE).unwrap();
                for k in 0..N {
                    let p = parts(k);
                    publisher.send(&transition(k, &p)).unwrap();
                    notifier.notify().unwrap();
                }
                while !received.load(std::sync::atomic::Ordering::Acquire) {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
            });
            let node = run.node(Role::Learner, 0);
            let listener = TransitionListener::open(&node).unwrap();
            let mut subscriber = TransitionSubscriber::open(&node, DIMS).unwrap();
            let mut next = 0;
            receive_n(&mut subscriber, &listener, N, |view| {
                assert_is(view, next, 2, 3);
                next += 1;
            });
            received.store(true, std::sync::atomic::Ordering::Release);
            assert_eq!((subscriber.accepted(), subscriber.rejected()), (N, 0));
        });
    });
}

fn valid_header(k: u64) -> TransitionHeader {
    let p = parts(k);
    transition(k, &p).header(0, 0, DIMS, 4).unwrap()
}

#[test]
fn garbage_is_rejected_and_counted_and_the_next_valid_transition_arrives() {
    watchdog(|| {
        let run = TestRun::new("garbage");
        let learner = run.node(Role::Learner, 0);
        let actor = run.node(Role::Actor, 0);
        let mut subscriber = TransitionSubscriber::open(&learner, DIMS).unwrap();
        let publisher = TransitionPublisher::open(&actor, DIMS, 0).unwrap();
        publisher.wait_for_subscriber(PATIENCE).unwrap();

        let len = DIMS.slice_len();
        let fill = |i: usize| i as f32;
        let mut header = valid_header(1);
        publisher.send_raw(header, len - 1, fill).unwrap();
        header.reward = f32::NAN;
        publisher.send_raw(header, len, fill).unwrap();
        header = valid_header(1);
        header.actor_id = 99;
        publisher.send_raw(header, len, fill).unwrap();
        header = valid_header(1);
        header.terminated = 2;
        publisher.send_raw(header, len, fill).unwrap();
        header = valid_header(1);
        header.protocol_version = PROTOCOL_VERSION + 6;
        publisher.send_raw(header, len, fill).unwrap();
        header = valid_header(1);
        header.original_dim = 16;
        publisher.send_raw(header, len - 2, fill).unwrap();
        header = valid_header(1);
        publisher.send_raw(header, len, |i| if i == 20 { f32::INFINITY } else { 0.0 }).unwrap();
        let p = parts(8);
        publisher.send(&transition(8, &p)).unwrap();

        let mut rejections = Vec::new();
        let valid = loop {
            match subscriber.receive().unwrap() {
                Some(Incoming::Rejected(r)) => rejections.push(r.error),
                Some(Incoming::Transition(sample)) => break sample,
                None => std::thread::sleep(std::time::Duration::from_millis(1)),
            }
        };
        assert_is(&valid.view(), 8, 0, 0);
        assert_eq!(
            rejections,
            [
                TransitionError::SliceLength { expected: len, found: len - 1 },
                TransitionError::NonFinite { field: "reward", index: 0 },
                TransitionError::ActorId { actor_id: 99, max_actors: 4 },
                TransitionError::Flag { field: "terminated", value: 2 },
                TransitionError::ProtocolVersion { ours: PROTOCOL_VERSION, theirs: PROTOCOL_VERSION + 6 },
                TransitionError::Dims {
                    expected_original: 17,
                    expected_action: 6,
                    found_original: 16,
                    found_action: 6
                },
                TransitionError::NonFinite { field: "next_obs", index: 3 },
            ]
        );
        let message = rejections[4].to_string();
        assert!(message.contains(&format!("version {}", PROTOCOL_VERSION + 6)), "{message}");
        assert!(message.contains(&format!("version {PROTOCOL_VERSION}")), "{message}");
        assert_eq!((subscriber.accepted(), subscriber.rejected()), (1, 7));
    });
}

#[test]
fn invalid_transitions_are_refused_by_the_sender() {
    watchdog(|| {
        let run = TestRun::new("sendcheck");
        let actor = run.node(Role::Actor, 1);
        let publisher = TransitionPublisher::open(&actor, DIMS, 0).unwrap();
        let mut p = parts(1);
        p.action[2] = f32::NAN;
        assert_eq!(
            publisher.send(&transition(1, &p)),
            Err(SendError::Transition(TransitionError::NonFinite { field: "action", index: 2 }))
        );
        p = parts(1);
        p.obs.pop();
        assert_eq!(
            publisher.send(&transition(1, &p)),
            Err(SendError::Transition(TransitionError::PartLength { field: "obs", expected: 17, found: 16 }))
        );
    });
}

#[test]
fn undelivered_and_backpressured_sends_are_errors_not_silent_loss() {
    watchdog(|| {
        let run = TestRun::new("bp");
        let learner = run.node(Role::Learner, 0);
        let actor = run.node(Role::Actor, 0);
        let publisher = TransitionPublisher::open(&actor, DIMS, 0).unwrap();
        let p = parts(0);
        assert!(matches!(publisher.send(&transition(0, &p)), Err(SendError::NotDelivered { .. })));

        let mut subscriber = TransitionSubscriber::open(&learner, DIMS).unwrap();
        publisher.wait_for_subscriber(PATIENCE).unwrap();
        assert!(subscriber.receive().unwrap().is_none(), "the subscriber connects on its first receive");
        for k in 0..TRANSITION_BUFFER as u64 {
            let p = parts(k);
            publisher.send(&transition(k, &p)).unwrap();
        }
        let p = parts(999);
        assert!(matches!(publisher.send(&transition(999, &p)), Err(SendError::Backpressure { .. })));
        assert!(matches!(subscriber.receive().unwrap(), Some(Incoming::Transition(_))));
        publisher.send(&transition(999, &p)).unwrap();
        let mut last = None;
        while let Some(incoming) = subscriber.receive().unwrap() {
            let Incoming::Transition(sample) = incoming else { panic!("unexpected rejection") };
            last = Some(sample.view().env_step());
        }
        assert_eq!(last, Some(999));
        assert_eq!(subscriber.accepted(), TRANSITION_BUFFER as u64 + 1);
    });
}

#[test]
fn only_actors_send_and_only_the_learner_receives() {
    watchdog(|| {
        let run = TestRun::new("roles");
        let learner = run.node(Role::Learner, 0);
        let eval = run.node(Role::EvalActor, 0);
        assert!(matches!(TransitionPublisher::open(&learner, DIMS, 0), Err(OpenError::Role { .. })));
        assert!(matches!(TransitionPublisher::open(&eval, DIMS, 0), Err(OpenError::Role { .. })));
        assert!(matches!(TransitionSubscriber::open(&eval, DIMS), Err(OpenError::Role { .. })));
        let capacity = super::CAPACITY;
        assert!(matches!(
            crate::ProcessNode::new(&run.id, Role::Actor, capacity.max_actors, capacity),
            Err(OpenError::Role { .. })
        ));
    });
}

#[test]
fn a_process_with_another_capacity_is_refused() {
    watchdog(|| {
        let run = TestRun::new("cap");
        let learner = run.node(Role::Learner, 0);
        let _subscriber = TransitionSubscriber::open(&learner, DIMS).unwrap();
        let bigger = crate::Capacity { max_actors: 16, max_eval_actors: 1 };
        let actor = crate::ProcessNode::new(&run.id, Role::Actor, 9, bigger).unwrap();
        let err = TransitionPublisher::open(&actor, DIMS, 0).unwrap_err();
        assert!(matches!(err, OpenError::Incompatible { .. }), "{err}");
        assert!(err.to_string().contains("another capacity"), "{err}");
    });
}

#[test]
fn transitions_sent_before_the_actor_exits_still_arrive() {
    watchdog(|| {
        let run = TestRun::new("exit");
        let learner = run.node(Role::Learner, 0);
        let mut subscriber = TransitionSubscriber::open(&learner, DIMS).unwrap();
        {
            let actor = run.node(Role::Actor, 0);
            let publisher = TransitionPublisher::open(&actor, DIMS, 0).unwrap();
            publisher.wait_for_subscriber(PATIENCE).unwrap();
            assert!(subscriber.receive().unwrap().is_none(), "the subscriber attaches to the publisher");
            for k in 0..10 {
                let p = parts(k);
                publisher.send(&transition(k, &p)).unwrap();
            }
        }
        let mut got = Vec::new();
        while let Some(incoming) = subscriber.receive().unwrap() {
            let Incoming::Transition(sample) = incoming else { panic!("unexpected rejection") };
            got.push(sample.view().env_step());
        }
        assert_eq!(got, (0..10).collect::<Vec<_>>());
    });
}
