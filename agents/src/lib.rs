//! The learning algorithms of anf: SAC and TD3, each dense or with a sparse
//! topology (ANF, Static-ANF, DS, Sparser-ANF), as in the paper's §4 and
//! appendix. An [`Agent`] acts on observations and updates from minibatches;
//! each algorithm is one file behind one trait (`algorithm.rs`).
//!
//! Pure math on the `nn` crate: no replay buffer (see `replay`), no
//! environment, no files, no processes. Generic over the float type so the
//! whole update can be checked in `f64` against finite differences.

mod algorithm;
mod checkpoint;
mod common;
mod config;
mod heads;
mod policy;
mod sac;
mod td3;
mod twin;

pub use checkpoint::CheckpointError;
pub use common::{
    AgentError, BatchRef, Connectivity, NEXT_OBS_PASSES, NextObsPass, OBS_PASSES, ObsPass, Passes, UpdateMetrics,
};
pub use config::{
    AgentConfig, Algorithm, AlgorithmConfig, ConfigError, PAPER_SAC, PAPER_TD3, SacConfig, Td3Config, Temperature,
    Topology, UnknownAlgorithm, Variant,
};
pub use heads::{ActionScale, LOG_STD_MAX, LOG_STD_MIN};
pub use policy::{Head, Policy, PolicyShapeError};

use algorithm::LearningAlgorithm;
use nn::{Float, Mlp};

/// The agent of a run: the algorithm its configuration names (SAC or TD3, dense or sparse),
/// behind one interface.
#[derive(Debug)]
pub struct Agent<T: Float> {
    algorithm: Box<dyn LearningAlgorithm<T>>,
}

impl<T: Float> Clone for Agent<T> {
    fn clone(&self) -> Self {
        Agent { algorithm: self.algorithm.clone_box() }
    }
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
        Ok(Agent { algorithm: algorithm::build(config, obs_dim, low, high, seed)? })
    }

    /// The configuration.
    pub fn config(&self) -> &AgentConfig {
        self.algorithm.config()
    }

    /// One update from a minibatch.
    pub fn update(&mut self, batch: BatchRef<'_, T>) -> Result<UpdateMetrics, AgentError> {
        self.algorithm.update(batch)
    }

    /// The passes over `obs` and `next_obs` the next update runs: a batch
    /// with a fresh noise draw per pass needs this many versions of each.
    pub fn passes(&self) -> Passes {
        self.algorithm.passes()
    }

    /// Updates done.
    pub fn updates(&self) -> u64 {
        self.algorithm.updates()
    }

    /// How the actor network's output becomes an action.
    pub fn head(&self) -> Head {
        self.algorithm.head()
    }

    /// The actor network.
    pub fn actor(&self) -> &Mlp<T> {
        self.algorithm.actor()
    }

    /// The two online critics.
    pub fn critics(&self) -> [&Mlp<T>; 2] {
        self.algorithm.critics()
    }

    /// Connectivity of the input layer and every sparse hidden layer of the
    /// actor and both critics.
    pub fn connectivity(&self, original: &[usize]) -> Vec<Connectivity> {
        self.algorithm.connectivity(original)
    }
}

impl Agent<f32> {
    /// An action for one observation: exploring with noise drawn from
    /// `explore`, or deterministic (evaluation) without. Same bits as a
    /// [`Policy`] holding a copy of [`Agent::actor`].
    pub fn act<R: rand::Rng + ?Sized>(&mut self, obs: &[f32], explore: Option<&mut R>) -> Result<Vec<f64>, AgentError> {
        let expected = self.actor().n_in();
        if obs.len() != expected {
            return Err(AgentError::ObsWidth { found: obs.len(), expected });
        }
        let p = self.algorithm.act_parts();
        Ok(policy::act_with(p.net, p.ws, p.head, p.scale, p.bounds, p.obs_row, p.action_row, obs, explore))
    }

    /// A [`Policy`] with a copy of the current actor network.
    pub fn policy(&self, low: &[f64], high: &[f64]) -> Policy {
        Policy::new(self.actor().clone(), self.head(), low, high).expect("the agent's actor fits its head")
    }
}

/// The plan of the actor network for `obs_dim` observation features and `action_dim`
/// actions: every layer's widths and connections, without building the network.
pub fn actor_plan(config: &AgentConfig, obs_dim: usize, action_dim: usize) -> Result<nn::MlpSpec, AgentError> {
    let outputs = match config.algorithm.algorithm() {
        Algorithm::Sac => 2 * action_dim,
        Algorithm::Td3 => action_dim,
    };
    common::plan("actor", obs_dim, config, outputs)
}

/// Existing weights of the actor network (biases not counted), as the paper's tables count
/// parameters; computed from the plan, without building the network.
pub fn actor_weight_count(config: &AgentConfig, obs_dim: usize, action_dim: usize) -> Result<usize, AgentError> {
    Ok(actor_plan(config, obs_dim, action_dim)?.weight_count())
}

/// Floating-point operations of the matrix products one update must do
/// (multiply-adds count 2), for a batch of `batch` samples: forward passes,
/// weight gradients at existing connections, and input gradients only where
/// the chain rule needs them (never for a network's own input, only the
/// action columns of a critic's input during the actor update). Adam, Polyak
/// averaging and the heads are not counted.
pub fn update_flops<T: Float>(agent: &Agent<T>, batch: usize) -> f64 {
    agent.algorithm.update_flops(batch)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The budget in `shared/notes/performance.md` (batch 100, hidden 256).
    #[test]
    fn flop_counts_match_the_planning_table() {
        let rows = [
            ("SAC", 17, 6, 0.23e9),
            ("SAC", 850, 6, 0.70e9),
            ("ANF-SAC", 850, 6, 0.31e9),
            ("SAC", 1700, 6, 1.17e9),
            ("ANF-SAC", 1700, 6, 0.41e9),
            ("SAC", 3760, 17, 2.34e9),
            ("ANF-SAC", 3760, 17, 0.64e9),
        ];
        for (name, obs_dim, actions, expected) in rows {
            let config = AgentConfig::paper(name.parse().unwrap());
            let agent = Agent::<f32>::new(config, obs_dim, &vec![-1.0; actions], &vec![1.0; actions], 0).unwrap();
            let flops = update_flops(&agent, 100);
            assert!((flops / expected - 1.0).abs() < 0.05, "{name} d {obs_dim}: {flops:e} vs {expected:e}");
        }
        let td3 = Agent::<f32>::new(AgentConfig::paper("TD3".parse().unwrap()), 17, &[-1.0; 6], &[1.0; 6], 0).unwrap();
        let ratio = update_flops(&td3, 100) / 0.23e9;
        assert!((0.7..0.8).contains(&ratio), "TD3 does about 25% less: {ratio}");
    }

    /// A batch of `n` samples whose obs / next_obs versions are the matrices given.
    fn per_pass_update(
        agent: &mut Agent<f64>,
        obs: &[nalgebra::DMatrix<f64>],
        next: &[nalgebra::DMatrix<f64>],
    ) -> UpdateMetrics {
        let n = obs[0].nrows();
        let actions = nalgebra::DMatrix::from_fn(n, 3, |i, j| ((i * 3 + j) as f64 * 0.41).sin() * 0.9);
        let rewards = nalgebra::DVector::from_fn(n, |i, _| (i as f64 * 0.7).cos());
        let terminated = nalgebra::DVector::from_fn(n, |i, _| f64::from(i % 5 == 0));
        agent
            .update(BatchRef { obs, actions: &actions, rewards: &rewards, terminated: &terminated, next_obs: next })
            .unwrap()
    }

    /// Every actor weight and bias as bits (tests compare agents bit for bit).
    pub(crate) fn actor_bits(agent: &Agent<f64>) -> Vec<u64> {
        agent
            .actor()
            .layers()
            .iter()
            .flat_map(|l| l.weights_flat().iter().chain(l.bias().iter()))
            .map(|v| v.to_bits())
            .collect()
    }

    #[test]
    fn every_forward_pass_reads_its_own_version_of_the_observations() {
        for name in ["ANF-SAC", "TD3"] {
            let mut config = AgentConfig::paper(name.parse().unwrap());
            config.hidden = vec![16, 16];
            config.batch_size = 8;
            let (low, high) = ([-1.0; 3], [1.0; 3]);
            let fresh = || Agent::<f64>::new(config.clone(), 12, &low, &high, 4).unwrap();
            let m = |seed: f64| nalgebra::DMatrix::from_fn(8, 12, |i, j| ((i * 12 + j) as f64 * seed).sin());
            let (obs, next) = (m(0.3), m(0.7));
            // Copies in every slot: the same bits as one shared matrix.
            let (mut shared, mut copies) = (fresh(), fresh());
            for _ in 0..4 {
                let a = per_pass_update(&mut shared, std::slice::from_ref(&obs), std::slice::from_ref(&next));
                let b = per_pass_update(
                    &mut copies,
                    &[obs.clone(), obs.clone(), obs.clone()],
                    &[next.clone(), next.clone()],
                );
                assert_eq!(a, b, "{name}");
            }
            assert_eq!(actor_bits(&shared), actor_bits(&copies), "{name}");
            // Another version for the critics' pass on the actor's actions: the critic step
            // (its losses) is unchanged, the actor's step is not. TD3 steps its actor on
            // every second update, so two updates are compared.
            let (mut base, mut other) = (fresh(), fresh());
            for update in 1..=2 {
                let a =
                    per_pass_update(&mut base, &[obs.clone(), obs.clone(), obs.clone()], &[next.clone(), next.clone()]);
                let b = per_pass_update(&mut other, &[obs.clone(), obs.clone(), m(1.9)], &[next.clone(), next.clone()]);
                // Until the actors differ, so do not the critics' targets.
                let actors_differed = name == "ANF-SAC" && update == 2;
                if !actors_differed {
                    assert_eq!((a.qf1_loss, a.qf2_loss), (b.qf1_loss, b.qf2_loss), "{name}: critic step {update}");
                }
            }
            assert_ne!(actor_bits(&base), actor_bits(&other), "{name}: the actor's loss read the other version");
            // Another version for the target critics: the TD targets, so the losses, change.
            let (mut base, mut other) = (fresh(), fresh());
            let a = per_pass_update(&mut base, std::slice::from_ref(&obs), &[next.clone(), next.clone()]);
            let b = per_pass_update(&mut other, std::slice::from_ref(&obs), &[next.clone(), m(2.3)]);
            assert_ne!(a.qf1_loss, b.qf1_loss, "{name}: target critics read their own version");
            // Four versions of obs fit no pass structure.
            let err = fresh().update(BatchRef {
                obs: &[obs.clone(), obs.clone(), obs.clone(), obs.clone()],
                actions: &nalgebra::DMatrix::zeros(8, 3),
                rewards: &nalgebra::DVector::zeros(8),
                terminated: &nalgebra::DVector::zeros(8),
                next_obs: std::slice::from_ref(&next),
            });
            assert_eq!(err.unwrap_err(), AgentError::Versions { what: "obs", found: 4, passes: OBS_PASSES });
        }
    }

    #[test]
    fn td3_runs_the_actor_passes_only_on_its_delayed_updates() {
        let mut agent =
            Agent::<f64>::new(AgentConfig::paper("TD3".parse().unwrap()), 12, &[-1.0; 3], &[1.0; 3], 1).unwrap();
        let sac = Agent::<f64>::new(AgentConfig::paper("SAC".parse().unwrap()), 12, &[-1.0; 3], &[1.0; 3], 1).unwrap();
        assert_eq!(sac.passes(), Passes { obs: 3, next_obs: 2 });
        let obs = nalgebra::DMatrix::from_fn(100, 12, |i, j| ((i + j) as f64).sin());
        let mut seen = Vec::new();
        for _ in 0..4 {
            seen.push(agent.passes().obs);
            per_pass_update(&mut agent, std::slice::from_ref(&obs), std::slice::from_ref(&obs));
        }
        assert_eq!(seen, [1, 3, 1, 3], "policy delay 2: the actor steps on updates 2 and 4");
    }

    /// The actor parameter counts of the paper's Table 2 and SPEC §4 (existing weights only).
    #[test]
    fn actor_weights_are_counted_as_the_paper_counts_them() {
        let rows = [
            ("ANF-TD3", 3760, 17, 262_400),
            ("TD3", 3760, 17, 1_032_448),
            ("ANF-TD3", 170, 6, 75_776),
            ("TD3", 170, 6, 110_592),
            ("ANF-TD3", 110, 3, 71_936),
            ("TD3", 110, 3, 94_464),
        ];
        for (name, obs, actions, expected) in rows {
            let config = AgentConfig::paper(name.parse().unwrap());
            assert_eq!(actor_weight_count(&config, obs, actions).unwrap(), expected, "{name} {obs}");
        }
        let mut sparser = AgentConfig::paper("Sparser-ANF-TD3".parse().unwrap());
        sparser.topology = Topology::SparserAnf { global_sparsity: 0.95 };
        assert_eq!(actor_weight_count(&sparser, 3760, 17).unwrap(), 51_622, "Sparser(95%)-ANF-TD3 on Humanoid");
    }

    #[test]
    fn a_policy_copy_acts_like_the_agent_bit_for_bit() {
        use rand::SeedableRng;
        use rand::rngs::Xoshiro256PlusPlus;
        for name in ["ANF-SAC", "TD3"] {
            let (low, high) = ([-0.4; 3], [0.4; 3]);
            let mut agent = Agent::<f32>::new(AgentConfig::paper(name.parse().unwrap()), 40, &low, &high, 8).unwrap();
            let mut policy = agent.policy(&low, &high);
            let obs: Vec<f32> = (0..40).map(|i| (i as f32 * 0.7).sin()).collect();
            let (mut r1, mut r2) = (Xoshiro256PlusPlus::seed_from_u64(3), Xoshiro256PlusPlus::seed_from_u64(3));
            for _ in 0..5 {
                let (a, b) = (agent.act(&obs, Some(&mut r1)).unwrap(), policy.act(&obs, Some(&mut r2)));
                assert_eq!(
                    a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                );
                assert!(a.iter().all(|v| (-0.4..=0.4).contains(v)), "{name}: {a:?}");
            }
            let det = agent.act(&obs, None::<&mut Xoshiro256PlusPlus>).unwrap();
            assert_eq!(det, policy.act(&obs, None::<&mut Xoshiro256PlusPlus>));
            assert_ne!(det, agent.act(&obs, Some(&mut r1)).unwrap(), "{name}: exploration adds noise");
        }
    }
}
