//! Command-line options shared by several subcommands: which task, and which
//! noise on top of it.

use anyhow::Context;
use clap::{Args, ValueEnum};
use noise::{NoiseDistribution, NoiseFraction, NoiseSpec};
use std::path::PathBuf;
use tasks::{Assets, ContactForces, TaskConfig, TaskName};
use taskspec::EnvConfig;

/// The task and where its model files are.
#[derive(Debug, Clone, Args)]
pub struct TaskArgs {
    /// Task: HalfCheetah-v3, Hopper-v3, Walker2d-v3 or Humanoid-v3.
    #[arg(long, value_parser = parse_task, default_value = "HalfCheetah-v3")]
    pub task: TaskName,
    /// Humanoid's contact-force features: zero as in Gym's v3 (the paper),
    /// or computed with mj_rnePostConstraint and charged as contact cost.
    #[arg(long, value_enum, default_value_t = ContactForcesArg::GymV3Zero)]
    pub contact_forces: ContactForcesArg,
    /// Folder with Gym's model files [default: $ANF_ASSETS, else <repo>/assets].
    #[arg(long, value_name = "DIR")]
    pub assets: Option<PathBuf>,
}

/// An env of one's own instead of one of anf's tasks (`anf train`).
#[derive(Debug, Clone, Args)]
pub struct OwnEnvArgs {
    /// An env of your own instead of --task: python:MODULE:CALLABLE (CALLABLE(**kwargs) returns a
    /// gymnasium.Env) or gym:ID (gymnasium.make). Its actors are Python processes.
    #[arg(long, value_name = "ENTRY", conflicts_with_all = ["task", "contact_forces", "assets"])]
    pub env: Option<String>,
    /// With --env: the env's keyword arguments, a JSON object.
    #[arg(long, value_name = "JSON", requires = "env")]
    pub env_kwargs: Option<String>,
    /// With --env: the run's time limit in env steps [default: the env's TimeLimit or
    /// registered max_episode_steps].
    #[arg(long, value_name = "N", requires = "env", value_parser = clap::value_parser!(u32).range(1..))]
    pub max_episode_steps: Option<u32>,
    /// With --env: the Python interpreter with the anf package (and the env's modules)
    /// [default: $ANF_PYTHON, else python3].
    #[arg(long, value_name = "PATH")]
    pub python: Option<PathBuf>,
}

impl OwnEnvArgs {
    /// The run's env: the env of one's own (its spec read once by the probe), or `task`.
    pub fn env_config(&self, task: &TaskArgs) -> anyhow::Result<EnvConfig> {
        let Some(entry) = &self.env else { return Ok(EnvConfig::Task(task.config())) };
        let kwargs = crate::env_probe::parse_kwargs(self.env_kwargs.as_deref().unwrap_or("{}"))?;
        let python = crate::actor_kind::python_interpreter(self.python.as_deref(), None);
        // The probe's messages name the entry point.
        let spec = crate::env_probe::probe(&python, entry, kwargs, self.max_episode_steps)?;
        Ok(EnvConfig::Python { python: spec })
    }
}

/// `--contact-forces` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ContactForcesArg {
    /// cfrc_ext stays zero (Gym Humanoid-v3 on MuJoCo 2.x).
    GymV3Zero,
    /// cfrc_ext computed after every step.
    Computed,
}

impl TaskArgs {
    /// The typed task configuration.
    pub fn config(&self) -> TaskConfig {
        let contact_forces = match self.contact_forces {
            ContactForcesArg::GymV3Zero => ContactForces::GymV3Zero,
            ContactForcesArg::Computed => ContactForces::Computed,
        };
        TaskConfig { name: self.task, contact_forces }
    }

    /// The assets folder.
    pub fn assets(&self) -> Assets {
        Assets::locate(self.assets.as_deref())
    }
}

fn parse_task(value: &str) -> Result<TaskName, String> {
    value.parse().map_err(|e: tasks::UnknownTask| e.to_string())
}

/// The extremely noisy environment on top of the task.
#[derive(Debug, Clone, Args)]
pub struct NoiseArgs {
    /// Fraction n_f of the observation that is noise, in [0, 1) (paper: 0.8 to
    /// 0.99) [default: 0; 0.9 for training].
    #[arg(long, value_name = "F", allow_negative_numbers = true)]
    pub noise_fraction: Option<f64>,
    /// Mean of the Gaussian noise features.
    #[arg(long, value_name = "MU", default_value_t = 0.0, allow_negative_numbers = true)]
    pub noise_mean: f32,
    /// Standard deviation of the Gaussian noise features (> 0).
    #[arg(long, value_name = "SIGMA", default_value_t = 1.0, allow_negative_numbers = true)]
    pub noise_std: f32,
    /// Imitated noise: sample noise features from this histogram file
    /// (written by `anf env histogram`) instead of a Gaussian.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["noise_mean", "noise_std"])]
    pub noise_histograms: Option<PathBuf>,
    /// PENE: shuffle all features with a new permutation every T_P training
    /// steps of the run (at the next episode start; training only: the env
    /// tools always show permutation 0).
    #[arg(long, value_name = "T_P")]
    pub permute_every: Option<u64>,
}

impl NoiseArgs {
    /// Whether any noise option was given (otherwise the plain task is used).
    pub fn any(&self) -> bool {
        self.noise_fraction.is_some() || self.noise_histograms.is_some() || self.permute_every.is_some()
    }

    /// The validated noise specification (n_f 0 unless given).
    pub fn spec(&self) -> anyhow::Result<NoiseSpec> {
        self.spec_with_default(0.0)
    }

    /// The validated noise specification, with `default_fraction` when
    /// `--noise-fraction` is not given.
    pub fn spec_with_default(&self, default_fraction: f64) -> anyhow::Result<NoiseSpec> {
        let noise_fraction =
            NoiseFraction::new(self.noise_fraction.unwrap_or(default_fraction)).context("invalid --noise-fraction")?;
        let distribution = match &self.noise_histograms {
            Some(path) => {
                // Absolute, so every process finds it from any working directory, and hashed,
                // so every process (and a resume) refuses a file that changed since.
                let histograms = std::fs::canonicalize(path)
                    .with_context(|| format!("cannot open histogram file {}", path.display()))?;
                let sha256 = noise::file_sha256(&histograms).context("cannot read histogram file")?;
                NoiseDistribution::Imitated { histograms, sha256: Some(sha256) }
            }
            None => NoiseDistribution::Gaussian { mean: self.noise_mean, std: self.noise_std },
        };
        let spec = NoiseSpec { noise_fraction, distribution, permute_every: self.permute_every };
        spec.validate().context("invalid noise options")?;
        Ok(spec)
    }
}
