//! Actors on other hosts, seen from the launcher: the run's certificates, one agent per host
//! started through the launch command (ssh, srun or the site's own) with the run's bundle on
//! its stdin, what the agents report, remote heartbeats, and which hosts are up.

use crate::agent_cmd::Bundle;
use crate::heartbeats::HeartbeatWatch;
use crate::supervisor::LauncherLog;
use anyhow::{Context, bail};
use protocol::{Role, RunId};
use runconfig::{RemoteConfig, TrainConfig};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};
use transport_zenoh::TlsFiles;
use transport_zenoh::control::{AgentCommand, AgentEvent, Incoming, LauncherControl, StartKind};

/// What happened on a remote host that the supervisor acts on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HostEvent {
    /// The agent of this host joined and takes commands.
    Ready(String),
    /// An actor process ended on its host.
    Exited {
        /// The actor.
        actor_id: u32,
        /// Its generation.
        generation: u32,
        /// Exit code 0: it finished.
        success: bool,
        /// How it ended, for the log.
        how: String,
    },
    /// The host has been gone for the host timeout: its actors must run elsewhere.
    Lost(String),
}

/// One remote host.
struct Host {
    name: String,
    launch: Child,
    /// Its lifeline: kept open while the run goes on.
    stdin: Option<ChildStdin>,
    ready: bool,
    /// Since when its agent is missing: not joined yet, its token vanished or its launch
    /// command ended.
    gone_since: Option<Instant>,
    lost: bool,
}

/// The run's remote hosts.
pub struct RemoteHosts {
    control: LauncherControl,
    hosts: Vec<Host>,
    timeout: Duration,
    logs: PathBuf,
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

impl RemoteHosts {
    /// Joins the run's control plane at the learner's router and starts every host's agent
    /// with the run's bundle on its stdin.
    pub fn start(
        config: &TrainConfig,
        run_id: &RunId,
        tls_dir: &Path,
        logs: &Path,
        log: &mut LauncherLog,
    ) -> anyhow::Result<RemoteHosts> {
        let remote = config.system.remote.as_ref().context("a run without remote hosts")?;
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
                config: config.clone(),
                ca: read(&files.ca)?,
                certificate: read(&files.certificate)?,
                key: read(&files.key)?,
            };
            let log_path = logs.join(format!("agent-{}.log", host.name));
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&log_path)
                .with_context(|| format!("cannot open {}", log_path.display()))?;
            let mut command = launch_command(remote, &host.name);
            command.stdin(Stdio::piped()).stdout(file.try_clone()?).stderr(file);
            experiment::end_with_parent(&mut command);
            let mut launch =
                command.spawn().with_context(|| format!("cannot start the agent of {} ({:?})", host.name, command))?;
            let mut stdin = launch.stdin.take().context("the launch command's stdin")?;
            let line = serde_json::to_string(&bundle).expect("bundles serialise") + "\n";
            // A launch command that died at once shows as a lost host.
            let _ = stdin.write_all(line.as_bytes()).and_then(|()| stdin.flush());
            log.note(&format!("agent of {} starts ({:?}), log {}", host.name, command, log_path.display()));
            hosts.push(Host {
                name: host.name.clone(),
                launch,
                stdin: Some(stdin),
                ready: false,
                // A host that does not join within the timeout (a slow ssh, a Slurm step
                // still queued) is lost until it does: the run goes on meanwhile.
                gone_since: Some(Instant::now()),
                lost: false,
            });
        }
        Ok(RemoteHosts {
            control,
            hosts,
            timeout: Duration::from_secs(remote.host_timeout_secs),
            logs: logs.to_owned(),
        })
    }

    /// Whether `host`'s agent takes commands.
    pub fn is_ready(&self, host: &str) -> bool {
        self.hosts.iter().any(|h| h.name == host && h.ready && !h.lost)
    }

    /// Asks `host`'s agent to start actor `actor_id` as `generation`.
    pub fn start_actor(&self, host: &str, actor_id: u32, generation: u32, start: StartKind) -> anyhow::Result<()> {
        self.control.command(host, &AgentCommand::Start { actor_id, generation, start })?;
        Ok(())
    }

    /// Asks `host`'s agent to stop actor `actor_id` (terminated, then killed after a grace).
    pub fn stop_actor(&self, host: &str, actor_id: u32) -> anyhow::Result<()> {
        self.control.command(host, &AgentCommand::StopActor { actor_id })?;
        Ok(())
    }

    /// Takes what arrived: remote heartbeats go to `heartbeats`, the rest is returned.
    pub fn poll(&mut self, heartbeats: &mut HeartbeatWatch, log: &mut LauncherLog) -> anyhow::Result<Vec<HostEvent>> {
        let mut events = Vec::new();
        for message in self.control.receive(Duration::ZERO) {
            match message {
                Incoming::Heartbeat(who, beat) => {
                    if let Some(id) = who.strip_prefix("actor/").and_then(|id| id.parse().ok()) {
                        heartbeats.beat((Role::Actor, id));
                    }
                    let _ = beat;
                }
                Incoming::Liveness(liveness) => {
                    if let Some(name) = liveness.who.strip_prefix("agent/")
                        && let Some(host) = self.hosts.iter_mut().find(|h| h.name == name)
                    {
                        if liveness.alive && host.lost && host.ready {
                            // Back after it was lost (a partition healed): its actors move home.
                            host.lost = false;
                            host.gone_since = None;
                            log.note(&format!("the agent of {name} is back"));
                            events.push(HostEvent::Ready(name.to_owned()));
                        } else if liveness.alive {
                            host.gone_since = None;
                        } else if host.gone_since.is_none() {
                            log.note(&format!("the agent of {name} is gone (its liveliness token vanished)"));
                            host.gone_since = Some(Instant::now());
                        }
                    }
                }
                Incoming::Agent(AgentEvent::Ready { host: name }) => {
                    if let Some(host) = self.hosts.iter_mut().find(|h| h.name == name && !h.ready) {
                        host.ready = true;
                        host.lost = false;
                        host.gone_since = None;
                        log.note(&format!("the agent of {name} joined"));
                        events.push(HostEvent::Ready(name));
                    }
                }
                Incoming::Agent(AgentEvent::Started { host, actor_id, generation, pid }) => {
                    log.note(&format!("actor {actor_id} generation {generation} runs on {host} as pid {pid}"));
                }
                Incoming::Agent(AgentEvent::Exited { host, actor_id, generation, code, signal }) => {
                    let how = match (code, signal) {
                        (Some(code), _) => format!("exit code {code} on {host}"),
                        (None, Some(signal)) => format!("signal {signal} on {host}"),
                        _ => format!("an unknown status on {host}"),
                    };
                    events.push(HostEvent::Exited { actor_id, generation, success: code == Some(0), how });
                }
                Incoming::Refused(why) => log.note(&format!("refused a control message: {why}")),
                Incoming::Stop | Incoming::Command(_) => {}
            }
        }
        for host in self.hosts.iter_mut().filter(|h| !h.lost) {
            if host.gone_since.is_none() && matches!(host.launch.try_wait(), Ok(Some(_))) {
                log.note(&format!("the launch command of {}'s agent ended", host.name));
                host.gone_since = Some(Instant::now());
            }
            if host.gone_since.is_some_and(|t| t.elapsed() >= self.timeout) {
                host.lost = true;
                log.note(&format!(
                    "{} has been gone for {:?}: its actors are placed elsewhere",
                    host.name, self.timeout
                ));
                events.push(HostEvent::Lost(host.name.clone()));
            }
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
            host.stdin = None;
        }
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline && self.hosts.iter_mut().any(|h| matches!(h.launch.try_wait(), Ok(None))) {
            let _ = self.control.refresh();
            std::thread::sleep(Duration::from_millis(100));
        }
        for host in &mut self.hosts {
            if matches!(host.launch.try_wait(), Ok(None)) {
                log.note(&format!("the agent of {} did not stop in time; ending its launch command", host.name));
                let _ = host.launch.kill();
                let _ = host.launch.wait();
            }
        }
        log.note(&format!("remote hosts stopped (agent logs in {})", self.logs.display()));
    }
}

/// A launch command that cannot be used.
pub fn check_launch(launch: &str) -> anyhow::Result<()> {
    if !matches!(launch, "ssh" | "srun") && !launch.contains("{command}") {
        bail!("--launch {launch:?} is not ssh, srun or a command with {{command}} (and usually {{host}}) in it");
    }
    Ok(())
}
