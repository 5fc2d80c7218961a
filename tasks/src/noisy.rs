//! The extremely noisy environment: a task whose observation is padded with
//! noise features (ENE) and, for a PENE, permuted every `T_p` training steps
//! of the run (the caller says which permutation each episode gets).

use crate::environment::{EnvState, Environment};
use crate::task::{Step, StepError, Task, TaskSpec};
use noise::{NoiseConfigError, NoiseKey, NoiseSource, NoiseSpec, ObservationStream, actor_stream};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

/// A task (by default Gym's on MuJoCo) wrapped as an ENE / PENE. Observations are `f32` (what networks
/// consume); each one is identified by a [`NoiseKey`] so that the original
/// features plus the key regenerate it exactly
/// ([`NoiseSource::noisy_observation`]).
///
/// The noise features are generated only when the noisy observation is
/// read: an actor in its random-action phase sends only the compact form
/// and never pays for them.
pub struct NoisyTask<E: Environment = Task> {
    task: E,
    observations: ObservationStream,
    env_steps: u64,
    reset_rng: Xoshiro256PlusPlus,
}

/// A [`NoisyTask`]'s state between two steps ([`NoisyTask::state`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoisyState {
    /// The wrapped environment's.
    pub env: EnvState,
    /// The noise stream (run seed and actor stream).
    pub stream: u64,
    /// Index of the next observation in the stream.
    pub next_obs_index: u64,
    /// Env steps over all episodes.
    pub env_steps: u64,
    /// The current episode's PENE permutation.
    pub permutation: u32,
    /// The reset-noise generator.
    pub reset_rng: Xoshiro256PlusPlus,
}

/// Why a saved [`NoisyState`] was refused.
#[derive(Debug, thiserror::Error)]
pub enum RestoreError {
    /// Saved by an environment of another noise stream.
    #[error(
        "the saved state is of noise stream {saved:#x}, this environment's is {ours:#x}: another actor or run seed"
    )]
    Stream {
        /// The saved stream.
        saved: u64,
        /// This environment's.
        ours: u64,
    },
    /// Saved before the first observation.
    #[error("the saved state has no observation yet")]
    NoObservation,
    /// The environment refused its part.
    #[error(transparent)]
    Env(#[from] StepError),
}

impl<E: Environment> NoisyTask<E> {
    /// Wraps `task`. The run seed and actor id select the actor's own noise
    /// stream and reset-noise stream.
    pub fn new(task: E, spec: &NoiseSpec, run_seed: u64, actor_id: u32) -> Result<NoisyTask<E>, NoiseConfigError> {
        let noise = NoiseSource::new(spec, task.spec().obs_dim, run_seed)?;
        if let noise::NoiseDistribution::Imitated { histograms, .. } = &spec.distribution {
            noise.check_task(&task.spec().name, histograms)?;
        }
        Ok(NoisyTask::with_source(task, noise, run_seed, actor_id))
    }

    /// Wraps `task` with a noise source built by the caller (e.g. with
    /// histograms already loaded).
    pub fn with_source(task: E, noise: NoiseSource, run_seed: u64, actor_id: u32) -> NoisyTask<E> {
        assert_eq!(noise.original_dim(), task.spec().obs_dim, "noise source built for another task");
        let stream = actor_stream(run_seed, actor_id);
        let reset_rng = Xoshiro256PlusPlus::seed_from_u64(stream ^ 0x7265_7365_7473_6565);
        NoisyTask { task, observations: ObservationStream::new(noise, stream), env_steps: 0, reset_rng }
    }

    /// Gives the wrapped task back (to wrap it again with other streams without loading it
    /// anew).
    pub fn into_task(self) -> E {
        self.task
    }

    /// The wrapped task's constants (its `obs_dim` is `d_og`).
    pub fn task_spec(&self) -> &TaskSpec {
        self.task.spec()
    }

    /// `d_ene`: features of every observation.
    pub fn obs_dim(&self) -> usize {
        self.observations.noise_source().noisy_dim()
    }

    /// The noise source, e.g. to regenerate observations elsewhere.
    pub fn noise_source(&self) -> &NoiseSource {
        self.observations.noise_source()
    }

    /// The wrapped task.
    pub fn task(&self) -> &E {
        &self.task
    }

    /// The permutation index of an episode that starts when the run has done
    /// `train_steps` training steps: `train_steps / T_p` for a PENE (the
    /// random-action phase counts as 0), always 0 for a plain ENE.
    pub fn permutation_for(&self, train_steps: u64) -> u32 {
        self.noise_source().permutation_index(train_steps)
    }

    /// Env steps taken over all episodes.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// The current noisy observation (generated on the first read after a
    /// step or reset).
    pub fn observation(&mut self) -> &[f32] {
        self.observations.observation()
    }

    /// The current observation's original features as `f32` (the compact
    /// form, with [`NoisyTask::key`]).
    pub fn original(&self) -> &[f32] {
        self.observations.original()
    }

    /// The key of the current observation.
    pub fn key(&self) -> NoiseKey {
        self.observations.key()
    }

    /// Starts an episode with Gym's reset noise from this actor's stream,
    /// shuffled by PENE permutation `permutation` (0: none; see
    /// [`NoisyTask::permutation_for`]). The permutation is the run's, not this
    /// environment's: every actor and the evaluation use the one of the run's
    /// training step.
    pub fn reset(&mut self, permutation: u32) -> &[f32] {
        self.observations.set_permutation(permutation);
        self.task.reset(&mut self.reset_rng);
        self.emit();
        self.observation()
    }

    /// Starts an episode from an exact state (see [`Task::set_state`]),
    /// shuffled by PENE permutation `permutation`.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64], permutation: u32) -> Result<&[f32], StepError> {
        self.observations.set_permutation(permutation);
        self.task.set_state(qpos, qvel)?;
        self.emit();
        Ok(self.observation())
    }

    /// One env step of the task; the new noisy observation is then
    /// [`NoisyTask::observation`].
    pub fn step(&mut self, action: &[f64]) -> Result<Step, StepError> {
        let step = self.task.step(action)?;
        self.env_steps += 1;
        self.emit();
        Ok(step)
    }

    /// Everything that decides the next observations, noise and resets.
    pub fn state(&self) -> NoisyState {
        NoisyState {
            env: self.task.state(),
            stream: self.observations.stream(),
            next_obs_index: self.observations.next_obs_index(),
            env_steps: self.env_steps,
            permutation: self.observations.permutation(),
            reset_rng: self.reset_rng.clone(),
        }
    }

    /// Continues exactly from `state`, which must be of this environment's stream (the same
    /// run seed and actor stream) and task.
    pub fn restore(&mut self, state: &NoisyState) -> Result<(), RestoreError> {
        let ours = self.observations.stream();
        if state.stream != ours {
            return Err(RestoreError::Stream { saved: state.stream, ours });
        }
        if state.next_obs_index == 0 {
            return Err(RestoreError::NoObservation);
        }
        self.task.restore(&state.env)?;
        self.env_steps = state.env_steps;
        self.observations.set_permutation(state.permutation);
        self.reset_rng = state.reset_rng.clone();
        self.observations.set_next_obs_index(state.next_obs_index - 1);
        // The saved observation again, under its own key.
        self.emit();
        Ok(())
    }

    fn emit(&mut self) {
        self.observations.emit(self.task.observation().iter().map(|&v| v as f32));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::StepError;
    use noise::NoiseFraction;
    use rand::{Rng, RngExt};

    /// A point on a line, pushed by its action: an environment that is not MuJoCo.
    struct Line {
        spec: TaskSpec,
        obs: Vec<f64>,
    }

    impl Line {
        fn new() -> Line {
            let spec = TaskSpec {
                name: "Line".into(),
                obs_dim: 2,
                action_dim: 1,
                action_low: vec![-1.0],
                action_high: vec![1.0],
                frame_skip: 1,
                dt: 0.1,
                nq: 1,
                nv: 1,
            };
            Line { spec, obs: vec![0.0, 0.0] }
        }
    }

    impl Environment for Line {
        fn spec(&self) -> &TaskSpec {
            &self.spec
        }
        fn observation(&self) -> &[f64] {
            &self.obs
        }
        fn reset(&mut self, rng: &mut dyn Rng) -> &[f64] {
            self.obs = vec![rng.random_range(-0.5..0.5), 0.0];
            &self.obs
        }
        fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<&[f64], StepError> {
            self.obs = vec![qpos[0], qvel[0]];
            Ok(&self.obs)
        }
        fn step(&mut self, action: &[f64]) -> Result<Step, StepError> {
            self.obs = vec![self.obs[0] + 0.1 * self.obs[1], self.obs[1] + action[0]];
            Ok(Step { reward: self.obs[0], terminated: false, truncated: false })
        }
        fn state(&self) -> crate::EnvState {
            crate::EnvState {
                time: 0.0,
                qpos: vec![self.obs[0]],
                qvel: vec![self.obs[1]],
                qacc_warmstart: vec![],
                xipos: vec![],
                obs: self.obs.clone(),
                episode_steps: 0,
                done: false,
            }
        }
        fn restore(&mut self, state: &crate::EnvState) -> Result<(), StepError> {
            self.obs = state.obs.clone();
            Ok(())
        }
    }

    #[test]
    fn any_environment_runs_under_the_noise_wrapper() {
        let spec = NoiseSpec { noise_fraction: NoiseFraction::new(0.75).unwrap(), ..NoiseSpec::default() };
        let mut env = NoisyTask::new(Line::new(), &spec, 5, 0).unwrap();
        assert_eq!(env.obs_dim(), 8, "2 original features are 25% of 8");
        env.set_state(&[1.0], &[2.0], 0).unwrap();
        let step = env.step(&[0.5]).unwrap();
        // x' = 1 + 0.1 * 2, v' = 2 + 0.5, by hand.
        assert!((step.reward - 1.2).abs() < 1e-12);
        assert_eq!(env.original(), [1.2f32, 2.5]);
        let (key, obs) = (env.key(), env.observation().to_vec());
        assert_eq!((key.obs_index, env.env_steps()), (1, 1));
        // The noisy observation is the original features plus noise the key regenerates.
        let mut again = vec![0.0; 8];
        NoiseSource::new(&spec, 2, 5).unwrap().noisy_observation(&[1.2, 2.5], key, &mut again);
        assert_eq!(obs, again);
        assert_eq!(obs.iter().filter(|&&v| v == 1.2f32 || v == 2.5).count(), 2, "{obs:?}");
    }
}
