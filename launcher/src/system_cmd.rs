//! `anf train`: the launcher. Writes the run folder, starts the learner, the
//! evaluation actor and N actors as processes, shows their progress,
//! restarts crashed actors, and shuts everything down cleanly.

use crate::train_cmd::{TrainArgs, progress_bar, run_dir};
use anyhow::{Context, bail};
use clap::Args;
use protocol::{Capacity, Command, Control, ControlPublisher, ProcessNode, ProgressSubscriber, Role, RunId};
use runconfig::{Sync, SystemConfig, TrainConfig};
use std::fs::OpenOptions;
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
            sync: if self.lockstep { Sync::Lockstep } else { Sync::Bounded { max_lead: self.max_lead } },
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

fn note(log: &mut std::fs::File, line: &str) {
    use std::io::Write;
    let _ = writeln!(log, "{line}");
}

/// The run's config and folder: a new one from the options, or the one to
/// resume.
fn config_and_dir(args: &SystemArgs) -> anyhow::Result<(TrainConfig, PathBuf)> {
    if let Some(dir) = &args.resume {
        let config = runconfig::load(&dir.join("config.json")).context("cannot resume the run")?;
        if !dir.join(learner::CHECKPOINT_FILE).is_file() {
            bail!(
                "cannot resume {}: it has no {} (the learner writes one every checkpoint_every updates)",
                dir.display(),
                learner::CHECKPOINT_FILE
            );
        }
        return Ok((config, dir.clone()));
    }
    let config = args.config()?;
    let run_dir = run_dir(&args.train, &config);
    runconfig::create_run_dir(&run_dir, &config)?;
    Ok((config, run_dir))
}

pub fn run(args: SystemArgs) -> anyhow::Result<()> {
    let learner_bin = checked_binary(args.learner_bin.as_ref(), "anf-learner", "--learner-bin")?;
    let actor_bin = checked_binary(args.actor_bin.as_ref(), "anf-actor", "--actor-bin")?;
    let (config, run_dir) = config_and_dir(&args)?;
    let resume = args.resume.is_some();
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let launcher_text = std::fs::read_to_string(logs.join("launcher.log")).unwrap_or_default();
    let mut launcher_log = OpenOptions::new().create(true).append(true).open(logs.join("launcher.log"))?;
    if resume {
        remove_stale_resources(&logs.join("launcher.log"), &mut launcher_log);
    }
    sweep_stale_runs(&mut launcher_log);
    let run_id = new_run_id();
    let capacity = Capacity { max_actors: config.system.actors, max_eval_actors: 1 };
    protocol::check_shm_space(64 << 20).context("shared memory (/dev/shm) is too small for a run")?;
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
    loop {
        if progress.latest()?.is_some() {
            break;
        }
        if let Some(status) = learner.child.try_wait()? {
            bail!(
                "the learner stopped with {} before starting the run: see {}",
                describe(status),
                learner.log.display()
            );
        }
        if node.termination_requested() {
            let _ = learner.child.kill();
            bail!("interrupted while the learner was starting (logs in {})", logs.display());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let eval_args: Vec<String> = base.iter().cloned().chain(["--eval".to_owned()]).collect();
    let mut eval = Some(spawn(&actor_bin, &eval_args, "evaluation actor", &logs.join("eval-actor.log"), assets)?);
    let actor_args = |id: u32, generation: u32| -> Vec<String> {
        let mut a = base.clone();
        a.extend(["--actor-id".to_owned(), id.to_string(), "--generation".to_owned(), generation.to_string()]);
        a
    };
    // A resumed actor gets a generation (and so a noise and seed stream) that
    // no earlier launch of the run used.
    let first_generations = if resume { next_generations(&launcher_text, config.system.actors) } else { Vec::new() };
    let mut actors: Vec<(Proc, u32)> = Vec::new();
    for id in 0..config.system.actors {
        let generation = first_generations.get(id as usize).copied().unwrap_or(0);
        note(&mut launcher_log, &format!("actor {id} starts as generation {generation}"));
        let name = format!("actor {id}");
        actors.push((
            spawn(&actor_bin, &actor_args(id, generation), &name, &logs.join(format!("actor-{id}.log")), assets)?,
            generation,
        ));
    }

    let total = config.random_steps + config.train_steps;
    let bar = progress_bar(total);
    let (mut last_updates, mut last_time) = (0u64, Instant::now());
    let mut updates_per_second = 0.0;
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
            let eval_return = last_eval(&run_dir.join("eval.csv")).map_or("-".to_owned(), |r| format!("{r:.1}"));
            let lag = last_lag(&run_dir.join("metrics.csv")).map_or("-".to_owned(), |l| format!("{l:.1}"));
            bar.set_message(format!(
                "updates {} ({updates_per_second:.0}/s), eval return {eval_return}, policy lag {lag}",
                p.updates
            ));
        }
        if let Some(status) = learner.child.try_wait()? {
            if status.success() {
                break Ok(());
            }
            break Err(anyhow::anyhow!("the learner stopped with {}: see {}", describe(status), learner.log.display()));
        }
        for (proc_, generation) in actors.iter_mut() {
            if let Some(status) = proc_.child.try_wait()? {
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
                *proc_ = spawn(&actor_bin, &actor_args(id, *generation), &proc_.name, &proc_.log, assets)?;
            }
        }
        if let Some(e) = eval.as_mut()
            && let Some(status) = e.child.try_wait()?
        {
            if !status.success() {
                let message =
                    format!("the evaluation actor stopped with {}: see {}", describe(status), e.log.display());
                bar.println(&message);
                note(&mut launcher_log, &message);
            }
            eval = None;
        }
    };
    bar.finish_and_clear();
    // The learner is done (or failed): let the evaluation actor finish the
    // saved policies, then stop everything.
    if outcome.is_ok()
        && let Some(e) = eval.as_mut()
    {
        let deadline = Instant::now() + Duration::from_secs(600);
        while e.child.try_wait()?.is_none() && Instant::now() < deadline && !node.termination_requested() {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    control.publish(&Control::new(Command::Stop))?;
    let mut everyone: Vec<&mut Proc> = actors.iter_mut().map(|(p, _)| p).collect();
    everyone.push(&mut learner);
    if let Some(e) = eval.as_mut() {
        everyone.push(e);
    }
    stop_all(&mut everyone, &mut launcher_log);
    drop(progress);
    drop(control);
    drop(node);
    match protocol::remove_run_resources(&run_id) {
        Ok(report) => note(&mut launcher_log, &format!("removed shared memory: {report:?}")),
        Err(e) => note(&mut launcher_log, &format!("could not remove shared memory: {e}")),
    }
    outcome?;
    let summary = serde_json::json!({
        "run_dir": run_dir,
        "final_eval_return": last_eval(&run_dir.join("eval.csv")),
        "actor_restarts": actors.iter().map(|(_, g)| g).sum::<u32>(),
    });
    println!("{summary}");
    Ok(())
}

/// The first generation of each actor in a resumed run: one past the
/// newest that `launcher.log` (the earlier launches' log) records for it.
fn next_generations(launcher_log: &str, actors: u32) -> Vec<u32> {
    let mut next = vec![0u32; actors as usize];
    let records = launcher_log.lines().filter_map(|line| {
        let (id, generation) = line.strip_prefix("actor ")?.split_once(" starts as generation ")?;
        Some((id.parse::<usize>().ok()?, generation.parse::<u32>().ok()?))
    });
    for (id, generation) in records {
        if let Some(slot) = next.get_mut(id) {
            *slot = (*slot).max(generation + 1);
        }
    }
    next
}

/// Removes what earlier, killed launches of a resumed run (their ids are in
/// `launcher.log`) left in shared memory; refused for a launch with a live
/// process.
fn remove_stale_resources(launcher_log: &Path, log: &mut std::fs::File) {
    let text = std::fs::read_to_string(launcher_log).unwrap_or_default();
    let ids =
        text.lines().filter_map(|l| l.strip_prefix("run id ")?.split(',').next().and_then(|id| RunId::new(id).ok()));
    for id in ids {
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

/// Mean return of the newest row of an `eval.csv`.
fn last_eval(path: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    // train_step, env_step, update, permutation, mean_return, ...
    text.lines().skip(1).last()?.split(',').nth(4)?.parse().ok()
}

/// Policy lag of the newest row of a `metrics.csv`.
fn last_lag(path: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines().skip(1).last()?.split(',').next_back()?.parse().ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn resumed_actors_start_past_every_recorded_generation() {
        let log = "run id r1, 2 actors, Bounded\nactor 0 starts as generation 0\nactor 1 starts as generation 0\n\
                   actor 1 stopped with signal 9; restarting it as generation 1\nactor 1 starts as generation 1\n";
        assert_eq!(super::next_generations(log, 2), [1, 2]);
        assert_eq!(super::next_generations("", 2), [0, 0]);
    }
}
