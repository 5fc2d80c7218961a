//! Recording the distribution of a task's original features under a policy,
//! for imitated noise.

use crate::task::{Task, TaskError};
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
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6163_7469_6f6e);
    let mut act = |spec: &crate::TaskSpec, _obs: &[f64], action: &mut [f64]| {
        if policy == RecordingPolicy::Random {
            for (a, (low, high)) in action.iter_mut().zip(spec.action_low.iter().zip(&spec.action_high)) {
                *a = rng.random_range(*low..*high);
            }
        }
    };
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
    assert!(steps > 0 && bins > 0, "callers validate steps and bins");
    let mut task = Task::new(config, assets)?;
    let mut reset_rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let spec = task.spec().clone();
    let mut recorder = HistogramRecorder::new(spec.obs_dim);
    let mut action = vec![0.0; spec.action_dim];
    task.reset(&mut reset_rng);
    for _ in 0..steps {
        act(&spec, task.observation(), &mut action);
        let step = task.step(&action).expect("actions inside the action box are valid");
        recorder.observe(task.observation());
        if step.terminated || step.truncated {
            task.reset(&mut reset_rng);
        }
    }
    Ok(recorder.finish(bins, spec.name.id(), policy))
}
