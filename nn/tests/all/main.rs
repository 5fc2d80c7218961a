//! Integration tests of the `nn` crate, one module per concern. Randomised tests draw a fresh
//! seed each run and print it; rerun one with `NN_TEST_SEED=<seed>`.

mod adam;
mod common;
mod gradcheck;
mod init;
mod mlp;
mod params;
mod polyak;
mod properties;
mod set;
mod sparse_vs_reference;
