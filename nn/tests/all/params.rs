//! Sparsity configurations and the paper's actor parameter counts (existing weights only).

use nn::{Connectivity, Init, Mlp, MlpSpec, SparsityConfig, SparsityDistribution, SpecError};
use rand::SeedableRng;
use rand::rngs::StdRng;

/// TD3 actor widths: input d_ene, two hidden layers of 256, output act_dim.
fn actor(input: usize, act: usize) -> [usize; 4] {
    [input, 256, 256, act]
}

fn count(widths: &[usize], sparsity: SparsityConfig) -> usize {
    let spec = MlpSpec::new(widths, sparsity).expect("valid spec");
    // The built network agrees with its plan.
    let net: Mlp<f32> = Mlp::new(&spec, Init::PytorchDefault, &mut StdRng::seed_from_u64(1)).expect("valid net");
    assert_eq!(net.weight_count(), spec.weight_count());
    spec.weight_count()
}

fn sparser(s: f64) -> SparsityConfig {
    SparsityConfig::Sparser { global_sparsity: s, distribution: SparsityDistribution::Uniform }
}

#[test]
fn halfcheetah_nf_09() {
    let w = actor(170, 6);
    assert_eq!(count(&w, SparsityConfig::Dense), 110_592);
    assert_eq!(count(&w, SparsityConfig::anf()), 75_776);
    assert_eq!(count(&w, sparser(0.8)), 22_118);
    assert_eq!(count(&w, sparser(0.95)), 5_529);
}

#[test]
fn walker2d_nf_09() {
    let w = actor(170, 6);
    assert_eq!(count(&w, SparsityConfig::Dense), 110_592);
    assert_eq!(count(&w, SparsityConfig::anf()), 75_776);
    assert_eq!(count(&w, sparser(0.8)), 22_118);
    assert_eq!(count(&w, sparser(0.95)), 5_529);
}

#[test]
fn hopper_nf_09() {
    let w = actor(110, 3);
    assert_eq!(count(&w, SparsityConfig::Dense), 94_464);
    assert_eq!(count(&w, SparsityConfig::anf()), 71_936);
    assert_eq!(count(&w, sparser(0.8)), 18_892);
    assert_eq!(count(&w, sparser(0.95)), 4_723);
}

#[test]
fn humanoid_nf_09() {
    let w = actor(3760, 17);
    assert_eq!(count(&w, SparsityConfig::Dense), 1_032_448);
    assert_eq!(count(&w, SparsityConfig::anf()), 262_400);
    assert_eq!(count(&w, sparser(0.8)), 206_489);
    assert_eq!(count(&w, sparser(0.95)), 51_622);
}

/// The Sparser allocation: output dense, input and hidden layers at one common density with
/// per-layer rounding, summing to floor((1 - s) * dense total).
#[test]
fn sparser_layers_share_a_density() {
    let spec = MlpSpec::new(&actor(170, 6), sparser(0.8)).expect("valid spec");
    let l = spec.layers();
    assert_eq!(l[2].connectivity, Connectivity::Dense);
    assert_eq!(l[0].connectivity, Connectivity::Sparse { connections: 8_213 });
    assert_eq!(l[1].connectivity, Connectivity::Sparse { connections: 12_369 });
    assert!((l[0].sparsity() - l[1].sparsity()).abs() < 1e-4);
}

/// DS: every layer but the output sparse, the whole network 50% sparse.
#[test]
fn ds_is_half_sparse() {
    for (input, act) in [(170, 6), (110, 3), (3760, 17), (17, 6)] {
        let spec = MlpSpec::new(&actor(input, act), SparsityConfig::Ds { distribution: SparsityDistribution::Uniform })
            .expect("valid spec");
        assert_eq!(spec.weight_count(), spec.dense_weight_count() / 2);
        assert_eq!(spec.layers()[2].connectivity, Connectivity::Dense);
        assert!((spec.layers()[0].sparsity() - spec.layers()[1].sparsity()).abs() < 1e-4);
        assert!(matches!(spec.layers()[0].connectivity, Connectivity::Sparse { .. }));
    }
}

/// Erdős–Rényi: connections in proportion to n_in + n_out (HalfCheetah n_f 0.9, TD3 actor:
/// budget 55,296 - 1,536 dense = 53,760 split 426 : 512, by hand 24,415.52 and 29,344.48 ->
/// 24,416 and 29,344), and a layer whose share exceeds its size is dense.
#[test]
fn erdos_renyi_splits_by_fan_and_promotes_full_layers() {
    let er = SparsityConfig::Ds { distribution: SparsityDistribution::ErdosRenyi };
    let spec = MlpSpec::new(&actor(170, 6), er).expect("valid spec");
    let l = spec.layers();
    assert_eq!(l[0].connectivity, Connectivity::Sparse { connections: 24_416 });
    assert_eq!(l[1].connectivity, Connectivity::Sparse { connections: 29_344 });
    assert_eq!(l[2].connectivity, Connectivity::Dense);
    assert!(l[0].sparsity() < l[1].sparsity(), "the smaller layer is denser");
    // 4 inputs: the input layer's share (32,512 * 260 / 772) exceeds its 1,024 positions, so
    // it is dense and the hidden layer takes the rest: 34,048 - 1,024 - 1,536 = 31,488.
    let spec = MlpSpec::new(&actor(4, 6), er).expect("valid spec");
    let l = spec.layers();
    assert_eq!(l[0].connectivity, Connectivity::Dense);
    assert_eq!(l[1].connectivity, Connectivity::Sparse { connections: 31_488 });
    assert_eq!(spec.weight_count(), spec.dense_weight_count() / 2);
}

/// Critic widths (concat(obs, action) -> 256 -> 256 -> 1) and the SAC actor head (2 * act_dim).
#[test]
fn critic_and_sac_actor_shapes() {
    let critic = MlpSpec::new(&[170 + 6, 256, 256, 1], SparsityConfig::anf()).expect("valid");
    assert_eq!(critic.weight_count(), (176.0f64 * 256.0 * 0.2).round() as usize + 65_536 + 256);
    let sac = MlpSpec::new(&[170, 256, 256, 12], SparsityConfig::anf()).expect("valid");
    assert_eq!(sac.weight_count(), 8_704 + 65_536 + 3_072);
}

#[test]
fn invalid_configurations_are_errors() {
    // SAC on HalfCheetah at 98% global sparsity: the dense output layer alone is too big.
    assert!(matches!(MlpSpec::new(&[170, 256, 256, 12], sparser(0.98)), Err(SpecError::Unreachable { .. })));
    assert!(MlpSpec::new(&[170, 256, 256, 12], sparser(0.97)).is_ok());
    for s in [-0.1, 1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(MlpSpec::new(&actor(170, 6), sparser(s)), Err(SpecError::InvalidSparsity { .. })));
        assert!(matches!(
            MlpSpec::new(&actor(170, 6), SparsityConfig::Anf { input_sparsity: s }),
            Err(SpecError::InvalidSparsity { .. })
        ));
    }
    assert_eq!(
        MlpSpec::new(&[5, 3], SparsityConfig::Ds { distribution: SparsityDistribution::Uniform }),
        Err(SpecError::NoSparseLayer)
    );
    assert_eq!(MlpSpec::new(&[5], SparsityConfig::Dense), Err(SpecError::TooFewWidths { found: 1 }));
    assert_eq!(MlpSpec::new(&[5, 0, 2], SparsityConfig::Dense), Err(SpecError::ZeroWidth { index: 1 }));
    // ANF on a single layer sparsifies that layer.
    let one = MlpSpec::new(&[10, 4], SparsityConfig::anf()).expect("valid");
    assert_eq!(one.weight_count(), 8);
}
