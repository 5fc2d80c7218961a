//! `anf env ...`: task facts, exact replays, a random-policy demo episode and
//! feature-histogram recording.

use crate::options::{NoiseArgs, TaskArgs};
use anyhow::{Context, bail};
use clap::{Subcommand, ValueEnum};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use tasks::{NoisyTask, RecordingPolicy, Task, TaskSpec};

#[derive(Debug, Subcommand)]
pub enum EnvCommand {
    /// Print a task's dimensions and constants as one JSON object.
    Info {
        #[command(flatten)]
        task: TaskArgs,
        #[command(flatten)]
        noise: NoiseArgs,
    },
    /// Replay an action sequence from a given state; one JSON line per step.
    Rollout {
        #[command(flatten)]
        task: TaskArgs,
        #[command(flatten)]
        noise: NoiseArgs,
        /// JSON file {"qpos": [...], "qvel": [...]} to start from.
        #[arg(long, value_name = "FILE")]
        init_state: PathBuf,
        /// Text file with one action per line, numbers separated by spaces.
        #[arg(long, value_name = "FILE")]
        actions: PathBuf,
        /// Run seed of the noise features.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Run one episode with uniform random actions on an ENE and print its
    /// return and dimensions.
    Demo {
        /// Task name.
        #[arg(long, default_value = "HalfCheetah-v3")]
        task: String,
        /// Noise fraction n_f.
        #[arg(long, default_value_t = 0.9)]
        noise_fraction: f64,
        /// Seed of the reset noise, the actions and the noise features.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Folder with Gym's model files.
        #[arg(long, value_name = "DIR")]
        assets: Option<PathBuf>,
    },
    /// Record per-feature histograms of a task's original features (the
    /// input of imitated noise, --noise-histograms).
    Histogram {
        #[command(flatten)]
        task: TaskArgs,
        /// Policy that acts while recording.
        #[arg(long, value_enum, default_value_t = PolicyArg::Random)]
        policy: PolicyArg,
        /// Env steps to record (the paper: 10,000 with a trained agent).
        #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
        steps: u64,
        /// Equal-width bins per feature.
        #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..=100_000))]
        bins: u32,
        /// Seed of the resets and the random actions.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output file (JSON).
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
}

/// `--policy` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyArg {
    /// Uniform random actions.
    Random,
    /// All-zero actions.
    Zero,
}

pub fn run(command: EnvCommand) -> anyhow::Result<()> {
    match command {
        EnvCommand::Info { task, noise } => info(&task, &noise),
        EnvCommand::Rollout { task, noise, init_state, actions, seed } => {
            rollout(&task, &noise, &init_state, &actions, seed)
        }
        EnvCommand::Demo { task, noise_fraction, seed, assets } => demo(&task, noise_fraction, seed, assets),
        EnvCommand::Histogram { task, policy, steps, bins, seed, out } => {
            histogram(&task, policy, steps, bins as usize, seed, &out)
        }
    }
}

fn make_task(args: &TaskArgs) -> anyhow::Result<Task> {
    Task::new(args.config(), &args.assets()).with_context(|| format!("cannot create {}", args.task))
}

#[derive(Serialize)]
struct Info<'a> {
    task: &'a str,
    original_obs_dim: usize,
    noisy_obs_dim: usize,
    noise_fraction: f64,
    action_dim: usize,
    action_low: &'a [f64],
    action_high: &'a [f64],
    frame_skip: u32,
    dt: f64,
}

fn info(task_args: &TaskArgs, noise_args: &NoiseArgs) -> anyhow::Result<()> {
    let spec = noise_args.spec()?;
    let task = make_task(task_args)?;
    let noisy = NoisyTask::new(task, &spec, 0, 0).context("invalid noise options")?;
    let task_spec: &TaskSpec = noisy.task_spec();
    let info = Info {
        task: task_spec.name.id(),
        original_obs_dim: task_spec.obs_dim,
        noisy_obs_dim: noisy.obs_dim(),
        noise_fraction: spec.noise_fraction.get(),
        action_dim: task_spec.action_dim,
        action_low: &task_spec.action_low,
        action_high: &task_spec.action_high,
        frame_skip: task_spec.frame_skip,
        dt: task_spec.dt,
    };
    println!("{}", serde_json::to_string(&info)?);
    Ok(())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InitState {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
}

fn read_init_state(path: &Path) -> anyhow::Result<InitState> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read init-state file {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!("init-state file {} must be JSON {{\"qpos\": [numbers], \"qvel\": [numbers]}}", path.display())
    })
}

/// Parses an actions file: one action of `action_dim` finite numbers per
/// line. Errors name the line (1-based).
pub fn parse_actions(text: &str, action_dim: usize, source: &Path) -> anyhow::Result<Vec<Vec<f64>>> {
    let lines: Vec<&str> = text.lines().collect();
    let last_content = lines.iter().rposition(|l| !l.trim().is_empty()).map_or(0, |i| i + 1);
    let mut actions = Vec::with_capacity(last_content);
    for (i, line) in lines[..last_content].iter().enumerate() {
        let at = format!("actions file {} line {}", source.display(), i + 1);
        let values: Vec<&str> = line.split_whitespace().collect();
        if values.len() != action_dim {
            bail!("{at}: expected {action_dim} numbers separated by spaces, found {}", values.len());
        }
        let mut action = Vec::with_capacity(action_dim);
        for (j, value) in values.iter().enumerate() {
            let number: f64 =
                value.parse().map_err(|_| anyhow::anyhow!("{at}: value {} ({value:?}) is not a number", j + 1))?;
            if !number.is_finite() {
                bail!("{at}: value {} is {number}; actions must be finite", j + 1);
            }
            action.push(number);
        }
        actions.push(action);
    }
    if actions.is_empty() {
        bail!("actions file {} holds no actions", source.display());
    }
    Ok(actions)
}

#[derive(Serialize)]
struct RolloutLine<'a, T: Serialize> {
    step: u32,
    reward: f64,
    terminated: bool,
    truncated: bool,
    obs: &'a [T],
}

fn rollout(task_args: &TaskArgs, noise_args: &NoiseArgs, init: &Path, actions: &Path, seed: u64) -> anyhow::Result<()> {
    let spec = noise_args.spec()?;
    let init = read_init_state(init)?;
    let task = make_task(task_args)?;
    let text =
        std::fs::read_to_string(actions).with_context(|| format!("cannot read actions file {}", actions.display()))?;
    let actions = parse_actions(&text, task.spec().action_dim, actions)?;
    let state_error = || format!("invalid init state for {}", task_args.task);
    // Without noise options the plain task's f64 observation is printed
    // (what Gym returns); with them, the ENE's f32 observation.
    let mut env = if noise_args.any() {
        let mut env = NoisyTask::new(task, &spec, seed, 0).context("invalid noise options")?;
        env.set_state(&init.qpos, &init.qvel).with_context(state_error)?;
        Replayed::Noisy(Box::new(env))
    } else {
        let mut task = task;
        task.set_state(&init.qpos, &init.qvel).with_context(state_error)?;
        Replayed::Plain(task)
    };
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for (i, action) in actions.iter().enumerate() {
        let (line, done) = env.step_line(i as u32 + 1, action)?;
        writeln!(out, "{line}")?;
        if done {
            break;
        }
    }
    out.flush()?;
    Ok(())
}

enum Replayed {
    Plain(Task),
    Noisy(Box<NoisyTask>),
}

impl Replayed {
    /// Steps and returns the step's JSON line and whether the episode ended.
    fn step_line(&mut self, step_number: u32, action: &[f64]) -> anyhow::Result<(String, bool)> {
        fn line<T: Serialize>(step_number: u32, step: tasks::Step, obs: &[T]) -> anyhow::Result<(String, bool)> {
            let line = RolloutLine {
                step: step_number,
                reward: step.reward,
                terminated: step.terminated,
                truncated: step.truncated,
                obs,
            };
            Ok((serde_json::to_string(&line)?, step.terminated || step.truncated))
        }
        match self {
            Replayed::Plain(task) => {
                let step = task.step(action)?;
                line(step_number, step, task.observation())
            }
            Replayed::Noisy(env) => {
                let step = env.step(action)?;
                line(step_number, step, env.observation())
            }
        }
    }
}

#[derive(Serialize)]
struct DemoReport {
    task: String,
    noise_fraction: f64,
    original_obs_dim: usize,
    noisy_obs_dim: usize,
    action_dim: usize,
    steps: u32,
    episode_return: f64,
    terminated: bool,
}

fn demo(task: &str, noise_fraction: f64, seed: u64, assets: Option<PathBuf>) -> anyhow::Result<()> {
    let task_args = TaskArgs {
        task: task.parse().map_err(|e: tasks::UnknownTask| anyhow::anyhow!(e))?,
        contact_forces: crate::options::ContactForcesArg::GymV3Zero,
        assets,
    };
    let noise_args = NoiseArgs {
        noise_fraction: Some(noise_fraction),
        noise_mean: 0.0,
        noise_std: 1.0,
        noise_histograms: None,
        permute_every: None,
    };
    let mut env = NoisyTask::new(make_task(&task_args)?, &noise_args.spec()?, seed, 0)?;
    let spec = env.task_spec().clone();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    env.reset();
    let (mut episode_return, mut steps) = (0.0, 0);
    let mut action = vec![0.0; spec.action_dim];
    loop {
        for (a, (low, high)) in action.iter_mut().zip(spec.action_low.iter().zip(&spec.action_high)) {
            *a = rng.random_range(*low..*high);
        }
        let step = env.step(&action)?;
        episode_return += step.reward;
        steps += 1;
        if step.terminated || step.truncated {
            let report = DemoReport {
                task: spec.name.id().to_owned(),
                noise_fraction,
                original_obs_dim: spec.obs_dim,
                noisy_obs_dim: env.obs_dim(),
                action_dim: spec.action_dim,
                steps,
                episode_return,
                terminated: step.terminated,
            };
            println!("{}", serde_json::to_string(&report)?);
            return Ok(());
        }
    }
}

fn histogram(
    task_args: &TaskArgs,
    policy: PolicyArg,
    steps: u64,
    bins: usize,
    seed: u64,
    out: &Path,
) -> anyhow::Result<()> {
    let policy = match policy {
        PolicyArg::Random => RecordingPolicy::Random,
        PolicyArg::Zero => RecordingPolicy::Zero,
    };
    let histograms = tasks::record_histograms(task_args.config(), &task_args.assets(), policy, steps, bins, seed)
        .with_context(|| format!("cannot create {}", task_args.task))?;
    histograms.save(out)?;
    eprintln!(
        "wrote {} feature histograms ({} steps, {} bins, {} policy) to {}",
        histograms.features.len(),
        steps,
        bins,
        policy.name(),
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> anyhow::Result<Vec<Vec<f64>>> {
        parse_actions(text, 2, Path::new("a.txt"))
    }

    #[test]
    fn actions_parse_and_errors_name_the_line() {
        assert_eq!(parse("0.5 -1\n1e-3 0\n\n").unwrap(), vec![vec![0.5, -1.0], vec![1e-3, 0.0]]);
        let cases = [
            ("0.5 -1\n0.1\n", "line 2: expected 2 numbers"),
            ("0.5 abc\n", "line 1: value 2 (\"abc\") is not a number"),
            ("0.5 1\nNaN 0\n", "line 2: value 1 is NaN"),
            ("1 1\n\n1 1\n", "line 2: expected 2 numbers"),
            ("inf 0\n", "line 1: value 1 is inf"),
            ("\n\n", "holds no actions"),
        ];
        for (text, expected) in cases {
            let err = parse(text).unwrap_err().to_string();
            assert!(err.contains(expected), "{text:?}: {err}");
        }
    }
}
