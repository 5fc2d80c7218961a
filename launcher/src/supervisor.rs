//! The processes of one launch of a run and their supervision: start the learner and wait
//! until it has set up the run, start the evaluation actor and the actors, watch them
//! (restart what crashed or hung, show progress), and finish (let the evaluations complete,
//! stop everyone, remove the run's shared memory, record the outcome).

use crate::heartbeats::{HeartbeatWatch, Liveness, Who};
use crate::progress_view::ProgressView;
use crate::remote::{HostEvent, RemoteHosts};
use anyhow::{Context, bail};
use protocol::{Command, Control, Role, RunId};
use runconfig::{RunPhase, RunState, TrainConfig};
use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use transport_shm::{ControlPublisher, ProcessNode, ProgressSubscriber};
use transport_zenoh::control::StartKind;

/// Restarts of the evaluation actor a run allows: one that fails again and again fails on
/// something a restart cannot mend (a bad policy file, say), and the run then reports the
/// evaluation points it lacks.
const EVAL_RESTARTS: u32 = 10;

/// How long the evaluation actor may take for the saved policies after training ended.
const EVAL_TAIL: Duration = Duration::from_secs(600);

/// How often the watch loop looks at the processes.
const LOOK_EVERY: Duration = Duration::from_millis(200);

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

/// One supervised child process.
struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
}

impl Proc {
    /// Kills the process (SIGKILL also ends a stopped one) and reaps it.
    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Where a training actor runs.
enum Place {
    /// A process of this host.
    Local(Proc),
    /// On a remote host, through its agent: not started yet (the agent has not joined), or
    /// started and, once it ended, how.
    Remote { host: String, started: bool, ended: Option<(bool, String)> },
}

/// A training actor with its generation and whether it finished (exit code 0).
struct ActorProc {
    id: u32,
    place: Place,
    generation: u32,
    finished: bool,
    /// The remote host it belongs on (`None`: this host); it runs here while that host is lost.
    home: Option<String>,
    /// Stopped here to move back to its home host, which joined again.
    moving: bool,
    log: PathBuf,
}

impl ActorProc {
    fn name(&self) -> String {
        match &self.place {
            Place::Remote { host, .. } => format!("actor {} (on {host})", self.id),
            Place::Local(_) => format!("actor {}", self.id),
        }
    }
}

/// How the run's processes are started: binaries, the arguments every process gets, assets.
pub struct Spawner {
    pub learner_bin: PathBuf,
    pub actor_bin: PathBuf,
    pub assets: Option<PathBuf>,
    pub run_dir: PathBuf,
    pub run_id: RunId,
    pub resume: bool,
}

impl Spawner {
    fn base(&self, resume: bool) -> Vec<String> {
        let mut args = vec![
            "--run-dir".to_owned(),
            self.run_dir.to_string_lossy().into_owned(),
            "--run-id".to_owned(),
            self.run_id.as_str().to_owned(),
        ];
        if resume {
            args.push("--resume".to_owned());
        }
        args
    }

    fn learner(&self, log: &Path) -> anyhow::Result<Proc> {
        spawn(&self.learner_bin, &self.base(self.resume), "learner", log, self.assets.as_deref())
    }

    /// The evaluation actor; a `restart` appends to `eval.csv` from the first evaluation point
    /// without a row (the policy files of the points it missed are still there).
    fn eval_actor(&self, restart: bool, log: &Path) -> anyhow::Result<Proc> {
        let mut args = self.base(self.resume || restart);
        args.push("--eval".to_owned());
        spawn(&self.actor_bin, &args, "evaluation actor", log, self.assets.as_deref())
    }

    /// Actor `id` in its `generation`; `replaces` one that stopped while the others went on.
    fn actor(&self, id: u32, generation: u32, replaces: bool, log: &Path) -> anyhow::Result<Proc> {
        let mut args = self.base(self.resume);
        args.extend(["--actor-id".to_owned(), id.to_string(), "--generation".to_owned(), generation.to_string()]);
        if replaces {
            args.push("--replaces".to_owned());
        }
        spawn(&self.actor_bin, &args, &format!("actor {id}"), log, self.assets.as_deref())
    }
}

fn spawn(bin: &Path, args: &[String], name: &str, log: &Path, assets: Option<&Path>) -> anyhow::Result<Proc> {
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    let mut command = std::process::Command::new(bin);
    let stdout = file.try_clone().with_context(|| format!("cannot share {}", log.display()))?;
    command.args(args).stdin(Stdio::null()).stdout(stdout).stderr(file);
    if let Some(assets) = assets {
        command.env(tasks::ASSETS_ENV, assets);
    }
    // The run's processes end with their launcher: if it is killed (kill -9 included), they
    // get SIGTERM and shut down as on Ctrl-C (the learner writes its checkpoint).
    experiment::end_with_parent(&mut command);
    let child = command.spawn().with_context(|| format!("cannot start {} ({})", name, bin.display()))?;
    Ok(Proc { name: name.to_owned(), child, log: log.to_owned() })
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("signal {signal}"),
        _ => "unknown status".to_owned(),
    }
}

/// The last `error:` line a process wrote to its log, for the launcher's own message.
fn error_line(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines().rev().find(|l| l.starts_with("error:")).map_or("no error line in its log".to_owned(), str::to_owned)
}

/// The run's shared memory, joined by the launcher.
pub struct Channels {
    pub node: ProcessNode,
    pub control: ControlPublisher,
    pub progress: ProgressSubscriber,
}

/// One launch of a run, from its learner's start to the recorded outcome.
pub struct Supervisor {
    config: TrainConfig,
    logs: PathBuf,
    log: LauncherLog,
    state: RunState,
    spawner: Spawner,
    channels: Channels,
    learner: Proc,
    /// Set when the launcher killed a hung learner: its exit is then explained.
    learner_hung: Option<u64>,
    eval: Option<Proc>,
    actors: Vec<ActorProc>,
    heartbeats: HeartbeatWatch,
    hang_timeout: Option<Duration>,
    remote: Option<RemoteHosts>,
    /// A termination request was seen (iceoryx2 reports one only once).
    interrupted: bool,
}

impl Supervisor {
    /// Starts the learner and waits until it has set up the run (on resume: loaded the
    /// checkpoint, cut the logs, removed newer policy files); the other processes read those,
    /// so they start after it. Then starts the evaluation actor and the actors.
    pub fn start(
        config: TrainConfig,
        mut log: LauncherLog,
        mut state: RunState,
        spawner: Spawner,
        mut channels: Channels,
        hang_timeout: Option<Duration>,
    ) -> anyhow::Result<Supervisor> {
        let logs = spawner.run_dir.join("logs");
        // The learner reads its certificate at start: they are made first.
        let tls_dir = match &config.system.remote {
            Some(remote) => Some(crate::remote::certificates(&spawner.run_dir, &spawner.run_id, remote)?),
            None => None,
        };
        channels.control.publish(&Control::new(Command::Start))?;
        let mut learner = spawner.learner(&logs.join("learner.log"))?;
        // A learner that exits at once, successfully, resumed a run trained to its end (whose
        // progress may be gone with it): only evaluations can be missing, and no actor is needed.
        let trained_already = loop {
            if channels.progress.latest()?.is_some() {
                break false;
            }
            if let Some(status) = learner.child.try_wait()? {
                if status.success() && spawner.resume {
                    break true;
                }
                bail!(
                    "the learner stopped with {} before starting the run: {} (log: {})",
                    describe(status),
                    error_line(&learner.log),
                    learner.log.display()
                );
            }
            if channels.node.termination_requested() {
                learner.kill();
                bail!("interrupted while the learner was starting (logs in {})", logs.display());
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        state.phase = RunPhase::Running;
        log.save_state(&state, &spawner.run_dir);
        let mut eval = Some(spawner.eval_actor(false, &logs.join("eval-actor.log"))?);
        let mut actors = Vec::new();
        let remote_config = config.system.remote.clone();
        for id in (0..config.system.actors).filter(|_| !trained_already) {
            // A resumed actor gets a generation (and so a noise and seed stream) that no
            // earlier launch of the run used.
            let generation = state.actor_generations[id as usize];
            let log_path = logs.join(format!("actor-{id}.log"));
            let home = remote_config.as_ref().and_then(|r| r.host_of(id, config.system.actors)).map(|h| h.name.clone());
            let place = match &home {
                // Started when its host's agent joins.
                Some(host) => Place::Remote { host: host.clone(), started: false, ended: None },
                None => {
                    log.note(&format!("actor {id} starts as generation {generation}"));
                    Place::Local(spawner.actor(id, generation, false, &log_path)?)
                }
            };
            actors.push(ActorProc { id, place, generation, finished: false, home, moving: false, log: log_path });
        }
        let remote = match (&tls_dir, trained_already) {
            (Some(tls_dir), false) => match RemoteHosts::start(&config, &spawner.run_id, tls_dir, &logs, &mut log) {
                Ok(remote) => Some(remote),
                Err(e) => {
                    // Nothing of this launch may outlive the failed start.
                    let mut started: Vec<&mut Proc> = actors
                        .iter_mut()
                        .filter_map(|a| match &mut a.place {
                            Place::Local(proc_) => Some(proc_),
                            Place::Remote { .. } => None,
                        })
                        .collect();
                    started.push(&mut learner);
                    started.extend(eval.as_mut());
                    started.iter_mut().for_each(|p| p.kill());
                    return Err(e);
                }
            },
            _ => None,
        };
        let heartbeats = HeartbeatWatch::new(&channels.node, hang_timeout)?;
        Ok(Supervisor {
            heartbeats,
            config,
            logs,
            log,
            state,
            spawner,
            channels,
            learner,
            learner_hung: None,
            eval,
            actors,
            hang_timeout,
            remote,
            interrupted: false,
        })
    }

    /// Watches the run until the learner ends (its outcome) or a termination request.
    pub fn watch(&mut self, view: &mut ProgressView) -> anyhow::Result<()> {
        loop {
            std::thread::sleep(LOOK_EVERY);
            if self.channels.node.termination_requested() {
                self.interrupted = true;
                bail!("interrupted: the run was stopped before its end (logs in {})", self.logs.display());
            }
            if let Some(p) = self.channels.progress.latest()? {
                view.show(&p);
            }
            for line in self.check_heartbeats(&self.expected_beats())? {
                view.println(&line);
            }
            if let Some(status) = self.learner.child.try_wait()? {
                return self.learner_outcome(status);
            }
            for line in self.watch_remote()? {
                view.println(&line);
            }
            for line in self.supervise_actors()? {
                view.println(&line);
            }
            if let Some(line) = self.supervise_eval()? {
                view.println(&line);
            }
        }
    }

    /// The processes that should be beating now.
    fn expected_beats(&self) -> Vec<Who> {
        let mut expected: Vec<Who> = self
            .actors
            .iter()
            .filter(|a| !a.finished && !matches!(a.place, Place::Remote { started: false, .. }))
            .map(|a| (Role::Actor, a.id))
            .collect();
        expected.push((Role::Learner, 0));
        if self.eval.is_some() {
            expected.push((Role::EvalActor, 0));
        }
        expected
    }

    /// Logs what the heartbeats show and kills a hung process; the next look at its exit
    /// status replaces it (actors, the evaluation actor) or ends the run (the learner).
    /// Returns the lines to show.
    fn check_heartbeats(&mut self, expected: &[Who]) -> anyhow::Result<Vec<String>> {
        let found = self.heartbeats.check(expected)?;
        let mut lines = Vec::new();
        for found in found {
            let line = found.line(self.hang_timeout);
            self.log.note(&line);
            lines.push(line);
            if let Liveness::Hung { who, secs } = found {
                self.kill_hung(who, secs);
            }
        }
        Ok(lines)
    }

    fn kill_hung(&mut self, who: Who, secs: u64) {
        match who.0 {
            Role::Actor => match self.actors.iter_mut().find(|a| a.id == who.1).map(|a| &mut a.place) {
                Some(Place::Local(proc_)) => proc_.kill(),
                Some(Place::Remote { host, .. }) => {
                    // Its agent terminates it, then kills it; the exit it reports restarts it.
                    if let Some(remote) = &self.remote
                        && let Err(e) = remote.stop_actor(host, who.1)
                    {
                        self.log.note(&format!("could not ask {host} to stop hung actor {}: {e}", who.1));
                    }
                }
                None => {}
            },
            Role::EvalActor => {
                if let Some(eval) = self.eval.as_mut() {
                    eval.kill();
                }
            }
            Role::Learner => {
                self.learner_hung = Some(secs);
                self.learner.kill();
            }
            Role::Launcher => {}
        }
        self.heartbeats.replaced(who);
    }

    fn learner_outcome(&self, status: ExitStatus) -> anyhow::Result<()> {
        if status.success() {
            return Ok(());
        }
        if let Some(secs) = self.learner_hung {
            bail!(
                "the learner sent no heartbeat for {secs} s (hung) and was killed; `anf train --resume {}` \
                 continues from its last checkpoint (log: {})",
                self.spawner.run_dir.display(),
                self.learner.log.display()
            );
        }
        bail!(
            "the learner stopped with {}: {} (log: {})",
            describe(status),
            error_line(&self.learner.log),
            self.learner.log.display()
        )
    }

    /// Starts remote actors whose agent joined, restarts the actors that crashed (or were killed
    /// as hung) where they belong, and moves back those that ran here while their host was lost;
    /// one that exits 0 saw the run end and is finished, not crashed.
    fn supervise_actors(&mut self) -> anyhow::Result<Vec<String>> {
        let mut lines = Vec::new();
        for i in 0..self.actors.len() {
            let actor = &mut self.actors[i];
            if actor.finished {
                continue;
            }
            let ended = match &mut actor.place {
                Place::Local(proc_) => proc_.child.try_wait()?.map(|status| (status.success(), describe(status))),
                Place::Remote { host, started: false, .. } => {
                    if self.remote.as_ref().is_some_and(|r| r.is_ready(host)) {
                        let host = host.clone();
                        self.start_remote(i, &host, false)?;
                    }
                    continue;
                }
                Place::Remote { ended, .. } => ended.take(),
            };
            let Some((success, how)) = ended else { continue };
            let actor = &mut self.actors[i];
            if actor.moving {
                actor.moving = false;
                let host = actor.home.clone().expect("only an actor with a home moves");
                self.log.note(&format!("{} stopped here ({how}) to move back to {host}", actor.name()));
                self.start_remote(i, &host, true)?;
                continue;
            }
            if success {
                self.log.note(&format!("{} finished", actor.name()));
                actor.finished = true;
                continue;
            }
            let line =
                format!("{} stopped with {how}; restarting it as generation {}", actor.name(), actor.generation + 1);
            self.log.note(&line);
            lines.push(line);
            self.state.actor_restarts += 1;
            match actor.place {
                Place::Remote { ref host, .. } if self.remote.as_ref().is_some_and(|r| r.is_ready(host)) => {
                    let host = host.clone();
                    self.start_remote(i, &host, true)?;
                }
                _ => self.start_local(i, true)?,
            }
        }
        Ok(lines)
    }

    /// Starts actor `i` on this host as its next generation (`replaces`: one that ran), or as
    /// the generation it has if it never ran.
    fn start_local(&mut self, i: usize, replaces: bool) -> anyhow::Result<()> {
        let actor = &mut self.actors[i];
        if replaces {
            actor.generation += 1;
        }
        self.state.actor_generations[actor.id as usize] = actor.generation;
        self.log.save_state(&self.state, &self.spawner.run_dir);
        self.log.note(&format!("actor {} starts as generation {}", actor.id, actor.generation));
        actor.place = Place::Local(self.spawner.actor(actor.id, actor.generation, replaces, &actor.log)?);
        self.heartbeats.replaced((Role::Actor, actor.id));
        Ok(())
    }

    /// Asks `host`'s agent to start actor `i` (`replaces`: as the next generation of one that
    /// ran).
    fn start_remote(&mut self, i: usize, host: &str, replaces: bool) -> anyhow::Result<()> {
        let remote = self.remote.as_ref().expect("remote actors come with remote hosts");
        let actor = &mut self.actors[i];
        if replaces {
            actor.generation += 1;
        }
        let start = if replaces {
            StartKind::Replacing
        } else if self.spawner.resume {
            StartKind::Joining
        } else {
            StartKind::Fresh
        };
        self.state.actor_generations[actor.id as usize] = actor.generation;
        self.log.save_state(&self.state, &self.spawner.run_dir);
        self.log.note(&format!("actor {} starts on {host} as generation {}", actor.id, actor.generation));
        remote.start_actor(host, actor.id, actor.generation, start)?;
        actor.place = Place::Remote { host: host.to_owned(), started: true, ended: None };
        self.heartbeats.replaced((Role::Actor, actor.id));
        Ok(())
    }

    /// What the remote hosts reported: an actor's end, a host lost (its actors come here) or
    /// back (its actors go home).
    fn watch_remote(&mut self) -> anyhow::Result<Vec<String>> {
        let Some(remote) = self.remote.as_mut() else { return Ok(Vec::new()) };
        let events = remote.poll(&mut self.heartbeats, &mut self.log)?;
        let mut lines = Vec::new();
        for event in events {
            match event {
                HostEvent::Exited { actor_id, generation, success, how } => {
                    if let Some(actor) = self.actors.iter_mut().find(|a| a.id == actor_id && a.generation == generation)
                        && let Place::Remote { ended, .. } = &mut actor.place
                    {
                        *ended = Some((success, how));
                    }
                }
                HostEvent::Lost(host) => {
                    let line = format!("{host} is lost: its actors run on this host until it joins again");
                    self.log.note(&line);
                    lines.push(line);
                    for i in 0..self.actors.len() {
                        let actor = &self.actors[i];
                        let Place::Remote { host: h, started, .. } = &actor.place else { continue };
                        if *h != host || actor.finished {
                            continue;
                        }
                        let ran = *started;
                        self.state.actor_restarts += u32::from(ran);
                        self.start_local(i, ran)?;
                    }
                }
                HostEvent::Ready(host) => {
                    for actor in self.actors.iter_mut() {
                        if actor.home.as_deref() == Some(host.as_str())
                            && !actor.finished
                            && let Place::Local(proc_) = &actor.place
                        {
                            // It stops cleanly (its transitions sent); its exit starts it at home.
                            actor.moving = true;
                            let _ = rustix::process::kill_process(
                                rustix::process::Pid::from_child(&proc_.child),
                                rustix::process::Signal::TERM,
                            );
                            let line = format!("{host} joined again: actor {} moves back to it", actor.id);
                            self.log.note(&line);
                            lines.push(line);
                        }
                    }
                }
            }
        }
        Ok(lines)
    }

    /// Restarts a failed evaluation actor (at most [`EVAL_RESTARTS`] times in a run); one that
    /// exits 0 has evaluated every point.
    fn supervise_eval(&mut self) -> anyhow::Result<Option<String>> {
        let Some(eval) = self.eval.as_mut() else { return Ok(None) };
        let Some(status) = eval.child.try_wait()? else { return Ok(None) };
        if status.success() {
            self.eval = None;
            return Ok(None);
        }
        let line = if self.state.eval_restarts < EVAL_RESTARTS {
            self.state.eval_restarts += 1;
            *eval = self.spawner.eval_actor(true, &eval.log)?;
            self.heartbeats.replaced((Role::EvalActor, 0));
            format!(
                "the evaluation actor stopped with {} (see {}); restarting it at the first evaluation point \
                 without a row",
                describe(status),
                eval.log.display()
            )
        } else {
            let line = format!(
                "the evaluation actor stopped with {} (see {}), not restarted after {EVAL_RESTARTS} restarts",
                describe(status),
                eval.log.display()
            );
            self.eval = None;
            line
        };
        self.log.note(&line);
        self.log.save_state(&self.state, &self.spawner.run_dir);
        Ok(Some(line))
    }

    /// Lets the evaluation actor finish the saved policies after a successful training,
    /// checks that every evaluation point has its row, stops every process, removes the run's
    /// shared memory and records the outcome in `run_state.json`. Returns the run state.
    pub fn finish(mut self, trained: anyhow::Result<()>) -> anyhow::Result<RunState> {
        let mut outcome = trained;
        if outcome.is_ok() {
            outcome = self.finish_evaluations();
        }
        self.channels.control.publish(&Control::new(Command::Stop))?;
        if let Some(remote) = self.remote.as_mut() {
            remote.stop(Duration::from_secs(12), &mut self.log);
        }
        let mut everyone: Vec<&mut Proc> = self
            .actors
            .iter_mut()
            .filter_map(|a| match &mut a.place {
                Place::Local(proc_) => Some(proc_),
                Place::Remote { .. } => None,
            })
            .collect();
        everyone.push(&mut self.learner);
        everyone.extend(self.eval.as_mut());
        stop_all(&mut everyone, &mut self.log);
        let interrupted = self.interrupted || self.channels.node.termination_requested();
        drop(self.heartbeats);
        drop(self.channels);
        match transport_shm::remove_run_resources(&self.spawner.run_id) {
            Ok(report) => self.log.note(&format!("removed shared memory: {report:?}")),
            Err(e) => self.log.note(&format!("could not remove shared memory: {e}")),
        }
        (self.state.phase, self.state.message) = match &outcome {
            Ok(()) => (RunPhase::Finished, None),
            Err(e) if interrupted => (RunPhase::Interrupted, Some(format!("{e:#}"))),
            Err(e) => (RunPhase::Failed, Some(format!("{e:#}"))),
        };
        self.log.save_state(&self.state, &self.spawner.run_dir);
        outcome.map(|()| self.state)
    }

    /// Training is complete; a run without its evaluations is not.
    fn finish_evaluations(&mut self) -> anyhow::Result<()> {
        let deadline = Instant::now() + EVAL_TAIL;
        while self.eval.is_some() && Instant::now() < deadline && !self.channels.node.termination_requested() {
            // Training has ended: only the evaluation actor is watched.
            for line in self.check_heartbeats(&[(Role::EvalActor, 0)])?.into_iter().chain(self.supervise_eval()?) {
                eprintln!("{line}");
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let run_dir = &self.spawner.run_dir;
        let evaluated = runconfig::evaluated_points(run_dir);
        let missing: Vec<u64> = self.config.evaluation_points().filter(|p| !evaluated.contains(p)).collect();
        if let Some(first) = missing.first() {
            bail!(
                "the run trained to its end, but {} of its {} evaluation points have no row in eval.csv (the first: \
                 train step {first}); `anf train --resume {}` evaluates them from the saved policies (logs in {})",
                missing.len(),
                self.config.evaluation_points().count(),
                run_dir.display(),
                self.logs.display()
            );
        }
        Ok(())
    }
}

/// Waits up to 10 s for every child to exit after the stop command, then kills the rest.
fn stop_all(procs: &mut [&mut Proc], log: &mut LauncherLog) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let running =
            procs.iter_mut().map(|p| matches!(p.child.try_wait(), Ok(None))).filter(|running| *running).count();
        if running == 0 || Instant::now() > deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    for p in procs.iter_mut() {
        if matches!(p.child.try_wait(), Ok(None)) {
            log.note(&format!("{} did not stop in time; killing it", p.name));
            p.kill();
        }
    }
}
