//! Why a run configuration is refused: each rule its own variant, so callers and tests match
//! on the rule and users read the field, the value and what is accepted.

/// A run configuration breaks a rule no other crate checks, or one that its parts check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidConfig {
    /// The noise settings are invalid.
    #[error(transparent)]
    Noise(#[from] noise::NoiseConfigError),
    /// An agent setting is out of range.
    #[error(transparent)]
    Agent(#[from] agents::ConfigError),
    /// The env of one's own cannot be used.
    #[error(transparent)]
    Env(#[from] taskspec::InvalidPythonEnv),
    /// A count that must be positive is 0.
    #[error("{field} must be at least 1, got 0")]
    Zero {
        /// The setting.
        field: &'static str,
    },
    /// Too many actors.
    #[error("actors must be in 1..=1024, got {0}")]
    Actors(u32),
    /// Lockstep with a setting it cannot have.
    #[error("lockstep needs {rule} (it repeats the single-process trainer), got {found}")]
    Lockstep {
        /// What it needs.
        rule: &'static str,
        /// The value found.
        found: u64,
    },
    /// The step total does not fit a counter.
    #[error(
        "random_steps ({random_steps}) + train_steps ({train_steps}) is more env steps than a run can count (at most {})",
        u64::MAX
    )]
    StepsOverflow {
        /// Random-action steps.
        random_steps: u64,
        /// Training steps.
        train_steps: u64,
    },
    /// More updates than a counter holds.
    #[error(
        "replay ratio {replay_ratio} x {train_steps} training steps is more updates than a run can count (at most {})",
        u64::MAX
    )]
    UpdatesOverflow {
        /// The ratio.
        replay_ratio: crate::ReplayRatio,
        /// Training steps.
        train_steps: u64,
    },
    /// A replay ratio so small that the run would never update.
    #[error(
        "replay ratio {replay_ratio} x {train_steps} training steps is less than one update: the run would never \
         train; raise --replay-ratio or --steps"
    )]
    NoUpdates {
        /// The ratio.
        replay_ratio: crate::ReplayRatio,
        /// Training steps.
        train_steps: u64,
    },
    /// A remote setting that cannot work.
    #[error("remote actors: {0}")]
    Remote(String),
    /// Nothing to do.
    #[error("a run needs at least one env step (random_steps + train_steps > 0)")]
    NoSteps,
}
