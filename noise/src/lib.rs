//! The noise side of extremely noisy environments (ENE) and their permuted
//! variant (PENE), from the paper's §2: how many noise features a task gets,
//! which values they take, and how all features are shuffled.
//!
//! Every noisy observation is a pure function of the task's original features
//! and a compact [`NoiseKey`], so any process that holds both (an actor that
//! stepped the task, a learner's replay buffer) produces the same vector bit
//! for bit with [`NoiseSource::noisy_observation`]. The noise is drawn from a
//! counter-based scheme: a key selects an independent random stream.
//!
//! This crate knows nothing about physics (see `tasks`) or learning; it does
//! no I/O except loading and saving feature-histogram files.

mod gaussian;
mod histogram;
mod observations;
mod permutation;
mod stream;

/// Standard normal values of stream `seed` (the Gaussian noise features
/// before mean and scale).
pub fn fill_standard_normal(seed: u64, out: &mut [f32]) {
    gaussian::fill_gaussian(seed, 0.0, 1.0, out);
}

pub use histogram::{
    FeatureHistogram, FeatureHistograms, HistogramError, HistogramRecorder, InvalidHistogram, MAX_EDGE, file_sha256,
};
pub use observations::ObservationStream;
pub use permutation::{PermutationCache, permutation};
pub use stream::{NoiseKey, actor_stream};

use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// The fraction `n_f` of an observation that is noise, validated to `[0, 1)`.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct NoiseFraction(f64);

/// A configuration value is out of its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NoiseConfigError {
    /// `n_f` must be in `[0, 1)`.
    #[error("noise fraction must be in [0, 1) (e.g. 0.9 for 90% noise features), got {0}")]
    NoiseFraction(f64),
    /// The Gaussian's standard deviation must be positive and finite.
    #[error("noise standard deviation must be positive and finite, got {0}")]
    Std(f32),
    /// The Gaussian's mean must be finite.
    #[error("noise mean must be finite, got {0}")]
    Mean(f32),
    /// `n_f` so close to 1 that the observation would have more features than anf supports.
    #[error(
        "noise fraction {noise_fraction} gives {noisy} features from {original} original ones; \
         anf supports at most {MAX_NOISY_DIM}: use a noise fraction of at most {max_fraction} for this task"
    )]
    TooManyFeatures {
        /// The fraction asked for.
        noise_fraction: f64,
        /// The task's original features.
        original: usize,
        /// What it would give.
        noisy: usize,
        /// The largest fraction within the limit, rounded down.
        max_fraction: f64,
    },
    /// A permutation period of zero steps.
    #[error("permutation period T_p must be at least 1 env step, got 0")]
    PermutationPeriod,
    /// The histogram file has another number of features than the task.
    #[error(
        "histogram file has {found} features but the task has {expected} original features: record it on the same task"
    )]
    HistogramFeatures {
        /// Original features of the task.
        expected: usize,
        /// Features in the file.
        found: usize,
    },
    /// The histogram file could not be loaded.
    #[error(transparent)]
    Histogram(#[from] HistogramError),
    /// The histogram file is not the one the run was configured with.
    #[error(
        "histogram file {path} changed since the run was configured (SHA-256 {found}, config.json has {expected}): restore the original file or start a new run"
    )]
    HistogramChanged {
        /// The file.
        path: PathBuf,
        /// The hash in the config.
        expected: String,
        /// The file's hash now.
        found: String,
    },
    /// The histogram file was recorded on another task.
    #[error("histogram file {path} was recorded on {found}, this run's task is {expected}: record it on {expected}")]
    HistogramTask {
        /// The file.
        path: PathBuf,
        /// This run's task.
        expected: String,
        /// The file's task.
        found: String,
    },
}

impl NoiseFraction {
    /// No noise features: the plain task.
    pub const NONE: NoiseFraction = NoiseFraction(0.0);

    /// Validates `n_f`.
    pub fn new(value: f64) -> Result<NoiseFraction, NoiseConfigError> {
        if (0.0..1.0).contains(&value) { Ok(NoiseFraction(value)) } else { Err(NoiseConfigError::NoiseFraction(value)) }
    }

    /// The value in `[0, 1)`.
    pub fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for NoiseFraction {
    type Error = NoiseConfigError;
    fn try_from(value: f64) -> Result<Self, Self::Error> {
        NoiseFraction::new(value)
    }
}

impl From<NoiseFraction> for f64 {
    fn from(value: NoiseFraction) -> f64 {
        value.0
    }
}

/// The most features an observation may have (original plus noise): Humanoid at n_f 0.999 has
/// 376,000; a million is past what the learner's input layers fit in memory on a workstation.
pub const MAX_NOISY_DIM: usize = 1_000_000;

/// Refuses a noise fraction whose observation of `original_dim` features would be wider than
/// [`MAX_NOISY_DIM`], before anything is allocated for it.
pub fn check_noisy_dim(original_dim: usize, noise_fraction: NoiseFraction) -> Result<usize, NoiseConfigError> {
    let noisy = noisy_dim(original_dim, noise_fraction);
    if noisy <= MAX_NOISY_DIM {
        return Ok(noisy);
    }
    // Rounded down to 6 decimals, so the suggested value is within the limit.
    let max_fraction = ((1.0 - original_dim as f64 / MAX_NOISY_DIM as f64) * 1e6).floor() / 1e6;
    Err(NoiseConfigError::TooManyFeatures {
        noise_fraction: noise_fraction.get(),
        original: original_dim,
        noisy,
        max_fraction,
    })
}

/// `d_ene = ceil(d_og / (1 - n_f))`, computed so that a quotient that is an
/// integer up to floating-point error (17 / (1 - 0.9) = 170.00000000000003)
/// is not rounded up to the next one.
pub fn noisy_dim(original_dim: usize, noise_fraction: NoiseFraction) -> usize {
    let exact = original_dim as f64 / (1.0 - noise_fraction.get());
    let nearest = exact.round();
    if (exact - nearest).abs() <= 1e-9 * nearest.max(1.0) { nearest as usize } else { exact.ceil() as usize }
}

/// Which values the noise features take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum NoiseDistribution {
    /// Every noise feature i.i.d. N(mean, std²) at every step.
    Gaussian {
        /// mu (paper: 0, 1, -2, 4).
        mean: f32,
        /// sigma (paper: 1, 2, 4, 8, 16).
        std: f32,
    },
    /// Noise feature k imitates original feature `k mod d_og`: a bin of its
    /// recorded histogram by probability mass, then a uniform value in it.
    Imitated {
        /// File written by `anf env histogram`.
        histograms: PathBuf,
        /// SHA-256 of the file when the run was configured (lowercase hex):
        /// every process refuses a file that changed since. `None` checks
        /// nothing (configs written before it existed).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        sha256: Option<String>,
    },
}

impl Default for NoiseDistribution {
    fn default() -> Self {
        NoiseDistribution::Gaussian { mean: 0.0, std: 1.0 }
    }
}

/// Everything that defines an ENE / PENE on top of a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSpec {
    /// Fraction of the observation that is noise.
    pub noise_fraction: NoiseFraction,
    /// Distribution of the noise features.
    #[serde(default)]
    pub distribution: NoiseDistribution,
    /// PENE: a new permutation of all features every this many training
    /// steps of the run (the random-action steps do not count), taking effect
    /// at the next episode start; `None` for a plain ENE.
    #[serde(default)]
    pub permute_every: Option<u64>,
}

impl Default for NoiseSpec {
    fn default() -> Self {
        NoiseSpec {
            noise_fraction: NoiseFraction::NONE,
            distribution: NoiseDistribution::default(),
            permute_every: None,
        }
    }
}

impl NoiseSpec {
    /// Checks every value that a deserialised spec could get wrong.
    pub fn validate(&self) -> Result<(), NoiseConfigError> {
        NoiseFraction::new(self.noise_fraction.get())?;
        if let NoiseDistribution::Gaussian { mean, std } = self.distribution {
            if !(std.is_finite() && std > 0.0) {
                return Err(NoiseConfigError::Std(std));
            }
            if !mean.is_finite() {
                return Err(NoiseConfigError::Mean(mean));
            }
        }
        if self.permute_every == Some(0) {
            return Err(NoiseConfigError::PermutationPeriod);
        }
        Ok(())
    }
}

#[derive(Debug, Clone)]
enum Sampler {
    Gaussian { mean: f32, std: f32 },
    Imitated(Arc<FeatureHistograms>),
}

/// Produces noisy observations from original features and a key. Holds no
/// per-step state except a cache of permutations, so one source can serve an
/// environment and a replay buffer alike.
#[derive(Debug, Clone)]
pub struct NoiseSource {
    original_dim: usize,
    noisy_dim: usize,
    sampler: Sampler,
    permutations: Option<PermutationCache>,
    permute_every: Option<u64>,
    unpermuted: Vec<f32>,
}

impl NoiseSource {
    /// Builds the source for a task with `original_dim` features. Loads the
    /// histogram file of an imitated-noise spec.
    pub fn new(spec: &NoiseSpec, original_dim: usize, run_seed: u64) -> Result<NoiseSource, NoiseConfigError> {
        spec.validate()?;
        check_noisy_dim(original_dim, spec.noise_fraction)?;
        let sampler = match &spec.distribution {
            NoiseDistribution::Gaussian { mean, std } => Sampler::Gaussian { mean: *mean, std: *std },
            NoiseDistribution::Imitated { histograms, sha256 } => {
                if let Some(expected) = sha256 {
                    let found = histogram::file_sha256(histograms)?;
                    if &found != expected {
                        return Err(NoiseConfigError::HistogramChanged {
                            path: histograms.clone(),
                            expected: expected.clone(),
                            found,
                        });
                    }
                }
                let loaded = FeatureHistograms::load(histograms)?;
                NoiseSource::check_histograms(&loaded, original_dim)?;
                Sampler::Imitated(Arc::new(loaded))
            }
        };
        Ok(NoiseSource::assemble(spec, original_dim, run_seed, sampler))
    }

    /// As [`NoiseSource::new`] with imitated noise from histograms already in
    /// memory (the spec's file path is ignored).
    pub fn with_histograms(
        spec: &NoiseSpec,
        original_dim: usize,
        run_seed: u64,
        histograms: Arc<FeatureHistograms>,
    ) -> Result<NoiseSource, NoiseConfigError> {
        spec.validate()?;
        check_noisy_dim(original_dim, spec.noise_fraction)?;
        NoiseSource::check_histograms(&histograms, original_dim)?;
        Ok(NoiseSource::assemble(spec, original_dim, run_seed, Sampler::Imitated(histograms)))
    }

    /// Refuses imitated noise recorded on another task than `task` (a task id such as
    /// `Hopper-v3`; tasks with equal feature counts would otherwise pass).
    pub fn check_task(&self, task: &str, histogram_file: &std::path::Path) -> Result<(), NoiseConfigError> {
        match &self.sampler {
            Sampler::Imitated(h) if h.task != task => Err(NoiseConfigError::HistogramTask {
                path: histogram_file.to_owned(),
                expected: task.to_owned(),
                found: h.task.clone(),
            }),
            _ => Ok(()),
        }
    }

    fn check_histograms(histograms: &FeatureHistograms, original_dim: usize) -> Result<(), NoiseConfigError> {
        if histograms.features.len() != original_dim {
            return Err(NoiseConfigError::HistogramFeatures {
                expected: original_dim,
                found: histograms.features.len(),
            });
        }
        Ok(())
    }

    fn assemble(spec: &NoiseSpec, original_dim: usize, run_seed: u64, sampler: Sampler) -> NoiseSource {
        let noisy_dim = noisy_dim(original_dim, spec.noise_fraction);
        NoiseSource {
            original_dim,
            noisy_dim,
            sampler,
            permutations: spec.permute_every.map(|_| PermutationCache::new(run_seed, noisy_dim)),
            permute_every: spec.permute_every,
            unpermuted: Vec::new(),
        }
    }

    /// `d_og`: features of the plain task.
    pub fn original_dim(&self) -> usize {
        self.original_dim
    }

    /// `d_ene`: features of every noisy observation.
    pub fn noisy_dim(&self) -> usize {
        self.noisy_dim
    }

    /// The permutation index in force for an episode that starts when the
    /// run has done `train_steps` training steps (the random-action phase
    /// counts as 0): `train_steps / T_p` for a PENE, always 0 otherwise.
    pub fn permutation_index(&self, train_steps: u64) -> u32 {
        match self.permute_every {
            Some(period) => u32::try_from(train_steps / period).unwrap_or(u32::MAX),
            None => 0,
        }
    }

    /// Writes the noisy observation for `original` and `key` into `out`
    /// (`d_ene` values): original features first, then the noise features,
    /// then all of them permuted if the key's permutation index is not 0.
    pub fn noisy_observation(&mut self, original: &[f32], key: NoiseKey, out: &mut [f32]) {
        assert_eq!(original.len(), self.original_dim, "original features of another task");
        assert_eq!(out.len(), self.noisy_dim, "output buffer of another ENE");
        let permutation = match &mut self.permutations {
            Some(cache) if key.permutation != 0 => Some(cache.get(key.permutation)),
            _ => None,
        };
        match permutation {
            None => {
                out[..self.original_dim].copy_from_slice(original);
                fill_noise(&self.sampler, key, &mut out[self.original_dim..]);
            }
            Some(permutation) => {
                let unpermuted = &mut self.unpermuted;
                unpermuted.resize(self.noisy_dim, 0.0);
                unpermuted[..self.original_dim].copy_from_slice(original);
                fill_noise(&self.sampler, key, &mut unpermuted[self.original_dim..]);
                for (slot, &source) in out.iter_mut().zip(permutation.iter()) {
                    *slot = unpermuted[source as usize];
                }
            }
        }
    }

    /// The original features of `noisy`, a noisy observation made with permutation index
    /// `permutation` (the inverse of [`NoiseSource::noisy_observation`] on its first `d_og`
    /// features): `out` gets `d_og` values, bit for bit those it was made from.
    pub fn original_features(&mut self, noisy: &[f32], permutation: u32, out: &mut [f32]) {
        assert_eq!(noisy.len(), self.noisy_dim, "noisy observation of another ENE");
        assert_eq!(out.len(), self.original_dim, "output buffer of another task");
        match &mut self.permutations {
            Some(cache) if permutation != 0 => {
                for (position, &source) in cache.get(permutation).iter().enumerate() {
                    if let Some(slot) = out.get_mut(source as usize) {
                        *slot = noisy[position];
                    }
                }
            }
            _ => out.copy_from_slice(&noisy[..self.original_dim]),
        }
    }

    /// `noisy`, made with permutation index `from`, shuffled by permutation `to` instead: the
    /// same feature values (original and noise) at the positions `to` gives them.
    pub fn repermute(&mut self, noisy: &[f32], from: u32, to: u32, out: &mut [f32]) {
        assert_eq!(noisy.len(), self.noisy_dim, "noisy observation of another ENE");
        assert_eq!(out.len(), self.noisy_dim, "output buffer of another ENE");
        let Some(cache) = self.permutations.as_mut().filter(|_| from != to) else {
            out.copy_from_slice(noisy);
            return;
        };
        let unpermuted = &mut self.unpermuted;
        unpermuted.resize(self.noisy_dim, 0.0);
        if from == 0 {
            unpermuted.copy_from_slice(noisy);
        } else {
            for (position, &source) in cache.get(from).iter().enumerate() {
                unpermuted[source as usize] = noisy[position];
            }
        }
        if to == 0 {
            out.copy_from_slice(unpermuted);
        } else {
            for (slot, &source) in out.iter_mut().zip(cache.get(to).iter()) {
                *slot = unpermuted[source as usize];
            }
        }
    }

    /// Where each original feature sits in a noisy observation made with
    /// permutation `index` (for reporting which inputs are relevant).
    pub fn original_positions(&mut self, index: u32) -> Vec<usize> {
        match &mut self.permutations {
            Some(cache) if index != 0 => {
                let permutation = cache.get(index);
                let mut positions = vec![0; self.original_dim];
                for (position, &source) in permutation.iter().enumerate() {
                    if (source as usize) < self.original_dim {
                        positions[source as usize] = position;
                    }
                }
                positions
            }
            _ => (0..self.original_dim).collect(),
        }
    }
}

fn fill_noise(sampler: &Sampler, key: NoiseKey, out: &mut [f32]) {
    if out.is_empty() {
        return;
    }
    match sampler {
        Sampler::Gaussian { mean, std } => gaussian::fill_gaussian(key.seed(), *mean, *std, out),
        Sampler::Imitated(histograms) => {
            let mut rng = key.rng();
            let features = &histograms.features;
            for (k, value) in out.iter_mut().enumerate() {
                *value = features[k % features.len()].sample(&mut rng) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fraction(value: f64) -> NoiseFraction {
        NoiseFraction::new(value).unwrap()
    }

    #[test]
    fn a_noise_fraction_beyond_a_million_features_is_refused_naming_the_largest_allowed() {
        // 17 / (1 - 0.999999999) is 1.7e10 features: refused before any allocation.
        let message = check_noisy_dim(17, fraction(0.999_999_999)).unwrap_err().to_string();
        assert!(message.contains("anf supports at most 1000000"), "{message}");
        // 1 - 17 / 1e6 = 0.999983, by hand; and it is within the limit (17 / 0.000017 = 1e6).
        assert!(message.contains("at most 0.999983 for this task"), "{message}");
        assert_eq!(check_noisy_dim(17, fraction(0.999_983)).unwrap(), 1_000_000);
        assert_eq!(check_noisy_dim(376, fraction(0.99)).unwrap(), 37_600);
        let spec = NoiseSpec { noise_fraction: fraction(0.999_999_999), ..NoiseSpec::default() };
        assert!(matches!(NoiseSource::new(&spec, 17, 0), Err(NoiseConfigError::TooManyFeatures { .. })));
    }

    /// The paper's full table of state dimensions (Table "tab:dims-full").
    #[test]
    fn paper_dimension_table_is_exact() {
        let table: [(&str, usize, [usize; 5]); 4] = [
            ("Humanoid-v3", 376, [1880, 3760, 7520, 18_800, 37_600]),
            ("HalfCheetah-v3", 17, [85, 170, 340, 850, 1700]),
            ("Walker2d-v3", 17, [85, 170, 340, 850, 1700]),
            ("Hopper-v3", 11, [55, 110, 220, 550, 1100]),
        ];
        for (task, d_og, expected) in table {
            for (n_f, want) in [0.8, 0.9, 0.95, 0.98, 0.99].into_iter().zip(expected) {
                assert_eq!(noisy_dim(d_og, fraction(n_f)), want, "{task} at n_f {n_f}");
            }
            assert_eq!(noisy_dim(d_og, NoiseFraction::NONE), d_og, "{task} without noise");
        }
    }

    #[test]
    fn noisy_dim_rounds_up_real_fractions() {
        assert_eq!(noisy_dim(17, fraction(0.5)), 34);
        assert_eq!(noisy_dim(17, fraction(0.3)), 25); // 24.29 -> 25
        assert_eq!(noisy_dim(11, fraction(0.85)), 74); // 73.33 -> 74
    }

    #[test]
    fn invalid_values_are_rejected() {
        assert_eq!(NoiseFraction::new(1.0), Err(NoiseConfigError::NoiseFraction(1.0)));
        assert!(NoiseFraction::new(-0.1).is_err());
        assert!(NoiseFraction::new(f64::NAN).is_err());
        let mut spec = NoiseSpec { noise_fraction: fraction(0.9), ..NoiseSpec::default() };
        spec.distribution = NoiseDistribution::Gaussian { mean: 0.0, std: 0.0 };
        assert_eq!(spec.validate(), Err(NoiseConfigError::Std(0.0)));
        spec.distribution = NoiseDistribution::Gaussian { mean: f32::INFINITY, std: 1.0 };
        assert!(matches!(spec.validate(), Err(NoiseConfigError::Mean(_))));
        spec.distribution = NoiseDistribution::default();
        spec.permute_every = Some(0);
        assert_eq!(spec.validate(), Err(NoiseConfigError::PermutationPeriod));
        let json = r#"{"noise_fraction": 1.5}"#;
        let err = serde_json::from_str::<NoiseSpec>(json).unwrap_err().to_string();
        assert!(err.contains("noise fraction must be in [0, 1)"), "{err}");
    }

    fn source(spec: &NoiseSpec, d_og: usize) -> NoiseSource {
        NoiseSource::new(spec, d_og, 7).unwrap()
    }

    #[test]
    fn same_key_same_vector_other_key_other_vector() {
        let spec = NoiseSpec { noise_fraction: fraction(0.9), ..NoiseSpec::default() };
        let mut a = source(&spec, 17);
        let mut b = source(&spec, 17);
        let original: Vec<f32> = (0..17).map(|i| i as f32 * 0.25).collect();
        let key = NoiseKey { stream: actor_stream(7, 0), obs_index: 41, permutation: 0 };
        let (mut x, mut y) = (vec![0.0; 170], vec![0.0; 170]);
        a.noisy_observation(&original, key, &mut x);
        b.noisy_observation(&original, key, &mut y);
        assert_eq!(
            x.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            y.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(&x[..17], &original[..]);
        let next = NoiseKey { obs_index: 42, ..key };
        b.noisy_observation(&original, next, &mut y);
        assert_eq!(&y[..17], &original[..]);
        assert_ne!(&x[17..], &y[17..]);
        let other_actor = NoiseKey { stream: actor_stream(7, 1), ..key };
        b.noisy_observation(&original, other_actor, &mut y);
        assert_ne!(&x[17..], &y[17..]);
    }

    #[test]
    fn gaussian_noise_has_the_configured_moments() {
        let spec = NoiseSpec {
            noise_fraction: fraction(0.99),
            distribution: NoiseDistribution::Gaussian { mean: -2.0, std: 4.0 },
            permute_every: None,
        };
        let mut source = source(&spec, 17);
        let mut out = vec![0.0; 1700];
        let (mut sum, mut sum_sq, mut n) = (0.0f64, 0.0f64, 0.0f64);
        for obs_index in 0..200 {
            source.noisy_observation(&[0.0; 17], NoiseKey { stream: 3, obs_index, permutation: 0 }, &mut out);
            for &v in &out[17..] {
                sum += v as f64;
                sum_sq += (v as f64) * (v as f64);
                n += 1.0;
            }
        }
        let mean = sum / n;
        let std = (sum_sq / n - mean * mean).sqrt();
        // 336,600 samples: the standard error of the mean is 4 / 580 ~ 0.007.
        assert!((mean + 2.0).abs() < 0.05, "mean {mean}");
        assert!((std - 4.0).abs() < 0.05, "std {std}");
    }

    #[test]
    fn permutation_moves_every_feature_consistently() {
        let spec = NoiseSpec { noise_fraction: fraction(0.8), permute_every: Some(100), ..NoiseSpec::default() };
        let mut source = source(&spec, 11);
        assert_eq!((source.permutation_index(99), source.permutation_index(100)), (0, 1));
        let original: Vec<f32> = (1..=11).map(|i| i as f32).collect();
        let plain_key = NoiseKey { stream: 1, obs_index: 5, permutation: 0 };
        let permuted_key = NoiseKey { permutation: 1, ..plain_key };
        let (mut plain, mut permuted) = (vec![0.0; 55], vec![0.0; 55]);
        source.noisy_observation(&original, plain_key, &mut plain);
        source.noisy_observation(&original, permuted_key, &mut permuted);
        assert_ne!(plain, permuted);
        let mut sorted_plain = plain.clone();
        let mut sorted_permuted = permuted.clone();
        sorted_plain.sort_by(f32::total_cmp);
        sorted_permuted.sort_by(f32::total_cmp);
        assert_eq!(sorted_plain, sorted_permuted, "a permutation only moves features");
        for (feature, position) in source.original_positions(1).into_iter().enumerate() {
            assert_eq!(permuted[position], original[feature]);
        }
    }

    #[test]
    fn original_features_and_repermute_undo_and_redo_a_permutation() {
        let spec = NoiseSpec { noise_fraction: fraction(0.8), permute_every: Some(100), ..NoiseSpec::default() };
        let mut source = source(&spec, 11);
        let original: Vec<f32> = (1..=11).map(|i| i as f32 * 0.5).collect();
        let key = |permutation| NoiseKey { stream: 4, obs_index: 9, permutation };
        let made = |source: &mut NoiseSource, permutation| {
            let mut out = vec![0.0; 55];
            source.noisy_observation(&original, key(permutation), &mut out);
            out
        };
        let (plain, first, second) = (made(&mut source, 0), made(&mut source, 1), made(&mut source, 2));
        for (noisy, permutation) in [(&plain, 0), (&first, 1), (&second, 2)] {
            let mut back = vec![0.0; 11];
            source.original_features(noisy, permutation, &mut back);
            assert_eq!(back, original, "permutation {permutation}");
        }
        // The same key under another permutation moves the same values: repermuting must
        // reproduce what noisy_observation makes with that permutation directly.
        let mut out = vec![0.0; 55];
        for (from, noisy) in [(0, &plain), (1, &first), (2, &second)] {
            for (to, expected) in [(0, &plain), (1, &first), (2, &second)] {
                source.repermute(noisy, from, to, &mut out);
                assert_eq!(&out, expected, "from {from} to {to}");
            }
        }
    }
}
