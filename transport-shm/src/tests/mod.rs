//! Tests against real iceoryx2 services. Every test uses its own run id, so
//! tests running in parallel (and leftovers of earlier runs) never meet, and
//! runs its body under a watchdog so that a hang fails instead of hanging.

mod channels;
mod cleanup;
mod cross_process;
mod params;
mod transitions;

use core::time::Duration;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;

use crate::{Capacity, ProcessNode, Role, RunId, remove_run_resources};

/// Generous bound for anything a test waits for.
pub(crate) const PATIENCE: Duration = Duration::from_secs(20);

/// The capacity used by tests unless they test capacity.
pub(crate) const CAPACITY: Capacity = Capacity { max_actors: 4, max_eval_actors: 1 };

/// Runs `body` on its own thread and fails the test if it has not finished
/// after 60 s; panics of the body are passed on.
pub(crate) fn watchdog(body: impl FnOnce() + Send + 'static) {
    let (done, finished) = mpsc::channel();
    let handle = std::thread::spawn(move || {
        body();
        done.send(()).expect("the watchdog outlives the body");
    });
    match finished.recv_timeout(Duration::from_secs(60)) {
        Ok(()) => handle.join().expect("the body finished"),
        Err(mpsc::RecvTimeoutError::Disconnected) => match handle.join() {
            Err(panic) => std::panic::resume_unwind(panic),
            Ok(()) => unreachable!("the body finished without reporting"),
        },
        Err(mpsc::RecvTimeoutError::Timeout) => panic!("test body still running after 60 s: it hangs"),
    }
}

/// A run id unique to this test process and call; its resources are removed
/// when it is dropped, so declare it before the nodes of the test.
pub(crate) struct TestRun {
    pub(crate) id: RunId,
}

impl TestRun {
    pub(crate) fn new(tag: &str) -> Self {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        Self { id: RunId::new(&format!("t{}-{tag}-{n}", std::process::id())).expect("test run ids are valid") }
    }

    pub(crate) fn node(&self, role: Role, id: u32) -> ProcessNode {
        ProcessNode::new(&self.id, role, id, CAPACITY).expect("test nodes open")
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        let removed = remove_run_resources(&self.id);
        if !std::thread::panicking() {
            removed.expect("a finished test leaves nothing alive");
        }
    }
}

#[test]
fn endpoints_can_move_between_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<ProcessNode>();
    assert_send::<crate::TransitionPublisher>();
    assert_send::<crate::TransitionSubscriber>();
    assert_send::<crate::ParamsPublisher>();
    assert_send::<crate::ParamsSubscriber>();
    assert_send::<crate::ProgressPublisher>();
    assert_send::<crate::ProgressSubscriber>();
    assert_send::<crate::ControlSubscriber>();
    assert_send::<crate::HeartbeatPublisher>();
    assert_send::<crate::HeartbeatSubscriber>();
    assert_send::<crate::TransitionListener>();
    assert_send::<crate::ProgressNotifier>();
    assert_send::<crate::EnvSpecSubscriber>();
}
