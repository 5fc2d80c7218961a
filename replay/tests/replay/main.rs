//! The replay buffer through its public API, one module per concern.

mod buffer;
mod checkpoint;
mod common;
mod no_alloc;
