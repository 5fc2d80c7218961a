//! Actors on other hosts, seen from the launcher: the run's certificates, each host's agent
//! started through the launch command (ssh, srun or the site's own) with the run's bundle on
//! its stdin, the control plane (assignments out; agents' states and remote heartbeats in),
//! and the launch commands' ends. What to do about any of it is `supervision::Fleet`'s.

use crate::agent_cmd::Bundle;
use crate::heartbeats::HeartbeatWatch;
use crate::launcher_log::{LauncherLog, describe};
use anyhow::{Context, bail};
use protocol::agent::{AgentCommand, AgentState, Assignment};
use protocol::{Role, RunId};
use runconfig::{RemoteConfig, TrainConfig};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};
use transport_zenoh::TlsFiles;
use transport_zenoh::control::{Incoming, LauncherControl};

/// Lines of an agent's log quoted when its launch fails.
const LOG_TAIL_LINES: usize = 3;

/// What arrived from the remote hosts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HostEvent {
    /// An agent's state.
    State(AgentState),
    /// The launch command `launch` of `host` ended.
    LaunchEnded {
        /// The host.
        host: String,
        /// Its launch.
        launch: u32,
        /// How it ended, and what it was.
        how: String,
        /// The end of the agent's log.
        log_tail: String,
    },
}

/// One launch of a host's agent.
struct Launch {
    number: u32,
    child: Child,
    /// Its lifeline: kept open while the run goes on.
    stdin: Option<ChildStdin>,
    command: String,
    ended: bool,
}

/// One remote host.
struct Host {
    name: String,
    bundle: Bundle,
    log: PathBuf,
    launches: Vec<Launch>,
}

/// The run's remote hosts.
pub struct RemoteHosts {
    control: LauncherControl,
    remote: RemoteConfig,
    hosts: Vec<Host>,
    logs: PathBuf,
    /// Lines for `launcher.log` from calls that have no log at hand (the fleet's `Remote`).
    pending_notes: Vec<String>,
}

/// The folder of the run's certificates, made for this launch unless the user gave theirs.
pub fn certificates(run_dir: &Path, run_id: &RunId, remote: &RemoteConfig) -> anyhow::Result<PathBuf> {
    if let Some(dir) = &remote.tls_dir {
        return Ok(PathBuf::from(dir));
    }
    let dir = transport_zenoh::tls_dir(run_dir);
    let listen = remote.listen_address()?;
    let hosts: Vec<String> = remote.hosts.iter().map(|h| h.name.clone()).collect();
    transport_zenoh::make_run_certificates(&dir, run_id.as_str(), &[listen.ip().to_string()], &hosts)?;
    Ok(dir)
}

/// Single quotes for a shell word.
fn quoted(word: &str) -> String {
    format!("'{}'", word.replace('\'', r"'\''"))
}

/// The command that starts `host`'s agent, by the launch setting.
fn launch_command(remote: &RemoteConfig, host: &str) -> Command {
    let agent = [remote.remote_anf.as_str(), "agent", "--host", host];
    match remote.launch.as_str() {
        "ssh" => {
            let mut command = Command::new("ssh");
            command.args(["-o", "BatchMode=yes", "-o", "ServerAliveInterval=5", "-o", "ServerAliveCountMax=3", host]);
            command.args(agent);
            command
        }
        "srun" => {
            let mut command = Command::new("srun");
            command.args(["--nodes=1", "--ntasks=1", "--kill-on-bad-exit=1", "--input=0"]);
            command.arg(format!("--nodelist={host}"));
            command.args(agent);
            command
        }
        template => {
            let words: Vec<String> = agent.iter().map(|w| quoted(w)).collect();
            let line = template.replace("{host}", host).replace("{command}", &words.join(" "));
            let mut command = Command::new("sh");
            command.args(["-c", &line]);
            command
        }
    }
}

/// A command as a person would type it.
fn shown(command: &Command) -> String {
    std::iter::once(command.get_program())
        .chain(command.get_args())
        .map(|w| {
            let w = w.to_string_lossy();
            if w.contains(' ') || w.is_empty() { quoted(&w) } else { w.into_owned() }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The last lines of `path`, on one line.
fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(LOG_TAIL_LINES)..].join(" / ")
}

impl RemoteHosts {
    /// Joins the run's control plane at the learner's router; the agents are launched by the
    /// fleet ([`supervision::Remote::launch`]).
    pub fn open(config: &TrainConfig, run_id: &RunId, tls_dir: &Path, logs: &Path) -> anyhow::Result<RemoteHosts> {
        let remote = config.system.remote.clone().context("a run without remote hosts")?;
        let endpoint = remote.listen_address()?;
        let launcher_tls = TlsFiles::in_dir(tls_dir, &transport_zenoh::certificate_name("launcher", None));
        let control =
            LauncherControl::open(run_id, endpoint, &launcher_tls).context("cannot join the run's network")?;
        let read =
            |path: &Path| std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()));
        let mut hosts = Vec::new();
        for host in &remote.hosts {
            let files = TlsFiles::in_dir(tls_dir, &transport_zenoh::certificate_name("agent", Some(&host.name)));
            let bundle = Bundle {
                run_id: run_id.as_str().to_owned(),
                endpoint,
                launch: 0,
                config: config.clone(),
                ca: read(&files.ca)?,
                certificate: read(&files.certificate)?,
                key: read(&files.key)?,
            };
            let log = logs.join(format!("agent-{}.log", host.name));
            hosts.push(Host { name: host.name.clone(), bundle, log, launches: Vec::new() });
        }
        Ok(RemoteHosts { control, remote, hosts, logs: logs.to_owned(), pending_notes: Vec::new() })
    }

    fn start_launch(&mut self, host: &str, number: u32) -> anyhow::Result<()> {
        let remote = &self.remote;
        let host = self.hosts.iter_mut().find(|h| h.name == host).context("not a host of the run")?;
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&host.log)
            .with_context(|| format!("cannot open {}", host.log.display()))?;
        let mut command = launch_command(remote, &host.name);
        command.stdin(Stdio::piped()).stdout(file.try_clone()?).stderr(file);
        experiment::end_with_parent(&mut command);
        let text = shown(&command);
        let mut child = command.spawn().with_context(|| format!("cannot run `{text}`"))?;
        let mut stdin = child.stdin.take().context("the launch command's stdin")?;
        host.bundle.launch = number;
        let line = serde_json::to_string(&host.bundle).expect("bundles serialise") + "\n";
        // A launch command that died at once is reported through its exit.
        let _ = stdin.write_all(line.as_bytes()).and_then(|()| stdin.flush());
        self.pending_notes.push(format!(
            "the agent of {} is started by `{text}` (launch {number}; log {})",
            host.name,
            host.log.display()
        ));
        host.launches.push(Launch { number, child, stdin: Some(stdin), command: text, ended: false });
        Ok(())
    }

    /// Takes what arrived and which launch commands ended: remote heartbeats go to
    /// `heartbeats`, the rest is returned.
    pub fn poll(&mut self, heartbeats: &mut HeartbeatWatch, log: &mut LauncherLog) -> anyhow::Result<Vec<HostEvent>> {
        for line in self.pending_notes.drain(..) {
            log.note(&line);
        }
        let mut events = Vec::new();
        for message in self.control.receive(Duration::ZERO) {
            match message {
                Incoming::Heartbeat(who, _) => {
                    if let Some(id) = who.strip_prefix("actor/").and_then(|id| id.parse().ok()) {
                        heartbeats.beat((Role::Actor, id));
                    }
                }
                Incoming::Agent(state) => events.push(HostEvent::State(state)),
                Incoming::Refused(why) => log.note(&format!("refused a control message: {why}")),
                Incoming::Liveness(_) | Incoming::Stop | Incoming::Command(_) => {}
            }
        }
        for host in &mut self.hosts {
            for launch in host.launches.iter_mut().filter(|l| !l.ended) {
                if let Some(status) = launch.child.try_wait()? {
                    launch.ended = true;
                    launch.stdin = None;
                    events.push(HostEvent::LaunchEnded {
                        host: host.name.clone(),
                        launch: launch.number,
                        how: format!("{} (`{}`)", describe(status), launch.command),
                        log_tail: log_tail(&host.log),
                    });
                }
            }
            // What ended is reaped; the newest launch is kept.
            let newest = host.launches.iter().map(|l| l.number).max();
            host.launches.retain(|l| !l.ended || Some(l.number) == newest);
        }
        self.control.refresh()?;
        Ok(events)
    }

    /// Stops every agent: the stop on the network, then the end of their lifelines; waits up to
    /// `grace` for the launch commands to end and kills the rest.
    pub fn stop(&mut self, grace: Duration, log: &mut LauncherLog) {
        if let Err(e) = self.control.stop() {
            log.note(&format!("could not send the stop to the remote hosts: {e}"));
        }
        for host in &mut self.hosts {
            let _ = self.control.command(&host.name, &AgentCommand::Stop);
            // The end of its lifeline stops an agent that the network no longer reaches (the
            // learner's router is gone once the learner has exited).
            for launch in &mut host.launches {
                launch.stdin = None;
            }
        }
        let running = |hosts: &mut Vec<Host>| {
            hosts.iter_mut().flat_map(|h| h.launches.iter_mut()).any(|l| matches!(l.child.try_wait(), Ok(None)))
        };
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline && running(&mut self.hosts) {
            let _ = self.control.refresh();
            std::thread::sleep(Duration::from_millis(100));
        }
        for host in &mut self.hosts {
            for launch in &mut host.launches {
                if matches!(launch.child.try_wait(), Ok(None)) {
                    log.note(&format!("the agent of {} did not stop in time; ending its launch command", host.name));
                    let _ = launch.child.kill();
                    let _ = launch.child.wait();
                }
            }
        }
        log.note(&format!("remote hosts stopped (agent logs in {})", self.logs.display()));
    }
}

impl supervision::Remote for RemoteHosts {
    fn assign(&mut self, host: &str, assignment: &Assignment) {
        // A command that cannot be sent now is sent again within a second.
        if let Err(e) = self.control.command(host, &AgentCommand::Assign(assignment.clone())) {
            self.pending_notes.push(format!("could not send {host} its assignment: {e}"));
        }
    }

    fn launch(&mut self, host: &str, launch: u32) -> Result<(), String> {
        self.start_launch(host, launch).map_err(|e| format!("{e:#}"))
    }
}

/// A launch command that cannot be used.
pub fn check_launch(launch: &str) -> anyhow::Result<()> {
    if !matches!(launch, "ssh" | "srun") && !launch.contains("{command}") {
        bail!("--launch {launch:?} is not ssh, srun or a command with {{command}} (and usually {{host}}) in it");
    }
    Ok(())
}
