//! The records this transport adds to `protocol`'s: a batch of transitions with the place of
//! its first one in its actor's stream, the learner's acknowledgement, and the learner's hello
//! (its env spec and run id, which every remote process checks before it joins).

use bytemuck::{Pod, Zeroable};
use protocol::wire::{EnvSpecWire, PROTOCOL_VERSION, PayloadError, Record, TransitionHeader, check_version};
use protocol::{RunId, TransitionDims};

/// Leads a batch of transitions of one actor generation: `count` transitions follow, each a
/// [`TransitionHeader`] and its `f32` payload, with consecutive env steps from
/// `first_env_step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct BatchHeader {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// The sending actor.
    pub actor_id: u32,
    /// Its generation (restarts so far).
    pub generation: u32,
    /// Transitions in the batch.
    pub count: u32,
    /// The env step of the first transition.
    pub first_env_step: u64,
    /// The env step this generation started at: the learner expects it first.
    pub generation_start: u64,
}

impl Record for BatchHeader {
    const TYPE_NAME: &'static str = "anf::zenoh::BatchHeader";
}

/// The learner's acknowledgement of one actor generation: every transition below
/// `next_env_step` is in (newest wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct Ack {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// The actor.
    pub actor_id: u32,
    /// Its generation.
    pub generation: u32,
    /// Padding, always written as zero.
    pub reserved: u32,
    /// The next env step the learner takes from this generation.
    pub next_env_step: u64,
}

impl Record for Ack {
    const TYPE_NAME: &'static str = "anf::zenoh::Ack";
}

/// Bytes of the NUL-padded run id in a [`Hello`].
pub const RUN_ID_LEN: usize = 32;

/// What the learner answers a process that joins: its environment and its run. The layout is
/// frozen like [`EnvSpecWire`]'s, so that two versions meet here and name each other.
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct Hello {
    /// The learner's environment (its first field is the protocol version).
    pub spec: EnvSpecWire,
    /// The run id, UTF-8, NUL-padded.
    pub run_id: [u8; RUN_ID_LEN],
}

impl Record for Hello {
    const TYPE_NAME: &'static str = "anf::zenoh::Hello";
}

impl Hello {
    /// The hello of `run_id` with `spec`.
    pub fn new(spec: EnvSpecWire, run_id: &RunId) -> Hello {
        let mut id = [0u8; RUN_ID_LEN];
        id[..run_id.as_str().len()].copy_from_slice(run_id.as_str().as_bytes());
        Hello { spec, run_id: id }
    }

    /// The run id it names (lossy: a corrupt one shows as such in messages).
    pub fn run_id(&self) -> String {
        let end = self.run_id.iter().position(|&b| b == 0).unwrap_or(RUN_ID_LEN);
        String::from_utf8_lossy(&self.run_id[..end]).into_owned()
    }
}

/// A record's bytes.
pub fn bytes_of<T: Record>(record: &T) -> &[u8] {
    bytemuck::bytes_of(record)
}

/// A record read from the start of `bytes` (any alignment); `None` if too short.
pub fn read<T: Record>(bytes: &[u8]) -> Option<T> {
    bytes.get(..size_of::<T>()).map(bytemuck::pod_read_unaligned)
}

/// Bytes of one transition in a batch.
pub fn transition_len(dims: TransitionDims) -> usize {
    size_of::<TransitionHeader>() + 4 * dims.slice_len()
}

/// A batch header from its bytes, checked: version and the claimed count against the bytes
/// that follow.
pub fn batch_header(bytes: &[u8], dims: TransitionDims) -> Result<BatchHeader, BatchError> {
    let header: BatchHeader = read(bytes).ok_or(BatchError::Short { found: bytes.len() })?;
    check_version("transition batch", header.protocol_version)?;
    let expected = size_of::<BatchHeader>() as u64 + u64::from(header.count) * transition_len(dims) as u64;
    if header.count == 0 || expected != bytes.len() as u64 {
        return Err(BatchError::Length { count: header.count, found: bytes.len(), expected });
    }
    Ok(header)
}

/// A received batch that cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BatchError {
    /// Shorter than its header.
    #[error("a transition batch of {found} bytes is shorter than its header")]
    Short {
        /// Bytes received.
        found: usize,
    },
    /// Another version or a bad code.
    #[error(transparent)]
    Payload(#[from] PayloadError),
    /// Its length does not fit its count.
    #[error("a transition batch claims {count} transitions in {found} bytes; that count takes {expected}")]
    Length {
        /// Transitions claimed.
        count: u32,
        /// Bytes received.
        found: usize,
        /// Bytes that count takes.
        expected: u64,
    },
}

/// An acknowledgement of `next_env_step` for one actor generation.
pub fn ack(actor_id: u32, generation: u32, next_env_step: u64) -> Ack {
    Ack { protocol_version: PROTOCOL_VERSION, actor_id, generation, reserved: 0, next_env_step }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_no_hidden_padding_and_read_back() {
        assert_eq!(size_of::<BatchHeader>(), 32);
        assert_eq!(size_of::<Ack>(), 24);
        assert_eq!(size_of::<Hello>(), size_of::<EnvSpecWire>() + RUN_ID_LEN);
        let a = ack(3, 2, 77);
        let mut bytes = vec![0u8];
        bytes.extend_from_slice(bytes_of(&a));
        assert_eq!(read::<Ack>(&bytes[1..]), Some(a), "unaligned bytes read back");
        assert_eq!(read::<Ack>(&bytes[..5]), None);
        let run = RunId::new("r0123456789abcdef").unwrap();
        assert_eq!(Hello::new(EnvSpecWire::default(), &run).run_id(), "r0123456789abcdef");
    }

    #[test]
    fn a_batch_must_hold_exactly_its_count() {
        let dims = TransitionDims { original_dim: 2, action_dim: 1 };
        let header = BatchHeader { protocol_version: PROTOCOL_VERSION, count: 2, ..Default::default() };
        let mut bytes = bytes_of(&header).to_vec();
        bytes.resize(size_of::<BatchHeader>() + 2 * transition_len(dims), 0);
        assert_eq!(batch_header(&bytes, dims), Ok(header));
        bytes.pop();
        assert!(matches!(batch_header(&bytes, dims), Err(BatchError::Length { count: 2, .. })));
        assert!(matches!(batch_header(&bytes[..4], dims), Err(BatchError::Short { found: 4 })));
        let other = BatchHeader { protocol_version: PROTOCOL_VERSION + 1, ..header };
        let mut bytes = bytes_of(&other).to_vec();
        bytes.resize(size_of::<BatchHeader>() + 2 * transition_len(dims), 0);
        let message = batch_header(&bytes, dims).unwrap_err().to_string();
        assert!(message.contains(&format!("version {PROTOCOL_VERSION}")), "{message}");
    }
}
