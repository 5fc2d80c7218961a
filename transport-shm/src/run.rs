//! Runs and process nodes: naming, isolation, capacity, clean-up.
//!
//! Every iceoryx2 file of a run (shared memory in `/dev/shm`, service and
//! node files under `/tmp/iceoryx2`) starts with the run's prefix
//! `anf.<run_id>.`, and every service name starts with `anf/<run_id>/`, so
//! two runs never share anything and one run's leftovers can be found and
//! removed without touching others.

use core::time::Duration;
use std::path::Path;

use iceoryx2::config::Config;
use iceoryx2::prelude::{
    CallbackProgression, FileName, Node, NodeBuilder, NodeName, NodeState, SemanticString, SignalHandlingMode,
    ipc_threadsafe,
};

use crate::error::OpenError;
use protocol::wire::Role;
use protocol::{MAX_ACTORS, RunId};

/// The iceoryx2 service flavour used everywhere: inter-process, with ports
/// that may be moved between threads.
pub(crate) type Ipc = ipc_threadsafe::Service;

/// Prefix of every iceoryx2 file of `run`. The final `.` cannot occur in a run id, so no
/// run's prefix is a prefix of another's.
pub(crate) fn file_prefix(run: &RunId) -> String {
    format!("anf.{}.", run.as_str())
}

/// Full service name of a channel of `run`.
pub(crate) fn service_name(run: &RunId, channel: &str) -> String {
    format!("anf/{}/{channel}", run.as_str())
}

/// The iceoryx2 configuration of `run`: defaults (no config file is read, so every process
/// agrees) with the run's file prefix.
pub(crate) fn run_config(run: &RunId) -> Config {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(file_prefix(run).as_bytes()).expect("a validated run id makes a valid file name");
    config
}

/// How many processes a run is sized for. Every service's limits are derived
/// from it, so every process of a run must use the same value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Capacity {
    /// Training actors, ids `0..max_actors`.
    pub max_actors: u32,
    /// Evaluation actors, ids `0..max_eval_actors`.
    pub max_eval_actors: u32,
}

impl Capacity {
    /// Checks the bounds: `1..=MAX_ACTORS` actors, `0..=MAX_ACTORS` evaluation actors.
    pub fn validate(&self) -> Result<(), OpenError> {
        if !(1..=MAX_ACTORS).contains(&self.max_actors) {
            return Err(OpenError::Capacity {
                reason: format!("max_actors is {}; use 1..={MAX_ACTORS}", self.max_actors),
            });
        }
        if self.max_eval_actors > MAX_ACTORS {
            return Err(OpenError::Capacity {
                reason: format!("max_eval_actors is {}; use 0..={MAX_ACTORS}", self.max_eval_actors),
            });
        }
        Ok(())
    }

    /// Processes of a full run: actors, evaluation actors, learner, launcher.
    pub(crate) fn processes(&self) -> usize {
        self.max_actors as usize + self.max_eval_actors as usize + 2
    }
}

/// Number of dead nodes handled by a clean-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be cleaned (e.g. another process is at it).
    pub failed: u64,
}

/// A run's resources could not be cleaned up.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CleanupError {
    /// Processes of the run are still alive.
    #[error(
        "{alive} process(es) of run {run} are still alive (pids {pids:?}); stop them before removing the run's resources"
    )]
    StillRunning {
        /// The run.
        run: String,
        /// Number of live nodes.
        alive: usize,
        /// Their pids, where readable.
        pids: Vec<u32>,
    },
    /// Listing the run's nodes failed.
    #[error("cannot list the nodes of run {run}: {detail}")]
    List {
        /// The run.
        run: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A file could not be removed.
    #[error("cannot remove {path}: {detail}")]
    Remove {
        /// The file.
        path: String,
        /// The OS error.
        detail: String,
    },
}

/// Removes the resources of dead nodes of `run` (processes that crashed or
/// were killed). Safe while other processes of the run are alive.
pub fn cleanup_dead_nodes(run: &RunId) -> Result<CleanupReport, CleanupError> {
    let mut report = CleanupReport::default();
    Node::<Ipc>::list(&run_config(run), |state| {
        if let NodeState::Dead(dead) = state {
            match dead.try_remove_stale_resources() {
                Ok(()) => report.cleaned += 1,
                // Another process or thread creating a node of the run is cleaning it up right
                // now (iceoryx2 does so on creation): not a failure, as iceoryx2 itself counts it.
                Err(iceoryx2::node::NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode) => {}
                Err(_) => report.failed += 1,
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| CleanupError::List { run: run.to_string(), detail: format!("{e:?}") })?;
    Ok(report)
}

/// Files removed by [`remove_run_resources`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RemovalReport {
    /// Dead nodes cleaned through iceoryx2.
    pub dead_nodes: CleanupReport,
    /// Leftover files (and emptied node directories) removed.
    pub files_removed: usize,
}

impl std::fmt::Display for RemovalReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let CleanupReport { cleaned, failed } = self.dead_nodes;
        write!(f, "{} files removed, the resources of {cleaned} dead processes cleaned", self.files_removed)?;
        if failed > 0 {
            write!(f, " ({failed} could not be cleaned: another process may be at it)")?;
        }
        Ok(())
    }
}

/// Where iceoryx2 keeps shared memory objects.
const SHM_DIR: &str = "/dev/shm";

/// Removes every shared-memory object and iceoryx2 file of `run`, for the
/// launcher after all processes of the run have exited. Refuses while a node
/// of the run is alive. Cleans dead nodes through iceoryx2 first, then
/// deletes what is left with the run's prefix (after a clean shutdown that is
/// one small management file in `/dev/shm`).
pub fn remove_run_resources(run: &RunId) -> Result<RemovalReport, CleanupError> {
    let config = run_config(run);
    let mut pids = Vec::new();
    let mut alive = 0;
    Node::<Ipc>::list(&config, |state| {
        if let NodeState::Alive(view) = &state {
            alive += 1;
            if let Some(details) = iceoryx2::node::NodeView::details(view) {
                pids.push(details.process_id().value() as u32);
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| CleanupError::List { run: run.to_string(), detail: format!("{e:?}") })?;
    if alive > 0 {
        return Err(CleanupError::StillRunning { run: run.to_string(), alive, pids });
    }
    let dead_nodes = cleanup_dead_nodes(run)?;
    let prefix = file_prefix(run);
    let mut files_removed = remove_prefixed(Path::new(SHM_DIR), &prefix, false)?;
    files_removed += remove_prefixed(Path::new(config.global.root_path().as_str()), &prefix, true)?;
    Ok(RemovalReport { dead_nodes, files_removed })
}

/// What [`remove_stale_runs`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StaleRunsReport {
    /// Runs whose every process was gone: their resources were removed.
    pub runs_removed: usize,
    /// Files removed for them.
    pub files_removed: usize,
    /// Runs left alone: a process of theirs is alive, starting, or their
    /// files are younger than the minimum age.
    pub runs_kept: usize,
}

/// Removes the shared memory of every earlier run on this machine whose
/// processes are all gone (e.g. killed with `kill -9`), so leftovers never
/// fill `/dev/shm`. A run is kept while any node of it is not dead, or while
/// any of its files is younger than `min_age` (a run that is starting has
/// files before its first node is listed).
pub fn remove_stale_runs(min_age: Duration) -> Result<StaleRunsReport, CleanupError> {
    let mut report = StaleRunsReport::default();
    let root = Config::default().global.root_path().as_str().to_owned();
    let mut runs = std::collections::BTreeMap::<String, bool>::new();
    for dir in [Path::new(SHM_DIR), Path::new(&root)] {
        collect_run_files(dir, min_age, &mut runs)?;
    }
    for (name, young) in runs {
        let Ok(run) = RunId::new(&name) else { continue };
        let mut settled = true;
        Node::<Ipc>::list(&run_config(&run), |state| {
            settled &= matches!(state, NodeState::Dead(_));
            CallbackProgression::Continue
        })
        .map_err(|e| CleanupError::List { run: run.to_string(), detail: format!("{e:?}") })?;
        if young || !settled {
            report.runs_kept += 1;
            continue;
        }
        match remove_run_resources(&run) {
            Ok(removed) => {
                report.runs_removed += 1;
                report.files_removed += removed.files_removed;
            }
            Err(CleanupError::StillRunning { .. }) => report.runs_kept += 1,
            Err(e) => return Err(e),
        }
    }
    Ok(report)
}

/// Adds the run id of every `anf.<run>.` file under `dir` to `runs`, marked
/// young if one of its files was modified less than `min_age` ago.
fn collect_run_files(
    dir: &Path,
    min_age: Duration,
    runs: &mut std::collections::BTreeMap<String, bool>,
) -> Result<(), CleanupError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(CleanupError::Remove { path: dir.display().to_string(), detail: e.to_string() }),
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            collect_run_files(&path, min_age, runs)?;
            continue;
        }
        let file_name = entry.file_name();
        let Some(run) = file_name.to_str().and_then(|n| n.strip_prefix("anf.")).and_then(|n| n.split('.').next())
        else {
            continue;
        };
        // A file whose age is unreadable counts as young: never remove what
        // cannot be judged.
        let young =
            entry.metadata().and_then(|m| m.modified()).map_or(true, |t| t.elapsed().map_or(true, |age| age < min_age));
        *runs.entry(run.to_owned()).or_insert(false) |= young;
    }
    Ok(())
}

/// Removes the files in `dir` whose names start with `prefix`; with
/// `recurse`, also in subdirectories, removing those left empty that held
/// such files. Returns the number of entries removed.
fn remove_prefixed(dir: &Path, prefix: &str, recurse: bool) -> Result<usize, CleanupError> {
    let remove_error = |path: &Path, e: std::io::Error| CleanupError::Remove {
        path: path.display().to_string(),
        detail: e.to_string(),
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(remove_error(dir, e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(|e| remove_error(dir, e))?;
        let path = entry.path();
        let file_type = entry.file_type().map_err(|e| remove_error(&path, e))?;
        if file_type.is_dir() {
            if recurse {
                let inner = remove_prefixed(&path, prefix, true)?;
                removed += inner;
                let now_empty = std::fs::read_dir(&path).map(|mut d| d.next().is_none()).unwrap_or(false);
                if inner > 0 && now_empty {
                    std::fs::remove_dir(&path).map_err(|e| remove_error(&path, e))?;
                    removed += 1;
                }
            }
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            match std::fs::remove_file(&path) {
                Ok(()) => removed += 1,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(remove_error(&path, e)),
            }
        }
    }
    Ok(removed)
}

/// /dev/shm cannot hold what the run needs.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShmError {
    /// Not enough free space.
    #[error(
        "/dev/shm has {available} bytes free but the run needs about {needed}; enlarge it \
         (docker: --shm-size; otherwise mount -o remount,size=...) or run fewer actors"
    )]
    TooSmall {
        /// Bytes free.
        available: u64,
        /// Bytes needed.
        needed: u64,
    },
    /// The free space could not be determined.
    #[error("cannot determine the free space of /dev/shm: {detail}")]
    Unknown {
        /// What failed.
        detail: String,
    },
}

/// Free bytes in /dev/shm (`statvfs`: blocks available to unprivileged users).
pub fn shm_available() -> Result<u64, ShmError> {
    let stats =
        rustix::fs::statvfs(SHM_DIR).map_err(|e| ShmError::Unknown { detail: format!("statvfs {SHM_DIR}: {e}") })?;
    Ok(stats.f_bavail.saturating_mul(stats.f_frsize))
}

/// Fails clearly if /dev/shm has less than `needed` bytes free (a full
/// /dev/shm kills publishers with SIGBUS, without any error first). Returns
/// the free bytes.
pub fn check_shm_space(needed: u64) -> Result<u64, ShmError> {
    let available = shm_available()?;
    if available < needed { Err(ShmError::TooSmall { available, needed }) } else { Ok(available) }
}

/// The iceoryx2 node of one process of a run; every endpoint is opened
/// through it.
///
/// Creating it removes the resources of dead nodes of the run and installs
/// iceoryx2's SIGINT/SIGTERM handling, so that a terminated process still
/// cleans up: poll [`ProcessNode::termination_requested`] in the main loop
/// and return normally when it says so.
#[derive(Debug)]
pub struct ProcessNode {
    node: Node<Ipc>,
    run: RunId,
    role: Role,
    id: u32,
    capacity: Capacity,
    stale_cleanup: CleanupReport,
}

impl ProcessNode {
    /// The node of process `role` `id` in `run`, for a run sized `capacity`.
    pub fn new(run: &RunId, role: Role, id: u32, capacity: Capacity) -> Result<Self, OpenError> {
        capacity.validate()?;
        let limit = match role {
            Role::Actor => Some(capacity.max_actors),
            Role::EvalActor => Some(capacity.max_eval_actors),
            Role::Learner | Role::Launcher => None,
        };
        if let Some(limit) = limit.filter(|&limit| id >= limit) {
            return Err(OpenError::Role {
                role,
                id,
                endpoint: "a node",
                reason: format!("ids of this role are 0..{limit} in this run's capacity"),
            });
        }
        let name = format!("{role}-{id}");
        let node_error = |detail: String| OpenError::Node { name: name.clone(), detail };
        let node_name = NodeName::new(&name).map_err(|e| node_error(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&run_config(run))
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|e| node_error(format!("{e:?}")))?;
        let state = node.try_cleanup_dead_nodes();
        let stale_cleanup = CleanupReport { cleaned: state.cleanups, failed: state.failed_cleanups };
        Ok(Self { node, run: run.clone(), role, id, capacity, stale_cleanup })
    }

    /// The run.
    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    /// This process's role.
    pub fn role(&self) -> Role {
        self.role
    }

    /// This process's id within its role.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// The run's capacity.
    pub fn capacity(&self) -> Capacity {
        self.capacity
    }

    /// Dead nodes cleaned when this node was created.
    pub fn stale_cleanup(&self) -> CleanupReport {
        self.stale_cleanup
    }

    /// Removes the resources of dead nodes now, e.g. after a
    /// [`crate::SendError::Backpressure`] caused by a killed subscriber.
    pub fn cleanup_dead_nodes(&self) -> CleanupReport {
        let state = self.node.try_cleanup_dead_nodes();
        CleanupReport { cleaned: state.cleanups, failed: state.failed_cleanups }
    }

    /// Whether SIGINT or SIGTERM has been received.
    pub fn termination_requested(&self) -> bool {
        self.node.wait(Duration::ZERO).is_err()
    }

    pub(crate) fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    pub(crate) fn service_name(&self, channel: &str) -> String {
        service_name(&self.run, channel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `df` is the independent reference; the two readings are moments apart, so other
    /// processes' shared memory may move the figure a little.
    #[test]
    fn free_shared_memory_is_what_df_reports() {
        let output = std::process::Command::new("df").args(["-P", "-k", SHM_DIR]).output().unwrap();
        let text = String::from_utf8_lossy(&output.stdout);
        let df: u64 = text.lines().nth(1).unwrap().split_whitespace().nth(3).unwrap().parse::<u64>().unwrap() * 1024;
        let ours = shm_available().unwrap();
        assert!(ours.abs_diff(df) < 64 << 20, "statvfs {ours} bytes, df {df} bytes");
        let err = check_shm_space(u64::MAX).unwrap_err().to_string();
        assert!(err.contains("enlarge it"), "{err}");
    }

    #[test]
    fn prefixes_of_different_runs_never_nest() {
        let a = file_prefix(&RunId::new("a").unwrap());
        let b = file_prefix(&RunId::new("a-b").unwrap());
        assert!(!b.starts_with(&a) && !a.starts_with(&b));
    }

    #[test]
    fn capacity_is_validated() {
        assert!(Capacity { max_actors: 4, max_eval_actors: 1 }.validate().is_ok());
        assert!(Capacity { max_actors: 0, max_eval_actors: 1 }.validate().is_err());
        assert!(Capacity { max_actors: 4, max_eval_actors: MAX_ACTORS + 1 }.validate().is_err());
    }

    #[test]
    fn shm_space_is_reported() {
        assert!(shm_available().unwrap() > 0);
        assert!(check_shm_space(0).is_ok());
        assert!(matches!(check_shm_space(u64::MAX), Err(ShmError::TooSmall { needed: u64::MAX, .. })));
    }
}
