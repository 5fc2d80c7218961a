//! TD3 (Fujimoto et al. 2018): deterministic actor, clipped double-Q with
//! target policy smoothing, delayed actor and target updates, and SET
//! topology updates for the sparse variants.

use crate::algorithm::{AlgorithmState, Flops, LearningAlgorithm};
use crate::checkpoint::{CheckpointError, NetState};
use crate::common::{
    AgentError, BatchRef, NEXT_OBS_PASSES, NextObsPass, OBS_PASSES, ObsPass, Passes, UpdateMetrics, check_batch,
    critic_input, mean, set_critic_actions,
};
use crate::config::{AgentConfig, Algorithm, Td3Config};
use crate::heads::{deterministic_backward, deterministic_forward};
use crate::policy::Head;
use crate::twin::{ActorCritic, fill_normal, polyak_pair, resize, td_step};
use nalgebra::{DMatrix, DVector};
use nn::{Float, Init, InputGrad, Mlp, MlpWorkspace};
use rand::rngs::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// A TD3 agent: actor, two critics and the three targets.
#[derive(Debug, Clone)]
pub struct Td3<T: Float> {
    ac: ActorCritic<T>,
    td3: Td3Config,
    /// The action box in `T`, for clipping smoothed target actions.
    low: Vec<T>,
    high: Vec<T>,
    actor_target: (Mlp<T>, MlpWorkspace<T>),
    scratch: Scratch<T>,
}

/// What [`crate::Agent::checkpoint`] stores of a [`Td3`].
#[derive(Serialize, Deserialize)]
#[serde(bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>"))]
pub(crate) struct Td3State<T> {
    actor: NetState<T>,
    actor_target: Mlp<T>,
    critics: [NetState<T>; 2],
    targets: [Mlp<T>; 2],
    updates: u64,
    rng: Xoshiro256PlusPlus,
}

#[derive(Debug, Clone)]
struct Scratch<T: Float> {
    noise: DMatrix<T>,
    next_action: DMatrix<T>,
    action: DMatrix<T>,
    next_in: DMatrix<T>,
    cur_in: DMatrix<T>,
    target_q: DVector<T>,
    grad_q: [DMatrix<T>; 2],
    grad_action: DMatrix<T>,
    grad_out: DMatrix<T>,
}

impl<T: Float> Td3<T> {
    /// Builds the networks (PyTorch's default Linear initialisation),
    /// drawing every random choice from `seed`.
    pub fn new(
        config: AgentConfig,
        td3: Td3Config,
        obs_dim: usize,
        low: &[f64],
        high: &[f64],
        seed: u64,
    ) -> Result<Td3<T>, AgentError> {
        let a = low.len();
        let ac = ActorCritic::new(config, obs_dim, low, high, seed, a, Init::PytorchDefault)?;
        let actor_target = (ac.actor.net.clone(), ac.actor.net.workspace());
        let b = ac.config.batch_size;
        let scratch = Scratch {
            noise: DMatrix::zeros(b, a),
            next_action: DMatrix::zeros(b, a),
            action: DMatrix::zeros(b, a),
            next_in: DMatrix::zeros(b, obs_dim + a),
            cur_in: DMatrix::zeros(b, obs_dim + a),
            target_q: DVector::zeros(b),
            grad_q: [DMatrix::zeros(b, 1), DMatrix::zeros(b, 1)],
            grad_action: DMatrix::zeros(b, a),
            grad_out: DMatrix::zeros(b, a),
        };
        Ok(Td3 {
            ac,
            td3,
            low: low.iter().map(|&v| T::of_f64(v)).collect(),
            high: high.iter().map(|&v| T::of_f64(v)).collect(),
            actor_target,
            scratch,
        })
    }
}

impl<T: Float> Td3<T> {
    /// Whether the next update also steps the actor (every `policy_delay`-th).
    fn actor_steps_next(&self) -> bool {
        (self.ac.updates + 1).is_multiple_of(u64::from(self.td3.policy_delay))
    }
}

impl<T: Float> LearningAlgorithm<T> for Td3<T> {
    fn base(&self) -> &ActorCritic<T> {
        &self.ac
    }

    fn base_mut(&mut self) -> &mut ActorCritic<T> {
        &mut self.ac
    }

    fn state(&self) -> AlgorithmState<T> {
        let (critics, targets) = self.ac.critic_states();
        AlgorithmState::Td3(Td3State {
            actor: NetState::of(&self.ac.actor),
            actor_target: self.actor_target.0.clone(),
            critics,
            targets,
            updates: self.ac.updates,
            rng: self.ac.rng.clone(),
        })
    }

    fn install(&mut self, state: AlgorithmState<T>) -> Result<(), CheckpointError> {
        let AlgorithmState::Td3(Td3State { actor, mut actor_target, critics, targets, updates, rng }) = state else {
            return Err(CheckpointError::Algorithm { expected: Algorithm::Td3, found: state.algorithm() });
        };
        self.ac.install_actor(actor, &mut [&mut actor_target])?;
        let ws = actor_target.workspace();
        self.actor_target = (actor_target, ws);
        self.ac.install_critics(critics, targets)?;
        (self.ac.updates, self.ac.rng) = (updates, rng);
        Ok(())
    }

    /// The head of the actor network.
    fn head(&self) -> Head {
        Head::Deterministic { exploration_noise: self.td3.exploration_noise }
    }

    /// The passes the next update runs: the critic's and both next-observation passes, and
    /// the actor's two when it steps the actor.
    fn passes(&self) -> Passes {
        Passes { obs: if self.actor_steps_next() { OBS_PASSES } else { 1 }, next_obs: NEXT_OBS_PASSES }
    }

    /// One critic step; every `policy_delay` updates also an actor step and
    /// the target updates; every `topology_period` updates (dynamic
    /// variants) a SET update of the critics, and of the actor when this
    /// update also stepped it.
    fn update(&mut self, batch: BatchRef<'_, T>) -> Result<UpdateMetrics, AgentError> {
        check_batch(&batch, self.ac.obs_dim, self.ac.scale.dim())?;
        let (n, a, d) = (batch.len(), self.ac.scale.dim(), self.ac.obs_dim);
        let inv_n = T::of_f64(1.0 / n as f64);
        let gamma = T::of_f64(self.ac.config.discount);
        let actor_step = self.actor_steps_next();
        let s = &mut self.scratch;
        for m in [&mut s.noise, &mut s.next_action, &mut s.action, &mut s.grad_action, &mut s.grad_out] {
            resize(m, n, a);
        }
        for m in s.grad_q.iter_mut() {
            resize(m, n, 1);
        }
        if s.target_q.len() != n {
            s.target_q = DVector::zeros(n);
        }

        critic_input(batch.obs(ObsPass::Critic), batch.actions, &mut s.cur_in);
        // What needs only the batch runs on both cores at once: the target actor on next_obs,
        // the actor on obs when it steps (its weights do not change before then), and both
        // critics on (obs, actions).
        let (at, atw) = &mut self.actor_target;
        let (actor, actor_ws) = (&self.ac.actor.net, &mut self.ac.actor.ws);
        let [c1, c2] = &mut self.ac.critics;
        let cur_in = &s.cur_in;
        rayon::join(
            || {
                at.forward(batch.next_obs(NextObsPass::TargetActor), atw);
                if actor_step {
                    actor.forward(batch.obs(ObsPass::Actor), actor_ws);
                }
            },
            || rayon::join(|| c1.net.forward(cur_in, &mut c1.ws), || c2.net.forward(cur_in, &mut c2.ws)),
        );

        // Target policy smoothing: a' = clip(pi'(s') + clip(N(0, sigma), -c, c), low, high).
        fill_normal(&mut s.noise, &mut self.ac.rng);
        deterministic_forward(atw.output(), &self.ac.scale, &mut s.next_action);
        for j in 0..a {
            let sc = self.ac.scale.scale[j];
            let (std, clip) = (T::of_f64(self.td3.target_noise) * sc, T::of_f64(self.td3.target_noise_clip) * sc);
            for i in 0..n {
                let noise = (s.noise[(i, j)] * std).clamp(-clip, clip);
                s.next_action[(i, j)] = (s.next_action[(i, j)] + noise).clamp(self.low[j], self.high[j]);
            }
        }
        critic_input(batch.next_obs(NextObsPass::TargetCritic), &s.next_action, &mut s.next_in);
        let [(t1, w1), (t2, w2)] = &mut self.ac.targets;
        let next_in = &s.next_in;
        let (q1t, q2t) = rayon::join(|| t1.forward(next_in, w1), || t2.forward(next_in, w2));
        for i in 0..n {
            s.target_q[i] = batch.rewards[i] + gamma * (T::one() - batch.terminated[i]) * q1t[i].min(q2t[i]);
        }

        let mut metrics = UpdateMetrics::default();
        let [g1, g2] = &mut s.grad_q;
        let (cur_in, target_q) = (&s.cur_in, &s.target_q);
        let ((qf1_loss, qf1_mean), (qf2_loss, qf2_mean)) =
            rayon::join(|| td_step(c1, cur_in, target_q, g1), || td_step(c2, cur_in, target_q, g2));
        (metrics.qf1_loss, metrics.qf1_mean, metrics.qf2_loss, metrics.qf2_mean) =
            (qf1_loss, qf1_mean, qf2_loss, qf2_mean);

        self.ac.updates += 1;
        if actor_step {
            // Actor: -mean Q1(s, pi(s)).
            deterministic_forward(self.ac.actor.ws.output(), &self.ac.scale, &mut s.action);
            if batch.same_obs(ObsPass::Critic, ObsPass::CriticOfActor) {
                set_critic_actions(&mut s.cur_in, &s.action);
            } else {
                critic_input(batch.obs(ObsPass::CriticOfActor), &s.action, &mut s.cur_in);
            }
            let c1 = &mut self.ac.critics[0];
            let q = c1.net.forward(&s.cur_in, &mut c1.ws);
            metrics.actor_loss = Some(-mean(q));
            let grad_q = &mut s.grad_q[0];
            grad_q.fill(-inv_n);
            let request = InputGrad { cols: d..d + a, out: &mut s.grad_action };
            c1.net.backward(&s.cur_in, &mut c1.ws, grad_q, None, Some(request));
            deterministic_backward(&s.action, &self.ac.scale, &s.grad_action, &mut s.grad_out);
            // The critic targets follow the final critics alongside the actor's step.
            let (actor, grad_out) = (&mut self.ac.actor, &s.grad_out);
            let (targets, critics, tau) = (&mut self.ac.targets, &self.ac.critics, self.ac.config.tau);
            rayon::join(|| actor.step(batch.obs(ObsPass::Actor), grad_out), || polyak_pair(targets, critics, tau));
            self.actor_target.0.polyak_from(&self.ac.actor.net, tau).expect("the actor target shares its topology");
        }
        if self.ac.topology_due() {
            self.ac.critics_topology_update();
            if actor_step {
                self.ac.actor.set_update(self.ac.config.drop_fraction, &mut self.ac.rng);
                self.actor_target.0.adopt_topology(&self.ac.actor.net).expect("the actor target has its structure");
            }
            metrics.topology_updated = true;
        }
        Ok(metrics)
    }

    fn clone_box(&self) -> Box<dyn LearningAlgorithm<T>> {
        Box::new(self.clone())
    }

    /// Target: the target actor and both target critics; critic steps; every
    /// `policy_delay` updates the actor step through the first critic.
    fn update_flops(&self, batch: usize) -> f64 {
        let f = Flops::new(batch);
        let (actor, [c1, c2]) = (&self.ac.actor.net, self.critics());
        let obs_dim = actor.n_in();
        let actor_step = f.forward(actor)
            + f.forward(c1)
            + f.hidden_input_grad(c1)
            + f.action_input_grad(c1, obs_dim)
            + f.weight_grad(actor)
            + f.hidden_input_grad(actor);
        f.target_and_critic_steps(actor, [c1, c2]) + actor_step / f64::from(self.td3.policy_delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::AlgorithmConfig;
    use crate::sac::tests::{Fixture, assert_gradients, jitter_biases, small_config};

    /// A TD3 agent of `config`, its seed printed.
    fn new_td3(config: AgentConfig, obs_dim: usize, low: &[f64], high: &[f64], seed: u64) -> Td3<f64> {
        println!("TD3 seed {seed}");
        let AlgorithmConfig::Td3(td3) = config.algorithm else { panic!("{} is not TD3", config.variant()) };
        Td3::new(config, td3, obs_dim, low, high, seed).unwrap()
    }

    fn forward(net: &Mlp<f64>, x: &DMatrix<f64>) -> DMatrix<f64> {
        net.forward(x, &mut net.workspace()).clone()
    }

    fn concat(obs: &DMatrix<f64>, action: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(0, 0);
        critic_input(obs, action, &mut out);
        out
    }

    const LOW: [f64; 2] = [-1.0, -0.4];
    const HIGH: [f64; 2] = [1.0, 0.4];

    #[test]
    fn critic_target_smooths_and_clips_the_target_action() {
        let fixture = Fixture::new(6, 5, 2, rand::random());
        let mut td3 = new_td3(small_config("TD3"), 5, &LOW, &HIGH, rand::random());
        let before = td3.clone();
        td3.update(fixture.batch()).unwrap();
        let mut noise = DMatrix::<f64>::zeros(6, 2);
        fill_normal(&mut noise, &mut before.ac.rng.clone());
        let out = forward(&before.actor_target.0, &fixture.next_obs);
        let next_action = DMatrix::from_fn(6, 2, |i, j| {
            let bound = HIGH[j];
            let smoothing = (noise[(i, j)] * 0.2 * bound).clamp(-0.5 * bound, 0.5 * bound);
            (out[(i, j)].tanh() * bound + smoothing).clamp(LOW[j], HIGH[j])
        });
        let next_in = concat(&fixture.next_obs, &next_action);
        let (q1, q2) = (forward(&before.ac.targets[0].0, &next_in), forward(&before.ac.targets[1].0, &next_in));
        for i in 0..6 {
            let y = fixture.rewards[i] + 0.99 * (1.0 - fixture.terminated[i]) * q1[i].min(q2[i]);
            assert!((td3.scratch.target_q[i] - y).abs() < 1e-12, "target {i}");
        }
    }

    #[test]
    fn actor_updates_every_second_step_by_the_q1_gradient() {
        for name in ["TD3", "ANF-TD3"] {
            let fixture = Fixture::new(6, 5, 2, rand::random());
            let mut td3 = new_td3(small_config(name), 5, &LOW, &HIGH, rand::random());
            jitter_biases(&mut td3.ac.actor.net, 1);
            jitter_biases(&mut td3.ac.critics[0].net, 2);
            td3.actor_target.0 = td3.ac.actor.net.clone();
            let first = td3.update(fixture.batch()).unwrap();
            assert_eq!(first.actor_loss, None, "{name}: no actor step on update 1");
            let actor_before = td3.ac.actor.net.clone();
            let target_before = td3.actor_target.0.clone();
            // Replay update 2's critic step on a clone to get the critics the actor step sees.
            let mut probe = td3.clone();
            probe.td3.policy_delay = u32::MAX;
            probe.update(fixture.batch()).unwrap();
            let critic1 = probe.ac.critics[0].net.clone();
            let second = td3.update(fixture.batch()).unwrap();
            let objective = |actor: &Mlp<f64>| {
                let out = forward(actor, &fixture.obs);
                let action = DMatrix::from_fn(6, 2, |i, j| out[(i, j)].tanh() * HIGH[j]);
                -forward(&critic1, &concat(&fixture.obs, &action)).mean()
            };
            assert!((objective(&actor_before) - second.actor_loss.unwrap()).abs() < 1e-12, "{name}");
            assert_gradients(name, &actor_before, &td3.ac.actor.grads, objective);
            assert_ne!(td3.actor_target.0.layers()[2].bias(), target_before.layers()[2].bias(), "target moved");
        }
    }

    #[test]
    fn topology_updates_move_critics_every_period_and_the_actor_only_on_delayed_steps() {
        let mut config = small_config("ANF-TD3");
        config.topology_period = 3;
        config.drop_fraction = 0.3;
        let fixture = Fixture::new(6, 5, 2, 9);
        let mut td3 = new_td3(config, 5, &LOW, &HIGH, 10);
        let count = |net: &Mlp<f64>| net.weight_count();
        let (actor_count, critic_count) = (count(&td3.ac.actor.net), count(&td3.ac.critics[0].net));
        let topology = |net: &Mlp<f64>| net.layers()[0].as_sparse().unwrap().topology_id();
        let (actor0, critic0) = (topology(&td3.ac.actor.net), topology(&td3.ac.critics[0].net));
        let flags: Vec<bool> = (0..3).map(|_| td3.update(fixture.batch()).unwrap().topology_updated).collect();
        assert_eq!(flags, [false, false, true]);
        assert_ne!(topology(&td3.ac.critics[0].net), critic0, "critics change at update 3");
        assert_eq!(topology(&td3.ac.actor.net), actor0, "update 3 is not an actor step");
        for _ in 0..3 {
            td3.update(fixture.batch()).unwrap();
        }
        assert_ne!(topology(&td3.ac.actor.net), actor0, "update 6 is an actor step");
        assert_eq!((count(&td3.ac.actor.net), count(&td3.ac.critics[0].net)), (actor_count, critic_count));
        assert_eq!(topology(&td3.ac.targets[0].0), topology(&td3.ac.critics[0].net));
        assert_eq!(topology(&td3.actor_target.0), topology(&td3.ac.actor.net));
    }
}
