//! Running an experiment's runs: one at a time (`run_one`, also what a Slurm task does) or
//! `jobs` at a time on this machine, resuming unfinished runs and skipping finished ones.

use crate::plan::{Plan, RecordPolicy, Run, Work, run_dir};
use crate::status::{RunState, run_state};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// How runs are started.
#[derive(Debug, Clone)]
pub struct Runner {
    /// The `anf` binary.
    pub anf: PathBuf,
    /// `RAYON_NUM_THREADS` of each run's learner.
    pub threads: usize,
}

/// A run could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A process could not be started or a file not moved.
    #[error("run {run}: {message}")]
    Io {
        /// The run.
        run: String,
        /// What failed.
        message: String,
    },
    /// The run's process failed.
    #[error("run {run} failed ({status}): see {log}")]
    Failed {
        /// The run.
        run: String,
        /// How it ended.
        status: String,
        /// Its log.
        log: PathBuf,
    },
    /// A run this one needs is not finished.
    #[error("run {run} needs run {needs}, which has not finished")]
    Needs {
        /// The run.
        run: String,
        /// The unfinished run.
        needs: String,
    },
}

/// What `start` did for a run.
#[derive(Debug)]
pub enum Started {
    /// Already done: nothing started.
    Done,
    /// A process making (or resuming) the run.
    Process(Child),
}

impl Runner {
    /// The log of `run` in experiment folder `dir`.
    pub fn log_path(dir: &Path, run: &Run) -> PathBuf {
        dir.join("logs").join(format!("{}.log", run.id.replace('/', "__")))
    }

    /// Starts making `run` of the experiment in `dir`: a fresh `anf train`, a resume from its
    /// checkpoint, or a recording; nothing if it is done. A started folder without a
    /// checkpoint (killed before the first) is moved aside, never deleted, and started anew.
    pub fn start(&self, dir: &Path, plan: &Plan, run: &Run) -> Result<Started, RunError> {
        let io = |message: String| RunError::Io { run: run.id.clone(), message };
        let state = run_state(dir, run);
        if state == RunState::Done {
            return Ok(Started::Done);
        }
        let log = Runner::log_path(dir, run);
        let logs = log.parent().expect("logs live in a folder");
        std::fs::create_dir_all(logs).map_err(|e| io(format!("cannot create {}: {e}", logs.display())))?;
        let mut command = Command::new(&self.anf);
        match &run.work {
            Work::Train { args, paths, .. } => {
                let folder = run_dir(dir, run);
                match state {
                    RunState::Partial { checkpoint: true, .. } => {
                        command.args(["train", "--resume"]).arg(&folder);
                    }
                    _ => {
                        if folder.exists() {
                            let aside = set_aside(&folder).map_err(io)?;
                            eprintln!("run {}: no checkpoint to resume from; moved to {}", run.id, aside.display());
                        }
                        if let Some(parent) = folder.parent() {
                            std::fs::create_dir_all(parent)
                                .map_err(|e| io(format!("cannot create {}: {e}", parent.display())))?;
                        }
                        let resolved = args.iter().enumerate().map(|(i, a)| {
                            if paths.contains(&i) { dir.join(a).to_string_lossy().into_owned() } else { a.clone() }
                        });
                        command.arg("train").args(resolved).arg("--run-dir").arg(&folder);
                    }
                }
            }
            Work::Record { task, source, steps, policy } => {
                let source_run = plan.run(source).expect("plans reference their own runs");
                if *policy == RecordPolicy::Final && run_state(dir, source_run) != RunState::Done {
                    return Err(RunError::Needs { run: run.id.clone(), needs: source.clone() });
                }
                let out = dir.join(format!("{}.json", run.id));
                if let Some(parent) = out.parent() {
                    std::fs::create_dir_all(parent)
                        .map_err(|e| io(format!("cannot create {}: {e}", parent.display())))?;
                }
                // Written under another name and renamed by `finish`, so a half-written file is
                // never taken for a recording.
                command
                    .args(["env", "histogram", "--task", task, "--steps", &steps.to_string(), "--seed"])
                    .arg(run.seed.to_string())
                    .arg("--out")
                    .arg(partial_path(&out));
                match policy {
                    RecordPolicy::Final => {
                        let source_dir = run_dir(dir, source_run);
                        command.arg("--policy").arg(source_dir.join("final_policy.bin"));
                        command.arg("--policy-config").arg(source_dir.join("config.json"));
                    }
                    RecordPolicy::Random => {
                        command.args(["--policy", "random"]);
                    }
                }
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .map_err(|e| io(format!("cannot open {}: {e}", log.display())))?;
        let err = file.try_clone().map_err(|e| io(format!("cannot share {}: {e}", log.display())))?;
        command.env("RAYON_NUM_THREADS", self.threads.max(1).to_string());
        command.stdin(Stdio::null()).stdout(file).stderr(err);
        // A killed runner's runs stop cleanly (checkpointed) and the next `experiment run`
        // resumes them, instead of running on unwatched.
        end_with_parent(&mut command);
        let child = command.spawn().map_err(|e| io(format!("cannot start {}: {e}", self.anf.display())))?;
        Ok(Started::Process(child))
    }

    /// Waits for nothing: checks a finished process of `run` and makes its result final.
    pub fn finish(&self, dir: &Path, run: &Run, status: std::process::ExitStatus) -> Result<(), RunError> {
        let log = Runner::log_path(dir, run);
        if !status.success() {
            return Err(RunError::Failed { run: run.id.clone(), status: status.to_string(), log });
        }
        if let Work::Record { .. } = run.work {
            let out = dir.join(format!("{}.json", run.id));
            std::fs::rename(partial_path(&out), &out)
                .map_err(|e| RunError::Io { run: run.id.clone(), message: format!("{}: {e}", out.display()) })?;
        }
        match run_state(dir, run) {
            RunState::Done => Ok(()),
            other => Err(RunError::Failed {
                run: run.id.clone(),
                status: format!("exited 0 but its folder is incomplete: {other:?}"),
                log,
            }),
        }
    }

    /// Makes `run` from start to end in this process's time (what a Slurm task or a
    /// scheduler's job does).
    pub fn run_one(&self, dir: &Path, plan: &Plan, run: &Run) -> Result<(), RunError> {
        match self.start(dir, plan, run)? {
            Started::Done => Ok(()),
            Started::Process(mut child) => {
                let status = child.wait().map_err(|e| RunError::Io { run: run.id.clone(), message: e.to_string() })?;
                self.finish(dir, run, status)
            }
        }
    }

    /// Makes every run of `plan`, stage after stage, `jobs` at a time, calling `on_tick`
    /// about once a second with what is done, running and queued. Returns the failures (a
    /// run that fails does not stop the others; a later stage's run that needs it fails).
    /// Stops starting runs once `stop` returns true and returns after the running ones end.
    pub fn run_all(
        &self,
        dir: &Path,
        plan: &Plan,
        jobs: usize,
        on_tick: &mut dyn FnMut(&Tick<'_>),
        stop: &dyn Fn() -> bool,
    ) -> Vec<RunError> {
        let mut failures = Vec::new();
        for stage in &plan.stages {
            let mut queue: std::collections::VecDeque<&Run> = stage.runs.iter().collect();
            let mut running: Vec<(&Run, Child)> = Vec::new();
            while !queue.is_empty() || !running.is_empty() {
                while running.len() < jobs.max(1) && !stop() {
                    let Some(run) = queue.pop_front() else { break };
                    match self.start(dir, plan, run) {
                        Ok(Started::Done) => {}
                        Ok(Started::Process(child)) => running.push((run, child)),
                        Err(e) => failures.push(e),
                    }
                }
                if stop() {
                    queue.clear();
                }
                let mut still = Vec::new();
                for (run, mut child) in running {
                    match child.try_wait() {
                        Ok(Some(status)) => {
                            if let Err(e) = self.finish(dir, run, status) {
                                failures.push(e);
                            }
                        }
                        Ok(None) => still.push((run, child)),
                        Err(e) => failures.push(RunError::Io { run: run.id.clone(), message: e.to_string() }),
                    }
                }
                running = still;
                let names: Vec<&str> = running.iter().map(|(r, _)| r.id.as_str()).collect();
                on_tick(&Tick { stage: &stage.name, running: &names, queued: queue.len(), failed: failures.len() });
                if !running.is_empty() {
                    std::thread::sleep(Duration::from_millis(500));
                }
            }
        }
        failures
    }
}

/// What `run_all` reports while it works.
#[derive(Debug)]
pub struct Tick<'a> {
    /// The stage being made.
    pub stage: &'a str,
    /// Runs with a process now.
    pub running: &'a [&'a str],
    /// Runs of the stage not started yet.
    pub queued: usize,
    /// Failures so far.
    pub failed: usize,
}

fn partial_path(out: &Path) -> PathBuf {
    out.with_extension("json.partial")
}

/// Renames `folder` to the first free `<folder>.incomplete-N`.
fn set_aside(folder: &Path) -> Result<PathBuf, String> {
    let aside = (1..)
        .map(|n| PathBuf::from(format!("{}.incomplete-{n}", folder.display())))
        .find(|p| !p.exists())
        .expect("some suffix is free");
    std::fs::rename(folder, &aside).map_err(|e| format!("cannot move {} aside: {e}", folder.display()))?;
    Ok(aside)
}

/// Makes the process `command` starts end with this one: if this process dies (kill -9
/// included), the kernel sends the child SIGTERM, and anf's processes shut down on it as on
/// Ctrl-C. Every process anf starts is started so (the launcher's, the experiment runner's).
pub fn end_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = rustix::process::getpid();
    // SAFETY: the closure runs in the child between fork and exec; it makes two system calls
    // (prctl, getppid) and builds its error without allocating, so it takes no lock the
    // parent's other threads may have held at the fork.
    unsafe {
        command.pre_exec(move || {
            rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
            // The parent may have died before the call above.
            if rustix::process::getppid() != Some(parent) {
                return Err(rustix::io::Errno::SRCH.into());
            }
            Ok(())
        });
    }
}
