//! Polyak averaging of target networks and topology adoption.

use nn::{Init, Mlp, MlpSpec, PolyakError, SparsityConfig, SparsityDistribution, StructureError};

use crate::common::rng;

#[test]
fn polyak_dense_and_sparse() {
    let (seed, mut rng) = rng("polyak_dense_and_sparse");
    let spec = MlpSpec::new(&[30, 16, 4], SparsityConfig::Anf { input_sparsity: 0.6 }).expect("valid");
    let online: Mlp<f64> = Mlp::new(&spec, Init::PytorchDefault, &mut rng).expect("valid");
    let mut target = online.clone();
    // Make the target differ: a different draw with the same topology.
    let other: Mlp<f64> = Mlp::new(&spec, Init::PytorchDefault, &mut rng).expect("valid");
    for k in 0..2 {
        let (w, b) = target.layer_mut(k).params_mut();
        let src = &other.layers()[k];
        let n = w.len().min(src.weights_flat().len());
        w[..n].copy_from_slice(&src.weights_flat()[..n]);
        b.copy_from_slice(src.bias().as_slice());
    }
    let before = target.clone();
    let tau = 0.005;
    target.polyak_from(&online, tau).expect("same structure");
    for k in 0..2 {
        let (t, o, b) = (&target.layers()[k], &online.layers()[k], &before.layers()[k]);
        for ((&t, &o), &b) in t.weights_flat().iter().zip(o.weights_flat()).zip(b.weights_flat()) {
            assert!((t - (tau * o + (1.0 - tau) * b)).abs() < 1e-15, "seed {seed}: layer {k}");
        }
        for ((&t, &o), &b) in t.bias().iter().zip(o.bias().iter()).zip(b.bias().iter()) {
            assert!((t - (tau * o + (1.0 - tau) * b)).abs() < 1e-15, "seed {seed}: bias {k}");
        }
    }
    assert_eq!(target.polyak_from(&online, 1.5), Err(PolyakError::InvalidTau { value: 1.5 }));
}

#[test]
fn target_adopts_online_topology() {
    let (seed, mut rng) = rng("target_adopts_online_topology");
    let spec = MlpSpec::new(&[40, 12, 12, 3], SparsityConfig::Ds { distribution: SparsityDistribution::Uniform })
        .expect("valid");
    let mut online: Mlp<f32> = Mlp::new(&spec, Init::XavierUniform, &mut rng).expect("valid");
    let mut target = online.clone();
    target.polyak_from(&online, 0.5).expect("same topology");
    online.set_update(0.3, &mut rng).expect("valid drop fraction");
    assert_eq!(
        target.polyak_from(&online, 0.5),
        Err(PolyakError::Structure(StructureError::Topology { layer: 0 })),
        "seed {seed}: a stale target topology is refused"
    );
    let old_target = target.clone();
    target.adopt_topology(&online).expect("same shapes");
    for k in 0..2 {
        let (t, o, old) = (
            target.layers()[k].as_sparse().expect("sparse"),
            online.layers()[k].as_sparse().expect("sparse"),
            old_target.layers()[k].as_sparse().expect("sparse"),
        );
        assert_eq!(t.topology_id(), o.topology_id());
        assert_eq!(t.col_indices(), o.col_indices(), "seed {seed}: layer {k} positions");
        for j in 0..t.n_out() {
            let (cols, vals) = t.row(j);
            for (&i, &v) in cols.iter().zip(vals) {
                let expected = old.weight(j, i as usize).unwrap_or(0.0);
                assert_eq!(v, expected, "seed {seed}: layer {k} ({j}, {i})");
            }
        }
        assert_eq!(t.bias(), old.bias());
    }
    target.polyak_from(&online, 0.5).expect("topology adopted");
    // Adopting an unchanged topology is a no-op.
    let snapshot = target.clone();
    target.adopt_topology(&online).expect("same shapes");
    assert_eq!(target.layers()[0].weights_flat(), snapshot.layers()[0].weights_flat());
    let other = Mlp::<f32>::new(
        &MlpSpec::new(&[40, 12, 3], SparsityConfig::Ds { distribution: SparsityDistribution::Uniform }).expect("valid"),
        Init::XavierUniform,
        &mut rng,
    )
    .expect("valid");
    assert_eq!(target.adopt_topology(&other), Err(StructureError::LayerCount { expected: 2, found: 3 }));
}
