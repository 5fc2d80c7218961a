//! Soft actor-critic (Haarnoja et al. 2018) with fixed or tuned temperature,
//! two critics with clipped double-Q and Polyak-averaged targets, and SET
//! topology updates for the sparse variants.

use crate::algorithm::{AlgorithmState, Flops, LearningAlgorithm};
use crate::checkpoint::{CheckpointError, NetState};
use crate::common::{
    AgentError, BatchRef, NEXT_OBS_PASSES, NextObsPass, OBS_PASSES, ObsPass, Passes, UpdateMetrics, check_batch,
    critic_input, set_critic_actions,
};
use crate::config::{AgentConfig, Algorithm, SacConfig, Temperature};
use crate::heads::{GaussianSample, gaussian_backward, gaussian_forward};
use crate::policy::Head;
use crate::twin::{ActorCritic, fill_normal, polyak_pair, resize, td_step};
use nalgebra::{DMatrix, DVector};
use nn::{AdamConfig, Float, Init, InputGrad, Mlp, MlpWorkspace, Moments};
use rand::rngs::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// A SAC agent: actor, two critics and their targets, and the temperature.
#[derive(Debug, Clone)]
pub struct Sac<T: Float> {
    ac: ActorCritic<T>,
    log_alpha: T,
    alpha_moments: Option<Moments<T>>,
    alpha_config: AdamConfig,
    target_entropy: f64,
    scratch: Scratch<T>,
}

/// What [`crate::Agent::checkpoint`] stores of a [`Sac`].
#[derive(Serialize, Deserialize)]
#[serde(bound(serialize = "T: Float + Serialize", deserialize = "T: Float + Deserialize<'de>"))]
pub(crate) struct SacState<T> {
    actor: NetState<T>,
    critics: [NetState<T>; 2],
    targets: [Mlp<T>; 2],
    log_alpha: T,
    alpha_moments: Option<Moments<T>>,
    updates: u64,
    rng: Xoshiro256PlusPlus,
}

/// Buffers reused by every update.
#[derive(Debug, Clone)]
struct Scratch<T: Float> {
    next_eps: DMatrix<T>,
    eps: DMatrix<T>,
    next_ws: MlpWorkspace<T>,
    next_sample: GaussianSample<T>,
    sample: GaussianSample<T>,
    next_in: DMatrix<T>,
    cur_in: DMatrix<T>,
    target_q: DVector<T>,
    q: [DVector<T>; 2],
    grad_q: [DMatrix<T>; 2],
    grad_action: [DMatrix<T>; 2],
    grad_out: DMatrix<T>,
}

impl<T: Float> Sac<T> {
    /// Builds the networks (Xavier-uniform weights, zero biases), drawing
    /// every random choice from `seed`.
    pub fn new(
        config: AgentConfig,
        sac: SacConfig,
        obs_dim: usize,
        low: &[f64],
        high: &[f64],
        seed: u64,
    ) -> Result<Sac<T>, AgentError> {
        let a = low.len();
        let ac = ActorCritic::new(config, obs_dim, low, high, seed, 2 * a, Init::XavierUniform)?;
        let (log_alpha, alpha_moments) = match sac.temperature {
            Temperature::Fixed { alpha } => (T::of_f64(alpha.ln()), None),
            Temperature::Auto { initial } => (T::of_f64(initial.ln()), Some(Moments::zeros(1))),
        };
        let b = ac.config.batch_size;
        let scratch = Scratch {
            next_eps: DMatrix::zeros(b, a),
            eps: DMatrix::zeros(b, a),
            next_ws: ac.actor.net.workspace(),
            next_sample: GaussianSample::new(b, a),
            sample: GaussianSample::new(b, a),
            next_in: DMatrix::zeros(b, obs_dim + a),
            cur_in: DMatrix::zeros(b, obs_dim + a),
            target_q: DVector::zeros(b),
            q: [DVector::zeros(b), DVector::zeros(b)],
            grad_q: [DMatrix::zeros(b, 1), DMatrix::zeros(b, 1)],
            grad_action: [DMatrix::zeros(b, a), DMatrix::zeros(b, a)],
            grad_out: DMatrix::zeros(b, 2 * a),
        };
        let alpha_config = AdamConfig { lr: ac.config.lr, weight_decay: 0.0, ..AdamConfig::default() };
        Ok(Sac { ac, log_alpha, alpha_moments, alpha_config, target_entropy: -(a as f64), scratch })
    }
}

impl<T: Float> Sac<T> {
    /// The current temperature.
    #[cfg(test)]
    pub fn alpha(&self) -> f64 {
        self.log_alpha.as_f64().exp()
    }
}

impl<T: Float> Sac<T> {
    fn prepare(&mut self, n: usize) {
        let a = self.ac.scale.dim();
        let s = &mut self.scratch;
        resize(&mut s.next_eps, n, a);
        resize(&mut s.eps, n, a);
        resize(&mut s.grad_out, n, 2 * a);
        for m in s.grad_q.iter_mut() {
            resize(m, n, 1);
        }
        for m in s.grad_action.iter_mut() {
            resize(m, n, a);
        }
        if s.target_q.len() != n {
            s.target_q = DVector::zeros(n);
            s.q = [DVector::zeros(n), DVector::zeros(n)];
        }
    }

    /// The forward passes that need only the batch, run together on both cores: the actor on
    /// `next_obs` (for the target) and on `obs` (for its own step, its weights do not change
    /// before then), and both critics on `(obs, actions)`. Both Gaussian draws of the policy
    /// happen here, in the order the two steps use them.
    fn batch_forwards(&mut self, batch: &BatchRef<'_, T>) {
        let s = &mut self.scratch;
        fill_normal(&mut s.next_eps, &mut self.ac.rng);
        fill_normal(&mut s.eps, &mut self.ac.rng);
        critic_input(batch.obs(ObsPass::Critic), batch.actions, &mut s.cur_in);
        let (actor, actor_ws, next_ws) = (&self.ac.actor.net, &mut self.ac.actor.ws, &mut s.next_ws);
        let [c1, c2] = &mut self.ac.critics;
        let cur_in = &s.cur_in;
        rayon::join(
            || {
                actor.forward(batch.next_obs(NextObsPass::TargetActor), next_ws);
                actor.forward(batch.obs(ObsPass::Actor), actor_ws);
            },
            || rayon::join(|| c1.net.forward(cur_in, &mut c1.ws), || c2.net.forward(cur_in, &mut c2.ws)),
        );
    }

    /// Both critics towards r + gamma (1 - terminated) (min Q'(s', a') -
    /// alpha log pi(a'|s')), a' ~ pi(s'), by mean squared TD error.
    fn critic_step(&mut self, batch: &BatchRef<'_, T>, metrics: &mut UpdateMetrics) {
        let n = batch.len();
        let alpha = self.log_alpha.exp();
        let gamma = T::of_f64(self.ac.config.discount);
        let s = &mut self.scratch;
        gaussian_forward(s.next_ws.output(), &s.next_eps, &self.ac.scale, &mut s.next_sample);
        critic_input(batch.next_obs(NextObsPass::TargetCritic), &s.next_sample.action, &mut s.next_in);
        // The two critics are independent: each runs on its own core.
        let [(t1, w1), (t2, w2)] = &mut self.ac.targets;
        let next_in = &s.next_in;
        let (q1t, q2t) = rayon::join(|| t1.forward(next_in, w1), || t2.forward(next_in, w2));
        for i in 0..n {
            let soft = q1t[i].min(q2t[i]) - alpha * s.next_sample.log_prob[i];
            s.target_q[i] = batch.rewards[i] + gamma * (T::one() - batch.terminated[i]) * soft;
        }
        let [c1, c2] = &mut self.ac.critics;
        let [g1, g2] = &mut s.grad_q;
        let (cur_in, target_q) = (&s.cur_in, &s.target_q);
        let ((qf1_loss, qf1_mean), (qf2_loss, qf2_mean)) =
            rayon::join(|| td_step(c1, cur_in, target_q, g1), || td_step(c2, cur_in, target_q, g2));
        (metrics.qf1_loss, metrics.qf1_mean, metrics.qf2_loss, metrics.qf2_mean) =
            (qf1_loss, qf1_mean, qf2_loss, qf2_mean);
    }

    /// The actor by mean(alpha log pi(a|s) - min Q(s, a)), a ~ pi(s)
    /// reparameterised, through the just-updated critics; then the targets.
    fn actor_step(&mut self, batch: &BatchRef<'_, T>, metrics: &mut UpdateMetrics) {
        let (n, a, d) = (batch.len(), self.ac.scale.dim(), self.ac.obs_dim);
        let inv_n = T::of_f64(1.0 / n as f64);
        let alpha = self.log_alpha.exp();
        let s = &mut self.scratch;
        gaussian_forward(self.ac.actor.ws.output(), &s.eps, &self.ac.scale, &mut s.sample);
        if batch.same_obs(ObsPass::Critic, ObsPass::CriticOfActor) {
            // cur_in holds [obs | actions] from the critic step: swap the actions.
            set_critic_actions(&mut s.cur_in, &s.sample.action);
        } else {
            critic_input(batch.obs(ObsPass::CriticOfActor), &s.sample.action, &mut s.cur_in);
        }
        let [c1, c2] = &mut self.ac.critics;
        let [q1, q2] = &mut s.q;
        let cur_in = &s.cur_in;
        rayon::join(
            || q1.copy_from(&c1.net.forward(cur_in, &mut c1.ws).column(0)),
            || q2.copy_from(&c2.net.forward(cur_in, &mut c2.ws).column(0)),
        );
        let mut actor_loss = 0.0;
        for i in 0..n {
            let first = q1[i] <= q2[i];
            let q_min = if first { q1[i] } else { q2[i] };
            actor_loss += (alpha * s.sample.log_prob[i] - q_min).as_f64();
            s.grad_q[0][i] = if first { -inv_n } else { T::zero() };
            s.grad_q[1][i] = if first { T::zero() } else { -inv_n };
        }
        let [ga1, ga2] = &mut s.grad_action;
        let [g1, g2] = &s.grad_q;
        rayon::join(
            || c1.net.backward(cur_in, &mut c1.ws, g1, None, Some(InputGrad { cols: d..d + a, out: ga1 })),
            || c2.net.backward(cur_in, &mut c2.ws, g2, None, Some(InputGrad { cols: d..d + a, out: ga2 })),
        );
        *ga1 += &*ga2;
        let grad_log_prob = DVector::from_element(n, alpha * inv_n);
        gaussian_backward(&s.sample, &s.eps, &self.ac.scale, ga1, &grad_log_prob, &mut s.grad_out);
        // The targets follow the critics, which are final now: alongside the actor's step.
        let (actor, grad_out) = (&mut self.ac.actor, &s.grad_out);
        let (targets, critics, tau) = (&mut self.ac.targets, &self.ac.critics, self.ac.config.tau);
        rayon::join(|| actor.step(batch.obs(ObsPass::Actor), grad_out), || polyak_pair(targets, critics, tau));
        metrics.actor_loss = Some(actor_loss / n as f64);
        metrics.log_prob_mean = Some(s.sample.log_prob.iter().map(|v| v.as_f64()).sum::<f64>() / n as f64);
        metrics.alpha = Some(alpha.as_f64());
    }

    fn topology_update(&mut self) {
        self.ac.actor.set_update(self.ac.config.drop_fraction, &mut self.ac.rng);
        self.ac.critics_topology_update();
    }
}

impl<T: Float> LearningAlgorithm<T> for Sac<T> {
    fn base(&self) -> &ActorCritic<T> {
        &self.ac
    }

    fn base_mut(&mut self) -> &mut ActorCritic<T> {
        &mut self.ac
    }

    fn state(&self) -> AlgorithmState<T> {
        let (critics, targets) = self.ac.critic_states();
        AlgorithmState::Sac(SacState {
            actor: NetState::of(&self.ac.actor),
            critics,
            targets,
            log_alpha: self.log_alpha,
            alpha_moments: self.alpha_moments.clone(),
            updates: self.ac.updates,
            rng: self.ac.rng.clone(),
        })
    }

    fn install(&mut self, state: AlgorithmState<T>) -> Result<(), CheckpointError> {
        let AlgorithmState::Sac(SacState { actor, critics, targets, log_alpha, alpha_moments, updates, rng }) = state
        else {
            return Err(CheckpointError::Algorithm { expected: Algorithm::Sac, found: state.algorithm() });
        };
        let alpha_ok = match (&alpha_moments, &self.alpha_moments) {
            (Some(m), Some(_)) => [&m.m, &m.v].iter().all(|v| v.len() == 1 && v[0].is_finite()),
            (None, None) => true,
            _ => false,
        };
        if !(alpha_ok && log_alpha.is_finite()) {
            return Err(CheckpointError::Temperature);
        }
        self.ac.install_actor(actor, &mut [])?;
        self.ac.install_critics(critics, targets)?;
        self.scratch.next_ws = self.ac.actor.net.workspace();
        (self.log_alpha, self.alpha_moments, self.ac.updates, self.ac.rng) = (log_alpha, alpha_moments, updates, rng);
        Ok(())
    }

    /// The actor network with its head, for acting elsewhere.
    fn head(&self) -> Head {
        Head::Gaussian
    }

    /// The passes every update runs: all of [`ObsPass`] and [`NextObsPass`].
    fn passes(&self) -> Passes {
        Passes { obs: OBS_PASSES, next_obs: NEXT_OBS_PASSES }
    }

    /// One gradient step of both critics, the actor and (if tuned) alpha,
    /// then the target update and, every `topology_period` updates for the
    /// dynamic variants, a SET topology update of every sparse layer.
    fn update(&mut self, batch: BatchRef<'_, T>) -> Result<UpdateMetrics, AgentError> {
        check_batch(&batch, self.ac.obs_dim, self.ac.scale.dim())?;
        self.prepare(batch.len());
        let mut metrics = UpdateMetrics::default();
        self.batch_forwards(&batch);
        self.critic_step(&batch, &mut metrics);
        self.actor_step(&batch, &mut metrics);
        if let Some(moments) = &mut self.alpha_moments {
            // Temperature loss: -log_alpha (mean log pi + target entropy).
            let signal = metrics.log_prob_mean.expect("the actor step measured log pi") + self.target_entropy;
            metrics.alpha_loss = Some(-self.log_alpha.as_f64() * signal);
            let mut param = [self.log_alpha];
            moments.update(&self.alpha_config, self.ac.updates + 1, &mut param, &[T::of_f64(-signal)]);
            self.log_alpha = param[0];
        }
        self.ac.updates += 1;
        if self.ac.topology_due() {
            self.topology_update();
            metrics.topology_updated = true;
        }
        Ok(metrics)
    }

    fn clone_box(&self) -> Box<dyn LearningAlgorithm<T>> {
        Box::new(self.clone())
    }

    /// Target: the actor on next_obs and both target critics; critic steps; the actor step
    /// through both critics.
    fn update_flops(&self, batch: usize) -> f64 {
        let f = Flops::new(batch);
        let (actor, [c1, c2]) = (&self.ac.actor.net, self.critics());
        let obs_dim = actor.n_in();
        let through_critics = [c1, c2]
            .iter()
            .map(|c| f.forward(c) + f.hidden_input_grad(c) + f.action_input_grad(c, obs_dim))
            .sum::<f64>();
        let actor_step = f.forward(actor) + through_critics + f.weight_grad(actor) + f.hidden_input_grad(actor);
        f.target_and_critic_steps(actor, [c1, c2]) + actor_step
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::{AlgorithmConfig, Variant};
    use nn::MlpGrads;
    use rand::{RngExt, SeedableRng};

    pub(crate) struct Fixture {
        pub obs: DMatrix<f64>,
        pub actions: DMatrix<f64>,
        pub rewards: DVector<f64>,
        pub terminated: DVector<f64>,
        pub next_obs: DMatrix<f64>,
    }

    impl Fixture {
        pub fn new(n: usize, d: usize, a: usize, seed: u64) -> Fixture {
            println!("fixture seed {seed}");
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let mut m = |r: usize, c: usize| DMatrix::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0));
            let (obs, actions, next_obs) = (m(n, d), m(n, a), m(n, d));
            let rewards = DVector::from_fn(n, |i, _| (i as f64 * 0.37).sin());
            let terminated = DVector::from_fn(n, |i, _| if i % 3 == 0 { 1.0 } else { 0.0 });
            Fixture { obs, actions, rewards, terminated, next_obs }
        }

        pub fn batch(&self) -> BatchRef<'_, f64> {
            BatchRef {
                obs: std::slice::from_ref(&self.obs),
                actions: &self.actions,
                rewards: &self.rewards,
                terminated: &self.terminated,
                next_obs: std::slice::from_ref(&self.next_obs),
            }
        }
    }

    /// A SAC agent of `config`, its seed printed.
    pub(crate) fn new_sac(config: AgentConfig, obs_dim: usize, low: &[f64], high: &[f64], seed: u64) -> Sac<f64> {
        println!("SAC seed {seed}");
        let AlgorithmConfig::Sac(sac) = config.algorithm else { panic!("{} is not SAC", config.variant()) };
        Sac::new(config, sac, obs_dim, low, high, seed).unwrap()
    }

    pub(crate) fn small_config(name: &str) -> AgentConfig {
        let mut config = AgentConfig::paper(name.parse::<Variant>().unwrap());
        config.hidden = vec![8, 8];
        config.batch_size = 6;
        config.topology = match config.topology {
            crate::Topology::Anf { .. } => crate::Topology::Anf { input_sparsity: 0.5 },
            other => other,
        };
        config
    }

    /// Checks `grads` (as computed by the agent) against central differences
    /// of `objective` over every parameter of `net`.
    pub(crate) fn assert_gradients(
        what: &str,
        net: &Mlp<f64>,
        grads: &MlpGrads<f64>,
        mut objective: impl FnMut(&Mlp<f64>) -> f64,
    ) {
        let mut checked = 0;
        for k in 0..net.layers().len() {
            let n_weights = net.layers()[k].weight_count();
            let n_bias = net.layers()[k].n_out();
            for p in 0..n_weights + n_bias {
                let mut eval = |delta: f64| {
                    let mut probe = net.clone();
                    let (w, b) = probe.layer_mut(k).params_mut();
                    if p < n_weights {
                        w[p] += delta
                    } else {
                        b[p - n_weights] += delta
                    }
                    objective(&probe)
                };
                let g = &grads.layers[k];
                let analytic = if p < n_weights { g.weights[p] } else { g.bias[p - n_weights] };
                // A second, smaller step when the first straddles a kink (ReLU,
                // the min of two critics); a wiring error fails both.
                let matches = |h: f64, eval: &mut dyn FnMut(f64) -> f64| {
                    let numeric = (eval(h) - eval(-h)) / (2.0 * h);
                    ((numeric - analytic).abs() / numeric.abs().max(1e-2) < 1e-4, numeric)
                };
                let (ok, numeric) = matches(1e-6, &mut eval);
                let ok = ok || matches(1e-8, &mut eval).0;
                assert!(ok, "{what}: layer {k} param {p}: analytic {analytic}, numeric {numeric}");
                checked += 1;
            }
        }
        assert!(checked > 100, "{what}: only {checked} parameters checked");
    }

    fn forward(net: &Mlp<f64>, x: &DMatrix<f64>) -> DMatrix<f64> {
        net.forward(x, &mut net.workspace()).clone()
    }

    /// Random non-zero biases: SAC starts with zero biases, and a sparse
    /// input layer can then leave a pre-activation exactly at ReLU's kink,
    /// where central differences disagree with any one-sided derivative.
    pub(crate) fn jitter_biases(net: &mut Mlp<f64>, seed: u64) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        for k in 0..net.layers().len() {
            for b in net.layer_mut(k).params_mut().1 {
                *b += rng.random_range(-0.1..0.1);
            }
        }
    }

    fn jitter(sac: &mut Sac<f64>) {
        jitter_biases(&mut sac.ac.actor.net, 1);
        for (k, critic) in sac.ac.critics.iter_mut().enumerate() {
            jitter_biases(&mut critic.net, 2 + k as u64);
            sac.ac.targets[k].0 = critic.net.clone();
        }
    }

    fn concat(obs: &DMatrix<f64>, action: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(0, 0);
        critic_input(obs, action, &mut out);
        out
    }

    #[test]
    fn critic_targets_and_gradients_follow_the_formulas() {
        for name in ["SAC", "ANF-SAC"] {
            let config = small_config(name);
            let fixture = Fixture::new(6, 5, 2, rand::random());
            let mut sac = new_sac(config, 5, &[-1.0, -0.4], &[1.0, 0.4], rand::random());
            jitter(&mut sac);
            let before = sac.clone();
            let batch = fixture.batch();
            sac.prepare(6);
            let mut metrics = UpdateMetrics::default();
            sac.batch_forwards(&batch);
            sac.critic_step(&batch, &mut metrics);

            // The target, recomputed independently from the state before.
            let mut eps = DMatrix::zeros(6, 2);
            fill_normal(&mut eps, &mut before.ac.rng.clone());
            let mut sample = GaussianSample::new(6, 2);
            gaussian_forward(&forward(&before.ac.actor.net, &fixture.next_obs), &eps, &before.ac.scale, &mut sample);
            let next_in = concat(&fixture.next_obs, &sample.action);
            let (q1t, q2t) = (forward(&before.ac.targets[0].0, &next_in), forward(&before.ac.targets[1].0, &next_in));
            for i in 0..6 {
                let soft = q1t[i].min(q2t[i]) - 0.2 * sample.log_prob[i];
                let y = fixture.rewards[i] + 0.99 * (1.0 - fixture.terminated[i]) * soft;
                assert!((sac.scratch.target_q[i] - y).abs() < 1e-12, "{name}: target {i}");
            }
            let y = sac.scratch.target_q.clone();
            let cur_in = concat(&fixture.obs, &fixture.actions);
            for k in 0..2 {
                let objective = |net: &Mlp<f64>| {
                    let q = forward(net, &cur_in);
                    (0..6).map(|i| (q[i] - y[i]).powi(2)).sum::<f64>() / 6.0
                };
                assert!((objective(&before.ac.critics[k].net) - [metrics.qf1_loss, metrics.qf2_loss][k]).abs() < 1e-12);
                assert_gradients(name, &before.ac.critics[k].net, &sac.ac.critics[k].grads, objective);
            }
        }
    }

    #[test]
    fn actor_gradient_matches_finite_differences_of_the_sac_objective() {
        for name in ["SAC", "ANF-SAC"] {
            let fixture = Fixture::new(6, 5, 2, rand::random());
            let mut sac = new_sac(small_config(name), 5, &[-1.0, -0.4], &[1.0, 0.4], rand::random());
            jitter(&mut sac);
            let batch = fixture.batch();
            sac.prepare(6);
            let mut metrics = UpdateMetrics::default();
            let mut rng = sac.ac.rng.clone();
            sac.batch_forwards(&batch);
            sac.critic_step(&batch, &mut metrics);
            let before = sac.clone();
            sac.actor_step(&batch, &mut metrics);
            // The actor's noise is the second draw of the update, after the target's.
            let mut eps = DMatrix::zeros(6, 2);
            fill_normal(&mut eps, &mut rng);
            fill_normal(&mut eps, &mut rng);
            let objective = |actor: &Mlp<f64>| {
                let mut sample = GaussianSample::new(6, 2);
                gaussian_forward(&forward(actor, &fixture.obs), &eps, &before.ac.scale, &mut sample);
                let input = concat(&fixture.obs, &sample.action);
                let (q1, q2) = (forward(&before.ac.critics[0].net, &input), forward(&before.ac.critics[1].net, &input));
                (0..6).map(|i| 0.2 * sample.log_prob[i] - q1[i].min(q2[i])).sum::<f64>() / 6.0
            };
            assert!((objective(&before.ac.actor.net) - metrics.actor_loss.unwrap()).abs() < 1e-12);
            assert_gradients(name, &before.ac.actor.net, &sac.ac.actor.grads, objective);
        }
    }

    #[test]
    fn tuned_temperature_moves_towards_the_target_entropy() {
        let mut config = small_config("SAC");
        config.algorithm = AlgorithmConfig::Sac(SacConfig { temperature: Temperature::Auto { initial: 1.0 } });
        let fixture = Fixture::new(6, 5, 2, 3);
        let mut sac = new_sac(config, 5, &[-1.0, -1.0], &[1.0, 1.0], 4);
        let metrics = sac.update(fixture.batch()).unwrap();
        // Entropy above target (log pi + H < 0) lowers alpha, and vice versa.
        let signal = metrics.log_prob_mean.unwrap() - 2.0;
        assert!(signal != 0.0);
        assert_eq!(sac.alpha() < 1.0, signal < 0.0, "alpha {} after signal {signal}", sac.alpha());
    }
}
