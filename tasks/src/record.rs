//! Recording the distribution of an env's original features under a policy,
//! for imitated noise.

use crate::environment::Environment;
use crate::task::{StepError, Task, TaskError};
use crate::{Assets, TaskConfig};
use noise::{FeatureHistograms, HistogramRecorder};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

/// The policy that acts while features are recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordingPolicy {
    /// Uniform random actions over the action box.
    Random,
    /// All-zero actions.
    Zero,
}

impl RecordingPolicy {
    /// Name written into the histogram file.
    pub fn name(self) -> &'static str {
        match self {
            RecordingPolicy::Random => "random",
            RecordingPolicy::Zero => "zero",
        }
    }
}

/// Runs `steps` env steps (resetting after every episode) and returns the
/// histogram of every original feature over the observations after each
/// step, with `bins` equal-width bins.
pub fn record_histograms(
    config: TaskConfig,
    assets: &Assets,
    policy: RecordingPolicy,
    steps: u64,
    bins: usize,
    seed: u64,
) -> Result<FeatureHistograms, TaskError> {
    let mut act = recording_actions(policy, seed);
    record_histograms_with(config, assets, policy.name(), steps, bins, seed, &mut act)
}

/// Writes the action for the current plain observation.
pub type ActionFn<'a> = dyn FnMut(&crate::TaskSpec, &[f64], &mut [f64]) + 'a;

/// As [`record_histograms`] with actions from `act` (given the task's constants and the
/// current plain observation, it writes the action), e.g. a trained policy acting
/// deterministically; `policy` names it in the file.
pub fn record_histograms_with(
    config: TaskConfig,
    assets: &Assets,
    policy: &str,
    steps: u64,
    bins: usize,
    seed: u64,
    act: &mut ActionFn<'_>,
) -> Result<FeatureHistograms, TaskError> {
    let mut task = Task::new(config, assets)?;
    Ok(record_env_histograms(&mut task, policy, steps, bins, seed, act)
        .expect("anf's tasks take every action inside their box"))
}

/// The histograms of any [`Environment`]'s features over `steps` steps with actions from
/// `act` (an env of one's own included); the env's own errors end the recording.
pub fn record_env_histograms<E: Environment>(
    env: &mut E,
    policy: &str,
    steps: u64,
    bins: usize,
    seed: u64,
    act: &mut ActionFn<'_>,
) -> Result<FeatureHistograms, StepError> {
    assert!(steps > 0 && bins > 0, "callers validate steps and bins");
    let mut reset_rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let spec = env.spec().clone();
    let mut recorder = HistogramRecorder::new(spec.obs_dim);
    let mut action = vec![0.0; spec.action_dim];
    env.reset(&mut reset_rng);
    for _ in 0..steps {
        act(&spec, env.observation(), &mut action);
        let step = env.step(&action)?;
        recorder.observe(env.observation());
        if step.terminated || step.truncated {
            env.reset(&mut reset_rng);
        }
    }
    Ok(recorder.finish(bins, &spec.name, policy))
}

/// Uniform random actions over the box (or zeros) from `seed`'s action stream: the acting of
/// a [`RecordingPolicy`].
pub fn recording_actions(policy: RecordingPolicy, seed: u64) -> impl FnMut(&crate::TaskSpec, &[f64], &mut [f64]) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6163_7469_6f6e);
    move |spec: &crate::TaskSpec, _obs: &[f64], action: &mut [f64]| {
        if policy == RecordingPolicy::Random {
            for (a, (low, high)) in action.iter_mut().zip(spec.action_low.iter().zip(&spec.action_high)) {
                *a = rng.random_range(*low..*high);
            }
        }
    }
}
