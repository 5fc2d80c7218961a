//! What SAC and TD3 share: the actor with twin critics and their targets
//! ([`ActorCritic`]), a TD step of one critic, the Polyak update of both
//! targets, and batch buffers.

use crate::algorithm::ActParts;
use crate::checkpoint::{CheckpointError, NetState};
use crate::common::{AgentError, TrainedNet, check_bounds, mean, plan};
use crate::config::AgentConfig;
use crate::heads::ActionScale;
use crate::policy::Head;
use nalgebra::{DMatrix, DVector};
use nn::{Float, Init, Mlp, MlpWorkspace};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

/// The networks and counters of an actor-critic with twin critics: the shared config, the
/// action box, the actor, both critics with their targets, the update count, the random
/// stream of updates, and the buffers of a one-row forward pass for acting.
#[derive(Debug, Clone)]
pub(crate) struct ActorCritic<T: Float> {
    pub(crate) config: AgentConfig,
    pub(crate) obs_dim: usize,
    pub(crate) scale: ActionScale<T>,
    pub(crate) low: Vec<f64>,
    pub(crate) high: Vec<f64>,
    pub(crate) actor: TrainedNet<T>,
    pub(crate) critics: [TrainedNet<T>; 2],
    pub(crate) targets: [(Mlp<T>, MlpWorkspace<T>); 2],
    pub(crate) updates: u64,
    pub(crate) rng: Xoshiro256PlusPlus,
    act_ws: MlpWorkspace<T>,
    act_obs: DMatrix<T>,
    act_out: DMatrix<T>,
}

impl<T: Float> ActorCritic<T> {
    /// Validates the config and bounds, then builds the actor (`actor_outputs` wide) and both
    /// critics in that order from one stream seeded by `seed`, which updates go on drawing
    /// from.
    pub(crate) fn new(
        config: AgentConfig,
        obs_dim: usize,
        low: &[f64],
        high: &[f64],
        seed: u64,
        actor_outputs: usize,
        init: Init,
    ) -> Result<ActorCritic<T>, AgentError> {
        config.validate()?;
        check_bounds(low, high)?;
        let a = low.len();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let actor_spec = plan("actor", obs_dim, &config, actor_outputs)?;
        let critic_spec = plan("critic", obs_dim + a, &config, 1)?;
        let actor = TrainedNet::new("actor", &actor_spec, init, &config, &mut rng)?;
        let critics = [
            TrainedNet::new("critic", &critic_spec, init, &config, &mut rng)?,
            TrainedNet::new("critic", &critic_spec, init, &config, &mut rng)?,
        ];
        let targets = [0, 1].map(|i| (critics[i].net.clone(), critics[i].net.workspace()));
        Ok(ActorCritic {
            obs_dim,
            scale: ActionScale::new(low, high),
            low: low.to_vec(),
            high: high.to_vec(),
            act_ws: actor.net.workspace(),
            act_obs: DMatrix::zeros(1, obs_dim),
            act_out: DMatrix::zeros(1, a),
            actor,
            critics,
            targets,
            updates: 0,
            rng,
            config,
        })
    }

    /// The stored critics and their targets.
    pub(crate) fn critic_states(&self) -> ([NetState<T>; 2], [Mlp<T>; 2]) {
        ([NetState::of(&self.critics[0]), NetState::of(&self.critics[1])], [0, 1].map(|i| self.targets[i].0.clone()))
    }

    /// Installs stored critics with their targets in place of the fresh ones.
    pub(crate) fn install_critics(
        &mut self,
        critics: [NetState<T>; 2],
        targets: [Mlp<T>; 2],
    ) -> Result<(), CheckpointError> {
        for ((critic, fresh), (mut target, slot)) in
            critics.into_iter().zip(&mut self.critics).zip(targets.into_iter().zip(&mut self.targets))
        {
            critic.install("critic", fresh, &mut [&mut target])?;
            let ws = target.workspace();
            *slot = (target, ws);
        }
        Ok(())
    }

    /// Installs a stored actor, with `targets` following it; the acting buffers follow too.
    pub(crate) fn install_actor(
        &mut self,
        actor: NetState<T>,
        targets: &mut [&mut Mlp<T>],
    ) -> Result<(), CheckpointError> {
        actor.install("actor", &mut self.actor, targets)?;
        self.act_ws = self.actor.net.workspace();
        Ok(())
    }

    /// Whether this update count is due a SET topology update.
    pub(crate) fn topology_due(&self) -> bool {
        self.config.topology.is_dynamic() && self.updates.is_multiple_of(self.config.topology_period)
    }

    /// SET on both critics, their targets adopting the new topologies.
    pub(crate) fn critics_topology_update(&mut self) {
        let drop = self.config.drop_fraction;
        for (critic, (target, _)) in self.critics.iter_mut().zip(&mut self.targets) {
            critic.set_update(drop, &mut self.rng);
            target.adopt_topology(&critic.net).expect("a target has its critic's structure");
        }
    }

    /// The actor with the buffers of a one-row forward pass.
    pub(crate) fn act_parts(&mut self, head: Head) -> ActParts<'_, T> {
        ActParts {
            net: &self.actor.net,
            ws: &mut self.act_ws,
            head,
            scale: &self.scale,
            bounds: (&self.low, &self.high),
            obs_row: &mut self.act_obs,
            action_row: &mut self.act_out,
        }
    }
}

/// One TD step of a critic towards `target_q`, from the forward pass on `input` already in
/// its workspace: mean squared error, its gradient into `grad_q`, an Adam step. Returns (loss,
/// mean Q).
pub(crate) fn td_step<T: Float>(
    critic: &mut TrainedNet<T>,
    input: &DMatrix<T>,
    target_q: &DVector<T>,
    grad_q: &mut DMatrix<T>,
) -> (f64, f64) {
    let n = input.nrows();
    let inv_n = T::of_f64(1.0 / n as f64);
    let q = critic.ws.output();
    let mut loss = 0.0;
    for i in 0..n {
        let err = q[i] - target_q[i];
        loss += (err * err).as_f64();
        grad_q[i] = T::of_f64(2.0) * err * inv_n;
    }
    let q_mean = mean(q);
    critic.step(input, grad_q);
    (loss / n as f64, q_mean)
}

/// Polyak averaging of both critic targets, one per core.
pub(crate) fn polyak_pair<T: Float>(
    targets: &mut [(Mlp<T>, MlpWorkspace<T>); 2],
    critics: &[TrainedNet<T>; 2],
    tau: f64,
) {
    let [(t1, _), (t2, _)] = targets;
    let [c1, c2] = critics;
    let polyak =
        |t: &mut Mlp<T>, c: &TrainedNet<T>| t.polyak_from(&c.net, tau).expect("targets share their critic's topology");
    rayon::join(|| polyak(t1, c1), || polyak(t2, c2));
}

pub(crate) fn resize<T: Float>(m: &mut DMatrix<T>, rows: usize, cols: usize) {
    if m.shape() != (rows, cols) {
        *m = DMatrix::zeros(rows, cols);
    }
}

pub(crate) fn fill_normal<T: Float>(m: &mut DMatrix<T>, rng: &mut Xoshiro256PlusPlus) {
    for v in m.iter_mut() {
        *v = T::of_f64(rng.sample(StandardNormal));
    }
}
