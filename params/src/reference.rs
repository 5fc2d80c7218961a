//! An independent forward pass over a snapshot's arrays (plain f64 loops, no
//! nn), the reference the conversion tests check a rebuilt network against.

use protocol::{ParamsSnapshot, SnapshotLayer};

/// Reference forward pass straight from the definitions, in f64.
pub(crate) fn naive_forward(s: &ParamsSnapshot, obs: &[f32]) -> Vec<f64> {
    let mut x: Vec<f64> = obs.iter().map(|&v| f64::from(v)).collect();
    for (k, layer) in s.layers.iter().enumerate() {
        let (n_in, n_out) = (layer.n_in() as usize, layer.n_out() as usize);
        let mut w = vec![vec![0.0f64; n_in]; n_out];
        let b = match layer {
            SnapshotLayer::Dense { weights, bias, .. } => {
                for (j, row) in w.iter_mut().enumerate() {
                    for (i, wji) in row.iter_mut().enumerate() {
                        *wji = f64::from(weights[i * n_out + j]);
                    }
                }
                bias
            }
            SnapshotLayer::Sparse { row_ptr, cols, values, bias, .. } => {
                for (j, row) in w.iter_mut().enumerate() {
                    for e in row_ptr[j] as usize..row_ptr[j + 1] as usize {
                        row[cols[e] as usize] = f64::from(values[e]);
                    }
                }
                bias
            }
        };
        x = (0..n_out)
            .map(|j| {
                let v = f64::from(b[j]) + (0..n_in).map(|i| w[j][i] * x[i]).sum::<f64>();
                if k + 1 < s.layers.len() { v.max(0.0) } else { v }
            })
            .collect();
    }
    x
}
