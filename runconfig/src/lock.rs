//! Exclusive locks on a run folder, so that two launches of one run cannot both write it.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Which lock of a run folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockKind {
    /// `run.lock`: the process that owns the run for its whole length (`anf train`'s launcher,
    /// `train-local`).
    Run,
    /// `learner.lock`: the process that writes the run's logs and checkpoints (`anf-learner`,
    /// or `train-local` itself), so that a learner left over from a killed launcher and a new
    /// one never write at once.
    Learner,
}

impl LockKind {
    fn file_name(self) -> &'static str {
        match self {
            LockKind::Run => "run.lock",
            LockKind::Learner => "learner.lock",
        }
    }
}

/// A run folder is locked by another process, or its lock file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another live process holds the lock.
    #[error(
        "run folder {dir} is in use by {holder}: wait for that run to end or stop it, \
         or choose another --run-dir"
    )]
    Held {
        /// The run folder.
        dir: PathBuf,
        /// What the holder wrote into the lock file (pid, program, since when).
        holder: String,
    },
    /// The lock file cannot be created, locked or written.
    #[error("cannot lock the run folder with {path}: {source}")]
    Io {
        /// The lock file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}

/// An exclusive advisory lock (`flock`) on a run folder, held until dropped or until the
/// process ends, however it ends: the kernel releases it, so a killed process leaves no stale
/// lock behind.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// Takes `kind`'s lock of `dir` (created if missing) without waiting, and records this
    /// process in the lock file (`who`, e.g. "anf train", with the pid and the time) so that a
    /// refused launch can name it.
    pub fn acquire(dir: &Path, kind: LockKind, who: &str) -> Result<RunLock, LockError> {
        let path = dir.join(kind.file_name());
        let io = |source| LockError::Io { path: path.clone(), source };
        std::fs::create_dir_all(dir).map_err(io)?;
        let mut file =
            OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = match holder.trim() {
                    "" => "another process (it has not written its name yet)".to_owned(),
                    text => text.to_owned(),
                };
                return Err(LockError::Held { dir: dir.to_owned(), holder });
            }
            Err(TryLockError::Error(source)) => return Err(io(source)),
        }
        let since = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        let record = format!("{who} (pid {}, since unix time {since})\n", std::process::id());
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| file.write_all(record.as_bytes()))
            .map_err(io)?;
        Ok(RunLock { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_of_a_folder_is_refused_naming_the_holder_until_the_first_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        let first = RunLock::acquire(&run, LockKind::Run, "anf train").unwrap();
        let refused = RunLock::acquire(&run, LockKind::Run, "anf train-local").unwrap_err().to_string();
        let pid = std::process::id();
        assert!(refused.contains(&format!("is in use by anf train (pid {pid}, since unix time")), "{refused}");
        // The learner's lock is another file: the launcher's learner takes it while the launcher
        // holds the run's.
        let learner = RunLock::acquire(&run, LockKind::Learner, "anf-learner").unwrap();
        drop(first);
        // A process that another test of this binary forks shares the lock's open file until it
        // execs (the file is close-on-exec), so the lock can outlive the drop by that moment.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        let again = loop {
            match RunLock::acquire(&run, LockKind::Run, "anf train-local") {
                Ok(lock) => break lock,
                Err(e) if std::time::Instant::now() < deadline => {
                    println!("retrying: {e}");
                    std::thread::sleep(std::time::Duration::from_millis(10));
                }
                Err(e) => panic!("the dropped lock was never freed: {e}"),
            }
        };
        let text = std::fs::read_to_string(run.join("run.lock")).unwrap();
        assert!(text.starts_with("anf train-local (pid"), "the new holder replaced the record: {text}");
        drop((again, learner));
    }

    #[test]
    fn a_lock_held_by_another_process_is_refused_and_freed_when_it_dies() {
        let dir = tempfile::tempdir().unwrap();
        // flock(1) holds the lock in a separate process, as another anf launch would (-o: its
        // command does not inherit the lock, so killing flock frees it).
        let lock_file = dir.path().join("run.lock");
        std::fs::write(&lock_file, "").unwrap();
        let mut holder = std::process::Command::new("flock")
            .arg("-o")
            .arg(&lock_file)
            .args(["sleep", "5"])
            .spawn()
            .expect("flock(1) from util-linux");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        let refused = loop {
            match RunLock::acquire(dir.path(), LockKind::Run, "anf train") {
                Err(e) => break e.to_string(),
                Ok(lock) => {
                    drop(lock);
                    assert!(std::time::Instant::now() < deadline, "flock never took the lock");
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
            }
        };
        // The record is the last holder's that wrote one (this test's probes before flock).
        assert!(refused.contains("is in use by "), "{refused}");
        holder.kill().unwrap();
        holder.wait().unwrap();
        // flock's child shares the lock from its fork until it closes the file before exec
        // (-o): on a busy machine that can be after flock's death, so the lock is free soon.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while let Err(e) = RunLock::acquire(dir.path(), LockKind::Run, "anf train") {
            assert!(std::time::Instant::now() < deadline, "a dead holder's lock is never freed: {e}");
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
    }
}
