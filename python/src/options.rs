//! The options every environment and wrapper of the package takes, checked once.

use crate::errors::value_error;
use noise::{NoiseDistribution, NoiseFraction, NoiseSource, NoiseSpec};
use pyo3::prelude::*;
use std::path::PathBuf;

/// An integer argument as u64, with a message naming it (pyo3's own would be an `OverflowError`
/// without the argument's name).
pub(crate) fn u64_arg(value: &Bound<'_, PyAny>, name: &str) -> PyResult<u64> {
    value.extract::<u64>().map_err(|_| value_error(format!("{name} must be an integer in [0, 2**64), got {value}")))
}

/// An optional integer argument as u64 (`None` stays `None`).
pub(crate) fn optional_u64_arg(value: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Option<u64>> {
    value.filter(|v| !v.is_none()).map(|v| u64_arg(v, name)).transpose()
}

/// What makes an observation noisy: the ENE / PENE settings and the seed of the PENE's
/// permutations.
#[derive(Debug, Clone)]
pub(crate) struct NoiseOptions {
    pub(crate) spec: NoiseSpec,
    /// The seed of the permutations: a PENE's permutations belong to the environment, like its
    /// task, so every env with the same seed permutes alike, whatever its reset seeds.
    pub(crate) permutation_seed: u64,
}

impl NoiseOptions {
    /// Checks the noise options as the Python functions take them.
    pub(crate) fn new(
        noise_fraction: f64,
        noise_mean: Option<f64>,
        noise_std: Option<f64>,
        permute_every: Option<&Bound<'_, PyAny>>,
        noise_histograms: Option<PathBuf>,
        permutation_seed: &Bound<'_, PyAny>,
    ) -> PyResult<NoiseOptions> {
        let noise_fraction = NoiseFraction::new(noise_fraction).map_err(value_error)?;
        let distribution = match (noise_histograms, noise_mean, noise_std) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                return Err(value_error(
                    "noise_mean and noise_std describe Gaussian noise, noise_histograms imitated noise: give one or the other",
                ));
            }
            (Some(histograms), None, None) => NoiseDistribution::Imitated { histograms, sha256: None },
            (None, mean, std) => {
                NoiseDistribution::Gaussian { mean: mean.unwrap_or(0.0) as f32, std: std.unwrap_or(1.0) as f32 }
            }
        };
        let permute_every = optional_u64_arg(permute_every, "permute_every")?;
        let spec = NoiseSpec { noise_fraction, distribution, permute_every };
        spec.validate().map_err(value_error)?;
        Ok(NoiseOptions { spec, permutation_seed: u64_arg(permutation_seed, "permutation_seed")? })
    }

    /// No noise feature and no permutation: observations are the original features.
    pub(crate) fn plain(&self) -> bool {
        self.spec.noise_fraction == NoiseFraction::NONE && self.spec.permute_every.is_none()
    }

    /// The noise source for observations of `original_dim` features, loading a histogram file
    /// (recorded on `task`, when the observations are a task's).
    pub(crate) fn source(&self, original_dim: usize, task: Option<&str>) -> PyResult<NoiseSource> {
        let source = NoiseSource::new(&self.spec, original_dim, self.permutation_seed).map_err(value_error)?;
        if let (NoiseDistribution::Imitated { histograms, .. }, Some(task)) = (&self.spec.distribution, task) {
            source.check_task(task, histograms).map_err(value_error)?;
        }
        Ok(source)
    }
}

/// The Gym model files: `assets` if given (the package's copy), else where anf's processes
/// look (`$ANF_ASSETS`, the checkout's `assets/`).
pub(crate) fn assets(assets: Option<PathBuf>) -> tasks::Assets {
    match (std::env::var_os(tasks::ASSETS_ENV), assets) {
        (Some(dir), _) => tasks::Assets::locate(Some(std::path::Path::new(&dir))),
        (None, dir) => tasks::Assets::locate(dir.as_deref()),
    }
}
