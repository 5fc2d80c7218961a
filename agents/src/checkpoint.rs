//! An agent's learned state as bytes: networks, targets, optimizer moments,
//! temperature, update count and update stream. Scratch buffers and
//! everything the config determines are rebuilt, not stored; a restored agent
//! continues bit for bit as the original would have.

use crate::algorithm::{AlgorithmState, build};
use crate::common::TrainedNet;
use crate::config::{AgentConfig, Algorithm};
use crate::policy::Head;
use crate::{Agent, AgentError};
use nn::{Adam, Float, Layer, Mlp, RestoreError};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// An agent checkpoint could not be read back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckpointError {
    /// The bytes do not decode (truncated, corrupt, or another format).
    #[error("agent state is truncated or corrupt: {0}")]
    Decode(String),
    /// The bytes decode but are followed by more.
    #[error("agent state has {0} trailing bytes")]
    Trailing(usize),
    /// The checkpoint holds another algorithm than the config names.
    #[error("agent state is {found:?}, the config asks for {expected:?}")]
    Algorithm {
        /// The config's.
        expected: Algorithm,
        /// The checkpoint's.
        found: Algorithm,
    },
    /// Observation or action widths differ from the ones given.
    #[error("agent state is for {found:?} (obs, actions), expected {expected:?}")]
    Dims {
        /// Given.
        expected: (usize, usize),
        /// Stored.
        found: (usize, usize),
    },
    /// A network has another structure than the config plans.
    #[error("agent state: the {network} network's layer {layer} does not fit the config")]
    Shape {
        /// Which network.
        network: &'static str,
        /// The layer.
        layer: usize,
    },
    /// An optimizer's settings differ from the config's.
    #[error("agent state: the {network} optimizer's settings differ from the config")]
    Optimizer {
        /// Which network.
        network: &'static str,
    },
    /// A network, its target and its moments do not belong together.
    #[error("agent state: the {network} network: {source}")]
    Restore {
        /// Which network.
        network: &'static str,
        /// What is wrong.
        source: RestoreError,
    },
    /// The temperature or its moments are not finite or do not fit the config.
    #[error("agent state: the temperature (log alpha, its moments) is not finite or does not fit the config")]
    Temperature,
    /// The config or bounds are invalid.
    #[error(transparent)]
    Agent(#[from] AgentError),
}

/// A network with its optimizer, as stored.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>"))]
pub(crate) struct NetState<T> {
    net: Mlp<T>,
    adam: Adam<T>,
}

impl<T: Float> NetState<T> {
    pub(crate) fn of(trained: &TrainedNet<T>) -> NetState<T> {
        NetState { net: trained.net.clone(), adam: trained.adam.clone() }
    }

    /// Puts this state in place of `fresh`'s (a network the config planned),
    /// with `targets` following it; checks structure, settings and values.
    pub(crate) fn install(
        self,
        network: &'static str,
        fresh: &mut TrainedNet<T>,
        targets: &mut [&mut Mlp<T>],
    ) -> Result<(), CheckpointError> {
        let NetState { mut net, mut adam } = self;
        if net.layers().len() != fresh.net.layers().len() {
            return Err(CheckpointError::Shape { network, layer: net.layers().len().min(fresh.net.layers().len()) });
        }
        for (layer, (a, b)) in net.layers().iter().zip(fresh.net.layers()).enumerate() {
            let kind = |l: &Layer<T>| (l.as_sparse().is_some(), l.n_in(), l.n_out(), l.weight_count());
            if kind(a) != kind(b) {
                return Err(CheckpointError::Shape { network, layer });
            }
        }
        if adam.config() != fresh.adam.config() || adam.sparse_moments() != fresh.adam.sparse_moments() {
            return Err(CheckpointError::Optimizer { network });
        }
        nn::relink_restored(&mut net, &mut adam, targets)
            .map_err(|source| CheckpointError::Restore { network, source })?;
        *fresh = TrainedNet { grads: adam.new_grads(&net), ws: net.workspace(), net, adam };
        Ok(())
    }
}

/// What [`Agent::checkpoint`] writes.
#[derive(Serialize, Deserialize)]
#[serde(bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>"))]
struct Stored<T> {
    obs_dim: usize,
    action_dim: usize,
    state: AlgorithmState<T>,
}

impl<T: Float + Serialize + DeserializeOwned> Agent<T> {
    /// The agent's learned state (see [`Agent::restore`]).
    pub fn checkpoint(&self) -> Vec<u8> {
        let (obs_dim, action_dim) = (self.actor().n_in(), self.head_action_dim());
        let state = self.algorithm.state();
        bincode::serde::encode_to_vec(Stored { obs_dim, action_dim, state }, bincode::config::standard())
            .expect("agent state always encodes")
    }

    /// The agent [`Agent::new`] would build for these arguments, with the
    /// learned state of `bytes` from [`Agent::checkpoint`], every part checked
    /// against the config's plan.
    pub fn restore(
        config: AgentConfig,
        obs_dim: usize,
        low: &[f64],
        high: &[f64],
        bytes: &[u8],
    ) -> Result<Agent<T>, CheckpointError> {
        let (stored, read): (Stored<T>, usize) = bincode::serde::decode_from_slice(bytes, bincode::config::standard())
            .map_err(|e| CheckpointError::Decode(e.to_string()))?;
        if read != bytes.len() {
            return Err(CheckpointError::Trailing(bytes.len() - read));
        }
        if (stored.obs_dim, stored.action_dim) != (obs_dim, low.len()) {
            return Err(CheckpointError::Dims {
                expected: (obs_dim, low.len()),
                found: (stored.obs_dim, stored.action_dim),
            });
        }
        let (expected, found) = (config.algorithm.algorithm(), stored.state.algorithm());
        if found != expected {
            return Err(CheckpointError::Algorithm { expected, found });
        }
        let mut algorithm = build(config, obs_dim, low, high, 0)?;
        algorithm.install(stored.state)?;
        Ok(Agent { algorithm })
    }

    fn head_action_dim(&self) -> usize {
        match self.head() {
            Head::Gaussian => self.actor().n_out() / 2,
            Head::Deterministic { .. } => self.actor().n_out(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{AlgorithmConfig, SacConfig, Temperature};
    use crate::sac::tests::{Fixture, small_config};
    use crate::tests::actor_bits;

    const D: usize = 10;
    const LOW: [f64; 3] = [-1.0; 3];
    const HIGH: [f64; 3] = [1.0; 3];

    fn config(name: &str) -> AgentConfig {
        let mut config = small_config(name);
        config.topology_period = 4;
        config
    }

    fn trained(config: &AgentConfig, fixture: &Fixture) -> Agent<f64> {
        let mut agent = Agent::<f64>::new(config.clone(), D, &LOW, &HIGH, 5).unwrap();
        for _ in 0..7 {
            agent.update(fixture.batch()).unwrap();
        }
        agent
    }

    #[test]
    fn a_restored_agent_continues_bit_for_bit() {
        for name in ["SAC", "ANF-SAC", "ANF-TD3", "TD3"] {
            let mut config = config(name);
            if name == "SAC" {
                config.algorithm = AlgorithmConfig::Sac(SacConfig { temperature: Temperature::Auto { initial: 0.2 } });
            }
            let fixture = Fixture::new(config.batch_size, D, LOW.len(), 4);
            let mut agent = trained(&config, &fixture);
            let mut restored = Agent::<f64>::restore(config.clone(), D, &LOW, &HIGH, &agent.checkpoint()).unwrap();
            assert_eq!(actor_bits(&restored), actor_bits(&agent), "{name}: same weights");
            for _ in 0..5 {
                let (a, b) = (agent.update(fixture.batch()).unwrap(), restored.update(fixture.batch()).unwrap());
                assert_eq!(a, b, "{name}: same metrics");
            }
            assert_eq!(restored.updates(), 12);
            assert_eq!(actor_bits(&restored), actor_bits(&agent), "{name}: same weights after 5 more updates");
        }
    }

    #[test]
    fn damaged_or_foreign_state_is_refused() {
        let config = config("ANF-SAC");
        let fixture = Fixture::new(config.batch_size, D, LOW.len(), 4);
        let bytes = trained(&config, &fixture).checkpoint();
        let restore = |config: &AgentConfig, bytes: &[u8]| Agent::<f64>::restore(config.clone(), D, &LOW, &HIGH, bytes);
        let err = restore(&config, &bytes[..bytes.len() / 2]).unwrap_err();
        assert!(matches!(err, CheckpointError::Decode(_)), "{err}");
        assert!(err.to_string().contains("truncated"), "{err}");
        let err = restore(&self::config("ANF-TD3"), &bytes).unwrap_err();
        assert_eq!(err, CheckpointError::Algorithm { expected: Algorithm::Td3, found: Algorithm::Sac });
        let mut wider = config.clone();
        wider.hidden = vec![8, 9];
        let err = restore(&wider, &bytes).unwrap_err();
        assert!(matches!(err, CheckpointError::Shape { network: "actor", layer: 1 }), "{err}");
        let err = Agent::<f64>::restore(config.clone(), D + 1, &LOW, &HIGH, &bytes).unwrap_err();
        assert!(matches!(err, CheckpointError::Dims { .. }), "{err}");
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(restore(&config, &longer).unwrap_err(), CheckpointError::Trailing(1));
    }
}
