//! Between networks and params snapshots: the learner turns its actor
//! network into a [`ParamsSnapshot`]; an actor turns a snapshot back into
//! the same network and acts with [`agents::Policy`]. The conversion is
//! lossless (weights travel as their f32 bits), so both sides act alike.

use agents::{Head, Policy, PolicyShapeError};
use nalgebra::{DMatrix, DVector};
use nn::{DenseLayer, Layer, Mlp, SparseLayer};
use protocol::{ParamsSnapshot, SnapshotLayer, wire};

/// A snapshot does not describe a network this build can run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SnapshotError {
    /// A layer's parts are inconsistent.
    #[error("params snapshot layer {layer}: {message}")]
    Layer {
        /// Layer index.
        layer: usize,
        /// What nn refused.
        message: String,
    },
    /// The layers do not chain into a network.
    #[error("params snapshot: {0}")]
    Network(String),
    /// The network does not fit the head or the action box.
    #[error(transparent)]
    Shape(#[from] PolicyShapeError),
}

/// The wire head of an agent head.
pub fn wire_head(head: Head) -> wire::Head {
    match head {
        Head::Gaussian => wire::Head::TanhGaussian,
        Head::Deterministic { .. } => wire::Head::DeterministicTanh,
    }
}

/// The snapshot of an actor network.
pub fn snapshot_of(net: &Mlp<f32>, head: Head, policy_version: u64, low: &[f64], high: &[f64]) -> ParamsSnapshot {
    let layers = net
        .layers()
        .iter()
        .map(|layer| match layer {
            Layer::Dense(l) => SnapshotLayer::Dense {
                n_in: l.n_in() as u32,
                n_out: l.n_out() as u32,
                weights: l.weights().as_slice().to_vec(),
                bias: l.bias().as_slice().to_vec(),
            },
            Layer::Sparse(l) => SnapshotLayer::Sparse {
                n_in: l.n_in() as u32,
                n_out: l.n_out() as u32,
                row_ptr: l.row_offsets().iter().map(|&r| r as u32).collect(),
                cols: l.col_indices().to_vec(),
                values: l.values().to_vec(),
                bias: l.bias().as_slice().to_vec(),
            },
        })
        .collect();
    ParamsSnapshot {
        policy_version,
        head: wire_head(head),
        obs_dim: net.n_in() as u32,
        action_dim: low.len() as u32,
        action_scale: low.iter().zip(high).map(|(l, h)| ((h - l) / 2.0) as f32).collect(),
        action_offset: low.iter().zip(high).map(|(l, h)| ((h + l) / 2.0) as f32).collect(),
        layers,
    }
}

/// The 32-bit words the params of a network planned as `plan` take on the wire
/// ([`ParamsSnapshot::encoded_len`]), known before the network exists (to size shared memory).
pub fn encoded_words(plan: &nn::MlpSpec) -> usize {
    plan.layers()
        .iter()
        .map(|layer| match layer.connectivity {
            nn::Connectivity::Dense => layer.n_in * layer.n_out + layer.n_out,
            // Row offsets, then column and value of every connection, then the bias.
            nn::Connectivity::Sparse { connections } => (layer.n_out + 1) + 2 * connections + layer.n_out,
        })
        .sum()
}

/// The actor network of a snapshot.
pub fn network_of(snapshot: &ParamsSnapshot) -> Result<Mlp<f32>, SnapshotError> {
    let layers = snapshot
        .layers
        .iter()
        .enumerate()
        .map(|(k, layer)| {
            let refused = |e: &dyn std::fmt::Display| SnapshotError::Layer { layer: k, message: e.to_string() };
            match layer {
                SnapshotLayer::Dense { n_in, n_out, weights, bias } => {
                    let weights = DMatrix::from_column_slice(*n_out as usize, *n_in as usize, weights);
                    DenseLayer::from_parts(weights, DVector::from_column_slice(bias))
                        .map(Layer::Dense)
                        .map_err(|e| refused(&e))
                }
                SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias } => SparseLayer::from_parts(
                    *n_in as usize,
                    *n_out as usize,
                    row_ptr.iter().map(|&r| r as usize).collect(),
                    cols.clone(),
                    values.clone(),
                    DVector::from_column_slice(bias),
                )
                .map(Layer::Sparse)
                .map_err(|e| refused(&e)),
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    Mlp::from_layers(layers).map_err(|e| SnapshotError::Network(e.to_string()))
}

/// A policy acting with a snapshot's params; `exploration_noise` is TD3's
/// (from the run configuration) and unused for SAC.
pub fn policy_of(
    snapshot: &ParamsSnapshot,
    exploration_noise: f64,
    low: &[f64],
    high: &[f64],
) -> Result<Policy, SnapshotError> {
    let head = match snapshot.head {
        wire::Head::TanhGaussian => Head::Gaussian,
        wire::Head::DeterministicTanh => Head::Deterministic { exploration_noise },
    };
    Ok(Policy::new(network_of(snapshot)?, head, low, high)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::naive_forward;
    use agents::{Agent, AgentConfig};
    use rand::SeedableRng;
    use rand::rngs::Xoshiro256PlusPlus;

    #[test]
    fn the_planned_size_is_the_encoded_size() {
        for name in ["SAC", "ANF-SAC", "TD3", "DS-TD3", "Sparser-ANF-SAC"] {
            let config = AgentConfig::paper(name.parse().unwrap());
            for (obs, actions) in [(170, 6), (3760, 17)] {
                let (low, high) = (vec![-1.0; actions], vec![1.0; actions]);
                let agent = Agent::<f32>::new(config.clone(), obs, &low, &high, 1).unwrap();
                let encoded = snapshot_of(agent.actor(), agent.head(), 0, &low, &high).encoded_len();
                let planned = encoded_words(&agents::actor_plan(&config, obs, actions).unwrap());
                assert_eq!(planned, encoded, "{name} with {obs} features");
            }
        }
    }

    #[test]
    fn a_snapshot_rebuilds_the_network_and_acts_alike() {
        for name in ["SAC", "ANF-SAC", "TD3", "ANF-TD3", "DS-SAC"] {
            let (low, high) = (vec![-0.4; 3], vec![0.4; 3]);
            let mut agent = Agent::<f32>::new(AgentConfig::paper(name.parse().unwrap()), 50, &low, &high, 4).unwrap();
            let snapshot = snapshot_of(agent.actor(), agent.head(), 7, &low, &high);
            snapshot.validate().unwrap();
            let words = {
                let mut w = vec![0u32; snapshot.encoded_len()];
                snapshot.encode_into(&mut w).unwrap();
                w
            };
            let decoded = ParamsSnapshot::decode(&snapshot.header().unwrap(), &words).unwrap();
            assert_eq!(decoded, snapshot, "{name}: wire round trip");
            let mut policy = policy_of(&decoded, 0.1, &low, &high).unwrap();
            let obs: Vec<f32> = (0..50).map(|i| (i as f32 * 0.3).cos()).collect();
            let (mut r1, mut r2) = (Xoshiro256PlusPlus::seed_from_u64(1), Xoshiro256PlusPlus::seed_from_u64(1));
            for _ in 0..3 {
                let ours = agent.act(&obs, Some(&mut r1)).unwrap();
                let theirs = policy.act(&obs, Some(&mut r2));
                assert_eq!(ours, theirs, "{name}: the actor acts exactly as the learner");
            }
            // An independent forward pass over the snapshot's arrays agrees up to summation order.
            let out = naive_forward(&decoded, &obs);
            assert_eq!(out.len(), agent.actor().n_out());
            let x = DMatrix::from_row_slice(1, 50, &obs);
            let mine = agent.actor().forward(&x, &mut agent.actor().workspace()).clone();
            for (a, b) in out.iter().zip(mine.iter()) {
                let b = f64::from(*b);
                assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()), "{name}: {a} vs {b}");
            }
        }
    }
}
