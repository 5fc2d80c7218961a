//! What every process of a run agrees on at start, whatever its transport: the run's
//! dimensions and the env spec an actor checks against the learner's.

use protocol::{EnvSpec, TransitionDims};
use runconfig::TrainConfig;
use std::time::Duration;

/// How long an actor waits for the learner at start before giving up.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(120);

/// The sizes of a run's transitions and observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunDims {
    /// Original features `d_og`.
    pub original: usize,
    /// Features with noise, `d_ene`.
    pub noisy: usize,
    /// Action dimension.
    pub action: usize,
}

impl RunDims {
    /// The shape of the run's transitions.
    pub fn transitions(self) -> TransitionDims {
        TransitionDims { original_dim: self.original as u32, action_dim: self.action as u32 }
    }
}

/// An env's name as the handshake carries it: whole if it fits the wire's field, else cut at
/// the last character boundary that fits (every process of a run cuts it alike).
fn wire_name(name: &str) -> &str {
    let mut end = name.len().min(protocol::wire::TASK_NAME_LEN);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    &name[..end]
}

/// The env-spec record of a run, as every process of it must agree on.
pub fn env_spec(config: &TrainConfig, dims: RunDims) -> EnvSpec {
    let (noise_kind, noise_mean, noise_std) = match &config.noise.distribution {
        noise::NoiseDistribution::Gaussian { mean, std } => (0, *mean, *std),
        noise::NoiseDistribution::Imitated { .. } => (1, 0.0, 0.0),
    };
    EnvSpec {
        task: wire_name(config.task.name()).to_owned(),
        original_dim: dims.original as u32,
        noisy_dim: dims.noisy as u32,
        action_dim: dims.action as u32,
        noise_fraction: config.noise.noise_fraction.get(),
        noise_mean,
        noise_std,
        noise_kind,
        permute_every: config.noise.permute_every.unwrap_or(0),
        run_seed: config.seed,
    }
}

#[cfg(test)]
mod tests {
    use super::wire_name;

    #[test]
    fn a_name_longer_than_the_wire_field_is_cut_at_a_character_boundary() {
        let field = protocol::wire::TASK_NAME_LEN;
        assert_eq!(wire_name("Pendulum-v1"), "Pendulum-v1");
        let long = "a".repeat(field + 5);
        assert_eq!(wire_name(&long), &long[..field]);
        // 'é' is 2 bytes: a cut through it steps back to the boundary before it.
        let accented = format!("{}é", "a".repeat(field - 1));
        assert_eq!(wire_name(&accented), &accented[..field - 1]);
    }
}
