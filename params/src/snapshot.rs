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
        action_scale: action_scale(low, high),
        action_offset: action_offset(low, high),
        layers,
    }
}

/// `action = offset + scale * tanh(...)` maps onto the box `low..high`: the scale of each
/// component.
pub fn action_scale(low: &[f64], high: &[f64]) -> Vec<f32> {
    low.iter().zip(high).map(|(l, h)| ((h - l) / 2.0) as f32).collect()
}

/// The offset of each component (see [`action_scale`]).
pub fn action_offset(low: &[f64], high: &[f64]) -> Vec<f32> {
    low.iter().zip(high).map(|(l, h)| ((h + l) / 2.0) as f32).collect()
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

/// Takes `snapshot` into `policy` in place when its network has the policy's structure (the
/// same head, layer shapes and, in sparse layers, the same connections): the weights are copied
/// and nothing is rebuilt or validated again. Between two topology updates every snapshot has
/// the structure of the one before, and rebuilding a network for each (fresh CSR arrays and
/// block starts) cost some 3% of a lockstep run at n_f 0.98. Returns false, leaving `policy` as
/// it was, when the structure differs: then [`policy_of`] builds a new one.
pub fn install(policy: &mut Policy, snapshot: &ParamsSnapshot) -> bool {
    let layers = policy.net().layers();
    let same = wire_head(policy.head()) == snapshot.head
        && layers.len() == snapshot.layers.len()
        && layers.iter().zip(&snapshot.layers).all(|(layer, wire)| same_structure(layer, wire));
    if !same {
        return false;
    }
    for (k, layer) in snapshot.layers.iter().enumerate() {
        let (weights, bias) = policy.layer_params_mut(k);
        let (new_weights, new_bias) = match layer {
            SnapshotLayer::Dense { weights, bias, .. } => (weights, bias),
            SnapshotLayer::Sparse { values, bias, .. } => (values, bias),
        };
        weights.copy_from_slice(new_weights);
        bias.copy_from_slice(new_bias);
    }
    true
}

/// Whether a snapshot layer has the shape (and a sparse one the connections) of `layer`, with
/// as many weights and biases.
fn same_structure(layer: &Layer<f32>, wire: &SnapshotLayer) -> bool {
    let dims = |n_in: u32, n_out: u32| layer.n_in() == n_in as usize && layer.n_out() == n_out as usize;
    match (layer, wire) {
        (Layer::Dense(l), SnapshotLayer::Dense { n_in, n_out, weights, bias }) => {
            dims(*n_in, *n_out) && weights.len() == l.weights().len() && bias.len() == l.n_out()
        }
        (Layer::Sparse(l), SnapshotLayer::Sparse { n_in, n_out, row_ptr, cols, values, bias }) => {
            dims(*n_in, *n_out)
                && l.col_indices() == cols.as_slice()
                && values.len() == cols.len()
                && bias.len() == l.n_out()
                && row_ptr.len() == l.row_offsets().len()
                && row_ptr.iter().zip(l.row_offsets()).all(|(&wire, &ours)| wire as usize == ours)
        }
        _ => false,
    }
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

    /// Actions of `policy` on a few observations, exploring with a fixed stream.
    fn actions(policy: &mut Policy) -> Vec<Vec<f64>> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        (0..4)
            .map(|k| {
                let obs: Vec<f32> = (0..50).map(|i| ((i + 7 * k) as f32 * 0.3).sin()).collect();
                policy.act(&obs, Some(&mut rng))
            })
            .collect()
    }

    #[test]
    fn params_of_the_same_structure_go_in_place_and_others_are_refused() {
        let (low, high) = (vec![-0.4; 3], vec![0.4; 3]);
        for name in ["SAC", "ANF-SAC", "TD3", "ANF-TD3"] {
            let agent = Agent::<f32>::new(AgentConfig::paper(name.parse().unwrap()), 50, &low, &high, 4).unwrap();
            let first = snapshot_of(agent.actor(), agent.head(), 1, &low, &high);
            // New weights on the same connections, as after updates without a topology update.
            let mut second = first.clone();
            second.policy_version = 2;
            for layer in &mut second.layers {
                let (SnapshotLayer::Dense { weights: w, bias, .. } | SnapshotLayer::Sparse { values: w, bias, .. }) =
                    layer;
                w.iter_mut().for_each(|v| *v = *v * 0.5 + 0.01);
                bias.iter_mut().for_each(|b| *b += 0.1);
            }
            let mut policy = policy_of(&first, 0.1, &low, &high).unwrap();
            let before = actions(&mut policy);
            assert!(install(&mut policy, &second), "{name}: same structure");
            let rebuilt = actions(&mut policy_of(&second, 0.1, &low, &high).unwrap());
            assert_eq!(actions(&mut policy), rebuilt, "{name}: acts exactly as a policy built from the snapshot");
            assert_ne!(rebuilt, before, "{name}: the new weights change the actions");

            // A connection moved (as a topology update moves them): refused, the policy unchanged.
            let mut moved = second.clone();
            let mut changed = false;
            for layer in &mut moved.layers {
                if let SnapshotLayer::Sparse { n_in, row_ptr, cols, .. } = layer {
                    let row = &mut cols[row_ptr[0] as usize..row_ptr[1] as usize];
                    let last = row.last_mut().expect("row 0 has a connection");
                    if *last + 1 < *n_in {
                        *last += 1;
                        changed = true;
                    }
                }
            }
            if let Some(SnapshotLayer::Dense { n_in, n_out, weights, .. }) =
                moved.layers.first_mut().filter(|_| !changed)
            {
                // Dense networks: one input fewer is another structure.
                *n_in -= 1;
                weights.truncate((*n_in * *n_out) as usize);
            }
            assert!(!install(&mut policy, &moved), "{name}: other structure");
            assert_eq!(actions(&mut policy), rebuilt, "{name}: left as it was");
        }
        // The other algorithm's head (and output width) is refused too.
        let sac = Agent::<f32>::new(AgentConfig::paper("SAC".parse().unwrap()), 50, &low, &high, 4).unwrap();
        let td3 = Agent::<f32>::new(AgentConfig::paper("TD3".parse().unwrap()), 50, &low, &high, 4).unwrap();
        let mut policy = policy_of(&snapshot_of(td3.actor(), td3.head(), 1, &low, &high), 0.1, &low, &high).unwrap();
        assert!(!install(&mut policy, &snapshot_of(sac.actor(), sac.head(), 2, &low, &high)));
    }
}
