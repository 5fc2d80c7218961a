//! `anf train`: the launcher. Writes the run folder, starts the learner, the
//! evaluation actor and N actors as processes, shows their progress,
//! restarts crashed actors, and shuts everything down cleanly.

use crate::run_args::{TrainArgs, progress_bar, run_dir};
use anyhow::{Context, bail};
use clap::Args;
use protocol::{Command, Control, ControlPublisher, ProcessNode, ProgressSubscriber, Role, RunId};
use runconfig::{LockKind, RunLock, RunPhase, RunState, SyncMode, SystemConfig, TrainConfig};
use std::fs::OpenOptions;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Options of a multi-process run.
#[derive(Debug, Args)]
pub struct SystemArgs {
    #[command(flatten)]
    train: TrainArgs,
    /// Training actor processes.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
    actors: u32,
    /// Each actor step waits for the learner (one actor only): the run then
    /// equals `anf train-local` bit for bit.
    #[arg(long)]
    lockstep: bool,
    /// Env steps the actors together may run ahead of the learner.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..))]
    max_lead: u64,
    /// Publish params every this many updates.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    params_every: u64,
    /// The learner binary [default: anf-learner next to anf].
    #[arg(long, value_name = "PATH")]
    learner_bin: Option<PathBuf>,
    /// The actor binary [default: anf-actor next to anf].
    #[arg(long, value_name = "PATH")]
    actor_bin: Option<PathBuf>,
    /// The learner writes checkpoint.bin every this many updates and when it
    /// stops (0: never).
    #[arg(long, value_name = "N", default_value_t = 50_000)]
    checkpoint_every: u64,
    /// Continue the killed run in RUN_DIR from its checkpoint.bin, with the
    /// config in RUN_DIR/config.json (every other run option is ignored).
    #[arg(long, value_name = "RUN_DIR")]
    resume: Option<PathBuf>,
}

impl SystemArgs {
    /// The run's config, validated (nothing is written).
    pub fn config(&self) -> anyhow::Result<TrainConfig> {
        let mut config = self.train.config()?;
        config.system = SystemConfig {
            actors: self.actors,
            sync: if self.lockstep { SyncMode::Lockstep } else { SyncMode::Bounded { max_lead: self.max_lead } },
            params_every: self.params_every,
        };
        config.checkpoint_every = self.checkpoint_every;
        config.validate().map_err(|e| anyhow::anyhow!("invalid run configuration: {e}"))?;
        Ok(config)
    }

    /// Checks the options as a launch would, without writing anything.
    pub fn check(&self) -> anyhow::Result<()> {
        if self.resume.is_some() {
            bail!("--resume continues one run; it is not a setting of a new one");
        }
        self.config().map(drop)
    }
}

fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the anf binary")?;
    Ok(exe.with_file_name(name))
}

fn checked_binary(given: Option<&PathBuf>, default: &str, flag: &str) -> anyhow::Result<PathBuf> {
    let path = match given {
        Some(path) => path.clone(),
        None => sibling_binary(default)?,
    };
    if !path.is_file() {
        bail!("{} does not exist: build it (`bash scripts/setup.sh`) or pass {flag} PATH", path.display());
    }
    Ok(path)
}

/// A fresh run id: unique per launch, so a killed run's leftovers never
/// collide with the next run.
fn new_run_id() -> RunId {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    let mixed = (nanos as u64) ^ (u64::from(std::process::id()) << 40);
    RunId::new(&format!("r{mixed:016x}")).expect("hex run ids are valid")
}

/// One supervised child process.
struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
}

fn spawn(bin: &Path, args: &[String], name: &str, log: &Path, assets: Option<&Path>) -> anyhow::Result<Proc> {
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    let mut command = std::process::Command::new(bin);
    command.args(args).stdin(Stdio::null()).stdout(file.try_clone()?).stderr(file);
    if let Some(assets) = assets {
        command.env(tasks::ASSETS_ENV, assets);
    }
    let launcher = rustix::process::getpid();
    // SAFETY: the closure runs in the child between fork and exec; it makes two system calls
    // (prctl, getppid) and builds its error without allocating, so it takes no lock the
    // launcher's other threads may have held at the fork.
    unsafe {
        command.pre_exec(move || {
            // The run's processes end with their launcher: if it is killed (kill -9 included),
            // they get SIGTERM and shut down as on Ctrl-C (the learner writes its checkpoint).
            rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
            // The launcher may have died before the call above.
            if rustix::process::getppid() != Some(launcher) {
                return Err(rustix::io::Errno::SRCH.into());
            }
            Ok(())
        });
    }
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

/// A line of `launcher.log`, stamped with the UTC time so events (stops, restarts, stalls) can
/// be traced across the processes' logs.
fn note(log: &mut std::fs::File, line: &str) {
    use std::io::Write;
    let now = humantime::format_rfc3339_seconds(std::time::SystemTime::now());
    let _ = writeln!(log, "{now} {line}");
}

fn unix_now() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// The run state of this launch: a new run's, or the resumed run's with a new launch whose
/// actors start one generation past the newest any launch used. Run folders written before
/// `run_state.json` existed are read from their `launcher.log`.
fn launch_state(
    run_dir: &Path,
    launcher_text: &str,
    run_id: &RunId,
    config: &TrainConfig,
    resume: bool,
) -> anyhow::Result<RunState> {
    let actors = config.system.actors;
    if !resume {
        return Ok(RunState::new(run_id.as_str(), unix_now(), actors));
    }
    let mut state = match RunState::load(run_dir)? {
        Some(state) => state,
        None => legacy_state(launcher_text, actors),
    };
    state.resume(run_id.as_str(), unix_now(), actors);
    Ok(state)
}

/// The run state a `launcher.log` of an older version implies: its launches' run ids and the
/// newest generation of every actor.
fn legacy_state(launcher_log: &str, actors: u32) -> RunState {
    let mut state = RunState::new("", 0, actors);
    state.launches.clear();
    for line in launcher_log.lines() {
        if let Some(id) = line.strip_prefix("run id ").and_then(|l| l.split(',').next()) {
            state.launches.push(runconfig::Launch { run_id: id.to_owned(), started_unix: 0, resumed: false });
        }
        let started = line.strip_prefix("actor ").and_then(|l| l.split_once(" starts as generation "));
        if let Some((id, generation)) = started
            && let (Ok(id), Ok(generation)) = (id.parse::<usize>(), generation.parse::<u32>())
            && let Some(slot) = state.actor_generations.get_mut(id)
        {
            *slot = (*slot).max(generation);
        }
    }
    state
}

fn save_state(state: &RunState, run_dir: &Path, log: &mut std::fs::File) {
    if let Err(e) = state.save(run_dir) {
        note(log, &format!("could not write the run state: {e}"));
    }
}

/// The run's config and folder, locked for this launch: a new one from the options, or the
/// one to resume.
fn config_and_dir(args: &SystemArgs) -> anyhow::Result<(TrainConfig, PathBuf, RunLock)> {
    if let Some(dir) = &args.resume {
        if !dir.is_dir() {
            bail!("cannot resume {}: no such run folder", dir.display());
        }
        let lock = RunLock::acquire(dir, LockKind::Run, "anf train")?;
        let config = runconfig::load(&dir.join("config.json")).context("cannot resume the run")?;
        if !dir.join(learner::CHECKPOINT_FILE).is_file() {
            bail!(
                "cannot resume {}: it has no {} (the learner writes one every checkpoint_every updates)",
                dir.display(),
                learner::CHECKPOINT_FILE
            );
        }
        return Ok((config, dir.clone(), lock));
    }
    let config = args.config()?;
    let run_dir = run_dir(&args.train, &config);
    let lock = RunLock::acquire(&run_dir, LockKind::Run, "anf train")?;
    let removed = runconfig::create_run_dir(&run_dir, &config)?;
    if !removed.is_empty() {
        eprintln!("{}", runconfig::failed_start_note(&run_dir, &removed));
    }
    Ok((config, run_dir, lock))
}

/// Restarts of the evaluation actor a run allows: one that fails again and again fails on
/// something a restart cannot mend (a bad policy file, say), and the run then reports the
/// evaluation points it lacks.
const EVAL_RESTARTS: u32 = 10;

pub fn run(args: SystemArgs) -> anyhow::Result<()> {
    let learner_bin = checked_binary(args.learner_bin.as_ref(), "anf-learner", "--learner-bin")?;
    let actor_bin = checked_binary(args.actor_bin.as_ref(), "anf-actor", "--actor-bin")?;
    // Held to the end of the run: a second launch of this folder is refused, naming this one.
    let (config, run_dir, _lock) = config_and_dir(&args)?;
    let resume = args.resume.is_some();
    let evaluated = runconfig::evaluated_points(&run_dir);
    if resume
        && let Ok(Some(done)) = RunState::load(&run_dir)
        && done.phase == RunPhase::Finished
        && config.evaluation_points().all(|p| evaluated.contains(&p))
    {
        eprintln!("run {} is already complete: nothing to resume", run_dir.display());
        let summary = serde_json::json!({"event": "run_summary", "run_dir": run_dir, "already_complete": true});
        println!("{summary}");
        return Ok(());
    }
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let launcher_text = std::fs::read_to_string(logs.join("launcher.log")).unwrap_or_default();
    let mut launcher_log = OpenOptions::new().create(true).append(true).open(logs.join("launcher.log"))?;
    let run_id = new_run_id();
    let mut state = launch_state(&run_dir, &launcher_text, &run_id, &config, resume)?;
    if resume {
        remove_stale_resources(&state.launches[..state.launches.len() - 1], &mut launcher_log);
    }
    sweep_stale_runs(&mut launcher_log);
    save_state(&state, &run_dir, &mut launcher_log);
    let capacity = transport::shm::capacity(&config);
    let needed = shm_needed(&config)?;
    protocol::check_shm_space(needed).context("shared memory (/dev/shm) is too small for this run")?;
    note(
        &mut launcher_log,
        &format!(
            "run id {}, {} actors, {:?}{}",
            run_id.as_str(),
            config.system.actors,
            config.system.sync,
            if resume { ", resumed from checkpoint.bin" } else { "" }
        ),
    );
    let node = ProcessNode::new(&run_id, Role::Launcher, 0, capacity).context("cannot join the run's shared memory")?;
    let control = ControlPublisher::open(&node)?;
    control.publish(&Control::new(Command::Start))?;
    let mut progress = ProgressSubscriber::open(&node)?;
    let assets = args.train.task.assets.as_deref();
    let dir_arg = run_dir.to_string_lossy().into_owned();
    let id_arg = run_id.as_str().to_owned();
    let mut base = vec!["--run-dir".to_owned(), dir_arg, "--run-id".to_owned(), id_arg];
    if resume {
        base.push("--resume".to_owned());
    }

    let mut learner = spawn(&learner_bin, &base, "learner", &logs.join("learner.log"), assets)?;
    // The learner's first progress record comes after it has set up the run
    // (on resume: loaded the checkpoint, cut the logs, removed newer policy
    // files); the other processes read those, so they start after it.
    // A learner that exits at once, successfully, resumed a run trained to its end (whose
    // progress may be gone with it): only evaluations can be missing, and no actor is needed.
    let trained_already = loop {
        if progress.latest()?.is_some() {
            break false;
        }
        if let Some(status) = learner.child.try_wait()? {
            if status.success() && resume {
                break true;
            }
            bail!(
                "the learner stopped with {} before starting the run: {} (log: {})",
                describe(status),
                error_line(&learner.log),
                learner.log.display()
            );
        }
        if node.termination_requested() {
            let _ = learner.child.kill();
            bail!("interrupted while the learner was starting (logs in {})", logs.display());
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    state.phase = RunPhase::Running;
    save_state(&state, &run_dir, &mut launcher_log);
    let eval_args: Vec<String> = base.iter().cloned().chain(["--eval".to_owned()]).collect();
    let mut eval = Some(spawn(&actor_bin, &eval_args, "evaluation actor", &logs.join("eval-actor.log"), assets)?);
    // A restarted evaluation actor appends to eval.csv and starts at the first evaluation point
    // without a row; the policy files of the points it missed are still there.
    let eval_restart_args: Vec<String> = {
        let mut a = base.clone();
        if !resume {
            a.push("--resume".to_owned());
        }
        a.push("--eval".to_owned());
        a
    };
    let supervise_eval = |eval: &mut Option<Proc>, state: &mut RunState, log: &mut std::fs::File| {
        let Some(e) = eval.as_mut() else { return Ok::<_, anyhow::Error>(None) };
        let Some(status) = e.child.try_wait()? else { return Ok(None) };
        if status.success() {
            *eval = None;
            return Ok(None);
        }
        let message = if state.eval_restarts < EVAL_RESTARTS {
            state.eval_restarts += 1;
            let message = format!(
                "the evaluation actor stopped with {} (see {}); restarting it at the first evaluation point \
                 without a row",
                describe(status),
                e.log.display()
            );
            *e = spawn(&actor_bin, &eval_restart_args, "evaluation actor", &e.log, assets)?;
            message
        } else {
            let message = format!(
                "the evaluation actor stopped with {} (see {}), not restarted after {EVAL_RESTARTS} restarts",
                describe(status),
                e.log.display()
            );
            *eval = None;
            message
        };
        note(log, &message);
        save_state(state, &run_dir, log);
        Ok(Some(message))
    };
    // A restart replaces an actor that stopped while the others went on.
    let actor_args = |id: u32, generation: u32, replaces: bool| -> Vec<String> {
        let mut a = base.clone();
        a.extend(["--actor-id".to_owned(), id.to_string(), "--generation".to_owned(), generation.to_string()]);
        if replaces {
            a.push("--replaces".to_owned());
        }
        a
    };
    // A resumed actor gets a generation (and so a noise and seed stream) that
    // no earlier launch of the run used.
    // Each actor with its generation and whether it finished (exit code 0).
    let mut actors: Vec<(Proc, u32, bool)> = Vec::new();
    for id in (0..config.system.actors).filter(|_| !trained_already) {
        let generation = state.actor_generations[id as usize];
        note(&mut launcher_log, &format!("actor {id} starts as generation {generation}"));
        let name = format!("actor {id}");
        actors.push((
            spawn(
                &actor_bin,
                &actor_args(id, generation, false),
                &name,
                &logs.join(format!("actor-{id}.log")),
                assets,
            )?,
            generation,
            false,
        ));
    }

    let mut heartbeats = HeartbeatWatch::new(&node)?;
    let total = config.random_steps + config.train_steps;
    let bar = progress_bar(total);
    let (mut last_updates, mut last_time) = (0u64, Instant::now());
    let mut updates_per_second = 0.0;
    let (mut eval_rows, mut metric_rows) =
        (LastRow::new(run_dir.join("eval.csv")), LastRow::new(run_dir.join("metrics.csv")));
    let outcome: anyhow::Result<()> = loop {
        std::thread::sleep(Duration::from_millis(200));
        if node.termination_requested() {
            break Err(anyhow::anyhow!("interrupted: the run was stopped before its end (logs in {})", logs.display()));
        }
        if let Some(p) = progress.latest()? {
            bar.set_position(p.transitions_received);
            let elapsed = last_time.elapsed().as_secs_f64();
            if elapsed > 2.0 {
                updates_per_second = (p.updates - last_updates) as f64 / elapsed;
                (last_updates, last_time) = (p.updates, Instant::now());
            }
            let eval_return = eval_rows.field(mean_return).map_or("-".to_owned(), |r| format!("{r:.1}"));
            let lag = metric_rows.field(policy_lag).map_or("-".to_owned(), |l| format!("{l:.1}"));
            bar.set_message(format!(
                "updates {} ({updates_per_second:.0}/s), eval return {eval_return}, policy lag {lag}",
                p.updates
            ));
        }
        for line in heartbeats.check(eval.is_some(), config.system.actors)? {
            bar.println(&line);
            note(&mut launcher_log, &line);
        }
        if let Some(status) = learner.child.try_wait()? {
            if status.success() {
                break Ok(());
            }
            break Err(anyhow::anyhow!(
                "the learner stopped with {}: {} (log: {})",
                describe(status),
                error_line(&learner.log),
                learner.log.display()
            ));
        }
        for (proc_, generation, finished) in actors.iter_mut() {
            if *finished {
                continue;
            }
            if let Some(status) = proc_.child.try_wait()? {
                if status.success() {
                    // It saw the run end (or a stop): finished, not crashed.
                    note(&mut launcher_log, &format!("{} finished", proc_.name));
                    *finished = true;
                    continue;
                }
                let id: u32 = proc_.name.trim_start_matches("actor ").parse().expect("actor names end with the id");
                *generation += 1;
                let message = format!(
                    "{} stopped with {}; restarting it as generation {generation}",
                    proc_.name,
                    describe(status)
                );
                bar.println(&message);
                note(&mut launcher_log, &message);
                note(&mut launcher_log, &format!("actor {id} starts as generation {generation}"));
                state.actor_generations[id as usize] = *generation;
                state.actor_restarts += 1;
                save_state(&state, &run_dir, &mut launcher_log);
                *proc_ = spawn(&actor_bin, &actor_args(id, *generation, true), &proc_.name, &proc_.log, assets)?;
            }
        }
        if let Some(message) = supervise_eval(&mut eval, &mut state, &mut launcher_log)? {
            bar.println(&message);
        }
    };
    bar.finish_and_clear();
    // The learner is done (or failed): let the evaluation actor finish the
    // saved policies, then stop everything.
    let mut outcome = outcome;
    if outcome.is_ok() {
        let deadline = Instant::now() + Duration::from_secs(600);
        while eval.is_some() && Instant::now() < deadline && !node.termination_requested() {
            if let Some(message) = supervise_eval(&mut eval, &mut state, &mut launcher_log)? {
                eprintln!("{message}");
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        // Training is complete; a run without its evaluations is not.
        let evaluated = runconfig::evaluated_points(&run_dir);
        let missing: Vec<u64> = config.evaluation_points().filter(|p| !evaluated.contains(p)).collect();
        if let Some(first) = missing.first() {
            outcome = Err(anyhow::anyhow!(
                "the run trained to its end, but {} of its {} evaluation points have no row in eval.csv (the first: \
                 train step {first}); `anf train --resume {}` evaluates them from the saved policies (logs in {})",
                missing.len(),
                config.evaluation_points().count(),
                run_dir.display(),
                logs.display()
            ));
        }
    }
    control.publish(&Control::new(Command::Stop))?;
    let mut everyone: Vec<&mut Proc> = actors.iter_mut().map(|(p, _, _)| p).collect();
    everyone.push(&mut learner);
    if let Some(e) = eval.as_mut() {
        everyone.push(e);
    }
    stop_all(&mut everyone, &mut launcher_log);
    let node_interrupted = node.termination_requested();
    drop(progress);
    drop(control);
    drop(node);
    match protocol::remove_run_resources(&run_id) {
        Ok(report) => note(&mut launcher_log, &format!("removed shared memory: {report:?}")),
        Err(e) => note(&mut launcher_log, &format!("could not remove shared memory: {e}")),
    }
    (state.phase, state.message) = match &outcome {
        Ok(()) => (RunPhase::Finished, None),
        Err(e) if node_interrupted => (RunPhase::Interrupted, Some(format!("{e:#}"))),
        Err(e) => (RunPhase::Failed, Some(format!("{e:#}"))),
    };
    save_state(&state, &run_dir, &mut launcher_log);
    outcome?;
    let summary = serde_json::json!({
        "event": "run_summary",
        "run_dir": run_dir,
        "final_eval_return": eval_rows.field(mean_return),
        "actor_restarts": state.actor_restarts,
        "eval_restarts": state.eval_restarts,
    });
    println!("{summary}");
    Ok(())
}

/// Removes what earlier, killed launches of a resumed run left in shared memory; refused for a
/// launch with a live process.
fn remove_stale_resources(launches: &[runconfig::Launch], log: &mut std::fs::File) {
    for id in launches.iter().filter_map(|l| RunId::new(&l.run_id).ok()) {
        match protocol::remove_run_resources(&id) {
            Ok(report) if report.files_removed > 0 => {
                note(log, &format!("removed the shared memory left by launch {}: {report:?}", id.as_str()));
            }
            Ok(_) => {}
            Err(e) => note(log, &format!("could not remove the shared memory of launch {}: {e}", id.as_str())),
        }
    }
}

/// Runs killed with all their processes (kill -9) leave shared memory
/// behind; it is removed once it is older than this, so it never fills
/// /dev/shm. Younger files may belong to a run that is starting.
const STALE_RUN_AGE: Duration = Duration::from_secs(600);

fn sweep_stale_runs(log: &mut std::fs::File) {
    match protocol::remove_stale_runs(STALE_RUN_AGE) {
        Ok(report) if report.runs_removed > 0 => note(
            log,
            &format!(
                "removed the shared memory of {} earlier runs whose processes are gone ({} files)",
                report.runs_removed, report.files_removed
            ),
        ),
        Ok(_) => {}
        Err(e) => note(log, &format!("could not sweep the shared memory of earlier runs: {e}")),
    }
}

/// A process of the run that sent no heartbeat for this long is reported (it beats about once a
/// second; stopped with SIGSTOP, paused in a debugger, or stalled). The longest silence of a
/// healthy process is an evaluation of 10 long episodes.
const SILENCE: Duration = Duration::from_secs(60);

/// The launcher's view of the heartbeats of the learner, the actors and the evaluation actor.
struct HeartbeatWatch {
    subscriber: protocol::HeartbeatSubscriber,
    last: std::collections::HashMap<(Role, u32), Instant>,
    silent: std::collections::HashSet<(Role, u32)>,
    started: Instant,
}

impl HeartbeatWatch {
    fn new(node: &ProcessNode) -> anyhow::Result<HeartbeatWatch> {
        Ok(HeartbeatWatch {
            subscriber: protocol::HeartbeatSubscriber::open(node)?,
            last: Default::default(),
            silent: Default::default(),
            started: Instant::now(),
        })
    }

    /// Takes every queued beat; returns a line for each process that fell silent for
    /// [`SILENCE`] or beats again after falling silent.
    fn check(&mut self, eval_running: bool, actors: u32) -> anyhow::Result<Vec<String>> {
        let name = |(role, id): (Role, u32)| match role {
            Role::Actor => format!("actor {id}"),
            Role::EvalActor => "the evaluation actor".to_owned(),
            Role::Learner => "the learner".to_owned(),
            Role::Launcher => "the launcher".to_owned(),
        };
        let mut lines = Vec::new();
        while let Some(beat) = self.subscriber.receive()? {
            let Some(role) = beat.sender_role() else { continue };
            let who = (role, beat.id);
            if self.silent.remove(&who) {
                lines.push(format!("{} sends heartbeats again", name(who)));
            }
            self.last.insert(who, Instant::now());
        }
        let mut expected: Vec<(Role, u32)> = (0..actors).map(|id| (Role::Actor, id)).collect();
        expected.push((Role::Learner, 0));
        if eval_running {
            expected.push((Role::EvalActor, 0));
        }
        for who in expected {
            let since = self.last.get(&who).copied().unwrap_or(self.started);
            if since.elapsed() > SILENCE && self.silent.insert(who) {
                lines.push(format!(
                    "{} has sent no heartbeat for {} s: stopped (SIGSTOP, a debugger) or stalled",
                    name(who),
                    since.elapsed().as_secs()
                ));
            }
        }
        Ok(lines)
    }
}

/// Waits up to 10 s for every child to exit after the stop command, then
/// kills the rest.
fn stop_all(procs: &mut [&mut Proc], log: &mut std::fs::File) {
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
            note(log, &format!("{} did not stop in time; killing it", p.name));
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
    }
}

/// The last `error:` line a process wrote to its log, for the launcher's own message.
fn error_line(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines().rev().find(|l| l.starts_with("error:")).map_or("no error line in its log".to_owned(), str::to_owned)
}

/// The newest complete row of a CSV file that grows while it is watched, read by what was
/// appended since the last look (a 1M-step run's `metrics.csv` is megabytes; the progress bar
/// looks five times a second).
struct LastRow {
    path: PathBuf,
    offset: u64,
    /// Bytes after the last newline (a row being written).
    partial: Vec<u8>,
    /// Complete lines so far, the header included.
    lines: u64,
    last: Option<String>,
}

impl LastRow {
    fn new(path: PathBuf) -> LastRow {
        LastRow { path, offset: 0, partial: Vec::new(), lines: 0, last: None }
    }

    /// Field `column` of the newest complete row (not the header), if it parses.
    fn field(&mut self, column: impl Fn(&str) -> Option<&str>) -> Option<f64> {
        use std::io::{Read, Seek, SeekFrom};
        if let Ok(mut file) = std::fs::File::open(&self.path) {
            if file.metadata().is_ok_and(|m| m.len() < self.offset) {
                // Truncated (a resume cuts the rows after its checkpoint): read it again.
                *self = LastRow::new(self.path.clone());
            }
            let mut appended = Vec::new();
            if file.seek(SeekFrom::Start(self.offset)).is_ok() && file.read_to_end(&mut appended).is_ok() {
                self.offset += appended.len() as u64;
                self.partial.extend_from_slice(&appended);
                if let Some(end) = self.partial.iter().rposition(|&b| b == b'\n') {
                    let complete: Vec<u8> = self.partial.drain(..=end).collect();
                    for line in String::from_utf8_lossy(&complete[..end]).split('\n') {
                        self.lines += 1;
                        if self.lines > 1 && !line.is_empty() {
                            self.last = Some(line.to_owned());
                        }
                    }
                }
            }
        }
        column(self.last.as_deref()?)?.parse().ok()
    }
}

/// Mean return of an `eval.csv` row (train_step, env_step, update, permutation, mean_return, ...).
fn mean_return(row: &str) -> Option<&str> {
    row.split(',').nth(4)
}

/// Policy lag of a `metrics.csv` row (its last field).
fn policy_lag(row: &str) -> Option<&str> {
    row.split(',').next_back()
}

/// The bytes of /dev/shm this run's channels take: every actor's transition segment and the
/// params segment, for this task, noise and network.
fn shm_needed(config: &TrainConfig) -> anyhow::Result<u64> {
    let (original, actions) = config.task.name.dims();
    let noisy = noise::noisy_dim(original, config.noise.noise_fraction);
    let plan = agents::actor_plan(&config.agent, noisy, actions).context("the run's actor network")?;
    let dims = protocol::TransitionDims { original_dim: original as u32, action_dim: actions as u32 };
    Ok(protocol::shm_bytes_needed(&transport::shm::capacity(config), dims, params::encoded_words(&plan)))
}

#[cfg(test)]
mod tests {
    use super::{LastRow, mean_return};

    #[test]
    fn the_last_row_is_read_from_what_was_appended() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("eval.csv");
        let mut rows = LastRow::new(path.clone());
        assert_eq!(rows.field(mean_return), None, "no file yet");
        let append = |text: &str| {
            use std::io::Write;
            std::fs::OpenOptions::new().create(true).append(true).open(&path).unwrap().write_all(text.as_bytes())
        };
        append("train_step,env_step,update,permutation,mean_return\n").unwrap();
        assert_eq!(rows.field(mean_return), None, "the header is not a row");
        append("0,1000,0,0,-3.5\n1000,2000,1000,0,12").unwrap();
        assert_eq!(rows.field(mean_return), Some(-3.5), "a row being written does not count yet");
        append(".25\n").unwrap();
        assert_eq!(rows.field(mean_return), Some(12.25));
        assert_eq!(rows.offset, std::fs::metadata(&path).unwrap().len());
        // A resume truncates the file to its checkpoint and writes on.
        std::fs::write(&path, "train_step,env_step,update,permutation,mean_return\n0,1,0,0,7\n").unwrap();
        assert_eq!(rows.field(mean_return), Some(7.0));
    }

    #[test]
    fn an_older_launcher_log_gives_its_launches_and_every_actors_newest_generation() {
        let log = "run id r1, 2 actors, Bounded\nactor 0 starts as generation 0\nactor 1 starts as generation 0\n\
                   actor 1 stopped with signal 9; restarting it as generation 1\nactor 1 starts as generation 1\n";
        let mut state = super::legacy_state(log, 2);
        assert_eq!(state.launches.iter().map(|l| l.run_id.as_str()).collect::<Vec<_>>(), ["r1"]);
        state.resume("r2", 0, 2);
        assert_eq!(state.actor_generations, [1, 2], "one past the newest generation of each actor");
    }
}
