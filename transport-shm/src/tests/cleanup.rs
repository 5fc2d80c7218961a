//! Removal of a run's resources.

use std::path::Path;

use super::transitions::DIMS;
use super::{TestRun, watchdog};
use crate::{
    CleanupError, HeartbeatPublisher, ParamsPublisher, ProgressListener, Role, RunId, TransitionPublisher,
    TransitionSubscriber, remove_run_resources,
};

/// Every file under /dev/shm and /tmp/iceoryx2 that belongs to `run`.
pub(crate) fn files_of(run: &RunId) -> Vec<String> {
    fn walk(dir: &Path, prefix: &str, out: &mut Vec<String>) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(&path, prefix, out);
            } else if entry.file_name().to_string_lossy().starts_with(prefix) {
                out.push(path.display().to_string());
            }
        }
    }
    let mut out = Vec::new();
    let prefix = crate::run::file_prefix(run);
    walk(Path::new("/dev/shm"), &prefix, &mut out);
    walk(Path::new("/tmp/iceoryx2"), &prefix, &mut out);
    out
}

#[test]
fn run_resources_are_removed_only_after_every_process_is_gone() {
    watchdog(|| {
        let run = TestRun::new("rm");
        {
            let learner = run.node(Role::Learner, 0);
            let actor = run.node(Role::Actor, 0);
            let _subscriber = TransitionSubscriber::open(&learner, DIMS).unwrap();
            let _params = ParamsPublisher::open(&learner, 1000).unwrap();
            let _publisher = TransitionPublisher::open(&actor, DIMS, 0).unwrap();
            let _listener = ProgressListener::open(&actor).unwrap();
            let _beat = HeartbeatPublisher::open(&actor, 0).unwrap();
            assert!(!files_of(&run.id).is_empty());
            match remove_run_resources(&run.id) {
                Err(CleanupError::StillRunning { alive: 2, pids, .. }) => {
                    assert_eq!(pids, [std::process::id(); 2]);
                }
                other => panic!("{other:?}"),
            }
        }
        remove_run_resources(&run.id).unwrap();
        assert_eq!(files_of(&run.id), Vec::<String>::new());
    });
}

#[test]
fn stale_runs_are_swept_and_live_or_young_runs_kept() {
    watchdog(|| {
        let (dead, live) = (TestRun::new("stale"), TestRun::new("alive"));
        let status = super::cross_process::spawn_child("crash", &dead.id).wait().unwrap();
        assert!(status.success());
        let learner = live.node(Role::Learner, 0);
        let _subscriber = TransitionSubscriber::open(&learner, DIMS).unwrap();
        let hour = std::time::Duration::from_secs(3600);
        let kept = crate::remove_stale_runs(hour).unwrap();
        assert!(kept.runs_kept >= 2, "{kept:?}");
        assert!(!files_of(&dead.id).is_empty(), "a run with fresh files is kept");
        // Age both runs' files past the limit: only the dead one goes.
        let old = std::time::SystemTime::now() - 2 * hour;
        for path in files_of(&dead.id).into_iter().chain(files_of(&live.id)) {
            std::fs::File::options().write(true).open(&path).unwrap().set_modified(old).unwrap();
        }
        let report = crate::remove_stale_runs(hour).unwrap();
        assert!(report.runs_removed >= 1 && report.files_removed > 0, "{report:?}");
        assert_eq!(files_of(&dead.id), Vec::<String>::new());
        assert!(!files_of(&live.id).is_empty(), "a run with a live process is kept");
    });
}
