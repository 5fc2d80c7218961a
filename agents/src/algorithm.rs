//! What every learning algorithm provides, and the one place algorithms are
//! registered. [`crate::Agent`] drives an algorithm only through
//! [`LearningAlgorithm`]; a new algorithm is one file implementing it, one
//! arm in [`build`], one variant of [`AlgorithmState`] and its settings in
//! [`crate::AlgorithmConfig`].

use crate::checkpoint::CheckpointError;
use crate::common::{AgentError, BatchRef, Connectivity, Passes, UpdateMetrics};
use crate::config::{AgentConfig, Algorithm, AlgorithmConfig};
use crate::heads::ActionScale;
use crate::policy::Head;
use crate::sac::{Sac, SacState};
use crate::td3::{Td3, Td3State};
use crate::twin::ActorCritic;
use nalgebra::DMatrix;
use nn::{Float, Mlp, MlpWorkspace};
use serde::{Deserialize, Serialize};

/// What acting needs of an algorithm: its actor and the buffers of a one-row forward pass.
pub(crate) struct ActParts<'a, T: Float> {
    pub(crate) net: &'a Mlp<T>,
    pub(crate) ws: &'a mut MlpWorkspace<T>,
    pub(crate) head: Head,
    pub(crate) scale: &'a ActionScale<T>,
    pub(crate) bounds: (&'a [f64], &'a [f64]),
    pub(crate) obs_row: &'a mut DMatrix<T>,
    pub(crate) action_row: &'a mut DMatrix<T>,
}

/// An algorithm's learned state, as checkpoints store it.
#[derive(Serialize, Deserialize)]
#[serde(bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>"))]
pub(crate) enum AlgorithmState<T> {
    /// Soft actor-critic.
    Sac(SacState<T>),
    /// TD3.
    Td3(Td3State<T>),
}

impl<T> AlgorithmState<T> {
    pub(crate) fn algorithm(&self) -> Algorithm {
        match self {
            AlgorithmState::Sac(_) => Algorithm::Sac,
            AlgorithmState::Td3(_) => Algorithm::Td3,
        }
    }
}

/// An actor-critic algorithm with twin critics, dense or sparse. What every such algorithm
/// holds is its [`ActorCritic`]; the rest is its own.
pub(crate) trait LearningAlgorithm<T: Float>: std::fmt::Debug + Send {
    /// The networks, counters and config every twin-critic algorithm has.
    fn base(&self) -> &ActorCritic<T>;
    /// The same, mutable.
    fn base_mut(&mut self) -> &mut ActorCritic<T>;
    /// One update from a minibatch.
    fn update(&mut self, batch: BatchRef<'_, T>) -> Result<UpdateMetrics, AgentError>;
    /// The passes over `obs` and `next_obs` the next update runs.
    fn passes(&self) -> Passes;
    /// How the actor network's output becomes an action.
    fn head(&self) -> Head;
    /// The learned state (networks, moments, counters, streams).
    fn state(&self) -> AlgorithmState<T>;
    /// Replaces the learned state of this freshly built algorithm by `state`.
    fn install(&mut self, state: AlgorithmState<T>) -> Result<(), CheckpointError>;
    /// A boxed copy.
    fn clone_box(&self) -> Box<dyn LearningAlgorithm<T>>;
    /// Floating-point operations of the matrix products of one update (see
    /// [`crate::update_flops`]).
    fn update_flops(&self, batch: usize) -> f64;

    /// The configuration.
    fn config(&self) -> &AgentConfig {
        &self.base().config
    }

    /// Updates done.
    fn updates(&self) -> u64 {
        self.base().updates
    }

    /// The actor network.
    fn actor(&self) -> &Mlp<T> {
        &self.base().actor.net
    }

    /// The two online critics.
    fn critics(&self) -> [&Mlp<T>; 2] {
        let [c1, c2] = &self.base().critics;
        [&c1.net, &c2.net]
    }

    /// The actor with the buffers of a one-row forward pass.
    fn act_parts(&mut self) -> ActParts<'_, T> {
        let head = self.head();
        self.base_mut().act_parts(head)
    }

    /// Connectivity of the input layer and every sparse hidden layer of the actor and both
    /// critics; `original` lists where the task's original features sit in the observation.
    fn connectivity(&self, original: &[usize]) -> Vec<Connectivity> {
        let obs_dim = self.actor().n_in();
        let [c1, c2] = self.critics();
        let mut stats = Connectivity::of("actor", self.actor(), obs_dim, original);
        stats.extend(Connectivity::of("critic1", c1, obs_dim, original));
        stats.extend(Connectivity::of("critic2", c2, obs_dim, original));
        stats
    }
}

/// The algorithm `config` names, seeded.
pub(crate) fn build<T: Float>(
    config: AgentConfig,
    obs_dim: usize,
    low: &[f64],
    high: &[f64],
    seed: u64,
) -> Result<Box<dyn LearningAlgorithm<T>>, AgentError> {
    Ok(match config.algorithm {
        AlgorithmConfig::Sac(sac) => Box::new(Sac::new(config, sac, obs_dim, low, high, seed)?),
        AlgorithmConfig::Td3(td3) => Box::new(Td3::new(config, td3, obs_dim, low, high, seed)?),
    })
}

/// Counts of the products of an update for a batch (multiply-adds count 2): forward passes,
/// weight gradients at existing connections, and input gradients only where the chain rule
/// needs them.
pub(crate) struct Flops {
    batch: f64,
}

impl Flops {
    pub(crate) fn new(batch: usize) -> Flops {
        Flops { batch: batch as f64 }
    }

    fn per_sample(&self, connections: usize) -> f64 {
        2.0 * self.batch * connections as f64
    }

    pub(crate) fn forward<T: Float>(&self, net: &Mlp<T>) -> f64 {
        self.per_sample(net.weight_count())
    }

    pub(crate) fn weight_grad<T: Float>(&self, net: &Mlp<T>) -> f64 {
        self.forward(net)
    }

    /// Input gradients of every layer but the first (never for a network's own input).
    pub(crate) fn hidden_input_grad<T: Float>(&self, net: &Mlp<T>) -> f64 {
        net.layers()[1..].iter().map(|l| self.per_sample(l.weight_count())).sum()
    }

    /// What every twin-critic update does before its actor step: the target (the actor or its
    /// target on next_obs, both target critics) and a TD step of each critic.
    pub(crate) fn target_and_critic_steps<T: Float>(&self, actor: &Mlp<T>, critics: [&Mlp<T>; 2]) -> f64 {
        let target = self.forward(actor) + 2.0 * self.forward(critics[0]);
        let steps: f64 =
            critics.iter().map(|c| self.forward(c) + self.weight_grad(c) + self.hidden_input_grad(c)).sum();
        target + steps
    }

    /// The input gradient of a critic into its action columns (the actor update's path).
    pub(crate) fn action_input_grad<T: Float>(&self, critic: &Mlp<T>, obs_dim: usize) -> f64 {
        let into_actions: u32 = critic.connections_per_input()[obs_dim..].iter().sum();
        self.per_sample(into_actions as usize)
    }
}
