//! `launcher.log` and the words it uses for process exits.

use anyhow::Context;
use runconfig::RunState;
use std::fs::OpenOptions;
use std::path::Path;
use std::process::ExitStatus;

/// `launcher.log`, each line stamped with the UTC time so events (stops, restarts, stalls) can
/// be traced across the processes' logs.
pub struct LauncherLog(std::fs::File);

impl LauncherLog {
    pub fn open(path: &Path) -> anyhow::Result<LauncherLog> {
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        Ok(LauncherLog(file))
    }

    pub fn note(&mut self, line: &str) {
        use std::io::Write;
        let now = humantime::format_rfc3339_seconds(std::time::SystemTime::now());
        // The log is for tracing; a full disk must not end the run here (the learner's own
        // writes report it).
        let _ = writeln!(self.0, "{now} {line}");
    }

    /// Writes `state`; a failure is noted, not fatal (the next write tries again).
    pub fn save_state(&mut self, state: &RunState, run_dir: &Path) {
        if let Err(e) = state.save(run_dir) {
            self.note(&format!("could not write the run state: {e}"));
        }
    }
}

/// How a process ended, in words.
pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("signal {signal}"),
        _ => "unknown status".to_owned(),
    }
}

/// An exit status as the agent protocol reports it.
pub fn exit_report(status: ExitStatus) -> protocol::agent::ActorStatus {
    use std::os::unix::process::ExitStatusExt;
    protocol::agent::ActorStatus::Exited { code: status.code(), signal: status.signal() }
}
