//! Transitions: what an actor sends for every env step, and the checks the
//! learner applies before trusting one.

use crate::wire::{PROTOCOL_VERSION, TransitionHeader, WireNoiseKey};

/// The shape of every transition of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TransitionDims {
    /// Original (noise-free) feature count `d_og` of obs and next_obs.
    pub original_dim: u32,
    /// Action dimension.
    pub action_dim: u32,
}

impl TransitionDims {
    /// Number of `f32` values in a transition's payload slice.
    pub const fn slice_len(self) -> usize {
        2 * self.original_dim as usize + self.action_dim as usize
    }
}

/// One env step as an actor hands it to [`crate::TransitionPublisher::send`].
/// Actor id and generation come from the publisher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    /// The actor's own env-step counter.
    pub env_step: u64,
    /// Version of the params that chose `action`.
    pub policy_version: u64,
    /// Noise of obs.
    pub obs_key: WireNoiseKey,
    /// Noise of next_obs.
    pub next_obs_key: WireNoiseKey,
    /// Reward of the step.
    pub reward: f32,
    /// Unhealthy end of episode (bootstrap with 0).
    pub terminated: bool,
    /// Time-limit end of episode (bootstrap with Q(next_obs)).
    pub truncated: bool,
    /// Original features of obs.
    pub obs: &'a [f32],
    /// Original features of next_obs.
    pub next_obs: &'a [f32],
    /// The action taken.
    pub action: &'a [f32],
}

impl Transition<'_> {
    /// The header a transport sends for this transition, checked as the learner will check it
    /// (part lengths against `dims`, the actor id against `max_actors`, finite values).
    pub fn header(
        &self,
        actor_id: u32,
        actor_generation: u32,
        dims: TransitionDims,
        max_actors: u32,
    ) -> Result<TransitionHeader, TransitionError> {
        header_for(self, actor_id, actor_generation, dims, max_actors)
    }

    /// The payload as it travels: obs, then next_obs, then action.
    pub fn payload(&self) -> impl Iterator<Item = f32> + '_ {
        self.obs.iter().chain(self.next_obs).chain(self.action).copied()
    }
}

/// Why a transition was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransitionError {
    /// The sender speaks another protocol version.
    #[error(
        "transition from protocol version {theirs}, this process speaks version {ours}; \
         rebuild every binary of the run from one commit"
    )]
    ProtocolVersion {
        /// [`PROTOCOL_VERSION`] of this process.
        ours: u32,
        /// The version in the header.
        theirs: u32,
    },
    /// The header's dims are not the run's.
    #[error(
        "transition dims are original_dim {found_original}, action_dim {found_action} but the run has \
         {expected_original}, {expected_action}; the actor runs another task configuration"
    )]
    Dims {
        /// Run's original_dim.
        expected_original: u32,
        /// Run's action_dim.
        expected_action: u32,
        /// Header's original_dim.
        found_original: u32,
        /// Header's action_dim.
        found_action: u32,
    },
    /// The payload slice does not match the header dims.
    #[error(
        "transition payload has {found} values but its header dims need {expected} (2 * original_dim + action_dim)"
    )]
    SliceLength {
        /// Values the header implies.
        expected: usize,
        /// Values present.
        found: usize,
    },
    /// A part handed to the publisher does not match the run's dims.
    #[error("transition {field} has {found} values but the run's dims need {expected}")]
    PartLength {
        /// `obs`, `next_obs` or `action`.
        field: &'static str,
        /// Values required.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A reward, observation or action value is NaN or infinite.
    #[error("transition {field}[{index}] is not finite")]
    NonFinite {
        /// `reward`, `obs`, `next_obs` or `action`.
        field: &'static str,
        /// Index within the field (0 for the reward).
        index: usize,
    },
    /// The actor id is outside `0..max_actors`.
    #[error("transition from actor {actor_id} but the run has max_actors {max_actors}")]
    ActorId {
        /// Id in the header.
        actor_id: u32,
        /// The run's capacity.
        max_actors: u32,
    },
    /// A flag byte is neither 0 nor 1.
    #[error("transition {field} flag is {value}; it must be 0 or 1")]
    Flag {
        /// `terminated` or `truncated`.
        field: &'static str,
        /// Value found.
        value: u8,
    },
}

fn check_values(reward: f32, obs: &[f32], next_obs: &[f32], action: &[f32]) -> Result<(), TransitionError> {
    if !reward.is_finite() {
        return Err(TransitionError::NonFinite { field: "reward", index: 0 });
    }
    for (field, values) in [("obs", obs), ("next_obs", next_obs), ("action", action)] {
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(TransitionError::NonFinite { field, index });
        }
    }
    Ok(())
}

/// A transition in shared memory whose shape has been checked: typed access
/// to the header and the three parts of the payload.
#[derive(Debug, Clone, Copy)]
pub struct TransitionView<'a> {
    header: &'a TransitionHeader,
    data: &'a [f32],
}

impl<'a> TransitionView<'a> {
    /// Checks the protocol version and that `data` has exactly the length the
    /// header dims imply; nothing else (see [`Self::validate`]).
    pub fn new(header: &'a TransitionHeader, data: &'a [f32]) -> Result<Self, TransitionError> {
        if header.protocol_version != PROTOCOL_VERSION {
            return Err(TransitionError::ProtocolVersion { ours: PROTOCOL_VERSION, theirs: header.protocol_version });
        }
        let expected = TransitionDims { original_dim: header.original_dim, action_dim: header.action_dim }.slice_len();
        if data.len() != expected {
            return Err(TransitionError::SliceLength { expected, found: data.len() });
        }
        Ok(Self { header, data })
    }

    /// Full check before the learner trusts the transition: dims equal the
    /// run's, flags are 0/1, the actor id is in `0..max_actors`, and reward,
    /// obs, next_obs and action are finite.
    pub fn validate(&self, dims: TransitionDims, max_actors: u32) -> Result<(), TransitionError> {
        let h = self.header;
        if h.original_dim != dims.original_dim || h.action_dim != dims.action_dim {
            return Err(TransitionError::Dims {
                expected_original: dims.original_dim,
                expected_action: dims.action_dim,
                found_original: h.original_dim,
                found_action: h.action_dim,
            });
        }
        if h.actor_id >= max_actors {
            return Err(TransitionError::ActorId { actor_id: h.actor_id, max_actors });
        }
        for (field, value) in [("terminated", h.terminated), ("truncated", h.truncated)] {
            if value > 1 {
                return Err(TransitionError::Flag { field, value });
            }
        }
        check_values(h.reward, self.obs(), self.next_obs(), self.action())
    }

    /// The raw header.
    pub fn header(&self) -> &'a TransitionHeader {
        self.header
    }

    /// Sending actor.
    pub fn actor_id(&self) -> u32 {
        self.header.actor_id
    }

    /// Restart generation of the sending actor.
    pub fn actor_generation(&self) -> u32 {
        self.header.actor_generation
    }

    /// The actor's env-step counter.
    pub fn env_step(&self) -> u64 {
        self.header.env_step
    }

    /// Params version that chose the action.
    pub fn policy_version(&self) -> u64 {
        self.header.policy_version
    }

    /// Noise of obs.
    pub fn obs_key(&self) -> WireNoiseKey {
        self.header.obs_key
    }

    /// Noise of next_obs.
    pub fn next_obs_key(&self) -> WireNoiseKey {
        self.header.next_obs_key
    }

    /// Reward.
    pub fn reward(&self) -> f32 {
        self.header.reward
    }

    /// Unhealthy end of episode.
    pub fn terminated(&self) -> bool {
        self.header.terminated == 1
    }

    /// Time-limit end of episode.
    pub fn truncated(&self) -> bool {
        self.header.truncated == 1
    }

    /// Original features of obs.
    pub fn obs(&self) -> &'a [f32] {
        &self.data[..self.header.original_dim as usize]
    }

    /// Original features of next_obs.
    pub fn next_obs(&self) -> &'a [f32] {
        let d = self.header.original_dim as usize;
        &self.data[d..2 * d]
    }

    /// The action.
    pub fn action(&self) -> &'a [f32] {
        &self.data[2 * self.header.original_dim as usize..]
    }
}

/// A received transition that failed the checks; it has been dropped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejection {
    /// Actor id claimed by the header (unchecked).
    pub actor_id: u32,
    /// Why it was refused.
    pub error: TransitionError,
}

/// Builds the header of `t` and checks it as the learner will, so that an
/// actor learns about a bad transition where it was made.
pub(crate) fn header_for(
    t: &Transition<'_>,
    actor_id: u32,
    actor_generation: u32,
    dims: TransitionDims,
    max_actors: u32,
) -> Result<TransitionHeader, TransitionError> {
    for (field, found, expected) in [
        ("obs", t.obs.len(), dims.original_dim as usize),
        ("next_obs", t.next_obs.len(), dims.original_dim as usize),
        ("action", t.action.len(), dims.action_dim as usize),
    ] {
        if found != expected {
            return Err(TransitionError::PartLength { field, expected, found });
        }
    }
    if actor_id >= max_actors {
        return Err(TransitionError::ActorId { actor_id, max_actors });
    }
    check_values(t.reward, t.obs, t.next_obs, t.action)?;
    Ok(TransitionHeader {
        protocol_version: PROTOCOL_VERSION,
        actor_id,
        actor_generation,
        original_dim: dims.original_dim,
        action_dim: dims.action_dim,
        reward: t.reward,
        env_step: t.env_step,
        policy_version: t.policy_version,
        obs_key: t.obs_key,
        next_obs_key: t.next_obs_key,
        terminated: u8::from(t.terminated),
        truncated: u8::from(t.truncated),
        ..TransitionHeader::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Small dims, and ones no payload can have.
    fn dim() -> impl Strategy<Value = u32> {
        prop_oneof![0u32..6, Just(u32::MAX), any::<u32>()]
    }

    /// A value that is finite most of the time.
    fn value() -> impl Strategy<Value = f32> {
        prop_oneof![4 => -1e3f32..1e3, 1 => Just(f32::NAN), 1 => Just(f32::NEG_INFINITY), 1 => any::<f32>()]
    }

    fn header(original_dim: u32, action_dim: u32) -> TransitionHeader {
        TransitionHeader { protocol_version: PROTOCOL_VERSION, original_dim, action_dim, ..TransitionHeader::default() }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// The view borrows the sample, so a header claiming huge dims costs nothing: it is
        /// refused by the slice length.
        #[test]
        fn a_view_is_made_exactly_for_the_right_version_and_length(
            version in prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()],
            original_dim in dim(),
            action_dim in dim(),
            len in 0usize..24,
        ) {
            let h = TransitionHeader { protocol_version: version, ..header(original_dim, action_dim) };
            let data: Vec<f32> = (0..len).map(|i| i as f32).collect();
            let expected = 2 * original_dim as usize + action_dim as usize;
            match TransitionView::new(&h, &data) {
                Ok(view) => {
                    prop_assert!(version == PROTOCOL_VERSION && len == expected);
                    let parts = [view.obs(), view.next_obs(), view.action()];
                    let lens = parts.map(<[f32]>::len);
                    prop_assert_eq!(lens, [original_dim as usize, original_dim as usize, action_dim as usize]);
                    prop_assert_eq!(parts.concat(), data);
                }
                Err(TransitionError::ProtocolVersion { ours, theirs }) => {
                    prop_assert_eq!((ours, theirs), (PROTOCOL_VERSION, version));
                    prop_assert_ne!(version, PROTOCOL_VERSION);
                }
                Err(TransitionError::SliceLength { expected: e, found }) => {
                    prop_assert_eq!((e, found), (expected, len));
                    prop_assert!(version == PROTOCOL_VERSION && len != expected);
                }
                Err(e) => prop_assert!(false, "unexpected error {e}"),
            }
        }

        /// `validate` refuses with the first broken rule, in the documented order, and accepts
        /// everything else.
        #[test]
        fn validate_refuses_the_first_broken_rule(
            dims in (0u32..4, 0u32..4),
            run_dims in prop_oneof![3 => Just(None), 1 => (0u32..4, 0u32..4).prop_map(Some)],
            actor_id in prop_oneof![0u32..6, any::<u32>()],
            max_actors in 0u32..6,
            flags in (prop_oneof![3 => 0u8..2, 1 => any::<u8>()], prop_oneof![3 => 0u8..2, 1 => any::<u8>()]),
            reward in value(),
            data in prop::collection::vec(value(), 16),
        ) {
            let (original_dim, action_dim) = dims;
            let h = TransitionHeader {
                actor_id,
                reward,
                terminated: flags.0,
                truncated: flags.1,
                ..header(original_dim, action_dim)
            };
            let data = &data[..2 * original_dim as usize + action_dim as usize];
            let view = TransitionView::new(&h, data).unwrap();
            let (o, a) = run_dims.unwrap_or(dims);
            let run = TransitionDims { original_dim: o, action_dim: a };
            let d = original_dim as usize;
            let non_finite = [("obs", &data[..d]), ("next_obs", &data[d..2 * d]), ("action", &data[2 * d..])]
                .into_iter()
                .find_map(|(field, part)| part.iter().position(|v| !v.is_finite()).map(|index| (field, index)));
            let expected = if (o, a) != dims {
                Err(TransitionError::Dims {
                    expected_original: o,
                    expected_action: a,
                    found_original: original_dim,
                    found_action: action_dim,
                })
            } else if actor_id >= max_actors {
                Err(TransitionError::ActorId { actor_id, max_actors })
            } else if flags.0 > 1 {
                Err(TransitionError::Flag { field: "terminated", value: flags.0 })
            } else if flags.1 > 1 {
                Err(TransitionError::Flag { field: "truncated", value: flags.1 })
            } else if !reward.is_finite() {
                Err(TransitionError::NonFinite { field: "reward", index: 0 })
            } else if let Some((field, index)) = non_finite {
                Err(TransitionError::NonFinite { field, index })
            } else {
                Ok(())
            };
            prop_assert_eq!(view.validate(run, max_actors), expected);
        }
    }
}
