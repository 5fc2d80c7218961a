//! The params channel: round trip, newest-wins, late joiners.

use std::sync::atomic::{AtomicBool, Ordering};

use super::{PATIENCE, TestRun, watchdog};
use crate::{Head, ParamsPublisher, ParamsSnapshot, ParamsSubscriber, Role, SendError, SnapshotLayer};
use protocol::testing::anf_policy;

fn versioned(version: u64) -> ParamsSnapshot {
    ParamsSnapshot { policy_version: version, ..anf_policy(170, 64, 6, Head::TanhGaussian, version) }
}

#[test]
fn params_round_trip_between_threads_and_late_joiners_are_served() {
    watchdog(|| {
        let run = TestRun::new("params");
        let snapshot = versioned(4);
        let received = AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                let node = run.node(Role::Learner, 0);
                let publisher = ParamsPublisher::open(&node, snapshot.encoded_len()).unwrap();
                publisher.publish(&snapshot).unwrap();
                while !received.load(Ordering::Acquire) {
                    publisher.refresh().unwrap();
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
            });
            let node = run.node(Role::Actor, 1);
            let mut subscriber = ParamsSubscriber::open(&node).unwrap();
            let got = subscriber.wait_for_params(PATIENCE).unwrap();
            received.store(true, Ordering::Release);
            assert_eq!(got, snapshot);
        });
    });
}

#[test]
fn the_newest_params_win() {
    watchdog(|| {
        let run = TestRun::new("newest");
        let learner = run.node(Role::Learner, 0);
        let actor = run.node(Role::Actor, 0);
        let max_words = versioned(1).encoded_len().max(versioned(2).encoded_len()).max(versioned(3).encoded_len());
        let publisher = ParamsPublisher::open(&learner, max_words).unwrap();
        let mut early = ParamsSubscriber::open(&actor).unwrap();
        for version in 1..=3 {
            publisher.publish(&versioned(version)).unwrap();
        }
        assert_eq!(early.receive_latest().unwrap(), Some(versioned(3)));
        assert_eq!(early.receive_latest().unwrap(), None);

        let eval = run.node(Role::EvalActor, 0);
        let mut late = ParamsSubscriber::open(&eval).unwrap();
        publisher.refresh().unwrap();
        assert_eq!(late.wait_for_params(PATIENCE).unwrap(), versioned(3));

        let mut too_big = anf_policy(400, 64, 6, Head::TanhGaussian, 9);
        too_big.policy_version = 9;
        assert_eq!(
            publisher.publish(&too_big),
            Err(SendError::TooLarge { words: too_big.encoded_len(), max: max_words })
        );
        let mut invalid = versioned(5);
        invalid.action_scale.clear();
        assert!(matches!(publisher.publish(&invalid), Err(SendError::Params(_))));
    });
}

/// The paper's Humanoid n_f 0.9 ANF-TD3 actor: 3760 inputs, input layer
/// 80 % sparse (192,512 connections), two hidden layers of 256, 17 actions.
fn humanoid_anf_td3() -> ParamsSnapshot {
    let (obs_dim, hidden, actions) = (3760u32, 256u32, 17u32);
    let per_row = 192_512 / hidden;
    let mut row_ptr = vec![0];
    let mut cols = Vec::new();
    for j in 0..hidden {
        cols.extend((0..per_row).map(|c| c * 5 + j % 5));
        row_ptr.push(cols.len() as u32);
    }
    let values = (0..cols.len()).map(|e| (e % 101) as f32 / 100.0 - 0.5).collect();
    let dense = |n_in: u32, n_out: u32| SnapshotLayer::Dense {
        n_in,
        n_out,
        weights: (0..n_in * n_out).map(|e| (e % 37) as f32 / 50.0 - 0.3).collect(),
        bias: vec![0.01; n_out as usize],
    };
    ParamsSnapshot {
        policy_version: 1,
        head: Head::DeterministicTanh,
        obs_dim,
        action_dim: actions,
        action_scale: vec![0.4; actions as usize],
        action_offset: vec![0.0; actions as usize],
        layers: vec![
            SnapshotLayer::Sparse { n_in: obs_dim, n_out: hidden, row_ptr, cols, values, bias: vec![0.0; 256] },
            dense(hidden, hidden),
            dense(hidden, actions),
        ],
    }
}

#[test]
fn humanoid_sized_params_travel_and_fit_the_estimate() {
    watchdog(|| {
        let snapshot = humanoid_anf_td3();
        assert_eq!(snapshot.connections(), 262_400, "the paper's actor parameter count");
        assert_eq!(snapshot.encoded_len(), 455_698);
        let run = TestRun::new("humanoid");
        let learner = run.node(Role::Learner, 0);
        let actor = run.node(Role::Actor, 0);
        let publisher = ParamsPublisher::open(&learner, snapshot.encoded_len()).unwrap();
        let mut subscriber = ParamsSubscriber::open(&actor).unwrap();
        publisher.publish(&snapshot).unwrap();
        assert_eq!(subscriber.wait_for_params(PATIENCE).unwrap(), snapshot);

        let dims = protocol::TransitionDims { original_dim: 376, action_dim: 17 };
        let capacity = crate::Capacity { max_actors: 16, max_eval_actors: 1 };
        let needed = crate::shm_bytes_needed(&capacity, dims, snapshot.encoded_len());
        let payloads = 16 * crate::TRANSITION_BUFFER as u64 * 4 * dims.slice_len() as u64 + 4 * 455_698;
        assert!(needed > payloads, "{needed} <= {payloads}");
    });
}
