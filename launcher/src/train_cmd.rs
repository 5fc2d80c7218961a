//! `anf train-local`: one process steps the task and trains the agent.

use crate::options::{NoiseArgs, TaskArgs};
use agents::{AgentConfig, Temperature, Topology, Variant};
use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use learner::{Progress, TrainConfig, train_local};
use replay::{NoiseReplay, PermutationReplay, ReplayConfig, Storage};
use std::path::PathBuf;

/// Options of a training run.
#[derive(Debug, Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub task: TaskArgs,
    #[command(flatten)]
    noise: NoiseArgs,
    /// SAC, TD3, ANF-SAC, ANF-TD3, Static-ANF-SAC, Static-ANF-TD3, DS-SAC,
    /// DS-TD3, Sparser-ANF-SAC or Sparser-ANF-TD3.
    #[arg(long, default_value = "ANF-SAC", value_parser = |s: &str| s.parse::<Variant>().map_err(|e| e.to_string()))]
    algorithm: Variant,
    /// ANF input-layer sparsity s_i in [0, 1), or "match-noise" for s_i = n_f.
    #[arg(long, value_name = "S_I")]
    input_sparsity: Option<String>,
    /// Sparser-ANF: sparsity of the whole network, in [0, 1).
    #[arg(long, value_name = "S")]
    global_sparsity: Option<f64>,
    /// SAC: tune the temperature automatically instead of alpha = 0.2.
    #[arg(long)]
    auto_alpha: bool,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Training steps after the random phase (one update each).
    #[arg(long, default_value_t = 1_000_000)]
    steps: u64,
    /// Env steps with uniformly random actions before training.
    #[arg(long, default_value_t = 25_000)]
    random_steps: u64,
    /// Evaluate every this many training steps.
    #[arg(long, default_value_t = 5_000, value_parser = clap::value_parser!(u64).range(1..))]
    eval_every: u64,
    /// Deterministic episodes per evaluation.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    eval_episodes: u32,
    /// Replay buffer capacity in transitions.
    #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u64).range(1..))]
    replay_capacity: u64,
    /// Replay storage: compact (original features + noise key) or full.
    #[arg(long, value_enum, default_value_t = StorageArg::Compact)]
    replay_storage: StorageArg,
    /// Replay fresh noise for every batch (the authors' public code) instead
    /// of the noise each observation was collected with.
    #[arg(long)]
    fresh_replay_noise: bool,
    /// Apply the current PENE permutation to all replayed data (the public code).
    #[arg(long)]
    current_replay_permutation: bool,
    /// Run folder [default: runs/<algorithm>-<task>-nf<n_f>-seed<seed>].
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
}

/// `--replay-storage` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StorageArg {
    /// Original features plus the 20-byte noise key per observation.
    Compact,
    /// The full noisy vectors.
    Full,
}

impl TrainArgs {
    pub fn config(&self) -> anyhow::Result<TrainConfig> {
        let noise = self.noise.spec_with_default(0.9)?;
        let mut variant = self.algorithm;
        if let Some(value) = &self.input_sparsity {
            let s_i = if value == "match-noise" {
                noise.noise_fraction.get()
            } else {
                value
                    .parse::<f64>()
                    .with_context(|| format!("--input-sparsity {value:?} is not a number or match-noise"))?
            };
            variant.topology = match variant.topology {
                Topology::Anf { .. } => Topology::Anf { input_sparsity: s_i },
                Topology::StaticAnf { .. } => Topology::StaticAnf { input_sparsity: s_i },
                _ => bail!("--input-sparsity applies to ANF and Static-ANF algorithms, not {variant}"),
            };
        }
        if let Some(global_sparsity) = self.global_sparsity {
            let Topology::SparserAnf { .. } = variant.topology else {
                bail!("--global-sparsity applies to Sparser-ANF algorithms, not {variant}");
            };
            variant.topology = Topology::SparserAnf { global_sparsity };
        }
        let mut agent = AgentConfig::paper(variant);
        if self.auto_alpha {
            if variant.algorithm != agents::Algorithm::Sac {
                bail!("--auto-alpha applies to SAC algorithms, not {variant}");
            }
            agent.temperature = Temperature::Auto { initial: 0.2 };
        }
        let replay = ReplayConfig {
            capacity: usize::try_from(self.replay_capacity).context("--replay-capacity too large")?,
            storage: match self.replay_storage {
                StorageArg::Compact => Storage::Compact,
                StorageArg::Full => Storage::Full,
            },
            noise_replay: if self.fresh_replay_noise { NoiseReplay::Fresh } else { NoiseReplay::AsCollected },
            permutation_replay: if self.current_replay_permutation {
                PermutationReplay::Current
            } else {
                PermutationReplay::AsCollected
            },
        };
        let config = TrainConfig {
            replay,
            random_steps: self.random_steps,
            train_steps: self.steps,
            eval_every: self.eval_every,
            eval_episodes: self.eval_episodes,
            ..TrainConfig::paper(self.task.config(), noise, agent, self.seed)
        };
        config.validate().map_err(|e| anyhow::anyhow!("invalid run configuration: {e}"))?;
        Ok(config)
    }
}

/// The run folder: `--run-dir`, or `runs/<algorithm>-<task>-nf<n_f>-seed<seed>`.
pub fn run_dir(args: &TrainArgs, config: &TrainConfig) -> PathBuf {
    args.run_dir.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "{}-{}-nf{}-seed{}",
            config.agent.variant,
            config.task.name,
            config.noise.noise_fraction.get(),
            config.seed
        ))
    })
}

/// A progress bar over the run's env steps.
pub fn progress_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} env steps ({per_sec}) {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let config = args.config()?;
    let run_dir = run_dir(&args, &config);
    let bar = progress_bar(config.random_steps + config.train_steps);
    let mut on_progress = |p: &Progress| {
        bar.set_position(p.env_step);
        let eval = p.last_eval.map_or("-".to_owned(), |r| format!("{r:.1}"));
        bar.set_message(format!("updates {} ({:.0}/s), eval return {eval}", p.updates, p.updates_per_second));
    };
    let summary = train_local(&config, &args.task.assets(), Some(&run_dir), &mut on_progress)
        .with_context(|| format!("training run in {} failed", run_dir.display()))?;
    bar.finish();
    let last = summary.evals.last().map(|e| e.returns.iter().sum::<f64>() / e.returns.len() as f64);
    let report = serde_json::json!({
        "run_dir": run_dir,
        "env_steps": summary.env_steps,
        "updates": summary.updates,
        "final_eval_return": last,
        "connectivity": summary.connectivity.iter().filter(|c| c.layer == 0).map(|c| serde_json::json!({
            "network": c.network, "mean_original": c.mean_original, "mean_noise": c.mean_noise
        })).collect::<Vec<_>>(),
    });
    println!("{report}");
    Ok(())
}
