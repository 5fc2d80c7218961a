//! `anf agent`: one per remote host, started by the launcher through its launch command (ssh,
//! srun or the site's own). It reads what the run gives it on stdin (one JSON line: the run's
//! id, config and certificates, so nothing has to be copied to the host first), joins the run,
//! and starts, restarts and stops its actors as the launcher asks, reporting every start and
//! exit. Its stdin stays open as its lifeline: when the launcher or its connection goes, the
//! agent stops its actors and exits, so a lost launcher leaves nothing running.

use anyhow::{Context, bail};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use supervision::agent::{AgentActors, Processes};
use supervision::{AgentCommand, StartKind};
use transport_zenoh::control::{AgentControl, Incoming};

/// The longest first line the agent reads: a run config and three PEM files.
const BUNDLE_LIMIT: u64 = 16 << 20;
/// How often the agent reports its state when nothing changes (and beats).
const REPORT_EVERY: Duration = Duration::from_secs(1);

/// Options of `anf agent`.
#[derive(Debug, Args)]
pub struct AgentArgs {
    /// This host's name in the run (its certificate is `anf-agent-HOST`).
    #[arg(long)]
    host: String,
    /// Where the run's files go on this host [default: a fresh folder under the temp dir,
    /// removed at exit].
    #[arg(long, value_name = "DIR")]
    work_dir: Option<PathBuf>,
    /// The actor binary [default: anf-actor next to anf].
    #[arg(long, value_name = "PATH")]
    actor_bin: Option<PathBuf>,
    /// For a run on an env of one's own: the Python interpreter with the anf package (and the
    /// env's modules) on this host [default: $ANF_PYTHON, else python3].
    #[arg(long, value_name = "PATH")]
    python: Option<PathBuf>,
}

/// What the launcher hands an agent on stdin.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bundle {
    /// The run's id.
    pub run_id: String,
    /// The learner's address.
    pub endpoint: std::net::SocketAddr,
    /// Which launch of this host's agent it is (1, 2, ...): an agent of an earlier launch that
    /// is still up stops when it learns of a later one.
    pub launch: u32,
    /// The run's `config.json`.
    pub config: runconfig::TrainConfig,
    /// PEM text of the run's CA certificate.
    pub ca: String,
    /// PEM text of this host's certificate.
    pub certificate: String,
    /// PEM text of its key.
    pub key: String,
}

/// The prefix of an agent's folder under the temp dir, and the file naming its owner.
const AGENT_FOLDER: &str = "anf-agent-";
const PID_FILE: &str = "agent.pid";

/// Removes the temporary folders of agents that died without cleaning up (kill -9): those
/// whose `agent.pid` names no running `anf agent`. Returns what it removed.
fn remove_dead_agents_folders(temp: &Path) -> Vec<PathBuf> {
    let alive = |pid: &str| {
        std::fs::read(format!("/proc/{}/cmdline", pid.trim()))
            .is_ok_and(|cmdline| cmdline.split(|&b| b == 0).any(|arg| arg == b"agent"))
    };
    let Ok(entries) = std::fs::read_dir(temp) else { return Vec::new() };
    entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|path| path.file_name().is_some_and(|n| n.to_string_lossy().starts_with(AGENT_FOLDER)))
        .filter(|path| std::fs::read_to_string(path.join(PID_FILE)).is_ok_and(|pid| !alive(&pid)))
        // One that cannot be removed (another user's) is left alone.
        .filter(|path| std::fs::remove_dir_all(path).is_ok())
        .collect()
}

/// Reads the bundle (its first line) and watches stdin for its end on a thread of its own.
fn read_bundle() -> anyhow::Result<(Bundle, Arc<AtomicBool>)> {
    let stdin = std::io::stdin();
    let mut line = String::new();
    stdin.lock().take(BUNDLE_LIMIT).read_line(&mut line).context("cannot read the run's bundle from stdin")?;
    if line.trim().is_empty() {
        bail!(
            "no bundle on stdin: `anf agent` is started by `anf train --remote`, which writes the run's bundle to it"
        );
    }
    let bundle: Bundle = serde_json::from_str(&line).context("the bundle on stdin is not an anf agent bundle")?;
    bundle.config.validate().map_err(|e| anyhow::anyhow!("the bundle's run config is invalid: {e}"))?;
    let closed = Arc::new(AtomicBool::new(false));
    let flag = closed.clone();
    std::thread::spawn(move || {
        // Whatever follows is ignored; the end of stdin is the launcher's end.
        let _ = std::io::copy(&mut std::io::stdin().lock(), &mut std::io::sink());
        flag.store(true, Ordering::Relaxed);
    });
    Ok((bundle, closed))
}

fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .with_context(|| format!("cannot write {}", path.display()))
}

/// The host's run folder: config.json and tls/.
fn set_up(work: &Path, bundle: &Bundle, name: &str) -> anyhow::Result<transport_zenoh::TlsFiles> {
    let tls_dir = work.join("tls");
    std::fs::create_dir_all(&tls_dir).with_context(|| format!("cannot create {}", tls_dir.display()))?;
    runconfig::save(&bundle.config, &work.join("config.json"))?;
    let files = transport_zenoh::TlsFiles::in_dir(&tls_dir, name);
    write_private(&files.ca, &bundle.ca)?;
    write_private(&files.certificate, &bundle.certificate)?;
    write_private(&files.key, &bundle.key)?;
    Ok(files)
}

pub fn run(args: AgentArgs) -> anyhow::Result<()> {
    transport_zenoh::signals::install();
    let (bundle, lifeline_closed) = read_bundle()?;
    let run_id = protocol::RunId::new(&bundle.run_id).context("the bundle's run id")?;
    let name = transport_zenoh::certificate_name("agent", Some(&args.host));
    let (work, temporary) = match &args.work_dir {
        Some(dir) => (dir.clone(), false),
        None => {
            for removed in remove_dead_agents_folders(&std::env::temp_dir()) {
                eprintln!("agent {}: removed {} (its agent was killed)", args.host, removed.display());
            }
            (
                std::env::temp_dir().join(format!("{AGENT_FOLDER}{}-{}-{}", run_id.as_str(), args.host, bundle.launch)),
                true,
            )
        }
    };
    let tls = set_up(&work, &bundle, &name)?;
    if temporary {
        std::fs::write(work.join(PID_FILE), std::process::id().to_string())
            .with_context(|| format!("cannot write {}", work.join(PID_FILE).display()))?;
    }
    let anf_actor = || match &args.actor_bin {
        Some(path) => Ok(path.clone()),
        None => Ok(std::env::current_exe().context("cannot locate the anf binary")?.with_file_name("anf-actor")),
    };
    let python = crate::actor_kind::python_interpreter(args.python.as_deref(), None);
    let actor = crate::actor_kind::actor_program(&bundle.config.task, anf_actor, args.actor_bin.is_some(), &python)?;
    let mut control = AgentControl::open(&run_id, bundle.endpoint, &tls, &args.host)
        .with_context(|| format!("agent {} cannot join run {} at {}", args.host, run_id.as_str(), bundle.endpoint))?;
    eprintln!("agent {}: joined run {} at {} (launch {})", args.host, run_id.as_str(), bundle.endpoint, bundle.launch);
    let processes = ActorProcesses {
        actor,
        work: work.clone(),
        run_id: run_id.as_str().to_owned(),
        endpoint: bundle.endpoint.to_string(),
        tls_dir: tls.ca.parent().unwrap_or(&work).to_owned(),
        name,
    };
    let host_timeout = bundle.config.system.remote.as_ref().map_or(30, |r| r.host_timeout_secs);
    let actors =
        AgentActors::new(&args.host, bundle.launch, processes, Duration::from_secs(host_timeout), Instant::now());
    let outcome = supervise(&args.host, &mut control, &lifeline_closed, actors);
    if temporary {
        // Only this agent's own folder; a failed removal leaves files of a finished run.
        let _ = std::fs::remove_dir_all(&work);
    }
    outcome
}

/// How the agent starts its actors.
struct ActorProcesses {
    actor: crate::actor_kind::Program,
    work: PathBuf,
    run_id: String,
    endpoint: String,
    tls_dir: PathBuf,
    name: String,
}

impl Processes for ActorProcesses {
    type Child = Child;

    fn spawn(&mut self, actor_id: u32, generation: u32, start: StartKind) -> Result<Child, String> {
        let mut command = self.actor.command();
        command
            .args(["--run-dir".as_ref(), self.work.as_os_str()])
            .args(["--run-id", &self.run_id, "--connect", &self.endpoint])
            .args(["--tls-dir".as_ref(), self.tls_dir.as_os_str()])
            .args(["--tls-name", &self.name, "--actor-id", &actor_id.to_string()])
            .args(["--generation", &generation.to_string()])
            .stdin(Stdio::null());
        match start {
            StartKind::Fresh => {}
            StartKind::Joining => {
                command.arg("--resume");
            }
            StartKind::Replacing => {
                command.arg("--replaces");
            }
        }
        experiment::end_with_parent(&mut command);
        command.spawn().map_err(|e| format!("cannot start {}: {e}", self.actor.describe()))
    }

    fn pid(&self, child: &Child) -> u32 {
        child.id()
    }

    fn terminate(&mut self, child: &Child) {
        // An actor that exited already has nothing to terminate.
        let _ = rustix::process::kill_process(rustix::process::Pid::from_child(child), rustix::process::Signal::TERM);
    }

    fn kill(&mut self, child: &Child) {
        let _ = rustix::process::kill_process(rustix::process::Pid::from_child(child), rustix::process::Signal::KILL);
    }

    fn exited(&mut self, child: &mut Child) -> Option<(Option<i32>, Option<i32>)> {
        use std::os::unix::process::ExitStatusExt;
        // A child that cannot be waited for is looked at again on the next tick.
        let status = child.try_wait().ok()??;
        Some((status.code(), status.signal()))
    }
}

/// Runs the launcher's assignments until it stops the run, another launch of this host takes
/// over, or the lifeline closes; reports the actors' state every second and at every change.
fn supervise(
    host: &str,
    control: &mut AgentControl,
    lifeline_closed: &AtomicBool,
    mut actors: AgentActors<ActorProcesses>,
) -> anyhow::Result<()> {
    let mut last_report: Option<Instant> = None;
    loop {
        let now = Instant::now();
        for message in control.receive(Duration::from_millis(100)) {
            match message {
                Incoming::Command(AgentCommand::Assign(assignment)) => {
                    actors.assign(&assignment, now).map_err(anyhow::Error::msg)?;
                    last_report = None;
                }
                Incoming::Command(AgentCommand::Stop) | Incoming::Stop => actors.stop_all(now),
                Incoming::Refused(why) => eprintln!("agent {host}: refused a message: {why}"),
                _ => {}
            }
        }
        if lifeline_closed.load(Ordering::Relaxed) || transport_zenoh::signals::termination_requested() {
            actors.stop_all(now);
        }
        if actors.tick(now) {
            last_report = None;
        }
        for note in actors.take_notes() {
            eprintln!("agent {host}: {note}");
        }
        if last_report.is_none_or(|t| now.saturating_duration_since(t) >= REPORT_EVERY) {
            // A state or beat that cannot be sent (a link down) is repeated at the next.
            let _ = control.report(&actors.state());
            let _ = control.beat();
            last_report = Some(now);
        }
        if actors.done() {
            let _ = control.report(&actors.state());
            eprintln!("agent {host}: stopped");
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_folders_of_dead_agents_are_removed() {
        let temp = tempfile::tempdir().unwrap();
        let folder = |name: &str, pid: Option<String>| {
            let path = temp.path().join(name);
            std::fs::create_dir_all(path.join("tls")).unwrap();
            std::fs::write(path.join("tls/anf-agent-b.key"), "key").unwrap();
            if let Some(pid) = pid {
                std::fs::write(path.join(PID_FILE), pid).unwrap();
            }
            path
        };
        let mut ended = std::process::Command::new("true").spawn().unwrap();
        let dead = ended.id().to_string();
        ended.wait().unwrap();
        // A running process whose arguments hold `agent`, as `anf agent --host b` does (a
        // compound command, so that sh does not exec sleep in its place).
        let mut agent = std::process::Command::new("sh").args(["-c", "sleep 30; true", "agent"]).spawn().unwrap();
        // spawn may return before the child's exec shows in /proc (bounded wait).
        for _ in 0..500 {
            if std::fs::read(format!("/proc/{}/cmdline", agent.id())).is_ok_and(|c| c.ends_with(b"agent\0")) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let gone = folder("anf-agent-r1-b", Some(dead));
        let running = folder("anf-agent-r2-b", Some(agent.id().to_string()));
        let no_pid_file = folder("anf-agent-r3-b", None);
        let other = folder("something-else", Some("999999999".to_owned()));
        let removed = remove_dead_agents_folders(temp.path());
        agent.kill().unwrap();
        agent.wait().unwrap();
        assert_eq!(removed, vec![gone.clone()]);
        assert!(!gone.exists() && running.exists() && no_pid_file.exists() && other.exists());
    }
}
