//! Network math for anf's learner: MLP layers on `nalgebra`, dense and truly sparse, ReLU, Adam
//! with L2 weight decay and moments only for existing connections, the SET topology update,
//! sparsity configurations (Dense, ANF, DS, Sparser) and parameter counting.
//!
//! Pure math: no IPC, no MuJoCo, no files. Work is split over rayon's pool in fixed halves, so
//! results do not depend on the thread count; [`compute::init`] starts that pool with every
//! thread's float mode set (flush subnormals), and every binary calls it first. Not here either:
//! the SAC/TD3 heads (tanh-Gaussian, deterministic), losses and training loop, which live in the
//! next crate up.
//!
//! # Conventions
//!
//! - A batch of activations is a `DMatrix<T>` of shape `(batch, features)`. nalgebra is
//!   column-major, so each feature's values over the batch are contiguous ("feature-major").
//! - A dense layer's weights are `(n_out, n_in)`, biases `(n_out)`; `y = x W^T + b`.
//! - A sparse layer stores only existing connections, by output neuron (CSR over outputs); see
//!   [`SparseLayer`] for why.
//! - Forward and backward write into caller-provided matrices and do not allocate (the sparse
//!   kernels' per-thread scratch grows once, to the largest layer seen); gradients are
//!   overwritten, not accumulated. The input gradient is computed only when asked, optionally for
//!   a sub-range of input columns, and can be computed without any weight gradient
//!   ([`Mlp::backward`] with `grads = None`).
//! - All randomness comes from a caller-supplied [`rand::Rng`], so seeded runs repeat exactly.
//! - Layers are generic over [`Float`] (`f32` for training, `f64` for gradient checks).
//!
//! # Typical use
//!
//! ```
//! use nn::{Adam, AdamConfig, Init, Mlp, MlpSpec, SparsityConfig};
//! use rand::{SeedableRng, rngs::StdRng};
//!
//! let mut rng = StdRng::seed_from_u64(7);
//! let spec = MlpSpec::new(&[170, 256, 256, 6], SparsityConfig::anf()).unwrap();
//! assert_eq!(spec.weight_count(), 75_776);
//! let mut net: Mlp<f32> = Mlp::new(&spec, Init::PytorchDefault, &mut rng).unwrap();
//! let mut target = net.clone();
//! let mut adam = Adam::new(AdamConfig::default(), &net).unwrap();
//! let (mut ws, mut grads) = (net.workspace(), net.new_grads());
//!
//! let x = nalgebra::DMatrix::<f32>::from_element(100, 170, 0.1);
//! let y = net.forward(&x, &mut ws).clone();
//! let grad_y = y; // gradient of 0.5 * ||y||^2
//! net.backward(&x, &mut ws, &grad_y, Some(&mut grads), None);
//! adam.step(&mut net, &grads).unwrap();
//! target.polyak_from(&net, 0.005).unwrap();
//!
//! // Every 1000 steps: SET on the sparse layers, then the optimizer and the target follow.
//! let updates = net.set_update(0.05, &mut rng).unwrap();
//! adam.apply_topology(&updates).unwrap();
//! target.adopt_topology(&net).unwrap();
//! ```

mod adam;
pub mod compute;
mod error;
mod init;
mod kernels;
mod layer;
mod mlp;
pub mod reference;
mod restore;
pub mod roofline;
mod scalar;
mod set;
mod simd;
mod sparse;
mod sparsity;

pub use adam::{Adam, AdamConfig, LayerMoments, Moments, SparseMoments};
pub use error::{AdamConfigError, LayerError, PolyakError, SetError, SpecError, StructureError};
pub use init::Init;
pub use layer::{DenseLayer, Layer, LayerGrads};
pub use mlp::{InputGrad, Mlp, MlpGrads, MlpTopologyUpdate, MlpWorkspace};
pub use restore::{RestoreError, relink_restored};
pub use scalar::Float;
pub use set::TopologyUpdate;
pub use sparse::{SparseLayer, TopologyId};
pub use sparsity::{
    ANF_INPUT_SPARSITY, Connectivity, DS_GLOBAL_SPARSITY, LayerSpec, MlpSpec, SparsityConfig, SparsityDistribution,
};
