//! Parts SAC and TD3 share: a trained network with its optimizer, the
//! critics' input, batches, metrics and connectivity statistics.

use crate::config::{AgentConfig, ConfigError};
use nalgebra::{DMatrix, DVector};
use nn::{Adam, AdamConfig, Float, Init, Mlp, MlpGrads, MlpSpec, MlpTopologyUpdate, MlpWorkspace};
use rand::Rng;
use serde::Serialize;

/// A forward pass of an update that reads the batch's observations. The
/// paper's results come from the authors' code, which adds fresh noise
/// features inside every forward pass, so a batch may carry one noisy version
/// of its observations per pass ([`BatchRef::obs`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsPass {
    /// Both critics on `(obs, actions)` for their TD step.
    Critic = 0,
    /// The actor on `obs`, for its own step.
    Actor = 1,
    /// The critics on `(obs, the actor's actions)`, for the actor's loss.
    CriticOfActor = 2,
}

/// A forward pass of an update that reads the batch's next observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NextObsPass {
    /// The (target) actor choosing the next action.
    TargetActor = 0,
    /// Both target critics on `(next_obs, next action)`.
    TargetCritic = 1,
}

/// Passes of an update that read `obs`: [`ObsPass`] has this many.
pub const OBS_PASSES: usize = 3;
/// Passes of an update that read `next_obs`: [`NextObsPass`] has this many.
pub const NEXT_OBS_PASSES: usize = 2;

/// A minibatch, feature-major: each matrix is `(batch, features)`.
///
/// `obs` and `next_obs` hold either one matrix, which every pass reads, or
/// one per pass, indexed by [`ObsPass`] / [`NextObsPass`]. An update that runs
/// fewer passes (TD3 without its delayed actor step, see
/// [`crate::Agent::passes`]) may be given only the first ones.
#[derive(Debug, Clone, Copy)]
pub struct BatchRef<'a, T> {
    /// Noisy observations: one shared matrix, or one per [`ObsPass`].
    pub obs: &'a [DMatrix<T>],
    /// Actions taken, in the action box.
    pub actions: &'a DMatrix<T>,
    /// Rewards.
    pub rewards: &'a DVector<T>,
    /// 1 where the episode terminated (no bootstrap), else 0. Truncated
    /// transitions have 0: they bootstrap from next_obs.
    pub terminated: &'a DVector<T>,
    /// Noisy next observations: one shared matrix, or one per [`NextObsPass`].
    pub next_obs: &'a [DMatrix<T>],
}

impl<'a, T> BatchRef<'a, T> {
    /// The observations `pass` reads.
    pub fn obs(&self, pass: ObsPass) -> &'a DMatrix<T> {
        self.obs.get(pass as usize).unwrap_or(&self.obs[0])
    }

    /// The next observations `pass` reads.
    pub fn next_obs(&self, pass: NextObsPass) -> &'a DMatrix<T> {
        self.next_obs.get(pass as usize).unwrap_or(&self.next_obs[0])
    }

    /// Whether two passes read the same matrix (one shared draw).
    pub fn same_obs(&self, a: ObsPass, b: ObsPass) -> bool {
        std::ptr::eq(self.obs(a), self.obs(b))
    }

    /// Samples in the batch.
    pub fn len(&self) -> usize {
        self.actions.nrows()
    }

    /// Whether the batch has no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// How many noisy versions of `obs` and `next_obs` the next update can read,
/// one per pass it runs (see [`crate::Agent::passes`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Passes {
    /// Passes over `obs`, the first of [`ObsPass`].
    pub obs: usize,
    /// Passes over `next_obs`, the first of [`NextObsPass`].
    pub next_obs: usize,
}

/// An agent could not be built or updated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AgentError {
    /// A hyperparameter is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The networks cannot be planned (e.g. a sparsity no layer can take).
    #[error("cannot build the {network} network: {source}")]
    Spec {
        /// "actor" or "critic".
        network: &'static str,
        /// The reason.
        source: nn::SpecError,
    },
    /// The action box is empty or not finite.
    #[error("invalid action bounds: low {low:?}, high {high:?} (need finite low < high of equal length)")]
    ActionBounds {
        /// Lower bounds.
        low: Vec<f64>,
        /// Upper bounds.
        high: Vec<f64>,
    },
    /// A batch has the wrong shape.
    #[error("batch {what} has shape {found:?}, expected {expected:?}")]
    BatchShape {
        /// Which part.
        what: &'static str,
        /// Its shape.
        found: (usize, usize),
        /// The agent's.
        expected: (usize, usize),
    },
    /// A batch holds another number of observation versions than one or one per pass.
    #[error("batch {what} holds {found} versions: give one, shared by every pass, or {passes}, one per pass")]
    Versions {
        /// "obs" or "next_obs".
        what: &'static str,
        /// Versions given.
        found: usize,
        /// Passes that read it.
        passes: usize,
    },
    /// An observation of the wrong width.
    #[error("observation has {found} features, the agent was built for {expected}")]
    ObsWidth {
        /// Features given.
        found: usize,
        /// Features expected.
        expected: usize,
    },
}

/// What one update measured (CleanRL-style names in the metrics CSV).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct UpdateMetrics {
    /// Mean squared TD error of critic 1.
    pub qf1_loss: f64,
    /// Mean squared TD error of critic 2.
    pub qf2_loss: f64,
    /// Mean Q1 on the batch.
    pub qf1_mean: f64,
    /// Mean Q2 on the batch.
    pub qf2_mean: f64,
    /// Actor loss, when the actor was updated.
    pub actor_loss: Option<f64>,
    /// SAC: the temperature used.
    pub alpha: Option<f64>,
    /// SAC with automatic tuning: the temperature loss.
    pub alpha_loss: Option<f64>,
    /// SAC: mean log-probability of the policy's actions.
    pub log_prob_mean: Option<f64>,
    /// Whether the sparse topologies were updated after this update.
    pub topology_updated: bool,
}

/// An online network with its optimizer and buffers.
#[derive(Debug, Clone)]
pub struct TrainedNet<T> {
    pub net: Mlp<T>,
    pub adam: Adam<T>,
    pub grads: MlpGrads<T>,
    pub ws: MlpWorkspace<T>,
}

impl<T: Float> TrainedNet<T> {
    pub fn new<R: Rng + ?Sized>(
        network: &'static str,
        spec: &MlpSpec,
        init: Init,
        config: &AgentConfig,
        rng: &mut R,
    ) -> Result<TrainedNet<T>, AgentError> {
        let net = Mlp::new(spec, init, rng).map_err(|source| AgentError::Spec { network, source })?;
        let adam_config = AdamConfig { lr: config.lr, weight_decay: config.weight_decay, ..AdamConfig::default() };
        let adam =
            Adam::with_sparse_moments(adam_config, &net, config.sparse_moments).expect("validated Adam settings");
        let (grads, ws) = (adam.new_grads(&net), net.workspace());
        Ok(TrainedNet { net, adam, grads, ws })
    }

    /// Backward with weight gradients, then one Adam step.
    pub fn step(&mut self, x: &DMatrix<T>, grad_y: &DMatrix<T>) {
        self.net.backward(x, &mut self.ws, grad_y, Some(&mut self.grads), None);
        self.adam.step(&mut self.net, &self.grads).expect("gradients and moments match the network");
    }

    /// SET on every sparse layer, with the optimizer's moments following.
    pub fn set_update<R: Rng + ?Sized>(&mut self, drop_fraction: f64, rng: &mut R) -> MlpTopologyUpdate {
        let updates = self.net.set_update(drop_fraction, rng).expect("validated drop fraction");
        self.adam.apply_topology(&updates).expect("moments follow their network");
        updates
    }
}

/// Plans a network of widths `input, hidden..., output` for the topology.
pub fn plan(network: &'static str, input: usize, config: &AgentConfig, output: usize) -> Result<MlpSpec, AgentError> {
    let mut widths = vec![input];
    widths.extend(&config.hidden);
    widths.push(output);
    MlpSpec::new(&widths, config.sparsity()).map_err(|source| AgentError::Spec { network, source })
}

pub fn check_bounds(low: &[f64], high: &[f64]) -> Result<(), AgentError> {
    let ok = !low.is_empty()
        && low.len() == high.len()
        && low.iter().zip(high).all(|(l, h)| l.is_finite() && h.is_finite() && l < h);
    if ok { Ok(()) } else { Err(AgentError::ActionBounds { low: low.to_vec(), high: high.to_vec() }) }
}

pub fn check_batch<T: Float>(batch: &BatchRef<'_, T>, obs_dim: usize, action_dim: usize) -> Result<(), AgentError> {
    for (what, versions, passes) in [("obs", batch.obs, OBS_PASSES), ("next_obs", batch.next_obs, NEXT_OBS_PASSES)] {
        if versions.is_empty() || versions.len() > passes {
            return Err(AgentError::Versions { what, found: versions.len(), passes });
        }
    }
    let n = batch.len();
    let parts = [
        ("actions", batch.actions.shape(), (n, action_dim)),
        ("rewards", batch.rewards.shape(), (n, 1)),
        ("terminated", batch.terminated.shape(), (n, 1)),
    ];
    let observations = batch.obs.iter().map(|m| ("obs", m)).chain(batch.next_obs.iter().map(|m| ("next_obs", m)));
    let observations = observations.map(|(what, m)| (what, m.shape(), (n, obs_dim)));
    for (what, found, expected) in parts.into_iter().chain(observations) {
        if found != expected || n == 0 {
            return Err(AgentError::BatchShape { what, found, expected });
        }
    }
    Ok(())
}

/// `[obs | action]` into `dst`, `(batch, obs_dim + action_dim)`. Column-major,
/// so both parts are single contiguous copies.
pub fn critic_input<T: Float>(obs: &DMatrix<T>, action: &DMatrix<T>, dst: &mut DMatrix<T>) {
    let (batch, d, a) = (obs.nrows(), obs.ncols(), action.ncols());
    if dst.shape() != (batch, d + a) {
        *dst = DMatrix::zeros(batch, d + a);
    }
    let split = batch * d;
    dst.as_mut_slice()[..split].copy_from_slice(obs.as_slice());
    dst.as_mut_slice()[split..].copy_from_slice(action.as_slice());
}

/// Overwrites the action columns of a critic input made by [`critic_input`].
pub fn set_critic_actions<T: Float>(dst: &mut DMatrix<T>, action: &DMatrix<T>) {
    let start = dst.len() - action.len();
    dst.as_mut_slice()[start..].copy_from_slice(action.as_slice());
}

/// Mean of a `(batch, 1)` matrix.
pub fn mean<T: Float>(m: &DMatrix<T>) -> f64 {
    m.iter().map(|v| v.as_f64()).sum::<f64>() / m.len() as f64
}

/// Per-input connectivity of one layer of one network.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Connectivity {
    /// "actor", "critic1" or "critic2".
    pub network: &'static str,
    /// Layer index (0 = input layer).
    pub layer: usize,
    /// Existing outgoing connections of every input neuron of the layer.
    pub per_input: Vec<u32>,
    /// Input layer: mean over the original features (for critics, plus the
    /// action inputs). NaN for hidden layers.
    pub mean_original: f64,
    /// Input layer: mean over the noise features (NaN without noise
    /// features, and for hidden layers).
    pub mean_noise: f64,
}

impl Connectivity {
    /// Statistics of the input layer and of every sparse hidden layer of
    /// `net`, where `original` lists the input positions of the task's
    /// original features. Inputs at or beyond `obs_dim` (a critic's action
    /// inputs) count as original.
    pub fn of<T: Float>(network: &'static str, net: &Mlp<T>, obs_dim: usize, original: &[usize]) -> Vec<Connectivity> {
        let per_input = net.connections_per_input();
        let mut is_original = vec![false; per_input.len()];
        for &p in original {
            is_original[p] = true;
        }
        for flag in is_original.iter_mut().skip(obs_dim) {
            *flag = true;
        }
        let mean_of = |want: bool| {
            let (sum, n) = per_input
                .iter()
                .zip(&is_original)
                .filter(|(_, o)| **o == want)
                .fold((0.0, 0usize), |(s, n), (c, _)| (s + f64::from(*c), n + 1));
            if n == 0 { f64::NAN } else { sum / n as f64 }
        };
        let input =
            Connectivity { network, layer: 0, mean_original: mean_of(true), mean_noise: mean_of(false), per_input };
        let hidden = net.layers().iter().enumerate().skip(1).filter_map(|(layer, l)| {
            l.as_sparse().map(|_| Connectivity {
                network,
                layer,
                per_input: l.connections_per_input(),
                mean_original: f64::NAN,
                mean_noise: f64::NAN,
            })
        });
        std::iter::once(input).chain(hidden).collect()
    }
}
