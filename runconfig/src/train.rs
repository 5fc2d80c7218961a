//! What defines the learning run: task, noise, algorithm, replay, schedule.

use agents::AgentConfig;
use noise::NoiseSpec;
use replay::ReplayConfig;
use serde::{Deserialize, Serialize};
use taskspec::EnvConfig;

use crate::InvalidConfig;
use crate::replay_ratio::ReplayRatio;
use crate::schedule::Schedule;
use crate::system::SystemConfig;

/// Everything that defines a run (with the code version, its results).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The environment: one of anf's tasks or an env of one's own.
    pub task: EnvConfig,
    /// The extremely noisy environment on top of it.
    pub noise: NoiseSpec,
    /// The algorithm and its hyperparameters.
    pub agent: AgentConfig,
    /// Replay buffer settings.
    pub replay: ReplayConfig,
    /// Run seed: networks, noise, resets, exploration and sampling all
    /// derive from it.
    pub seed: u64,
    /// Env steps with uniformly random actions before training (25,000).
    pub random_steps: u64,
    /// Training env steps after the random phase (1M).
    pub train_steps: u64,
    /// Updates per training env step, exact (the paper: 1). After N training transitions the
    /// learner has made exactly floor(N * R) updates.
    #[serde(default)]
    pub replay_ratio: ReplayRatio,
    /// Evaluate every this many training steps, and at step 0 (5,000).
    pub eval_every: u64,
    /// Deterministic episodes per evaluation (10).
    pub eval_episodes: u32,
    /// Write averaged update metrics every this many updates (1,000).
    pub log_every: u64,
    /// The learner writes `checkpoint.bin` every this many updates and when
    /// it stops (0: never; ignored by `train-local`).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: u64,
    /// How the run is spread over processes (ignored by `train-local`).
    #[serde(default)]
    pub system: SystemConfig,
}

/// Updates between checkpoints of a config written before checkpoints existed.
fn default_checkpoint_every() -> u64 {
    50_000
}

impl TrainConfig {
    /// The paper's schedule for `agent` on `task` with `noise`.
    pub fn paper(task: impl Into<EnvConfig>, noise: NoiseSpec, agent: AgentConfig, seed: u64) -> TrainConfig {
        TrainConfig {
            task: task.into(),
            noise,
            agent,
            replay: ReplayConfig::default(),
            seed,
            random_steps: 25_000,
            train_steps: 1_000_000,
            replay_ratio: ReplayRatio::ONE,
            eval_every: 5_000,
            eval_episodes: 10,
            log_every: 1_000,
            checkpoint_every: default_checkpoint_every(),
            system: SystemConfig::default(),
        }
    }

    /// The training steps the run is evaluated at: 0, `eval_every`, … up to `train_steps`;
    /// none for a run without training.
    pub fn evaluation_points(&self) -> impl Iterator<Item = u64> + Clone + use<> {
        let every = self.eval_every.max(1);
        let count = if self.train_steps == 0 { 0 } else { self.train_steps / every + 1 };
        (0..count).map(move |k| k * every)
    }

    /// The run's counts by transition: updates, checkpoints, the total.
    pub fn schedule(&self) -> Schedule {
        Schedule {
            random_steps: self.random_steps,
            train_steps: self.train_steps,
            replay_ratio: self.replay_ratio,
            checkpoint_every: self.checkpoint_every,
        }
    }

    /// Checks the values no other crate checks, and those of its parts.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        self.noise.validate()?;
        self.agent.validate()?;
        let positive = [
            ("eval_every", self.eval_every),
            ("eval_episodes", u64::from(self.eval_episodes)),
            ("log_every", self.log_every),
            ("replay capacity", self.replay.capacity as u64),
        ];
        if let Some((field, _)) = positive.iter().find(|(_, value)| *value == 0) {
            return Err(InvalidConfig::Zero { field });
        }
        self.system.validate()?;
        self.task.validate()?;
        noise::check_noisy_dim(self.task.dims().0, self.noise.noise_fraction)?;
        let (random_steps, train_steps) = (self.random_steps, self.train_steps);
        match random_steps.checked_add(train_steps) {
            None => return Err(InvalidConfig::StepsOverflow { random_steps, train_steps }),
            Some(0) => return Err(InvalidConfig::NoSteps),
            Some(_) => {}
        }
        let replay_ratio = self.replay_ratio;
        if !replay_ratio.fits(train_steps) {
            return Err(InvalidConfig::UpdatesOverflow { replay_ratio, train_steps });
        }
        if train_steps > 0 && replay_ratio.updates_after(train_steps) == 0 {
            return Err(InvalidConfig::NoUpdates { replay_ratio, train_steps });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_from_before_checkpoints_gets_the_default_period() {
        let config = TrainConfig::paper(
            taskspec::TaskConfig::new(taskspec::TaskName::Hopper),
            NoiseSpec::default(),
            AgentConfig::paper("SAC".parse().unwrap()),
            0,
        );
        let mut json = serde_json::to_value(&config).unwrap();
        json.as_object_mut().unwrap().remove("checkpoint_every");
        let old: TrainConfig = serde_json::from_value(json).unwrap();
        assert_eq!(old.checkpoint_every, 50_000);
        assert_eq!(old, config);
    }

    #[test]
    fn step_counts_that_overflow_and_observations_too_wide_are_refused() {
        let mut config = TrainConfig::paper(
            taskspec::TaskConfig::new(taskspec::TaskName::Hopper),
            NoiseSpec::default(),
            AgentConfig::paper("SAC".parse().unwrap()),
            0,
        );
        assert_eq!(config.validate(), Ok(()));
        config.train_steps = u64::MAX;
        let message = config.validate().unwrap_err().to_string();
        assert!(message.contains("more env steps than a run can count"), "{message}");
        config.random_steps = 0;
        assert_eq!(config.validate(), Ok(()), "u64::MAX steps in all is countable");
        config.noise.noise_fraction = noise::NoiseFraction::new(0.999_999_999).unwrap();
        let message = config.validate().unwrap_err().to_string();
        assert!(
            message.contains("features from 11 original ones") && message.contains("at most 0.999989"),
            "{message}"
        );
    }
}
