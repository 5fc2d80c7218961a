//! Weight initialisation schemes (SPEC §7).

use rand::{Rng, RngExt};

use crate::Float;

/// How a layer's weights and biases are drawn. Bounds always use the *dense* fan-in/fan-out, also
/// for sparse layers ("initialised dense then masked, no rescaling").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Init {
    /// Xavier/Glorot uniform with gain 1: weights `U(-a, a)`, `a = sqrt(6 / (fan_in + fan_out))`;
    /// biases 0. Used by SAC.
    XavierUniform,
    /// PyTorch's default `nn.Linear` initialisation: weights and biases `U(-b, b)`,
    /// `b = 1 / sqrt(fan_in)`. Used by TD3.
    PytorchDefault,
}

impl Init {
    /// Half-width of the uniform weight distribution for a layer with these fans.
    pub fn weight_bound(self, fan_in: usize, fan_out: usize) -> f64 {
        match self {
            Init::XavierUniform => (6.0 / (fan_in + fan_out) as f64).sqrt(),
            Init::PytorchDefault => 1.0 / (fan_in as f64).sqrt(),
        }
    }

    /// Half-width of the uniform bias distribution (0: biases start at exactly 0).
    pub fn bias_bound(self, fan_in: usize) -> f64 {
        match self {
            Init::XavierUniform => 0.0,
            Init::PytorchDefault => 1.0 / (fan_in as f64).sqrt(),
        }
    }
}

/// Fills `out` with i.i.d. `U(-bound, bound)` draws (all zeros, consuming no randomness, if
/// `bound == 0`).
pub(crate) fn fill_uniform<T: Float, R: Rng + ?Sized>(out: &mut [T], bound: f64, rng: &mut R) {
    if bound == 0.0 {
        out.fill(T::zero());
        return;
    }
    for v in out {
        let u: f64 = rng.random();
        *v = T::of_f64((2.0 * u - 1.0) * bound);
    }
}
