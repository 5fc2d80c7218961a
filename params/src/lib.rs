//! Params between the learner and its actors, above the wire: an actor
//! network turned into a [`ParamsSnapshot`] and back into the same network
//! acting through [`agents::Policy`] ([`snapshot_of`], [`policy_of`]), and
//! policy files (a snapshot on disk, one per evaluation point).
//!
//! The learner produces params and actors consume them; both depend on this
//! crate, neither on the other. Not here: the wire encoding and channels
//! (`protocol`), learning (`agents`).

pub mod policy_file;
mod snapshot;

pub use policy_file::{PolicyFileError, load_policy, policies_dir, policy_path, save_policy};
pub use protocol::ParamsSnapshot;
pub use snapshot::{
    SnapshotError, action_offset, action_scale, encoded_words, install, network_of, policy_of, snapshot_of, wire_head,
};

#[cfg(test)]
mod reference;
