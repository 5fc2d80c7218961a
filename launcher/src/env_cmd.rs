//! `anf env ...`: task facts, exact replays, a random-policy demo episode and
//! feature-histogram recording.

use crate::options::{NoiseArgs, OwnEnvArgs, TaskArgs};
use anyhow::{Context, bail};
use clap::Subcommand;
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
        #[command(flatten)]
        own_env: OwnEnvArgs,
        /// Policy that acts while recording: random, zero, or a saved policy
        /// file (e.g. a run's final_policy.bin, trained on this task without
        /// noise), which acts deterministically as in evaluation (the paper).
        #[arg(long, default_value = "random", value_parser = parse_policy)]
        policy: PolicyArg,
        /// The `config.json` of the run the policy file was trained in: the policy then acts on
        /// that run's noisy observations (its noise features, and under PENE the permutation of
        /// its last training step) while the task's original features are recorded (the
        /// paper's Appendix E: ANF-TD3 trained with 90% noise features).
        #[arg(long, value_name = "FILE")]
        policy_config: Option<PathBuf>,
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
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicyArg {
    /// Uniform random actions.
    Random,
    /// All-zero actions.
    Zero,
    /// A saved policy (`anf train`'s policy files).
    File(PathBuf),
}

fn parse_policy(value: &str) -> Result<PolicyArg, String> {
    match value {
        "random" => Ok(PolicyArg::Random),
        "zero" => Ok(PolicyArg::Zero),
        "" => Err("give random, zero or a policy file".to_owned()),
        path => Ok(PolicyArg::File(PathBuf::from(path))),
    }
}

pub fn run(command: EnvCommand) -> anyhow::Result<()> {
    match command {
        EnvCommand::Info { task, noise } => info(&task, &noise),
        EnvCommand::Rollout { task, noise, init_state, actions, seed } => {
            rollout(&task, &noise, &init_state, &actions, seed)
        }
        EnvCommand::Demo { task, noise_fraction, seed, assets } => demo(&task, noise_fraction, seed, assets),
        EnvCommand::Histogram { task, own_env, policy, policy_config, steps, bins, seed, out } => {
            if own_env.env.is_some() {
                return own_env_histogram(&task, &own_env, &policy, policy_config.as_deref(), steps, bins, seed, &out);
            }
            histogram(&task, &policy, policy_config.as_deref(), steps, bins as usize, seed, &out)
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
        task: &task_spec.name,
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
    // Bytes, not text: a file that is not UTF-8 is refused for its shape, like any non-JSON.
    let bytes = std::fs::read(path).with_context(|| format!("cannot read init-state file {}", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| {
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
        env.set_state(&init.qpos, &init.qvel, 0).with_context(state_error)?;
        Replayed::Noisy(Box::new(env))
    } else {
        let mut task = task;
        task.set_state(&init.qpos, &init.qvel).with_context(state_error)?;
        Replayed::Plain(Box::new(task))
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
    Plain(Box<Task>),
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
    env.reset(0);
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
                task: spec.name.clone(),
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

/// The histograms of an env of one's own, recorded in a Python process
/// (`python -m anf.histogram`) with the spec the probe read; random and zero actions only.
#[allow(clippy::too_many_arguments)]
fn own_env_histogram(
    task_args: &TaskArgs,
    own_env: &OwnEnvArgs,
    policy: &PolicyArg,
    policy_config: Option<&Path>,
    steps: u64,
    bins: u32,
    seed: u64,
    out: &Path,
) -> anyhow::Result<()> {
    let policy = match (policy, policy_config) {
        (PolicyArg::Random, None) => "random",
        (PolicyArg::Zero, None) => "zero",
        _ => bail!(
            "with --env, histograms are recorded with --policy random or zero; a policy file acting on an env of \
             your own is not supported"
        ),
    };
    let spec = own_env.env_config(task_args)?;
    let spec = serde_json::to_string(spec.python().expect("--env gives an env of one's own"))?;
    let python = crate::actor_kind::python_interpreter(own_env.python.as_deref(), None);
    let status = std::process::Command::new(&python)
        .args(["-m", "anf.histogram", &spec, "--policy", policy])
        .args(["--steps", &steps.to_string(), "--bins", &bins.to_string(), "--seed", &seed.to_string()])
        .arg("--out")
        .arg(out)
        .stdin(std::process::Stdio::null())
        .status()
        .with_context(|| format!("cannot run {} -m anf.histogram", python.display()))?;
    if !status.success() {
        bail!("{} -m anf.histogram failed ({status}): its message is above", python.display());
    }
    eprintln!("wrote the feature histograms ({steps} steps, {bins} bins, {policy} policy) to {}", out.display());
    Ok(())
}

fn histogram(
    task_args: &TaskArgs,
    policy: &PolicyArg,
    policy_config: Option<&Path>,
    steps: u64,
    bins: usize,
    seed: u64,
    out: &Path,
) -> anyhow::Result<()> {
    let (config, assets) = (task_args.config(), task_args.assets());
    let histograms = match (policy, policy_config) {
        (PolicyArg::Random | PolicyArg::Zero, Some(_)) => {
            bail!("--policy-config belongs to a policy file: give --policy <final_policy.bin> with it, or leave it out")
        }
        (PolicyArg::Random | PolicyArg::Zero, None) => {
            let policy = if *policy == PolicyArg::Random { RecordingPolicy::Random } else { RecordingPolicy::Zero };
            tasks::record_histograms(config, &assets, policy, steps, bins, seed)
        }
        (PolicyArg::File(path), policy_config) => {
            let snapshot = params::load_policy(path)?;
            let spec = make_task(task_args)?.spec().clone();
            let mut view = PolicyView::new(policy_config, &spec, seed)?;
            anyhow::ensure!(
                snapshot.obs_dim as usize == view.obs_dim() && snapshot.action_dim as usize == spec.action_dim,
                "policy {} reads {} features and writes {} actions, but {} has {} and {} {}: record with the \
                 config.json of the run that trained it (--policy-config), or with a policy trained on {} without \
                 noise features",
                path.display(),
                snapshot.obs_dim,
                snapshot.action_dim,
                spec.name,
                view.obs_dim(),
                spec.action_dim,
                view.describe(),
                spec.name
            );
            let mut policy = params::policy_of(&snapshot, 0.0, &spec.action_low, &spec.action_high)?;
            let name = format!("trained {} (update {})", path.display(), snapshot.policy_version);
            let mut act = |_: &tasks::TaskSpec, obs: &[f64], action: &mut [f64]| {
                action.copy_from_slice(&policy.act(view.observe(obs), None::<&mut Xoshiro256PlusPlus>));
            };
            tasks::record_histograms_with(config, &assets, &name, steps, bins, seed, &mut act)
        }
    }
    .with_context(|| format!("cannot create {}", task_args.task))?;
    histograms.save(out)?;
    eprintln!(
        "wrote {} feature histograms ({} steps, {} bins, {} policy) to {}",
        histograms.features.len(),
        steps,
        bins,
        histograms.policy,
        out.display()
    );
    Ok(())
}

/// What a recorded policy sees: the plain observation, or the noisy one of the run it was
/// trained in (fresh noise every step, that run's last permutation).
struct PolicyView {
    noise: Option<(noise::NoiseSource, u64, u32, String)>,
    plain: Vec<f32>,
    noisy: Vec<f32>,
    index: u64,
}

impl PolicyView {
    fn new(policy_config: Option<&Path>, spec: &tasks::TaskSpec, seed: u64) -> anyhow::Result<PolicyView> {
        let noise = match policy_config {
            None => None,
            Some(path) => {
                let run =
                    runconfig::load(path).with_context(|| format!("cannot read --policy-config {}", path.display()))?;
                anyhow::ensure!(
                    run.task.name() == spec.name,
                    "--policy-config {} is a run on {}, not {}: give the config of the run that trained the policy",
                    path.display(),
                    run.task.name(),
                    spec.name
                );
                let source = noise::NoiseSource::new(&run.noise, spec.obs_dim, run.seed)
                    .with_context(|| format!("the noise of --policy-config {}", path.display()))?;
                let permutation = source.permutation_index(run.train_steps.saturating_sub(1));
                let describe = format!("with the noise of {}", path.display());
                Some((source, noise::actor_stream(seed, u32::MAX), permutation, describe))
            }
        };
        let noisy_dim = noise.as_ref().map_or(spec.obs_dim, |n| n.0.noisy_dim());
        Ok(PolicyView { noise, plain: vec![0.0; spec.obs_dim], noisy: vec![0.0; noisy_dim], index: 0 })
    }

    fn obs_dim(&self) -> usize {
        self.noisy.len()
    }

    fn describe(&self) -> &str {
        self.noise.as_ref().map_or("without noise", |n| n.3.as_str())
    }

    fn observe(&mut self, obs: &[f64]) -> &[f32] {
        for (o, &v) in self.plain.iter_mut().zip(obs) {
            *o = v as f32;
        }
        match &mut self.noise {
            None => &self.plain,
            Some((source, stream, permutation, _)) => {
                let key = noise::NoiseKey { stream: *stream, obs_index: self.index, permutation: *permutation };
                self.index += 1;
                source.noisy_observation(&self.plain, key, &mut self.noisy);
                &self.noisy
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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

    /// Finite numbers of every magnitude, signed zeros included.
    fn finite() -> impl Strategy<Value = f64> {
        prop_oneof![-2.0f64..2.0, Just(-0.0), any::<f64>().prop_filter("finite", |v| v.is_finite())]
    }

    /// The first line (1-based) `parse_actions` must refuse in `text`, if any.
    fn first_bad_line(text: &str, action_dim: usize) -> Option<usize> {
        let lines: Vec<&str> = text.lines().collect();
        let last = lines.iter().rposition(|l| !l.trim().is_empty()).map_or(0, |i| i + 1);
        lines[..last]
            .iter()
            .position(|line| {
                let values: Vec<&str> = line.split_whitespace().collect();
                values.len() != action_dim || values.iter().any(|v| v.parse::<f64>().map_or(true, |n| !n.is_finite()))
            })
            .map(|i| i + 1)
    }

    fn init_state_of(bytes: &[u8]) -> anyhow::Result<InitState> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("init.json");
        std::fs::write(&path, bytes).unwrap();
        read_init_state(&path)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Numbers written with `{}` (Rust's shortest exact form), separated by any blanks,
        /// with blank lines after the last action, read back bit for bit.
        #[test]
        fn written_actions_parse_bit_for_bit(
            (action_dim, actions) in (1usize..6).prop_flat_map(|d| {
                (Just(d), prop::collection::vec(prop::collection::vec(finite(), d), 1..20))
            }),
            blanks in prop::sample::select(vec![" ", "\t", "  \t "]),
            tail in prop::sample::select(vec!["", "\n", "\n\n  \n", "\r\n"]),
        ) {
            let lines: Vec<String> =
                actions.iter().map(|a| a.iter().map(f64::to_string).collect::<Vec<_>>().join(blanks)).collect();
            let text = lines.join("\n") + tail;
            let parsed = parse_actions(&text, action_dim, Path::new("a.txt")).unwrap();
            let bits = |a: &[Vec<f64>]| a.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&parsed), bits(&actions));
            prop_assert_eq!(parsed.len(), actions.len());
        }

        /// Any text: the actions of every line up to the last non-blank one, or an error
        /// naming the first line that is not `action_dim` finite numbers.
        #[test]
        fn any_text_parses_or_is_refused_naming_the_first_bad_line(
            text in "([0-9 .eE+-]|\t|\n|nan|inf|x){0,60}",
            action_dim in 1usize..4,
        ) {
            match (parse_actions(&text, action_dim, Path::new("a.txt")), first_bad_line(&text, action_dim)) {
                (Ok(actions), None) => {
                    prop_assert!(actions.iter().all(|a| a.len() == action_dim && a.iter().all(|v| v.is_finite())));
                    let last = text.lines().collect::<Vec<_>>().iter().rposition(|l| !l.trim().is_empty());
                    prop_assert_eq!(Some(actions.len()), last.map(|i| i + 1));
                }
                (Err(e), None) => {
                    prop_assert!(text.trim().is_empty(), "{e}");
                    prop_assert!(e.to_string().ends_with("holds no actions"), "{e}");
                }
                (Err(e), Some(line)) => {
                    let message = e.to_string();
                    prop_assert!(message.starts_with(&format!("actions file a.txt line {line}: ")), "{message}");
                }
                (Ok(actions), Some(line)) => prop_assert!(false, "line {line} accepted: {actions:?}"),
            }
        }

        #[test]
        fn written_init_states_read_back(
            qpos in prop::collection::vec(finite(), 0..30),
            qvel in prop::collection::vec(finite(), 0..30),
        ) {
            let text = serde_json::json!({"qpos": qpos, "qvel": qvel}).to_string();
            let state = init_state_of(text.as_bytes()).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!((bits(&state.qpos), bits(&state.qvel)), (bits(&qpos), bits(&qvel)));
        }

        /// Bytes that are not the JSON shape (not UTF-8, other keys, other types) are refused
        /// with the shape the file must have.
        #[test]
        fn other_init_state_files_are_refused_with_the_expected_shape(
            bytes in prop_oneof![
                prop::collection::vec(any::<u8>(), 0..128),
                prop::sample::select(vec![
                    br#"{"qpos": [1], "qvel": [2], "act": []}"#.to_vec(),
                    br#"{"qpos": [1]}"#.to_vec(),
                    br#"{"qpos": ["1"], "qvel": []}"#.to_vec(),
                    br#"{"qpos": [1e999], "qvel": []}"#.to_vec(),
                ]),
            ],
        ) {
            let message = format!("{:#}", init_state_of(&bytes).err().expect("refused"));
            prop_assert!(message.contains("init.json must be JSON {\"qpos\": [numbers], \"qvel\": [numbers]}"), "{message}");
        }
    }

    /// The count of numbers is checked before an action is allocated, so an absurd dimension
    /// costs nothing.
    #[test]
    fn a_huge_action_dim_is_refused_before_allocating() {
        let err = parse_actions("1 2\n", usize::MAX, Path::new("a.txt")).unwrap_err().to_string();
        assert!(err.contains(&format!("line 1: expected {} numbers", usize::MAX)), "{err}");
    }
}
