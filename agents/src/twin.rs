//! What SAC and TD3 share about their twin critics: a TD step of one critic,
//! the Polyak update of both targets, and batch buffers.

use crate::common::{TrainedNet, mean};
use nalgebra::{DMatrix, DVector};
use nn::{Float, Mlp, MlpWorkspace};
use rand::RngExt;
use rand::rngs::Xoshiro256PlusPlus;
use rand_distr::StandardNormal;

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
