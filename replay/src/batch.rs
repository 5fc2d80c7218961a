//! A sampled minibatch in the layout the network kernels read, and the block
//! transposition that writes it.

use crate::config::Draws;
use nalgebra::{DMatrix, DVector};
use std::fmt;

/// Samples that one transposition block gathers: their rows are read side by
/// side and every feature's `BLOCK` values are written as one contiguous run
/// of its batch column (64 bytes).
pub(crate) const BLOCK: usize = 16;

/// One minibatch, feature-major: nalgebra matrices are column-major, so the
/// `batch_size` values of one feature (or one action component) are
/// contiguous. Row `i` of every field belongs to the same transition.
///
/// It holds one or more noisy versions ("draws") of the observations and of
/// the next observations: under
/// [`NoiseReplay::FreshPerForward`](crate::NoiseReplay::FreshPerForward) each
/// forward pass of an update reads its own draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Draws of the noisy observations, each `(batch_size, d_ene)`.
    pub obs: Vec<DMatrix<f32>>,
    /// Actions, `(batch_size, action_dim)`.
    pub actions: DMatrix<f32>,
    /// Rewards, `batch_size`.
    pub rewards: DVector<f32>,
    /// 1.0 where the transition terminated (bootstrap with 0), else 0.0.
    pub terminated: DVector<f32>,
    /// Draws of the noisy next observations, each `(batch_size, d_ene)`.
    pub next_obs: Vec<DMatrix<f32>>,
}

/// The dimensions of a [`Batch`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchShape {
    /// Transitions.
    pub batch_size: usize,
    /// Features of every (next) observation, `d_ene`.
    pub noisy_dim: usize,
    /// Components of every action.
    pub action_dim: usize,
}

impl fmt::Display for BatchShape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} transitions x {} features x {} action components",
            self.batch_size, self.noisy_dim, self.action_dim
        )
    }
}

impl Batch {
    /// A zeroed batch with one draw of each side, allocated once and refilled
    /// by every [`ReplayBuffer::sample`](crate::ReplayBuffer::sample).
    pub fn new(batch_size: usize, noisy_dim: usize, action_dim: usize) -> Batch {
        Batch::with_draws(batch_size, noisy_dim, action_dim, Draws::ONE)
    }

    /// A zeroed batch with room for `draws` (at least one of each side).
    pub fn with_draws(batch_size: usize, noisy_dim: usize, action_dim: usize, draws: Draws) -> Batch {
        let matrices = |n: usize| (0..n.max(1)).map(|_| DMatrix::zeros(batch_size, noisy_dim)).collect();
        Batch {
            obs: matrices(draws.obs),
            actions: DMatrix::zeros(batch_size, action_dim),
            rewards: DVector::zeros(batch_size),
            terminated: DVector::zeros(batch_size),
            next_obs: matrices(draws.next_obs),
        }
    }

    /// The draws it has room for.
    pub fn capacity(&self) -> Draws {
        Draws { obs: self.obs.len(), next_obs: self.next_obs.len() }
    }

    /// Its dimensions, if all fields and draws agree on them.
    pub fn shape(&self) -> Option<BatchShape> {
        let first = self.obs.first()?;
        let shape =
            BatchShape { batch_size: first.nrows(), noisy_dim: first.ncols(), action_dim: self.actions.ncols() };
        let consistent = self.actions.nrows() == shape.batch_size
            && self.rewards.len() == shape.batch_size
            && self.terminated.len() == shape.batch_size
            && !self.next_obs.is_empty()
            && self.obs.iter().chain(&self.next_obs).all(|m| m.shape() == first.shape());
        consistent.then_some(shape)
    }
}

/// Writes `rows` (at most [`BLOCK`], each `width` values, row-major) into rows
/// `first..first + rows.len()` of the column-major `out` with `out_rows` rows.
pub(crate) fn transpose_block(rows: &[&[f32]], width: usize, out: &mut [f32], out_rows: usize, first: usize) {
    debug_assert!(rows.len() <= BLOCK && first + rows.len() <= out_rows);
    debug_assert_eq!(out.len(), out_rows * width);
    match <&[&[f32]; BLOCK]>::try_from(rows) {
        Ok(full) => transpose_full_block(full, width, out, out_rows, first),
        Err(_) => {
            for (feature, column) in out.chunks_exact_mut(out_rows).enumerate() {
                for (slot, row) in column[first..first + rows.len()].iter_mut().zip(rows) {
                    *slot = row[feature];
                }
            }
        }
    }
}

/// [`transpose_block`] for exactly [`BLOCK`] rows: for every feature, one
/// value from each row, stored as one run of `BLOCK` (the fixed sizes let the
/// compiler drop the bounds checks; this measured 1.5x faster than going
/// through a stack tile).
fn transpose_full_block(rows: &[&[f32]; BLOCK], width: usize, out: &mut [f32], out_rows: usize, first: usize) {
    let rows = rows.map(|row| &row[..width]);
    for (feature, column) in out.chunks_exact_mut(out_rows).enumerate() {
        let run: [f32; BLOCK] = std::array::from_fn(|b| rows[b][feature]);
        column[first..first + BLOCK].copy_from_slice(&run);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_land_in_their_rows_of_every_column() {
        for (batch, width) in [(40, 150), (BLOCK, 64), (BLOCK + 3, 1), (5, 700)] {
            let source: Vec<Vec<f32>> =
                (0..batch).map(|i| (0..width).map(|j| (i * 10_000 + j) as f32).collect()).collect();
            let mut out = vec![f32::NAN; batch * width];
            for (block, rows) in source.chunks(BLOCK).enumerate() {
                let rows: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
                transpose_block(&rows, width, &mut out, batch, block * BLOCK);
            }
            let matrix = DMatrix::from_column_slice(batch, width, &out);
            for i in 0..batch {
                for j in 0..width {
                    assert_eq!(matrix[(i, j)], source[i][j], "batch {batch} width {width} at ({i}, {j})");
                }
            }
        }
    }

    #[test]
    fn shape_detects_inconsistent_fields() {
        let mut batch = Batch::new(4, 30, 2);
        assert_eq!(batch.shape(), Some(BatchShape { batch_size: 4, noisy_dim: 30, action_dim: 2 }));
        batch.next_obs[0] = DMatrix::zeros(4, 31);
        assert_eq!(batch.shape(), None);
        let mut batch = Batch::with_draws(4, 30, 2, Draws { obs: 3, next_obs: 2 });
        assert_eq!(batch.capacity(), Draws { obs: 3, next_obs: 2 });
        assert!(batch.shape().is_some());
        batch.obs[2] = DMatrix::zeros(5, 30);
        assert_eq!(batch.shape(), None);
    }
}
