//! One environment as the package steps it: anf's task under its noise wrapper, with
//! gymnasium's seeding, episode bookkeeping and time limit. The single env and every env of a
//! vector env are one of these, so the two step alike by construction.

use crate::options::NoiseOptions;
use noise::NoiseSource;
use tasks::{Assets, NoisyTask, Step, StepError, Task, TaskConfig};
use taskspec::EPISODE_STEPS;

/// Why an env could not be made.
#[derive(Debug, thiserror::Error)]
pub(crate) enum MakeError {
    /// The task could not be loaded.
    #[error(transparent)]
    Task(#[from] tasks::TaskError),
    /// A time limit outside what the task allows.
    #[error(
        "max_episode_steps must be in [1, {EPISODE_STEPS}] (Gym's v3 tasks end after {EPISODE_STEPS} steps), got {0}"
    )]
    TimeLimit(u64),
}

/// Why an env refused to step.
#[derive(Debug, thiserror::Error)]
pub(crate) enum StepRefused {
    /// No reset since the env was made.
    #[error("call reset() before step(): the environment has not started an episode")]
    NotStarted,
    /// The episode ended (terminated or truncated).
    #[error("the episode has ended (terminated or truncated): call reset() before step()")]
    EpisodeOver,
    /// The task refused the action.
    #[error(transparent)]
    Step(#[from] StepError),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    NotStarted,
    Running,
    Over,
}

/// The config of one env: what `anf.make` was given.
#[derive(Debug, Clone)]
pub(crate) struct EnvConfig {
    pub(crate) task: TaskConfig,
    pub(crate) noise: NoiseOptions,
    /// Which of a seed's streams the env draws from: anf's actor `actor_id` of a run with seed
    /// `s` steps as this env does after `reset(seed=s)`.
    pub(crate) actor_id: u32,
    /// Episodes are truncated after this many steps.
    pub(crate) time_limit: u32,
}

impl EnvConfig {
    /// Checks the time limit (`None`: the task's own, 1000 steps).
    pub(crate) fn time_limit(max_episode_steps: Option<u64>) -> Result<u32, MakeError> {
        match max_episode_steps {
            None => Ok(EPISODE_STEPS),
            Some(limit @ 1..=1000) => Ok(limit as u32),
            Some(other) => Err(MakeError::TimeLimit(other)),
        }
    }
}

/// One env: anf's task in its noise wrapper, seeded as gymnasium seeds envs.
pub(crate) struct EnvCore {
    env: Option<NoisyTask<Task>>,
    /// The noise source every reseeded stream starts from (it holds the permutations).
    source: NoiseSource,
    actor_id: u32,
    plain: bool,
    time_limit: u32,
    seeded: bool,
    phase: Phase,
    episode_steps: u32,
}

impl EnvCore {
    /// Loads the task; it has no stream until [`EnvCore::reseed`].
    pub(crate) fn new(config: &EnvConfig, source: NoiseSource, assets: &Assets) -> Result<EnvCore, MakeError> {
        let task = Task::new(config.task, assets)?;
        Ok(EnvCore {
            env: Some(NoisyTask::with_source(task, source.clone(), 0, config.actor_id)),
            source,
            actor_id: config.actor_id,
            plain: config.noise.plain(),
            time_limit: config.time_limit,
            seeded: false,
            phase: Phase::NotStarted,
            episode_steps: 0,
        })
    }

    fn env(&self) -> &NoisyTask<Task> {
        self.env.as_ref().expect("an env core always holds its env between calls")
    }

    fn env_mut(&mut self) -> &mut NoisyTask<Task> {
        self.env.as_mut().expect("an env core always holds its env between calls")
    }

    /// Starts the streams of `seed` afresh (reset noise, noise features, the env's step count,
    /// which times PENE permutations): the env then repeats exactly what it did after the last
    /// reseed with `seed`, and what anf's actor `actor_id` of a run with seed `seed` does.
    pub(crate) fn reseed(&mut self, seed: u64) {
        let task = self.env.take().expect("an env core always holds its env between calls").into_task();
        self.env = Some(NoisyTask::with_source(task, self.source.clone(), seed, self.actor_id));
        self.seeded = true;
    }

    /// The noise source the env's streams start from.
    pub(crate) fn noise_source(&self) -> &NoiseSource {
        &self.source
    }

    /// Whether the env has been seeded.
    pub(crate) fn seeded(&self) -> bool {
        self.seeded
    }

    /// Starts an episode with the task's reset noise, under the permutation of the env's step
    /// count (a PENE counts this env's own steps).
    pub(crate) fn reset(&mut self) {
        let env = self.env_mut();
        let permutation = env.permutation_for(env.env_steps());
        env.reset(permutation);
        self.started();
    }

    /// Starts an episode from an exact state, as gymnasium's MuJoCo envs' `set_state`.
    pub(crate) fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), StepError> {
        let env = self.env_mut();
        let permutation = env.permutation_for(env.env_steps());
        env.set_state(qpos, qvel, permutation)?;
        self.started();
        Ok(())
    }

    fn started(&mut self) {
        self.phase = Phase::Running;
        self.episode_steps = 0;
    }

    /// Refuses a step before a reset or after the episode's end.
    pub(crate) fn check_can_step(&self) -> Result<(), StepRefused> {
        match self.phase {
            Phase::Running => Ok(()),
            Phase::NotStarted => Err(StepRefused::NotStarted),
            Phase::Over => Err(StepRefused::EpisodeOver),
        }
    }

    /// One env step; `truncated` also at the env's time limit.
    pub(crate) fn step(&mut self, action: &[f64]) -> Result<Step, StepRefused> {
        self.check_can_step()?;
        let mut step = self.env_mut().step(action)?;
        self.episode_steps += 1;
        step.truncated |= self.episode_steps >= self.time_limit;
        if step.terminated || step.truncated {
            self.phase = Phase::Over;
        }
        Ok(step)
    }

    /// Observations are the task's f64 features (no noise feature, no permutation).
    pub(crate) fn plain(&self) -> bool {
        self.plain
    }

    /// Features of every observation.
    pub(crate) fn obs_dim(&self) -> usize {
        if self.plain { self.env().task_spec().obs_dim } else { self.env().obs_dim() }
    }

    /// The task's constants.
    pub(crate) fn task_spec(&self) -> &tasks::TaskSpec {
        self.env().task_spec()
    }

    /// The current observation of a plain env.
    pub(crate) fn plain_observation(&self) -> &[f64] {
        self.env().task().observation()
    }

    /// The current noisy observation.
    pub(crate) fn noisy_observation(&mut self) -> &[f32] {
        self.env_mut().observation()
    }

    /// Writes the current observation into `out` (an f64 or f32 row, by [`EnvCore::plain`]).
    pub(crate) fn write_observation(&mut self, out: ObsRow<'_>) {
        match out {
            ObsRow::F64(out) => out.copy_from_slice(self.plain_observation()),
            ObsRow::F32(out) => out.copy_from_slice(self.noisy_observation()),
        }
    }

    /// The simulation's generalised positions and velocities.
    pub(crate) fn qpos_qvel(&self) -> (Vec<f64>, Vec<f64>) {
        let task = self.env().task();
        (task.qpos().to_vec(), task.qvel().to_vec())
    }
}

/// One observation's place in an output buffer.
pub(crate) enum ObsRow<'a> {
    /// A plain env's.
    F64(&'a mut [f64]),
    /// A noisy env's.
    F32(&'a mut [f32]),
}
