//! `anf train`: the launcher. Writes the run folder, starts the learner, the
//! evaluation actor and N actors as processes, shows their progress,
//! restarts crashed actors, and shuts everything down cleanly.

use crate::actor_kind;
use crate::launcher_log::LauncherLog;
use crate::progress_view::ProgressView;
use crate::run_args::{TrainArgs, run_dir};
use crate::supervisor::{Channels, Spawner, Supervisor};
use anyhow::{Context, bail};
use clap::Args;
use protocol::{Role, RunId};
use runconfig::{LockKind, RunLock, RunPhase, RunState, SyncMode, SystemConfig, TrainConfig};
use std::path::{Path, PathBuf};
use std::time::Duration;
use transport_shm::{ControlPublisher, ProcessNode, ProgressSubscriber};

/// The host timeout when none is given.
const DEFAULT_HOST_TIMEOUT_SECS: u64 = 30;

/// Options of a multi-process run.
#[derive(Debug, Args)]
pub struct SystemArgs {
    #[command(flatten)]
    train: TrainArgs,
    /// Training actor processes on this host (with --remote, 0 puts every actor on the
    /// remote hosts).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(0..=1024))]
    actors: u32,
    /// Actors on another host, HOST:N (repeat for more hosts): N actors there, through one agent
    /// started by --launch; they take the actor ids after this host's, in the order given.
    #[arg(long = "remote", value_name = "HOST:N")]
    remote: Vec<String>,
    /// With --remote: the one address the learner listens on and the hosts connect to
    /// (IP:PORT; never every interface).
    #[arg(long, value_name = "IP:PORT")]
    listen: Option<String>,
    /// With --remote: how an agent is started on a host: ssh, srun (inside a Slurm allocation,
    /// one node per host) or a command with {command} (and usually {host}) in it, run by sh.
    #[arg(long, default_value = "ssh")]
    launch: String,
    /// With --remote: the anf binary on the remote hosts [default: this binary's path].
    #[arg(long, value_name = "PATH")]
    remote_anf: Option<String>,
    /// With --remote: the most params snapshots a second over each host's link, shared by its
    /// actors (lockstep sends every version).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    remote_params_hz: u32,
    /// With --remote: a host whose agent is gone this many seconds has its actors placed on this
    /// host (they move back when it joins again) [default: 30]. Given, it also lets a host whose
    /// agent fails to start have its actors run here; without it that failure stops the run.
    #[arg(long, value_name = "SECS", value_parser = clap::value_parser!(u64).range(1..))]
    host_timeout: Option<u64>,
    /// With --remote: the run's certificates (ca.pem, anf-learner.pem/.key, anf-launcher.pem/.key,
    /// anf-agent-HOST.pem/.key) instead of the ones each launch makes.
    #[arg(long, value_name = "DIR")]
    tls_dir: Option<PathBuf>,
    /// Each actor step waits for the learner (one actor only): the run then
    /// equals `anf train-local` bit for bit.
    #[arg(long)]
    lockstep: bool,
    /// The flow control's tolerance: env steps the actors together may run
    /// ahead of the transitions the learner has taken in and trained on (at
    /// replay ratio R the learner is then at most max_lead x R updates behind
    /// the data; it never updates ahead of it).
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
    /// A process of the run that sends no heartbeat (about one a second) for this long is
    /// killed and replaced; a hung learner ends the run, to be resumed (0: never; silence is
    /// then only reported). Also applies to a resumed run.
    #[arg(long, value_name = "SECS", default_value_t = 120)]
    hang_timeout: u64,
}

impl SystemArgs {
    /// The run's config, validated (nothing is written).
    pub fn config(&self) -> anyhow::Result<TrainConfig> {
        let mut config = self.train.config()?;
        let remote = self.remote_config()?;
        let remote_actors = remote.as_ref().map_or(0, |r| r.actors());
        if self.actors + remote_actors == 0 {
            bail!("--actors 0 needs actors elsewhere: give --remote HOST:N");
        }
        config.system = SystemConfig {
            actors: self.actors + remote_actors,
            sync: if self.lockstep { SyncMode::Lockstep } else { SyncMode::Bounded { max_lead: self.max_lead } },
            params_every: self.params_every,
            remote,
        };
        config.checkpoint_every = self.checkpoint_every;
        config.validate().map_err(|e| anyhow::anyhow!("invalid run configuration: {e}"))?;
        Ok(config)
    }

    /// The remote hosts and how they are reached (`None` without --remote).
    fn remote_config(&self) -> anyhow::Result<Option<runconfig::RemoteConfig>> {
        if self.remote.is_empty() {
            if self.listen.is_some() || self.tls_dir.is_some() {
                bail!("--listen and --tls-dir are for runs with --remote HOST:N");
            }
            return Ok(None);
        }
        let listen =
            self.listen.clone().context("--remote needs --listen IP:PORT: the address the hosts connect to")?;
        crate::remote::check_launch(&self.launch)?;
        let hosts = self
            .remote
            .iter()
            .map(|given| {
                let (name, actors) =
                    given.rsplit_once(':').with_context(|| format!("--remote {given:?} is not HOST:N"))?;
                let actors =
                    actors.parse::<u32>().with_context(|| format!("--remote {given:?}: {actors:?} is not a count"))?;
                Ok(runconfig::RemoteHost { name: name.to_owned(), actors })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let remote_anf = match &self.remote_anf {
            Some(path) => path.clone(),
            None => std::env::current_exe().context("cannot locate the anf binary")?.to_string_lossy().into_owned(),
        };
        let tls_dir = match &self.tls_dir {
            Some(dir) => Some(
                dir.canonicalize()
                    .with_context(|| format!("--tls-dir {}", dir.display()))?
                    .to_string_lossy()
                    .into_owned(),
            ),
            None => None,
        };
        Ok(Some(runconfig::RemoteConfig {
            listen,
            hosts,
            launch: self.launch.clone(),
            remote_anf,
            params_hz: self.remote_params_hz,
            host_timeout_secs: self.host_timeout.unwrap_or(DEFAULT_HOST_TIMEOUT_SECS),
            fall_back: self.host_timeout.is_some(),
            tls_dir,
        }))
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
        None => legacy_state(launcher_text, actors)?,
    };
    state.resume(run_id.as_str(), unix_now(), actors);
    Ok(state)
}

/// The run state a `launcher.log` of an older version implies: its launches' run ids and the
/// newest generation of every actor.
fn legacy_state(launcher_log: &str, actors: u32) -> anyhow::Result<RunState> {
    let mut state = RunState::new("", 0, actors);
    state.launches.clear();
    for line in launcher_log.lines() {
        if let Some(id) = line.strip_prefix("run id ").and_then(|l| l.split(',').next()) {
            let launch = runconfig::Launch {
                run_id: id.to_owned(),
                started_unix: 0,
                resumed: false,
                learner_bin: None,
                python: None,
            };
            state.launches.push(launch);
        }
        let started = line.strip_prefix("actor ").and_then(|l| l.split_once(" starts as generation "));
        if let Some((id, generation)) = started
            && let (Ok(id), Ok(generation)) = (id.parse::<usize>(), generation.parse::<u32>())
            && let Some(slot) = state.actor_generations.get_mut(id)
        {
            // A resume starts one past it: u32::MAX would wrap to 0 and reuse a stream.
            if generation == u32::MAX {
                bail!(
                    "logs/launcher.log names actor {id} at generation {generation}, the last there is: it is corrupt"
                );
            }
            *slot = (*slot).max(generation);
        }
    }
    Ok(state)
}

/// The run's config and folder, locked for this launch, and whether it resumes: a new run
/// from the options, or the one to resume.
fn config_and_dir(args: &SystemArgs) -> anyhow::Result<(TrainConfig, PathBuf, RunLock, bool)> {
    if let Some(dir) = &args.resume {
        if !dir.is_dir() {
            bail!("cannot resume {}: no such run folder", dir.display());
        }
        let lock = RunLock::acquire(dir, LockKind::Run, "anf train")?;
        let config = runconfig::load(&dir.join("config.json")).context("cannot resume the run")?;
        if !dir.join(learner::CHECKPOINT_FILE).is_file() {
            // Killed before its first checkpoint (the end of the random phase, or the first
            // checkpoint_every updates): nothing to resume from, so it starts over.
            let removed = runconfig::start_over(dir, &config)?;
            let message = format!(
                "{} has no {} (it was stopped before its first checkpoint): it starts over; removed {}",
                dir.display(),
                learner::CHECKPOINT_FILE,
                removed.join(", ")
            );
            runconfig::log_event(&serde_json::json!({"event": "note", "message": message}));
            return Ok((config, dir.clone(), lock, false));
        }
        return Ok((config, dir.clone(), lock, true));
    }
    let config = args.config()?;
    let run_dir = run_dir(&args.train, &config);
    let lock = RunLock::acquire(&run_dir, LockKind::Run, "anf train")?;
    let removed = runconfig::create_run_dir(&run_dir, &config)?;
    if !removed.is_empty() {
        runconfig::log_event(&runconfig::failed_start_note(&run_dir, &removed));
    }
    Ok((config, run_dir, lock, false))
}

pub fn run(args: SystemArgs) -> anyhow::Result<()> {
    // Held to the end of the run: a second launch of this folder is refused, naming this one.
    let (config, run_dir, _lock, resume) = config_and_dir(&args)?;
    // A resume runs the learner the run ran, unless told otherwise.
    let given_learner = match &args.learner_bin {
        Some(path) => Some(std::path::absolute(path).with_context(|| format!("--learner-bin {}", path.display()))?),
        None if resume => RunState::load(&run_dir)?.and_then(|s| s.launches.last().and_then(|l| l.learner_bin.clone())),
        None => None,
    };
    let learner_bin = checked_binary(given_learner.as_ref(), "anf-learner", "--learner-bin")?;
    let recorded_python = if resume {
        RunState::load(&run_dir)?.and_then(|s| s.launches.last().and_then(|l| l.python.clone()))
    } else {
        None
    };
    let python = actor_kind::python_interpreter(args.train.own_env.python.as_deref(), recorded_python.as_deref());
    let anf_actor = || checked_binary(args.actor_bin.as_ref(), "anf-actor", "--actor-bin");
    let actor = actor_kind::actor_program(&config.task, anf_actor, args.actor_bin.is_some(), &python)?;
    if config.task.python().is_some() {
        actor_kind::check_python_actor(&actor)?;
    }
    if resume && already_complete(&run_dir, &config) {
        eprintln!("run {} is already complete: nothing to resume", run_dir.display());
        let summary = serde_json::json!({"event": "run_summary", "run_dir": run_dir, "already_complete": true});
        println!("{summary}");
        return Ok(());
    }
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let launcher_path = logs.join("launcher.log");
    let launcher_text = match std::fs::read_to_string(&launcher_path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", launcher_path.display())),
    };
    let mut log = LauncherLog::open(&launcher_path)?;
    let run_id = new_run_id();
    let mut state = launch_state(&run_dir, &launcher_text, &run_id, &config, resume)?;
    let this_launch = state.launches.last_mut().expect("this launch");
    this_launch.learner_bin = given_learner.clone();
    this_launch.python = config.task.python().map(|_| python.clone());
    if resume {
        remove_stale_resources(&state.launches[..state.launches.len() - 1], &mut log);
    }
    sweep_stale_runs(&mut log);
    log.save_state(&state, &run_dir);
    transport_shm::check_shm_space(shm_needed(&config)?)
        .context("shared memory (/dev/shm) is too small for this run")?;
    let sync = match config.system.sync {
        runconfig::SyncMode::Lockstep => "in lockstep".to_owned(),
        runconfig::SyncMode::Bounded { max_lead } => format!("a lead of at most {max_lead} env steps"),
    };
    let resumed = if resume { ", resumed from checkpoint.bin" } else { "" };
    log.note(&format!("run id {}, {} actors, {sync}{resumed}", run_id.as_str(), config.system.actors));
    if let Some(path) = &given_learner {
        let inherited = if args.learner_bin.is_none() { " (the run's, from run_state.json)" } else { "" };
        log.note(&format!("the learner is {}{inherited}", path.display()));
    }
    let node = ProcessNode::new(&run_id, Role::Launcher, 0, transport_shm::capacity(&config))
        .context("cannot join the run's shared memory")?;
    let channels =
        Channels { control: ControlPublisher::open(&node)?, progress: ProgressSubscriber::open(&node)?, node };
    let spawner = Spawner {
        learner_bin,
        actor,
        assets: args.train.task.assets.clone(),
        run_dir: run_dir.clone(),
        run_id: run_id.clone(),
        resume,
    };
    let hang_timeout = (args.hang_timeout > 0).then(|| Duration::from_secs(args.hang_timeout));
    let mut supervisor = match Supervisor::start(config.clone(), log, state, spawner, channels, hang_timeout) {
        Ok(supervisor) => supervisor,
        Err(e) => {
            // Nothing of the run is left running (the learner exited or was killed): its shared
            // memory goes with it.
            if let Err(cleanup) = transport_shm::remove_run_resources(&run_id) {
                eprintln!("could not remove the run's shared memory: {cleanup}");
            }
            return Err(e);
        }
    };
    let mut view = ProgressView::new(&run_dir, config.random_steps + config.train_steps);
    let trained = supervisor.watch(&mut view);
    view.clear();
    let state = supervisor.finish(trained)?;
    let summary = serde_json::json!({
        "event": "run_summary",
        "run_dir": run_dir,
        "final_eval_return": view.final_return(),
        "actor_restarts": state.actor_restarts,
        "eval_restarts": state.eval_restarts,
    });
    println!("{summary}");
    Ok(())
}

/// Whether a run to resume finished and has every evaluation.
fn already_complete(run_dir: &Path, config: &TrainConfig) -> bool {
    let evaluated = runconfig::evaluated_points(run_dir);
    matches!(RunState::load(run_dir), Ok(Some(done)) if done.phase == RunPhase::Finished)
        && config.evaluation_points().all(|p| evaluated.contains(&p))
}

/// Removes what earlier, killed launches of a resumed run left in shared memory; refused for a
/// launch with a live process.
fn remove_stale_resources(launches: &[runconfig::Launch], log: &mut LauncherLog) {
    for id in launches.iter().filter_map(|l| RunId::new(&l.run_id).ok()) {
        match transport_shm::remove_run_resources(&id) {
            Ok(report) if report.files_removed > 0 => {
                log.note(&format!("removed the shared memory left by launch {}: {report}", id.as_str()));
            }
            Ok(_) => {}
            Err(e) => log.note(&format!("could not remove the shared memory of launch {}: {e}", id.as_str())),
        }
    }
}

/// Runs killed with all their processes (kill -9) leave shared memory
/// behind; it is removed once it is older than this, so it never fills
/// /dev/shm. Younger files may belong to a run that is starting.
const STALE_RUN_AGE: Duration = Duration::from_secs(600);

fn sweep_stale_runs(log: &mut LauncherLog) {
    match transport_shm::remove_stale_runs(STALE_RUN_AGE) {
        Ok(report) if report.runs_removed > 0 => log.note(&format!(
            "removed the shared memory of {} earlier runs whose processes are gone ({} files)",
            report.runs_removed, report.files_removed
        )),
        Ok(_) => {}
        Err(e) => log.note(&format!("could not sweep the shared memory of earlier runs: {e}")),
    }
}

/// The bytes of /dev/shm this run's channels take: every actor's transition segment and the
/// params segment, for this task, noise and network.
fn shm_needed(config: &TrainConfig) -> anyhow::Result<u64> {
    let (original, actions) = config.task.dims();
    let noisy = noise::noisy_dim(original, config.noise.noise_fraction);
    let plan = agents::actor_plan(&config.agent, noisy, actions).context("the run's actor network")?;
    let dims = protocol::TransitionDims { original_dim: original as u32, action_dim: actions as u32 };
    Ok(transport_shm::shm_bytes_needed(&transport_shm::capacity(config), dims, params::encoded_words(&plan)))
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_older_launcher_log_gives_its_launches_and_every_actors_newest_generation() {
        let log = "run id r1, 2 actors, Bounded\nactor 0 starts as generation 0\nactor 1 starts as generation 0\n\
                   actor 1 stopped with signal 9; restarting it as generation 1\nactor 1 starts as generation 1\n";
        let mut state = super::legacy_state(log, 2).unwrap();
        assert_eq!(state.launches.iter().map(|l| l.run_id.as_str()).collect::<Vec<_>>(), ["r1"]);
        state.resume("r2", 0, 2);
        assert_eq!(state.actor_generations, [1, 2], "one past the newest generation of each actor");
        let corrupt = format!("actor 0 starts as generation {}\n", u32::MAX);
        assert!(super::legacy_state(&corrupt, 1).unwrap_err().to_string().contains("it is corrupt"));
    }
}
