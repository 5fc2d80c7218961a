//! Acting: one observation in, one action out, from an actor network and its
//! head. The learner's agent and an actor process holding a params snapshot
//! both act through [`Policy`], so the same params give the same action
//! bits in either place. Exploration noise comes from a caller-owned stream,
//! never from the agent's update stream.

use crate::heads::{ActionScale, GaussianSample, deterministic_forward, gaussian_forward, gaussian_mode};
use nalgebra::DMatrix;
use nn::{Mlp, MlpWorkspace};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;

/// How the actor network's output becomes an action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Head {
    /// SAC: output `[mean | log_std]`; explore by sampling, evaluate with
    /// `tanh(mean)`.
    Gaussian,
    /// TD3: output `u`, action `tanh(u)`; explore by adding Gaussian noise of
    /// `exploration_noise` times the action bound, clipped to the box.
    Deterministic {
        /// Std of the exploration noise as a fraction of the bound (0.1).
        exploration_noise: f64,
    },
}

/// An actor network with its head and action box, ready to act.
#[derive(Debug, Clone)]
pub struct Policy {
    net: Mlp<f32>,
    head: Head,
    scale: ActionScale<f32>,
    low: Vec<f64>,
    high: Vec<f64>,
    ws: MlpWorkspace<f32>,
    obs: DMatrix<f32>,
    action: DMatrix<f32>,
}

/// A network does not fit the head and action box.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("a policy with {actions} actions and a {head} head needs {expected} network outputs, the network has {found}")]
pub struct PolicyShapeError {
    /// Actions of the box.
    pub actions: usize,
    /// "Gaussian" or "deterministic".
    pub head: &'static str,
    /// Outputs the head needs.
    pub expected: usize,
    /// Outputs the network has.
    pub found: usize,
}

impl Policy {
    /// A policy from an actor network, checked against the head.
    pub fn new(net: Mlp<f32>, head: Head, low: &[f64], high: &[f64]) -> Result<Policy, PolicyShapeError> {
        let actions = low.len();
        let (expected, name) = match head {
            Head::Gaussian => (2 * actions, "Gaussian"),
            Head::Deterministic { .. } => (actions, "deterministic"),
        };
        if net.n_out() != expected {
            return Err(PolicyShapeError { actions, head: name, expected, found: net.n_out() });
        }
        let ws = net.workspace();
        let obs = DMatrix::zeros(1, net.n_in());
        Ok(Policy {
            net,
            head,
            scale: ActionScale::new(low, high),
            low: low.to_vec(),
            high: high.to_vec(),
            ws,
            obs,
            action: DMatrix::zeros(1, actions),
        })
    }

    /// The actor network.
    pub fn net(&self) -> &Mlp<f32> {
        &self.net
    }

    /// How the network's output becomes an action.
    pub fn head(&self) -> Head {
        self.head
    }

    /// The stored weights (a sparse layer's values) and biases of layer `k`, to take new params
    /// of the same structure in place, without rebuilding the network.
    pub fn layer_params_mut(&mut self, k: usize) -> (&mut [f32], &mut [f32]) {
        self.net.layer_mut(k).params_mut()
    }

    /// Replaces the network (new params); it must keep the shape.
    pub fn set_net(&mut self, net: Mlp<f32>) -> Result<(), PolicyShapeError> {
        let replacement = Policy::new(net, self.head, &self.low, &self.high)?;
        if replacement.net.n_in() != self.net.n_in() {
            return Err(PolicyShapeError {
                actions: self.low.len(),
                head: "same",
                expected: self.net.n_in(),
                found: replacement.net.n_in(),
            });
        }
        *self = replacement;
        Ok(())
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.net.n_in()
    }

    /// The action for `obs`: exploring with noise from `explore`, or the
    /// deterministic evaluation action when `explore` is `None`.
    pub fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], explore: Option<&mut R>) -> Vec<f64> {
        assert_eq!(obs.len(), self.net.n_in(), "observation of another width");
        act_with(
            &self.net,
            &mut self.ws,
            self.head,
            &self.scale,
            (&self.low, &self.high),
            &mut self.obs,
            &mut self.action,
            obs,
            explore,
        )
    }
}

/// The acting computation shared by [`Policy`] and the learner's agent.
#[allow(clippy::too_many_arguments)]
pub(crate) fn act_with<R: Rng + ?Sized>(
    net: &Mlp<f32>,
    ws: &mut MlpWorkspace<f32>,
    head: Head,
    scale: &ActionScale<f32>,
    (low, high): (&[f64], &[f64]),
    obs_row: &mut DMatrix<f32>,
    action_row: &mut DMatrix<f32>,
    obs: &[f32],
    explore: Option<&mut R>,
) -> Vec<f64> {
    obs_row.as_mut_slice().copy_from_slice(obs);
    let out = net.forward(obs_row, ws);
    let a = scale.dim();
    match (head, explore) {
        (Head::Gaussian, Some(rng)) => {
            let eps = DMatrix::from_fn(1, a, |_, _| rng.sample::<f32, _>(StandardNormal));
            let mut sample = GaussianSample::new(1, a);
            gaussian_forward(out, &eps, scale, &mut sample);
            sample.action.iter().map(|&v| f64::from(v)).collect()
        }
        (Head::Gaussian, None) => {
            gaussian_mode(out, scale, action_row);
            action_row.iter().map(|&v| f64::from(v)).collect()
        }
        (Head::Deterministic { exploration_noise }, explore) => {
            deterministic_forward(out, scale, action_row);
            let mut action: Vec<f64> = action_row.iter().map(|&v| f64::from(v)).collect();
            if let Some(rng) = explore {
                for (j, value) in action.iter_mut().enumerate() {
                    let std = exploration_noise * f64::from(scale.scale[j]);
                    let noisy = *value + std * rng.sample::<f64, _>(StandardNormal);
                    *value = noisy.clamp(low[j], high[j]);
                }
            }
            action
        }
    }
}
