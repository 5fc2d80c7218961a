//! `anf experiment ...`: the paper's experiments from `experiments/*.toml`, run on this machine
//! or submitted to Slurm, and where they stand.

use crate::time_left::{Running, TimeLeft, Waiting};
use crate::train_cmd::SystemArgs;
use anyhow::{Context, bail};
use clap::{Args, CommandFactory, Parser, Subcommand};
use experiment::{Overrides, Plan, RunState, Runner, SlurmOptions, TrainOptions, Work};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// The experiment files in experiments/, with their runs.
    List {
        /// Folder of experiment files [default: the repository's experiments/].
        #[arg(long, value_name = "DIR")]
        dir: Option<PathBuf>,
    },
    /// Runs an experiment: every run not finished yet, resuming interrupted ones.
    Run {
        #[command(flatten)]
        which: Which,
        /// Runs at a time on this machine; the cores are split evenly between them
        /// (RAYON_NUM_THREADS of each learner = cores / jobs, at least 1).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
        jobs: u32,
        /// Submit to Slurm as one job array per stage instead of running here.
        #[arg(long)]
        slurm: bool,
        /// Slurm: the partition [default: the cluster's default].
        #[arg(long, requires = "slurm")]
        partition: Option<String>,
        /// Slurm: the time limit of each run, HH:MM:SS or D-HH:MM:SS.
        #[arg(long, requires = "slurm", default_value = "24:00:00")]
        time: String,
        /// Slurm: CPUs of each run (its learner's threads).
        #[arg(long, requires = "slurm", default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=1024))]
        cpus_per_run: u32,
    },
    /// Where every run of an experiment stands.
    Status {
        /// An experiment name or file (its folder under --out's default), or an experiment folder.
        target: String,
        /// The experiment folder [default: runs/<name>].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Prints one command per run (each resumes or skips its run), for any scheduler; writes
    /// the plan into the experiment folder.
    Commands {
        #[command(flatten)]
        which: Which,
    },
    /// Makes one run of a planned experiment (what a Slurm task runs).
    #[command(hide = true)]
    RunOne {
        /// The experiment folder (holds plan.json).
        dir: PathBuf,
        /// The run's id.
        #[arg(long, conflicts_with_all = ["stage", "index"])]
        run: Option<String>,
        /// The stage (with --index).
        #[arg(long, requires = "index")]
        stage: Option<String>,
        /// The run's index in its stage.
        #[arg(long, requires = "stage")]
        index: Option<usize>,
    },
}

/// Which experiment, scaled how.
#[derive(Debug, Args)]
pub struct Which {
    /// An experiment name (experiments/<NAME>.toml) or file.
    experiment: String,
    /// Seeds 0..K instead of the file's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    seeds: Option<u32>,
    /// Training steps per run instead of the file's.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    steps: Option<u64>,
    /// Only the cells whose grid setting KEY has VALUE (repeatable).
    #[arg(long, value_name = "KEY=VALUE", value_parser = parse_only)]
    only: Vec<(String, String)>,
    /// The experiment folder [default: runs/<name>].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

fn parse_only(value: &str) -> Result<(String, String), String> {
    match value.split_once('=') {
        Some((k, v)) if !k.is_empty() && !v.is_empty() => Ok((k.to_owned(), v.to_owned())),
        _ => Err(format!("{value:?} is not KEY=VALUE (e.g. --only algorithm=ANF-SAC)")),
    }
}

/// The repository's experiments/ folder.
fn experiments_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("experiments")
}

/// An experiment file: a path that exists, else experiments/<name>.toml.
fn experiment_file(name: &str) -> anyhow::Result<PathBuf> {
    let given = Path::new(name);
    if given.is_file() {
        return Ok(given.to_owned());
    }
    let named = experiments_dir().join(format!("{name}.toml"));
    if named.is_file() {
        return Ok(named);
    }
    let known = experiment_names(&experiments_dir()).unwrap_or_default();
    bail!("no experiment file {name} and no experiments/{name}.toml: give a file, or one of {}", known.join(", "))
}

fn experiment_names(dir: &Path) -> anyhow::Result<Vec<String>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok()?.path().file_name()?.to_str()?.strip_suffix(".toml").map(str::to_owned))
        .collect();
    names.sort();
    Ok(names)
}

/// `anf train`'s options, checked with its own parser and config validation.
struct AnfTrain;

#[derive(Debug, Parser)]
#[command(name = "anf train")]
struct TrainOnly {
    #[command(flatten)]
    args: SystemArgs,
}

impl TrainOptions for AnfTrain {
    fn names(&self) -> Vec<String> {
        TrainOnly::command().get_arguments().filter_map(|a| a.get_long()).map(|l| l.replace('-', "_")).collect()
    }

    fn parse(&self, args: &[String]) -> Result<(), String> {
        TrainOnly::try_parse_from(std::iter::once("anf train".to_owned()).chain(args.iter().cloned()))
            .map(drop)
            .map_err(|e| e.to_string())
    }

    fn check(&self, args: &[String]) -> Result<(), String> {
        let parsed = TrainOnly::try_parse_from(std::iter::once("anf train".to_owned()).chain(args.iter().cloned()))
            .map_err(|e| e.to_string())?;
        parsed.args.check().map_err(|e| format!("{e:#}"))
    }
}

/// The plan of `which`, and the folder and file text it belongs to.
fn plan(which: &Which) -> anyhow::Result<(Plan, PathBuf, String)> {
    let path = experiment_file(&which.experiment)?;
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let file = experiment::ExperimentFile::parse(&text, &path)?;
    let overrides = Overrides { seeds: which.seeds, steps: which.steps, only: which.only.clone() };
    let plan = Plan::new(&file, &path, &overrides, &AnfTrain)?;
    let dir = which.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&plan.name));
    let dir = absolute(&dir)?;
    Ok((plan, dir, text))
}

fn absolute(dir: &Path) -> anyhow::Result<PathBuf> {
    Ok(if dir.is_absolute() { dir.to_owned() } else { std::env::current_dir()?.join(dir) })
}

fn runner(jobs: u32) -> anyhow::Result<Runner> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let anf = std::env::current_exe().context("cannot locate the anf binary")?;
    Ok(Runner { anf, threads: (cores / jobs as usize).max(1) })
}

pub fn run(command: ExperimentCommand) -> anyhow::Result<()> {
    match command {
        ExperimentCommand::List { dir } => list(&dir.unwrap_or_else(experiments_dir)),
        ExperimentCommand::Run { which, jobs, slurm, partition, time, cpus_per_run } => {
            let (plan, dir, text) = plan(&which)?;
            experiment::save_plan(&dir, &plan, &text)?;
            if slurm {
                let options = SlurmOptions { partition, time, cpus_per_run };
                let anf = std::env::current_exe().context("cannot locate the anf binary")?;
                let ids = experiment::submit(&dir, &plan, &anf, &options)?;
                println!(
                    "submitted {} runs of {} as Slurm job arrays {} (scripts and logs in {}); \
                     `anf experiment status {}` shows where they stand",
                    plan.runs().count(),
                    plan.name,
                    ids.join(", "),
                    dir.join("slurm").display(),
                    dir.display()
                );
                return Ok(());
            }
            run_here(&plan, &dir, jobs)
        }
        ExperimentCommand::Status { target, out } => {
            let dir = match out {
                Some(dir) => dir,
                None if Path::new(&target).join("plan.json").is_file() => PathBuf::from(&target),
                None => {
                    let path = experiment_file(&target)?;
                    let file = experiment::ExperimentFile::load(&path)?;
                    PathBuf::from("runs").join(file.name)
                }
            };
            status(&dir)
        }
        ExperimentCommand::Commands { which } => {
            let (plan, dir, text) = plan(&which)?;
            experiment::save_plan(&dir, &plan, &text)?;
            let anf = std::env::current_exe().context("cannot locate the anf binary")?;
            let (anf, dir_text) = (anf.to_string_lossy().into_owned(), dir.to_string_lossy().into_owned());
            for stage in &plan.stages {
                println!(
                    "# stage {} ({} runs; start it after the stage before has finished)",
                    stage.name,
                    stage.runs.len()
                );
                for run in &stage.runs {
                    println!(
                        "{} experiment run-one {} --run {}",
                        experiment::shell_quote(&anf),
                        experiment::shell_quote(&dir_text),
                        experiment::shell_quote(&run.id)
                    );
                }
            }
            Ok(())
        }
        ExperimentCommand::RunOne { dir, run, stage, index } => {
            let plan = experiment::load_plan(&dir)?;
            let dir = absolute(&dir)?;
            let chosen = match (run, stage, index) {
                (Some(id), _, _) => plan.run(&id).with_context(|| format!("{} has no run {id}", dir.display()))?,
                (None, Some(stage), Some(index)) => {
                    let s = plan.stages.iter().find(|s| s.name == stage).with_context(|| {
                        let names: Vec<&str> = plan.stages.iter().map(|s| s.name.as_str()).collect();
                        format!("{} has no stage {stage} (stages: {})", dir.display(), names.join(", "))
                    })?;
                    s.runs.get(index).with_context(|| {
                        format!("stage {stage} has {} runs, no run {index} (indices from 0)", s.runs.len())
                    })?
                }
                _ => bail!("give --run ID, or --stage NAME --index I"),
            };
            let threads = std::env::var("RAYON_NUM_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
            let runner = Runner { threads, ..runner(1)? };
            runner.run_one(&dir, &plan, chosen)?;
            println!("{}", serde_json::json!({ "run": chosen.id, "state": "done" }));
            Ok(())
        }
    }
}

fn list(dir: &Path) -> anyhow::Result<()> {
    for name in experiment_names(dir)? {
        let path = dir.join(format!("{name}.toml"));
        let line = match experiment::ExperimentFile::load(&path)
            .map_err(anyhow::Error::from)
            .and_then(|file| Ok((Plan::new(&file, &path, &Overrides::default(), &AnfTrain)?, file)))
        {
            Ok((plan, file)) => {
                let description = file.description.lines().next().unwrap_or_default().to_owned();
                format!(
                    "{:<24} {:>5} runs, {} seeds, {} steps  {description}",
                    name,
                    plan.runs().count(),
                    plan.seeds,
                    plan.steps
                )
            }
            Err(e) => format!("{name:<24} invalid: {e:#}"),
        };
        println!("{line}");
    }
    Ok(())
}

/// Env steps a run takes in all (recordings count as nothing).
fn run_total(plan: &Plan, run: &experiment::Run) -> u64 {
    match run.work {
        Work::Train { .. } => plan.random_steps + plan.steps,
        Work::Record { .. } => 0,
    }
}

fn steps_done(plan: &Plan, run: &experiment::Run, state: &RunState) -> u64 {
    match state {
        RunState::Done => run_total(plan, run),
        RunState::Partial { env_steps, .. } => *env_steps,
        RunState::Queued => 0,
    }
}

/// Training steps a run takes in all (recordings count as nothing).
fn training_total(plan: &Plan, run: &experiment::Run) -> u64 {
    match run.work {
        Work::Train { .. } => plan.steps,
        Work::Record { .. } => 0,
    }
}

/// Training steps a run has done: its env steps past the random phase.
fn training_done(plan: &Plan, run: &experiment::Run, state: &RunState) -> u64 {
    let total = training_total(plan, run);
    match state {
        RunState::Done => total,
        RunState::Partial { env_steps, .. } => env_steps.saturating_sub(plan.random_steps).min(total),
        RunState::Queued => 0,
    }
}

fn run_here(plan: &Plan, dir: &Path, jobs: u32) -> anyhow::Result<()> {
    let runner = runner(jobs)?;
    let total: u64 = plan.runs().map(|r| run_total(plan, r)).sum();
    let mut states: HashMap<&str, RunState> =
        plan.runs().map(|r| (r.id.as_str(), experiment::run_state(dir, r))).collect();
    let done_before = states.values().filter(|s| **s == RunState::Done).count();
    eprintln!(
        "experiment {} in {}: {} runs ({} done already), {} at a time, {} learner threads each",
        plan.name,
        dir.display(),
        states.len(),
        done_before,
        jobs,
        runner.threads
    );
    let bar = ProgressBar::new(total.max(1));
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {percent}% of env steps, {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let runs: Vec<&experiment::Run> = plan.runs().collect();
    const LOG_EVERY: std::time::Duration = std::time::Duration::from_secs(60);
    let started = std::time::Instant::now();
    let mut last_line = started;
    let mut time_left = TimeLeft::default();
    let mut on_tick = |tick: &experiment::Tick<'_>| {
        for run in &runs {
            let cached_done = states.get(run.id.as_str()) == Some(&RunState::Done);
            if !cached_done
                && (tick.running.contains(&run.id.as_str()) || !matches!(states[run.id.as_str()], RunState::Queued))
            {
                states.insert(run.id.as_str(), experiment::run_state(dir, run));
            }
        }
        let position: u64 = runs.iter().map(|r| steps_done(plan, r, &states[r.id.as_str()])).sum();
        bar.set_position(position);
        let eta_s = time_left.seconds(
            started.elapsed(),
            jobs as usize,
            &running_progress(plan, tick, &states),
            &waiting_runs(plan, tick, &states),
        );
        let done = states.values().filter(|s| **s == RunState::Done).count();
        let eta = eta_s.map_or("time left unknown yet".to_owned(), |s| {
            format!("about {} left", humantime::format_duration(std::time::Duration::from_secs(s)))
        });
        let message = format!(
            "{eta}, stage {}: {done} done, {} running, {} queued, {} failed",
            tick.stage,
            tick.running.len(),
            runs.len() - done - tick.running.len(),
            tick.failed
        );
        // The bar draws only on a terminal; a log (nohup, a Slurm job) gets a line a minute.
        if bar.is_hidden() && last_line.elapsed() >= LOG_EVERY {
            last_line = std::time::Instant::now();
            runconfig::log_event(
                &serde_json::json!({ "event": "experiment_progress", "elapsed_s": started.elapsed().as_secs(),
                    "env_steps": position, "total_env_steps": total, "eta_s": eta_s, "state": message }),
            );
        }
        bar.set_message(message);
    };
    let failures = runner.run_all(dir, plan, jobs as usize, &mut on_tick, &|| false);
    bar.finish();
    for failure in &failures {
        eprintln!("{failure}");
    }
    if !failures.is_empty() {
        bail!("{} of {} runs failed; run the same command again to retry them", failures.len(), plan.runs().count());
    }
    let report_dir = dir.join("report");
    let wall_time = if plan.report_wall_time { " --wall-time" } else { "" };
    let command = format!("anf report {}{wall_time} --out {}", dir.display(), report_dir.display());
    let options = report::ReportOptions { wall_time: plan.report_wall_time };
    let summary = report::write_report(&[dir.to_owned()], &report_dir, &command, options)
        .with_context(|| format!("every run finished, but the report into {} failed", report_dir.display()))?;
    println!(
        "{}",
        serde_json::json!({ "experiment": plan.name, "dir": dir, "runs": plan.runs().count(), "state": "done",
            "report": summary.markdown })
    );
    Ok(())
}

/// The training steps of the runs with a process now.
fn running_progress<'a>(
    plan: &Plan,
    tick: &experiment::Tick<'a>,
    states: &HashMap<&str, RunState>,
) -> Vec<Running<'a>> {
    tick.running
        .iter()
        .filter_map(|&id| {
            let run = plan.runs().find(|r| r.id == id)?;
            Some(Running { id, done: training_done(plan, run, &states[id]), total: training_total(plan, run) })
        })
        .collect()
}

/// Every run still to start, per stage from the current one: the
/// current stage's last `tick.queued` runs (the runner starts them in order), then every later
/// stage's runs not done.
fn waiting_runs(plan: &Plan, tick: &experiment::Tick<'_>, states: &HashMap<&str, RunState>) -> Vec<Vec<Waiting>> {
    let Some(current) = plan.stages.iter().position(|s| s.name == tick.stage) else { return vec![] };
    plan.stages[current..]
        .iter()
        .enumerate()
        .map(|(i, stage)| {
            let waiting =
                if i == 0 { &stage.runs[stage.runs.len().saturating_sub(tick.queued)..] } else { &stage.runs[..] };
            waiting
                .iter()
                .map(|run| {
                    let done = training_done(plan, run, &states[run.id.as_str()]);
                    Waiting { steps: training_total(plan, run) - done, trained: done > 0 }
                })
                .collect()
        })
        .collect()
}

fn status(dir: &Path) -> anyhow::Result<()> {
    let plan = experiment::load_plan(dir)?;
    let (mut done, mut partial, mut queued) = (0, 0, 0);
    for stage in &plan.stages {
        println!("stage {} ({} runs)", stage.name, stage.runs.len());
        for run in &stage.runs {
            let state = experiment::run_state(dir, run);
            let text = match &state {
                RunState::Done => {
                    done += 1;
                    "done".to_owned()
                }
                RunState::Partial { env_steps, total, checkpoint } => {
                    partial += 1;
                    let share = if *total > 0 { 100.0 * *env_steps as f64 / *total as f64 } else { 0.0 };
                    format!(
                        "started, {share:.0}% ({env_steps} of {total} env steps){}",
                        if *checkpoint { ", checkpoint" } else { "" }
                    )
                }
                RunState::Queued => {
                    queued += 1;
                    "not started".to_owned()
                }
            };
            println!("  {:<60} {text}", run.id);
        }
    }
    println!("{done} done, {partial} started, {queued} not started, of {}", plan.runs().count());
    Ok(())
}
