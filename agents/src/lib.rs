//! The learning algorithms of anf: SAC and TD3, each dense or with a sparse
//! topology (ANF, Static-ANF, DS, Sparser-ANF), as in the paper's §4 and
//! appendix. An [`Agent`] acts on observations and updates from minibatches.
//!
//! Pure math on the `nn` crate: no replay buffer (see `replay`), no
//! environment, no files, no processes. Generic over the float type so the
//! whole update can be checked in `f64` against finite differences.

mod common;
mod config;
mod heads;
mod sac;
mod td3;

pub use common::{AgentError, BatchRef, Connectivity, UpdateMetrics};
pub use config::{AgentConfig, Algorithm, ConfigError, Temperature, Topology, UnknownAlgorithm, Variant};
pub use heads::{ActionScale, LOG_STD_MAX, LOG_STD_MIN};
pub use sac::Sac;
pub use td3::Td3;

use nn::{Float, Mlp};

/// SAC or TD3 behind one interface.
#[derive(Debug, Clone)]
pub enum Agent<T: Float> {
    /// Soft actor-critic.
    Sac(Sac<T>),
    /// TD3.
    Td3(Td3<T>),
}

impl<T: Float> Agent<T> {
    /// Builds the agent the configuration names, seeded.
    pub fn new(
        config: AgentConfig,
        obs_dim: usize,
        low: &[f64],
        high: &[f64],
        seed: u64,
    ) -> Result<Agent<T>, AgentError> {
        Ok(match config.variant.algorithm {
            Algorithm::Sac => Agent::Sac(Sac::new(config, obs_dim, low, high, seed)?),
            Algorithm::Td3 => Agent::Td3(Td3::new(config, obs_dim, low, high, seed)?),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AgentConfig {
        match self {
            Agent::Sac(a) => a.config(),
            Agent::Td3(a) => a.config(),
        }
    }

    /// An exploring (`explore`) or deterministic action for one observation.
    pub fn act(&mut self, obs: &[T], explore: bool) -> Result<Vec<f64>, AgentError> {
        match self {
            Agent::Sac(a) => a.act(obs, explore),
            Agent::Td3(a) => a.act(obs, explore),
        }
    }

    /// One update from a minibatch.
    pub fn update(&mut self, batch: BatchRef<'_, T>) -> Result<UpdateMetrics, AgentError> {
        match self {
            Agent::Sac(a) => a.update(batch),
            Agent::Td3(a) => a.update(batch),
        }
    }

    /// Updates done.
    pub fn updates(&self) -> u64 {
        match self {
            Agent::Sac(a) => a.updates(),
            Agent::Td3(a) => a.updates(),
        }
    }

    /// The actor network.
    pub fn actor(&self) -> &Mlp<T> {
        match self {
            Agent::Sac(a) => a.actor(),
            Agent::Td3(a) => a.actor(),
        }
    }

    /// Input-layer connectivity of the actor and both critics.
    pub fn connectivity(&self, original: &[usize]) -> Vec<Connectivity> {
        match self {
            Agent::Sac(a) => a.connectivity(original),
            Agent::Td3(a) => a.connectivity(original),
        }
    }
}
