//! Transitions and noise sources shared by the integration tests.

use noise::{FeatureHistogram, FeatureHistograms, NoiseFraction, NoiseKey, NoiseSource, NoiseSpec, actor_stream};
use replay::TransitionRef;
use std::sync::Arc;

/// An owned transition; [`Owned::as_ref`] hands it to `push`.
#[derive(Debug, Clone)]
pub struct Owned {
    pub obs: Vec<f32>,
    pub obs_key: NoiseKey,
    pub action: Vec<f32>,
    pub reward: f32,
    pub terminated: bool,
    pub next_obs: Vec<f32>,
    pub next_obs_key: NoiseKey,
}

impl Owned {
    pub fn as_ref(&self) -> TransitionRef<'_> {
        TransitionRef {
            obs: &self.obs,
            obs_key: self.obs_key,
            action: &self.action,
            reward: self.reward,
            terminated: self.terminated,
            next_obs: &self.next_obs,
            next_obs_key: self.next_obs_key,
        }
    }
}

/// Transition `i`: reward `i` (unique), features and action derived from `i`,
/// keys of one actor's stream, PENE permutation `permutation`.
pub fn transition(i: usize, d_og: usize, action_dim: usize, permutation: u32) -> Owned {
    let stream = actor_stream(11, 0);
    let features = |offset: f32| (0..d_og).map(|k| offset + i as f32 * 0.01 + k as f32).collect::<Vec<f32>>();
    Owned {
        obs: features(0.0),
        obs_key: NoiseKey { stream, obs_index: 2 * i as u64, permutation },
        action: (0..action_dim).map(|a| (i * action_dim + a) as f32 * 0.001).collect(),
        reward: i as f32,
        terminated: i.is_multiple_of(3),
        next_obs: features(0.5),
        next_obs_key: NoiseKey { stream, obs_index: 2 * i as u64 + 1, permutation },
    }
}

pub fn spec(n_f: f64, permute_every: Option<u64>) -> NoiseSpec {
    NoiseSpec { noise_fraction: NoiseFraction::new(n_f).unwrap(), permute_every, ..NoiseSpec::default() }
}

pub fn gaussian(n_f: f64, d_og: usize, permute_every: Option<u64>) -> NoiseSource {
    NoiseSource::new(&spec(n_f, permute_every), d_og, 5).unwrap()
}

/// Imitated noise from made-up histograms (feature k: bins [k, k + 1) and
/// [k + 1, k + 3)).
pub fn imitated(n_f: f64, d_og: usize, permute_every: Option<u64>) -> NoiseSource {
    let features = (0..d_og)
        .map(|k| {
            let k = k as f64;
            FeatureHistogram::new(vec![k, k + 1.0, k + 3.0], vec![0.25, 0.75]).unwrap()
        })
        .collect();
    let histograms = FeatureHistograms {
        format: "anf-feature-histograms".into(),
        version: 1,
        task: "test".into(),
        steps: 0,
        policy: "made up".into(),
        features,
    };
    NoiseSource::with_histograms(&spec(n_f, permute_every), d_og, 5, Arc::new(histograms)).unwrap()
}

/// `noise`'s noisy observation of `original` with `key`.
pub fn noisy(noise: &mut NoiseSource, original: &[f32], key: NoiseKey) -> Vec<f32> {
    let mut out = vec![0.0; noise.noisy_dim()];
    noise.noisy_observation(original, key, &mut out);
    out
}

pub fn bits(values: &[f32]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}
