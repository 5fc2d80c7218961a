//! Saving and restoring a buffer's transitions. The noise source and the
//! sampling scratch are rebuilt from the config, not stored.

use super::{ReplayBuffer, Rows};
use crate::config::ReplayConfig;
use noise::{NoiseKey, NoiseSource};
use serde::{Deserialize, Serialize};

/// [`ReplayBuffer::restore`] refused the bytes.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RestoreError {
    /// The bytes do not decode (truncated, corrupt, or another format).
    #[error("replay contents are truncated or corrupt: {0}")]
    Decode(String),
    /// The bytes decode but are followed by more.
    #[error("replay contents have {0} trailing bytes")]
    Trailing(usize),
    /// The config itself is refused.
    #[error(transparent)]
    New(#[from] super::NewError),
    /// The ring position does not fit the capacity.
    #[error("replay contents hold {len} transitions, next slot {next}, for a capacity of {capacity}")]
    Position {
        /// Transitions stored.
        len: usize,
        /// Next slot written.
        next: usize,
        /// The config's capacity.
        capacity: usize,
    },
    /// A field's rows do not have the buffer's widths.
    #[error("replay contents: {0} rows have the wrong shape for this task and config")]
    Shape(&'static str),
    /// A stored value is NaN or infinite.
    #[error("replay contents: {0} holds a value that is not finite")]
    NotFinite(&'static str),
}

#[derive(Serialize)]
struct StoredRef<'a> {
    len: usize,
    next: usize,
    current_permutation: u32,
    obs: &'a Rows<f32>,
    next_obs: &'a Rows<f32>,
    keys: &'a Rows<NoiseKey>,
    actions: &'a Rows<f32>,
    rewards: &'a Rows<f32>,
    terminated: &'a Rows<bool>,
}

#[derive(Deserialize)]
struct Stored {
    len: usize,
    next: usize,
    current_permutation: u32,
    obs: Rows<f32>,
    next_obs: Rows<f32>,
    keys: Rows<NoiseKey>,
    actions: Rows<f32>,
    rewards: Rows<f32>,
    terminated: Rows<bool>,
}

impl ReplayBuffer {
    /// The stored transitions, ring position and current permutation.
    pub fn checkpoint(&self) -> Vec<u8> {
        let stored = StoredRef {
            len: self.len,
            next: self.next,
            current_permutation: self.current_permutation,
            obs: &self.obs,
            next_obs: &self.next_obs,
            keys: &self.keys,
            actions: &self.actions,
            rewards: &self.rewards,
            terminated: &self.terminated,
        };
        bincode::serde::encode_to_vec(stored, bincode::config::standard()).expect("replay contents always encode")
    }

    /// The buffer [`ReplayBuffer::new`] makes for these arguments, holding the
    /// contents of `bytes` from [`ReplayBuffer::checkpoint`]; it samples the
    /// same batches as the buffer that wrote them.
    pub fn restore(
        config: ReplayConfig,
        noise: NoiseSource,
        action_dim: usize,
        bytes: &[u8],
    ) -> Result<ReplayBuffer, RestoreError> {
        let mut buffer = ReplayBuffer::new(config, noise, action_dim)?;
        let (s, read): (Stored, usize) = bincode::serde::decode_from_slice(bytes, bincode::config::standard())
            .map_err(|e| RestoreError::Decode(e.to_string()))?;
        if read != bytes.len() {
            return Err(RestoreError::Trailing(bytes.len() - read));
        }
        let capacity = buffer.config.capacity;
        let full = s.len == capacity;
        if s.len > capacity || s.next >= capacity || (!full && s.next != s.len) {
            return Err(RestoreError::Position { len: s.len, next: s.next, capacity });
        }
        let shapes = [
            ("obs", s.obs.has_shape(&buffer.obs, s.len)),
            ("next_obs", s.next_obs.has_shape(&buffer.next_obs, s.len)),
            ("key", s.keys.has_shape(&buffer.keys, s.len)),
            ("action", s.actions.has_shape(&buffer.actions, s.len)),
            ("reward", s.rewards.has_shape(&buffer.rewards, s.len)),
            ("terminated", s.terminated.has_shape(&buffer.terminated, s.len)),
        ];
        if let Some((name, _)) = shapes.iter().find(|(_, ok)| !ok) {
            return Err(RestoreError::Shape(name));
        }
        for (name, rows) in [("obs", &s.obs), ("next_obs", &s.next_obs), ("action", &s.actions), ("reward", &s.rewards)]
        {
            if !rows.values().iter().all(|v| v.is_finite()) {
                return Err(RestoreError::NotFinite(name));
            }
        }
        (buffer.len, buffer.next, buffer.current_permutation) = (s.len, s.next, s.current_permutation);
        (buffer.obs, buffer.next_obs, buffer.keys) = (s.obs, s.next_obs, s.keys);
        (buffer.actions, buffer.rewards, buffer.terminated) = (s.actions, s.rewards, s.terminated);
        Ok(buffer)
    }
}
