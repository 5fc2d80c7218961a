//! The options of a training run, shared by `anf train`, `anf train-local` and `anf params`:
//! from command-line values to a checked [`TrainConfig`] and its run folder.

use crate::options::{NoiseArgs, OwnEnvArgs, TaskArgs};
use agents::{AgentConfig, AlgorithmConfig, Temperature, Topology, Variant};
use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use nn::{SparseMoments, SparsityDistribution};
use replay::{NoiseReplay, PermutationReplay, ReplayConfig, Storage};
use runconfig::TrainConfig;
use std::path::PathBuf;

/// Options of a training run.
#[derive(Debug, Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub task: TaskArgs,
    #[command(flatten)]
    pub own_env: OwnEnvArgs,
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
    /// DS / Sparser-ANF: how the global sparsity is split over the sparse
    /// layers [default: erdos-renyi for DS (Sokar et al.), uniform for
    /// Sparser-ANF (the paper)].
    #[arg(long, value_enum)]
    sparsity_distribution: Option<DistributionArg>,
    /// Sparse algorithms: which weights Adam keeps moments for [default: adam
    /// for DS (Sokar et al.), mask-adam for the others (the paper's ANF)].
    #[arg(long, value_enum)]
    optimizer: Option<OptimizerArg>,
    /// SAC: tune the temperature automatically (starting at alpha 1) instead of
    /// the paper's fixed alpha = 0.2.
    #[arg(long)]
    auto_alpha: bool,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Training env steps after the random phase: the run's clock for evaluation,
    /// PENE's T_p and eval.csv (the learner makes R updates per step).
    #[arg(long, default_value_t = 1_000_000)]
    steps: u64,
    /// Replay ratio R: gradient updates per training env step, exact (a decimal
    /// or a fraction: 0.25, 1/3, 1, 4; at most 1000). After N training steps
    /// the learner has made floor(N x R) updates (metrics.csv's update column).
    /// The paper's "train every k steps" is R = 1/k; below 1, more actors add
    /// env steps per second.
    #[arg(long, value_name = "R", default_value = "1")]
    replay_ratio: String,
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
    /// Which noise features a replayed observation carries.
    #[arg(long, value_enum, default_value_t = ReplayNoiseArg::FreshPerForward)]
    replay_noise: ReplayNoiseArg,
    /// Which PENE permutation replayed observations are shuffled by.
    #[arg(long, value_enum, default_value_t = ReplayPermutationArg::Current)]
    replay_permutation: ReplayPermutationArg,
    /// Run folder [default: runs/<algorithm>-<task>-nf<n_f>-seed<seed>].
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
}

/// `--sparsity-distribution` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DistributionArg {
    /// One common density for every sparse layer.
    Uniform,
    /// Connections in proportion to n_in + n_out (larger layers sparser).
    ErdosRenyi,
}

/// `--optimizer` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OptimizerArg {
    /// Adam with moments for existing connections only ("MaskAdam"): a regrown
    /// connection starts from zero moments.
    MaskAdam,
    /// Adam with moments for every position, present or absent, as PyTorch's
    /// Adam over masked weights: a regrown connection takes an informed step.
    Adam,
}

/// `--replay-noise` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReplayNoiseArg {
    /// The paper's results: a fresh noise draw for every network forward pass
    /// of an update, as the authors' code adds new noise inside each forward.
    FreshPerForward,
    /// One fresh noise draw per sampled batch, shared by every pass.
    FreshPerBatch,
    /// The noise each observation was collected with, replayed exactly (a
    /// noisy sensor whose readings are stored: a harder problem).
    Stored,
}

/// `--replay-permutation` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReplayPermutationArg {
    /// The permutation in force now, for all replayed data (the authors' code).
    Current,
    /// The permutation each observation was collected with.
    AsCollected,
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
        if let Some(distribution) = self.sparsity_distribution {
            if !variant.topology.has_global_sparsity() {
                bail!("--sparsity-distribution applies to DS and Sparser-ANF algorithms, not {variant}");
            }
            agent.sparsity_distribution = match distribution {
                DistributionArg::Uniform => SparsityDistribution::Uniform,
                DistributionArg::ErdosRenyi => SparsityDistribution::ErdosRenyi,
            };
        }
        if let Some(optimizer) = self.optimizer {
            if variant.topology == Topology::Dense {
                bail!("--optimizer chooses how sparse layers keep Adam's moments; {variant} has none");
            }
            agent.sparse_moments = match optimizer {
                OptimizerArg::MaskAdam => SparseMoments::Existing,
                OptimizerArg::Adam => SparseMoments::AllPositions,
            };
        }
        if self.auto_alpha {
            let AlgorithmConfig::Sac(sac) = &mut agent.algorithm else {
                bail!("--auto-alpha applies to SAC algorithms, not {variant}");
            };
            // log alpha starts at 0, as in the authors' code (and SAC's reference implementation).
            sac.temperature = Temperature::Auto { initial: 1.0 };
        }
        let replay = ReplayConfig {
            capacity: usize::try_from(self.replay_capacity).context("--replay-capacity too large")?,
            storage: match self.replay_storage {
                StorageArg::Compact => Storage::Compact,
                StorageArg::Full => Storage::Full,
            },
            noise_replay: match self.replay_noise {
                ReplayNoiseArg::FreshPerForward => NoiseReplay::FreshPerForward,
                ReplayNoiseArg::FreshPerBatch => NoiseReplay::FreshPerBatch,
                ReplayNoiseArg::Stored => NoiseReplay::Stored,
            },
            permutation_replay: match self.replay_permutation {
                ReplayPermutationArg::Current => PermutationReplay::Current,
                ReplayPermutationArg::AsCollected => PermutationReplay::AsCollected,
            },
        };
        let replay_ratio = self.replay_ratio.parse().map_err(|e| anyhow::anyhow!("--replay-ratio: {e}"))?;
        let config = TrainConfig {
            replay,
            random_steps: self.random_steps,
            train_steps: self.steps,
            replay_ratio,
            eval_every: self.eval_every,
            eval_episodes: self.eval_episodes,
            ..TrainConfig::paper(self.own_env.env_config(&self.task)?, noise, agent, self.seed)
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
            config.agent.variant(),
            config.task.name().replace(std::path::MAIN_SEPARATOR, "-"),
            config.noise.noise_fraction.get(),
            config.seed
        ))
    })
}

/// A progress bar over the run's env steps.
pub fn progress_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} env steps ({rate}) {msg}")
            .expect("valid template")
            .with_key("rate", |state: &indicatif::ProgressState, out: &mut dyn std::fmt::Write| {
                let _ = out.write_str(&rate_text(state.per_sec()));
            })
            .progress_chars("=> "),
    );
    bar
}

/// A rate as a person reads it: "152/s", "3.4/s" (indicatif's own prints "151.9536/s").
pub fn rate_text(per_second: f64) -> String {
    if !per_second.is_finite() {
        "-/s".to_owned()
    } else if per_second >= 10.0 {
        format!("{per_second:.0}/s")
    } else {
        format!("{per_second:.1}/s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn rates_read_as_whole_numbers_above_ten() {
        let cases = [(151.9536, "152/s"), (10.0, "10/s"), (3.44, "3.4/s"), (0.0, "0.0/s"), (f64::NAN, "-/s")];
        for (rate, text) in cases {
            assert_eq!(rate_text(rate), text, "{rate}");
        }
    }

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: TrainArgs,
    }

    fn config(line: &str) -> anyhow::Result<TrainConfig> {
        Cli::try_parse_from(std::iter::once("anf").chain(line.split_whitespace()))?.args.config()
    }

    #[test]
    fn the_paper_semantics_are_the_default_and_every_mode_is_named() {
        let default = config("").unwrap();
        assert_eq!(default.replay.noise_replay, NoiseReplay::FreshPerForward);
        assert_eq!(default.replay.permutation_replay, PermutationReplay::Current);
        let stored = config("--replay-noise stored --replay-permutation as-collected").unwrap();
        assert_eq!(stored.replay.noise_replay, NoiseReplay::Stored);
        assert_eq!(stored.replay.permutation_replay, PermutationReplay::AsCollected);
        assert_eq!(config("--replay-noise fresh-per-batch").unwrap().replay.noise_replay, NoiseReplay::FreshPerBatch);
        let err = config("--replay-noise fresh").unwrap_err().to_string();
        assert!(err.contains("fresh-per-forward") && err.contains("stored"), "{err}");
    }

    #[test]
    fn ds_defaults_to_sokar_et_al_and_the_choices_are_checked() {
        let ds = config("--algorithm DS-SAC").unwrap().agent;
        assert_eq!(
            (ds.sparsity_distribution, ds.sparse_moments),
            (SparsityDistribution::ErdosRenyi, SparseMoments::AllPositions)
        );
        let anf = config("--algorithm ANF-SAC").unwrap().agent;
        assert_eq!(anf.sparse_moments, SparseMoments::Existing);
        let sparser = config("--algorithm Sparser-ANF-TD3").unwrap().agent;
        assert_eq!(sparser.sparsity_distribution, SparsityDistribution::Uniform);
        let masked = config("--algorithm DS-TD3 --optimizer mask-adam --sparsity-distribution uniform").unwrap().agent;
        assert_eq!(
            (masked.sparsity_distribution, masked.sparse_moments),
            (SparsityDistribution::Uniform, SparseMoments::Existing)
        );
        let err = config("--algorithm ANF-SAC --sparsity-distribution uniform").unwrap_err().to_string();
        assert!(err.contains("applies to DS and Sparser-ANF"), "{err}");
        let err = config("--algorithm SAC --optimizer adam").unwrap_err().to_string();
        assert!(err.contains("SAC has none"), "{err}");
    }

    #[test]
    fn the_replay_ratio_is_exact_and_a_bad_one_is_refused_before_anything_starts() {
        assert_eq!(config("").unwrap().replay_ratio, runconfig::ReplayRatio::ONE);
        assert_eq!(config("--replay-ratio 0.25").unwrap().replay_ratio.fraction(), (1, 4));
        assert_eq!(config("--replay-ratio 1/3").unwrap().replay_ratio.fraction(), (1, 3));
        assert_eq!(config("--replay-ratio 4").unwrap().replay_ratio.fraction(), (4, 1));
        for (value, expected) in [
            ("0", "must be positive"),
            ("-0.5", "must be positive"),
            ("NaN", "is not a number"),
            ("1/0", "divides by zero"),
            ("1001", "above 1000"),
        ] {
            let err = format!("{:#}", config(&format!("--replay-ratio={value}")).unwrap_err());
            assert!(err.contains("--replay-ratio") && err.contains(expected), "{value}: {err}");
        }
        // 1000 steps at R 1/2000 would make no update.
        let err = config("--steps 1000 --replay-ratio 1/2000").unwrap_err().to_string();
        assert!(err.contains("less than one update") && err.contains("raise --replay-ratio or --steps"), "{err}");
        assert!(config("--steps 2000 --replay-ratio 1/2000").is_ok(), "one update is enough");
    }

    #[test]
    fn automatic_temperature_starts_at_alpha_one_as_the_authors_code() {
        assert_eq!(
            config("--auto-alpha").unwrap().agent.algorithm,
            AlgorithmConfig::Sac(agents::SacConfig { temperature: Temperature::Auto { initial: 1.0 } })
        );
        assert!(config("--algorithm TD3 --auto-alpha").is_err());
    }
}
