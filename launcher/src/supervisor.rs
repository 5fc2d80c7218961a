//! The processes of one launch of a run and their supervision: start the learner and wait
//! until it has set up the run, start the evaluation actor and the training actors, watch them
//! (what to restart, move or stop is `supervision::Fleet`'s; this holds the processes, the
//! network and the clock), show progress and who holds a stalled run back, and finish (let the
//! evaluations complete, stop everyone, remove the run's shared memory, record the outcome).

use crate::actor_kind::Program;
use crate::heartbeats::{HeartbeatWatch, Liveness, Who};
use crate::launcher_log::{LauncherLog, describe, exit_report};
use crate::progress_view::ProgressView;
use crate::remote::{HostEvent, RemoteHosts};
use anyhow::{Context, bail};
use protocol::agent::{Assignment, StartKind};
use protocol::{Command, Control, Role, RunId};
use runconfig::{RunPhase, RunState, TrainConfig};
use std::collections::BTreeMap;
use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use supervision::{Fleet, FleetError, Settings};
use transport_shm::{ControlPublisher, ProcessNode, ProgressSubscriber};

/// Restarts of the evaluation actor a run allows: one that fails again and again fails on
/// something a restart cannot mend (a bad policy file, say), and the run then reports the
/// evaluation points it lacks.
const EVAL_RESTARTS: u32 = 10;

/// How long the evaluation actor may take for the saved policies after training ended.
const EVAL_TAIL: Duration = Duration::from_secs(600);

/// How often the watch loop looks at the processes.
const LOOK_EVERY: Duration = Duration::from_millis(200);

/// A run whose learner takes no transition for this long (without a hang timeout) is
/// reported as stalled, with what each actor is doing.
const STALL_REPORT: Duration = Duration::from_secs(120);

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

    fn terminate(&self) {
        // A process that exited already has nothing to terminate.
        let _ =
            rustix::process::kill_process(rustix::process::Pid::from_child(&self.child), rustix::process::Signal::TERM);
    }
}

/// How the run's processes are started: binaries, the arguments every process gets, assets.
#[derive(Clone)]
pub struct Spawner {
    pub learner_bin: PathBuf,
    /// The actors' program, by the kind of the run's env (`actor_kind`).
    pub actor: Program,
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
        let learner = Program::binary(self.learner_bin.clone());
        spawn(&learner, &self.base(self.resume), "learner", log, self.assets.as_deref())
    }

    /// The evaluation actor; a `restart` appends to `eval.csv` from the first evaluation point
    /// without a row (the policy files of the points it missed are still there).
    fn eval_actor(&self, restart: bool, log: &Path) -> anyhow::Result<Proc> {
        let mut args = self.base(self.resume || restart);
        args.push("--eval".to_owned());
        spawn(&self.actor, &args, "evaluation actor", log, self.assets.as_deref())
    }

    /// Actor `id` in its `generation`; `replaces` one that stopped while the others went on.
    fn actor(&self, id: u32, generation: u32, replaces: bool, log: &Path) -> anyhow::Result<Proc> {
        let mut args = self.base(self.resume);
        args.extend(["--actor-id".to_owned(), id.to_string(), "--generation".to_owned(), generation.to_string()]);
        if replaces {
            args.push("--replaces".to_owned());
        }
        spawn(&self.actor, &args, &format!("actor {id}"), log, self.assets.as_deref())
    }
}

fn spawn(program: &Program, args: &[String], name: &str, log: &Path, assets: Option<&Path>) -> anyhow::Result<Proc> {
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    let mut command = program.command();
    let stdout = file.try_clone().with_context(|| format!("cannot share {}", log.display()))?;
    command.args(args).stdin(Stdio::null()).stdout(stdout).stderr(file);
    if let Some(assets) = assets {
        command.env(tasks::ASSETS_ENV, assets);
    }
    // The run's processes end with their launcher: if it is killed (kill -9 included), they
    // get SIGTERM and shut down as on Ctrl-C (the learner writes its checkpoint).
    experiment::end_with_parent(&mut command);
    let child = command.spawn().with_context(|| format!("cannot start {} ({})", name, program.describe()))?;
    Ok(Proc { name: name.to_owned(), child, log: log.to_owned() })
}

/// The last `error:` line a process wrote to its log, for the launcher's own message.
fn error_line(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines().rev().find(|l| l.starts_with("error:")).map_or("no error line in its log".to_owned(), str::to_owned)
}

/// The training actors that run on this host, by id, with their generation.
struct LocalActors {
    spawner: Spawner,
    logs: PathBuf,
    procs: BTreeMap<u32, (u32, Proc)>,
}

impl LocalActors {
    /// The actors whose process exited since the last look, with the generation and status.
    fn exited(&mut self) -> anyhow::Result<Vec<(u32, u32, ExitStatus)>> {
        let mut out = Vec::new();
        for (&id, (generation, proc_)) in &mut self.procs {
            if let Some(status) = proc_.child.try_wait()? {
                out.push((id, *generation, status));
            }
        }
        for (id, _, _) in &out {
            self.procs.remove(id);
        }
        Ok(out)
    }
}

impl supervision::Local for LocalActors {
    fn start(&mut self, actor_id: u32, generation: u32, start: StartKind) -> Result<(), String> {
        let log = self.logs.join(format!("actor-{actor_id}.log"));
        let proc_ = self
            .spawner
            .actor(actor_id, generation, start == StartKind::Replacing, &log)
            .map_err(|e| format!("{e:#}"))?;
        self.procs.insert(actor_id, (generation, proc_));
        Ok(())
    }

    fn terminate(&mut self, actor_id: u32) {
        if let Some((_, proc_)) = self.procs.get(&actor_id) {
            proc_.terminate();
        }
    }

    fn kill(&mut self, actor_id: u32) {
        if let Some((_, proc_)) = self.procs.get_mut(&actor_id) {
            let _ = proc_.child.kill();
        }
    }
}

/// The remote hosts, if the run has any.
struct Hosts(Option<RemoteHosts>);

impl supervision::Remote for Hosts {
    fn assign(&mut self, host: &str, assignment: &Assignment) {
        if let Some(remote) = &mut self.0 {
            remote.assign(host, assignment);
        }
    }

    fn launch(&mut self, host: &str, launch: u32) -> Result<(), String> {
        match &mut self.0 {
            Some(remote) => remote.launch(host, launch),
            None => Err(format!("the run has no remote host {host}")),
        }
    }
}

/// The run's shared memory, joined by the launcher.
pub struct Channels {
    pub node: ProcessNode,
    pub control: ControlPublisher,
    pub progress: ProgressSubscriber,
}

/// The learner's transitions and since when they stand still.
struct StallWatch {
    transitions: u64,
    since: Instant,
    reported: bool,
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
    fleet: Fleet<LocalActors, Hosts>,
    heartbeats: HeartbeatWatch,
    hang_timeout: Option<Duration>,
    stall: StallWatch,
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
        let remote = match (&tls_dir, trained_already) {
            (Some(tls_dir), false) => match RemoteHosts::open(&config, &spawner.run_id, tls_dir, &logs) {
                Ok(remote) => Some(remote),
                Err(e) => {
                    // Nothing of this launch may outlive the failed start.
                    learner.kill();
                    eval.as_mut().map(Proc::kill);
                    return Err(e);
                }
            },
            _ => None,
        };
        let actors = if trained_already { 0 } else { config.system.actors };
        let remote_config = config.system.remote.as_ref().filter(|_| !trained_already);
        let settings = Settings {
            homes: (0..actors)
                .map(|id| remote_config.and_then(|r| r.host_of(id, actors)).map(|h| h.name.clone()))
                .collect(),
            hosts: remote_config.map(|r| r.hosts.iter().map(|h| h.name.clone()).collect()).unwrap_or_default(),
            generations: state.actor_generations.clone(),
            resume: spawner.resume,
            host_timeout: Duration::from_secs(remote_config.map_or(30, |r| r.host_timeout_secs)),
            fall_back: remote_config.is_some_and(|r| r.fall_back),
        };
        let local = LocalActors { spawner: spawner.clone(), logs: logs.clone(), procs: BTreeMap::new() };
        let fleet = match Fleet::start(settings, local, Hosts(remote), Instant::now()) {
            Ok(fleet) => fleet,
            Err(e) => {
                learner.kill();
                eval.as_mut().map(Proc::kill);
                return Err(e.into());
            }
        };
        let heartbeats = HeartbeatWatch::new(&channels.node, hang_timeout)?;
        let mut supervisor = Supervisor {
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
            fleet,
            hang_timeout,
            stall: StallWatch { transitions: 0, since: Instant::now(), reported: false },
            interrupted: false,
        };
        supervisor.take_fleet_notes(&mut |_| {});
        Ok(supervisor)
    }

    /// Whether SIGINT or SIGTERM arrived (sticky: iceoryx2 reports each request once).
    fn terminated(&mut self) -> bool {
        if !self.interrupted && self.channels.node.termination_requested() {
            self.interrupted = true;
        }
        self.interrupted
    }

    /// Watches the run until the learner ends (its outcome) or a termination request.
    pub fn watch(&mut self, view: &mut ProgressView) -> anyhow::Result<()> {
        loop {
            std::thread::sleep(LOOK_EVERY);
            if self.terminated() {
                bail!("interrupted: the run was stopped before its end (logs in {})", self.logs.display());
            }
            if let Some(p) = self.channels.progress.latest()? {
                view.show(&p);
                self.watch_stall(p.transitions_received, view);
            }
            let expected = self.expected_beats();
            for line in self.check_heartbeats(&expected)? {
                view.println(&line);
            }
            if let Some(status) = self.learner.child.try_wait()? {
                return self.learner_outcome(status);
            }
            // What the fleet noted is shown even when it then fails (a failed launch says how).
            let outcome = self.watch_fleet();
            self.take_fleet_notes(&mut |line| view.println(line));
            outcome?;
            if let Some(line) = self.supervise_eval()? {
                view.println(&line);
            }
        }
    }

    /// What the processes and hosts did since the last look, handed to the fleet.
    fn watch_fleet(&mut self) -> anyhow::Result<()> {
        let logs = self.logs.clone();
        self.look_at_fleet().map_err(|e| match e.downcast::<FleetError>() {
            Ok(e) => fleet_failure(&logs, e),
            Err(e) => e,
        })
    }

    fn look_at_fleet(&mut self) -> anyhow::Result<()> {
        let now = Instant::now();
        let events = match self.fleet.remote().0.as_mut() {
            Some(remote) => remote.poll(&mut self.heartbeats, &mut self.log)?,
            None => Vec::new(),
        };
        for event in events {
            match event {
                HostEvent::State(state) => self.fleet.agent_state(&state, now)?,
                HostEvent::LaunchEnded { host, launch, how, log_tail } => {
                    self.fleet.launch_ended(&host, launch, &how, &log_tail, now);
                }
            }
        }
        for (id, generation, status) in self.fleet.local().exited()? {
            self.fleet.local_exited(id, generation, exit_report(status), now)?;
        }
        self.fleet.tick(now)?;
        Ok(())
    }

    /// Logs what the fleet noted (showing what it marks for the terminal through `show`) and
    /// records its generations and restarts.
    fn take_fleet_notes(&mut self, show: &mut dyn FnMut(&str)) {
        for note in self.fleet.take_notes() {
            self.log.note(&note.line);
            if note.show {
                show(&note.line);
            }
        }
        for id in self.fleet.take_started() {
            self.heartbeats.replaced((Role::Actor, id));
        }
        let generations = self.fleet.generations();
        let restarts = self.fleet.restarts();
        if generations != self.state.actor_generations || restarts != self.state.actor_restarts {
            self.state.actor_generations = generations;
            self.state.actor_restarts = restarts;
            self.log.save_state(&self.state, &self.spawner.run_dir);
        }
    }

    /// Reports a learner that took no transition for the hang timeout (or [`STALL_REPORT`]),
    /// naming what each actor is doing.
    fn watch_stall(&mut self, transitions: u64, view: &mut ProgressView) {
        if transitions != self.stall.transitions {
            self.stall = StallWatch { transitions, since: Instant::now(), reported: false };
            return;
        }
        let limit = self.hang_timeout.unwrap_or(STALL_REPORT);
        if self.stall.reported || self.stall.since.elapsed() < limit {
            return;
        }
        self.stall.reported = true;
        let actors: Vec<String> = (0..self.config.system.actors).map(|id| self.fleet.describe(id)).collect();
        let line = format!(
            "no progress for {} s: the learner has taken {transitions} transitions; {}",
            limit.as_secs(),
            actors.join("; ")
        );
        self.log.note(&line);
        view.println(&line);
    }

    /// The processes that should be beating now.
    fn expected_beats(&self) -> Vec<Who> {
        let mut expected: Vec<Who> = self.fleet.beating().into_iter().map(|id| (Role::Actor, id)).collect();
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
            Role::Actor => self.fleet.hung(who.1, Instant::now()),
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
        self.fleet.assign_nothing();
        if let Some(remote) = self.fleet.remote().0.as_mut() {
            remote.stop(Duration::from_secs(12), &mut self.log);
        }
        let mut everyone: Vec<&mut Proc> = self.fleet.local().procs.values_mut().map(|(_, p)| p).collect();
        everyone.push(&mut self.learner);
        everyone.extend(self.eval.as_mut());
        stop_all(&mut everyone, &mut self.log);
        let interrupted = self.terminated();
        drop(self.heartbeats);
        drop(self.channels);
        match transport_shm::remove_run_resources(&self.spawner.run_id) {
            Ok(report) => self.log.note(&format!("removed the run's shared memory: {report}")),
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
        while self.eval.is_some() && Instant::now() < deadline && !self.terminated() {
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

/// A fleet's failure, with the log that says more.
fn fleet_failure(logs: &Path, e: FleetError) -> anyhow::Error {
    let log = match &e {
        FleetError::CrashLoop { host: Some(host), .. } => logs.join(format!("agent-{host}.log")),
        FleetError::CrashLoop { actor_id, host: None, .. } => logs.join(format!("actor-{actor_id}.log")),
        FleetError::Spawn { .. } | FleetError::EveryLaunchFailed(_) => return e.into(),
    };
    anyhow::anyhow!("{e} (log: {})", log.display())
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
