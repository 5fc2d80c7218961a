//! Policy heads on top of an actor MLP's linear output, with their exact
//! backward passes: SAC's tanh-squashed Gaussian and TD3's deterministic tanh.
//!
//! Actions are scaled to the action box: `action = tanh(u) * scale + offset`
//! with `scale = (high - low) / 2`, `offset = (high + low) / 2`.

use nalgebra::{DMatrix, DVector};
use nn::Float;

/// Bounds of SAC's log standard deviation (SPEC §7).
pub const LOG_STD_MIN: f64 = -20.0;
/// Upper bound of SAC's log standard deviation.
pub const LOG_STD_MAX: f64 = 2.0;
/// Added inside the tanh correction's logarithm.
pub const TANH_EPSILON: f64 = 1e-6;

/// The affine map from `[-1, 1]` to the action box.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionScale<T> {
    /// `(high - low) / 2` per action.
    pub scale: Vec<T>,
    /// `(high + low) / 2` per action.
    pub offset: Vec<T>,
}

impl<T: Float> ActionScale<T> {
    /// From the action box.
    pub fn new(low: &[f64], high: &[f64]) -> ActionScale<T> {
        ActionScale {
            scale: low.iter().zip(high).map(|(l, h)| T::of_f64((h - l) / 2.0)).collect(),
            offset: low.iter().zip(high).map(|(l, h)| T::of_f64((h + l) / 2.0)).collect(),
        }
    }

    /// Number of actions.
    pub fn dim(&self) -> usize {
        self.scale.len()
    }
}

/// What a tanh-Gaussian sample keeps for its backward pass. All matrices are
/// `(batch, action_dim)`; reused across calls.
#[derive(Debug, Clone)]
pub struct GaussianSample<T> {
    /// The action in the action box.
    pub action: DMatrix<T>,
    /// `log pi(action | obs)`, one per sample.
    pub log_prob: DVector<T>,
    /// `tanh(u)`.
    tanh_u: DMatrix<T>,
    /// `exp(clamped log_std)`.
    std: DMatrix<T>,
    /// Whether the raw log_std was inside the clamp range (gradient passes).
    log_std_inside: DMatrix<bool>,
}

impl<T: Float> GaussianSample<T> {
    /// Buffers for `batch` samples of `action_dim` actions.
    pub fn new(batch: usize, action_dim: usize) -> GaussianSample<T> {
        GaussianSample {
            action: DMatrix::zeros(batch, action_dim),
            log_prob: DVector::zeros(batch),
            tanh_u: DMatrix::zeros(batch, action_dim),
            std: DMatrix::zeros(batch, action_dim),
            log_std_inside: DMatrix::from_element(batch, action_dim, false),
        }
    }

    fn ensure(&mut self, batch: usize, action_dim: usize) {
        if self.action.shape() != (batch, action_dim) {
            *self = GaussianSample::new(batch, action_dim);
        }
    }
}

/// SAC's head: `out = [mean | log_std]` (`batch x 2A`), `u = mean + std * eps`,
/// `action = tanh(u) * scale + offset`, and
/// `log_prob = sum_j [N(u; mean, std) - log(scale_j (1 - tanh(u)^2) + 1e-6)]`.
/// `eps` (`batch x A`) is the standard normal noise of the reparameterisation.
pub fn gaussian_forward<T: Float>(
    out: &DMatrix<T>,
    eps: &DMatrix<T>,
    scale: &ActionScale<T>,
    s: &mut GaussianSample<T>,
) {
    let (batch, a) = (out.nrows(), scale.dim());
    assert_eq!(out.ncols(), 2 * a, "actor output must be [mean | log_std]");
    assert_eq!(eps.shape(), (batch, a), "eps shape");
    s.ensure(batch, a);
    let half_log_two_pi = T::of_f64(0.5 * (2.0 * std::f64::consts::PI).ln());
    let (lo, hi) = (T::of_f64(LOG_STD_MIN), T::of_f64(LOG_STD_MAX));
    let (half, one, tiny) = (T::of_f64(0.5), T::one(), T::of_f64(TANH_EPSILON));
    s.log_prob.fill(T::zero());
    for j in 0..a {
        for b in 0..batch {
            let mean = out[(b, j)];
            let raw = out[(b, a + j)];
            let log_std = raw.clamp(lo, hi);
            let std = log_std.exp();
            let e = eps[(b, j)];
            let t = (mean + std * e).tanh();
            s.tanh_u[(b, j)] = t;
            s.std[(b, j)] = std;
            s.log_std_inside[(b, j)] = lo <= raw && raw <= hi;
            s.action[(b, j)] = t * scale.scale[j] + scale.offset[j];
            let normal = -half * e * e - log_std - half_log_two_pi;
            s.log_prob[b] += normal - (scale.scale[j] * (one - t * t) + tiny).ln();
        }
    }
}

/// Backward of [`gaussian_forward`]: given `dL/daction` and `dL/dlog_prob`,
/// writes `dL/dout` (`batch x 2A`). Uses the fixed `eps` of the forward pass
/// (reparameterisation); the clamp passes no gradient outside its range.
pub fn gaussian_backward<T: Float>(
    s: &GaussianSample<T>,
    eps: &DMatrix<T>,
    scale: &ActionScale<T>,
    grad_action: &DMatrix<T>,
    grad_log_prob: &DVector<T>,
    grad_out: &mut DMatrix<T>,
) {
    let (batch, a) = s.action.shape();
    assert_eq!(grad_action.shape(), (batch, a));
    assert_eq!(grad_out.shape(), (batch, 2 * a));
    let (one, two, tiny) = (T::one(), T::of_f64(2.0), T::of_f64(TANH_EPSILON));
    for j in 0..a {
        let sc = scale.scale[j];
        for b in 0..batch {
            let t = s.tanh_u[(b, j)];
            let dtanh = one - t * t;
            let gl = grad_log_prob[b];
            // d/du of -log(scale (1 - t^2) + eps) = 2 t scale (1 - t^2) / (scale (1 - t^2) + eps)
            let correction = two * t * sc * dtanh / (sc * dtanh + tiny);
            let grad_u = grad_action[(b, j)] * sc * dtanh + gl * correction;
            grad_out[(b, j)] = grad_u;
            // u depends on log_std through std * eps; the Gaussian term adds -1.
            let grad_log_std = grad_u * s.std[(b, j)] * eps[(b, j)] - gl;
            grad_out[(b, a + j)] = if s.log_std_inside[(b, j)] { grad_log_std } else { T::zero() };
        }
    }
}

/// SAC's evaluation action: `tanh(mean) * scale + offset`.
pub fn gaussian_mode<T: Float>(out: &DMatrix<T>, scale: &ActionScale<T>, action: &mut DMatrix<T>) {
    let a = scale.dim();
    for j in 0..a {
        for b in 0..out.nrows() {
            action[(b, j)] = out[(b, j)].tanh() * scale.scale[j] + scale.offset[j];
        }
    }
}

/// TD3's head: `action = tanh(out) * scale + offset`.
pub fn deterministic_forward<T: Float>(out: &DMatrix<T>, scale: &ActionScale<T>, action: &mut DMatrix<T>) {
    assert_eq!(out.ncols(), scale.dim(), "TD3 actor output must have action_dim columns");
    for j in 0..scale.dim() {
        for b in 0..out.nrows() {
            action[(b, j)] = out[(b, j)].tanh() * scale.scale[j] + scale.offset[j];
        }
    }
}

/// Backward of [`deterministic_forward`], given the forward's `action`.
pub fn deterministic_backward<T: Float>(
    action: &DMatrix<T>,
    scale: &ActionScale<T>,
    grad_action: &DMatrix<T>,
    grad_out: &mut DMatrix<T>,
) {
    for j in 0..scale.dim() {
        let sc = scale.scale[j];
        for b in 0..action.nrows() {
            let t = (action[(b, j)] - scale.offset[j]) / sc;
            grad_out[(b, j)] = grad_action[(b, j)] * sc * (T::one() - t * t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    fn random_matrix(rows: usize, cols: usize, spread: f64, rng: &mut Xoshiro256PlusPlus) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-spread..spread))
    }

    /// A scalar loss of the head's outputs with fixed random weights, so every
    /// output's gradient path is exercised.
    fn loss(s: &GaussianSample<f64>, wa: &DMatrix<f64>, wl: &DVector<f64>) -> f64 {
        s.action.component_mul(wa).sum() + s.log_prob.dot(wl)
    }

    #[test]
    fn gaussian_head_matches_finite_differences() {
        let seed = rand::random::<u64>();
        println!("seed {seed}");
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let (batch, a) = (7, 3);
        let scale = ActionScale::<f64>::new(&[-0.4, -1.0, 0.0], &[0.4, 1.0, 2.0]);
        // Moderate means, log_stds and noise keep tanh away from saturation,
        // where 1 - tanh^2 falls towards the 1e-6 of the correction and
        // central differences stop being accurate.
        let mut out = random_matrix(batch, 2 * a, 0.8, &mut rng);
        out[(0, a)] = 3.0; // a clamped log_std: no gradient
        let mut eps = random_matrix(batch, a, 1.0, &mut rng);
        eps[(0, 0)] = 0.05; // sample 0 has std e^2: keep its u moderate
        let wa = random_matrix(batch, a, 1.0, &mut rng);
        let wl = DVector::from_fn(batch, |_, _| rng.random_range(-1.0..1.0));
        let mut s = GaussianSample::new(batch, a);
        gaussian_forward(&out, &eps, &scale, &mut s);
        let mut grad = DMatrix::zeros(batch, 2 * a);
        gaussian_backward(&s, &eps, &scale, &wa, &wl, &mut grad);
        assert_eq!(grad[(0, a)], 0.0, "clamped log_std passes no gradient");
        let h = 1e-6;
        for i in 0..batch {
            for k in 0..2 * a {
                if (i, k) == (0, a) {
                    continue;
                }
                let mut plus = out.clone();
                plus[(i, k)] += h;
                let mut minus = out.clone();
                minus[(i, k)] -= h;
                let mut sp = GaussianSample::new(batch, a);
                let mut sm = GaussianSample::new(batch, a);
                gaussian_forward(&plus, &eps, &scale, &mut sp);
                gaussian_forward(&minus, &eps, &scale, &mut sm);
                let numeric = (loss(&sp, &wa, &wl) - loss(&sm, &wa, &wl)) / (2.0 * h);
                let err = (numeric - grad[(i, k)]).abs() / numeric.abs().max(1.0);
                assert!(err < 1e-6, "seed {seed}: d/dout[{i},{k}] analytic {} numeric {numeric}", grad[(i, k)]);
            }
        }
    }

    #[test]
    fn gaussian_log_prob_is_the_squashed_density() {
        // One action: u ~ N(0.3, 0.5^2) at eps = 0.4, scale 1.
        let out = DMatrix::from_row_slice(1, 2, &[0.3, 0.5f64.ln()]);
        let eps = DMatrix::from_element(1, 1, 0.4);
        let scale = ActionScale::<f64>::new(&[-1.0], &[1.0]);
        let mut s = GaussianSample::new(1, 1);
        gaussian_forward(&out, &eps, &scale, &mut s);
        let u: f64 = 0.3 + 0.5 * 0.4;
        let density = (-(0.4f64 * 0.4) / 2.0).exp() / (0.5 * (2.0 * std::f64::consts::PI).sqrt());
        let expected = density.ln() - (1.0 - u.tanh().powi(2) + 1e-6).ln();
        assert!((s.log_prob[0] - expected).abs() < 1e-12);
        assert!((s.action[(0, 0)] - u.tanh()).abs() < 1e-15);
    }

    #[test]
    fn deterministic_head_matches_finite_differences() {
        let seed = rand::random();
        println!("seed {seed}");
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let scale = ActionScale::<f64>::new(&[-0.4, -1.0], &[0.4, 3.0]);
        let out = random_matrix(5, 2, 2.0, &mut rng);
        let w = random_matrix(5, 2, 1.0, &mut rng);
        let mut action = DMatrix::zeros(5, 2);
        deterministic_forward(&out, &scale, &mut action);
        let mut grad = DMatrix::zeros(5, 2);
        deterministic_backward(&action, &scale, &w, &mut grad);
        let h = 1e-6;
        for i in 0..5 {
            for k in 0..2 {
                let f = |delta: f64| {
                    let mut o = out.clone();
                    o[(i, k)] += delta;
                    let mut a = DMatrix::zeros(5, 2);
                    deterministic_forward(&o, &scale, &mut a);
                    a.component_mul(&w).sum()
                };
                let numeric = (f(h) - f(-h)) / (2.0 * h);
                assert!((numeric - grad[(i, k)]).abs() < 1e-7, "{i},{k}: {numeric} vs {}", grad[(i, k)]);
            }
        }
        assert!(action.iter().enumerate().all(|(n, &v)| {
            let j = n / 5;
            v >= [-0.4, -1.0][j] && v <= [0.4, 3.0][j]
        }));
    }
}
