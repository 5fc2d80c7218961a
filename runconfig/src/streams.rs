//! The run's random streams: every seed derives from the run seed, so a
//! process knows its streams from the config alone.

/// The evaluation environment's actor id: its own noise and reset streams.
pub const EVAL_ACTOR_ID: u32 = u32::MAX;

/// SplitMix64's finaliser of `seed ^ salt`: unrelated seeds for unrelated
/// streams of one run.
fn mix(seed: u64, salt: u64) -> u64 {
    let mut z = seed ^ salt;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Seeds of the learner's random streams, derived from the run seed.
#[derive(Debug, Clone, Copy)]
pub struct Streams {
    /// Network initialisation, the update's policy samples, SET growth.
    pub agent: u64,
    /// Replay sampling.
    pub sampling: u64,
}

/// Seeds of one actor's random streams (its noise and reset streams come
/// from `noise::actor_stream`).
#[derive(Debug, Clone, Copy)]
pub struct ActorStreams {
    /// Uniform actions of the random phase.
    pub random_actions: u64,
    /// Exploration noise of the policy.
    pub exploration: u64,
}

impl Streams {
    /// The learner's streams of a run seed.
    pub fn of(seed: u64) -> Streams {
        Streams { agent: mix(seed, 0xa9e7), sampling: mix(seed, 0x5a3b) }
    }

    /// Actor `actor_id`'s streams (the single-process trainer is actor 0).
    pub fn actor(seed: u64, actor_id: u32) -> ActorStreams {
        let base = mix(seed, 0x7a1d ^ (u64::from(actor_id) << 32));
        ActorStreams { random_actions: mix(base, 1), exploration: mix(base, 2) }
    }
}

/// The noise and seed stream id of actor `actor_id` after `generation`
/// restarts: the actor id itself at first (so one actor's first life is the
/// single-process trainer's stream 0), a fresh stream after each restart.
pub fn actor_stream_id(actor_id: u32, generation: u32) -> u32 {
    actor_id.wrapping_add(generation.wrapping_mul(1 << 16))
}
