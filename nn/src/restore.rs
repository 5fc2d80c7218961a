//! Checks that deserialized networks and optimizers belong together, and gives them fresh
//! topology ids so they can never be confused with connection sets of this process.

use thiserror::Error;

use crate::Float;
use crate::adam::Adam;
use crate::error::{AdamConfigError, StructureError};
use crate::layer::Layer;
use crate::mlp::Mlp;
use crate::sparse::TopologyId;

/// Restored networks do not belong together.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RestoreError {
    /// A network, its target or its optimizer differ in structure or connection set.
    #[error("{what}: {source}")]
    Structure {
        /// Which part ("target", "moments").
        what: &'static str,
        /// The difference.
        source: StructureError,
    },
    /// The optimizer's hyperparameters are out of range.
    #[error("optimizer settings: {0}")]
    AdamConfig(#[from] AdamConfigError),
    /// A parameter or moment is NaN or infinite.
    #[error("{what}: layer {layer} holds a value that is not finite")]
    NotFinite {
        /// Which part ("network", "target", "moments").
        what: &'static str,
        /// The layer.
        layer: usize,
    },
}

fn finite<T: Float>(what: &'static str, layer: usize, values: &[T]) -> Result<(), RestoreError> {
    if values.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(RestoreError::NotFinite { what, layer }) }
}

fn finite_net<T: Float>(what: &'static str, net: &Mlp<T>) -> Result<(), RestoreError> {
    for (k, l) in net.layers().iter().enumerate() {
        finite(what, k, l.weights_flat())?;
        finite(what, k, l.bias().as_slice())?;
    }
    Ok(())
}

/// Checks a restored `online` network, its `adam` and its `targets` (finite values, moments
/// aligned with the connection sets, targets with online's structure and connection set), then
/// gives every sparse layer of all of them one fresh [`TopologyId`] per layer.
pub fn relink_restored<T: Float>(
    online: &mut Mlp<T>,
    adam: &mut Adam<T>,
    targets: &mut [&mut Mlp<T>],
) -> Result<(), RestoreError> {
    finite_net("network", online)?;
    adam.config().validate()?;
    let structure = |what, source| RestoreError::Structure { what, source };
    adam.check_aligned(online).map_err(|e| structure("moments", e))?;
    for k in 0..online.layers().len() {
        let m = adam.moments(k);
        for v in [&m.weights.m, &m.weights.v, &m.bias.m, &m.bias.v] {
            finite("moments", k, v)?;
        }
    }
    for target in targets.iter() {
        finite_net("target", target)?;
        same_connections(online, target).map_err(|e| structure("target", e))?;
    }
    for k in 0..online.layers().len() {
        if online.layers()[k].as_sparse().is_none() {
            continue;
        }
        let id = TopologyId::fresh();
        for net in std::iter::once(&mut *online).chain(targets.iter_mut().map(|t| &mut **t)) {
            net.layer_mut(k).as_sparse_mut().expect("checked above").topology = id;
        }
        adam.set_topology(k, id);
    }
    Ok(())
}

/// `target` has `online`'s layers, widths and sparse connection sets (ids and positions).
fn same_connections<T: Float>(online: &Mlp<T>, target: &Mlp<T>) -> Result<(), StructureError> {
    let (a, b) = (online.layers(), target.layers());
    if a.len() != b.len() {
        return Err(StructureError::LayerCount { expected: a.len(), found: b.len() });
    }
    for (layer, (a, b)) in a.iter().zip(b).enumerate() {
        match (a, b) {
            (Layer::Dense(a), Layer::Dense(b)) if a.weights().shape() == b.weights().shape() => {}
            (Layer::Sparse(a), Layer::Sparse(b)) => {
                if (a.n_in(), a.n_out()) != (b.n_in(), b.n_out()) {
                    return Err(StructureError::Shape { layer });
                }
                let same = a.topology_id() == b.topology_id()
                    && a.row_offsets() == b.row_offsets()
                    && a.col_indices() == b.col_indices();
                if !same {
                    return Err(StructureError::Topology { layer });
                }
            }
            (Layer::Dense(_), Layer::Dense(_)) => return Err(StructureError::Shape { layer }),
            _ => return Err(StructureError::Kind { layer }),
        }
    }
    Ok(())
}
