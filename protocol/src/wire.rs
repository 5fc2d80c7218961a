//! The wire format: versioned `#[repr(C)]` payloads that live in shared memory.
//!
//! Every payload is plain old data (`#[repr(C)]`, no pointers, no heap, no
//! hidden padding, any bit pattern a value: [`bytemuck::Pod`], checked at
//! compile time) and carries [`PROTOCOL_VERSION`] as its first field, so a
//! receiver can name both versions when they differ. A transport moves the
//! bytes as they are (shared memory maps them, a network sends them) and the
//! receiver validates. Padding is spelled out as `reserved` fields (always
//! written as zero), which is why the structs with padding are built with
//! constructors.
//!
//! Numeric codes (roles, commands, states, heads, layer kinds) travel as `u32`;
//! the enums here convert both ways and receivers reject unknown codes.

use bytemuck::{Pod, Zeroable};

/// Version of this wire format. Bump it whenever the layout or the meaning of
/// any payload changes; processes of different versions refuse each other.
pub const PROTOCOL_VERSION: u32 = 1;

/// Largest number of layers a [`ParamsHeader`] can describe.
pub const MAX_LAYERS: usize = 8;

/// Largest action dimension a [`ParamsHeader`] can carry scale and offset for.
pub const MAX_ACTIONS: usize = 32;

/// Bytes of the NUL-padded task name in [`EnvSpecWire`].
pub const TASK_NAME_LEN: usize = 32;

/// A payload that could not be accepted by a receiver.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PayloadError {
    /// The sender speaks another protocol version.
    #[error(
        "protocol version mismatch on {what}: this process speaks version {ours}, the sender version {theirs}; \
         rebuild every binary of the run from one commit"
    )]
    ProtocolVersion {
        /// The payload that carried the version.
        what: &'static str,
        /// [`PROTOCOL_VERSION`] of this process.
        ours: u32,
        /// The version written by the sender.
        theirs: u32,
    },
    /// A numeric code field holds a value this version does not know.
    #[error("{what}.{field} holds the unknown code {value}; the sender speaks another protocol or is corrupt")]
    UnknownCode {
        /// The payload that carried the code.
        what: &'static str,
        /// The field name.
        field: &'static str,
        /// The value found.
        value: u32,
    },
}

/// A top-level record of the wire format: what a transport sends as one message or header.
/// `TYPE_NAME` names its layout across processes (a transport refuses to pair records of
/// different names).
pub trait Record: Pod + core::fmt::Debug + Default + Send + Sync + 'static {
    /// The name of the record's layout, e.g. `anf::Progress`.
    const TYPE_NAME: &'static str;
}

/// Checks a received record's protocol version.
pub fn check_version(what: &'static str, theirs: u32) -> Result<(), PayloadError> {
    if theirs == PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(PayloadError::ProtocolVersion { what, ours: PROTOCOL_VERSION, theirs })
    }
}

/// Declares a `u32`-coded enum with `code()` and `from_code()`.
macro_rules! wire_code {
    ($(#[$meta:meta])* $name:ident { $($(#[$vmeta:meta])* $variant:ident = $code:literal => $text:literal,)+ }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant,)+
        }

        impl $name {
            /// The code that travels on the wire.
            pub const fn code(self) -> u32 {
                match self { $(Self::$variant => $code,)+ }
            }

            /// The value of a wire code, if this version knows it.
            pub const fn from_code(code: u32) -> Option<Self> {
                match code { $($code => Some(Self::$variant),)+ _ => None }
            }

            /// A short lowercase name, as used in node names and messages.
            pub const fn name(self) -> &'static str {
                match self { $(Self::$variant => $text,)+ }
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

wire_code! {
    /// The kind of an anf process.
    Role {
        /// The one learner: trains and publishes params and progress.
        Learner = 0 => "learner",
        /// A training actor (ids `0..max_actors`): steps an env, sends transitions.
        Actor = 1 => "actor",
        /// An evaluation actor: runs test episodes, sends no transitions.
        EvalActor = 2 => "eval_actor",
        /// The launcher: starts, controls and supervises the others.
        Launcher = 3 => "launcher",
    }
}

wire_code! {
    /// What the launcher asks every process to do ([`Control::command`]).
    Command {
        /// Run (or resume).
        Start = 0 => "start",
        /// Finish and exit. (Code 1 is unused.)
        Stop = 2 => "stop",
    }
}

wire_code! {
    /// The learner's state ([`Progress::state`]).
    RunState {
        /// Training (the learner's first progress record means set up). Code 0 is unused.
        Running = 1 => "running",
        /// Shutting down; actors finish.
        Stopping = 2 => "stopping",
    }
}

wire_code! {
    /// How the policy output is turned into an action ([`ParamsHeader::head`]).
    Head {
        /// SAC: the MLP outputs `[mean | log_std]` (2 * action_dim values),
        /// the action is tanh-squashed.
        TanhGaussian = 0 => "tanh_gaussian",
        /// TD3: the MLP outputs action_dim values, the action is their tanh.
        DeterministicTanh = 1 => "deterministic_tanh",
    }
}

impl Head {
    /// Number of MLP outputs for an action dimension.
    pub const fn output_dim(self, action_dim: u32) -> u64 {
        match self {
            Self::TanhGaussian => 2 * action_dim as u64,
            Self::DeterministicTanh => action_dim as u64,
        }
    }
}

wire_code! {
    /// Storage of one layer in a params snapshot ([`LayerDesc::kind`]).
    LayerKind {
        /// All `n_out * n_in` weights, column-major.
        Dense = 0 => "dense",
        /// CSR by output neuron.
        Sparse = 1 => "sparse",
    }
}

/// Identifies the noise of one observation, mirroring `noise::NoiseKey`
/// without depending on that crate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Pod, Zeroable)]
#[repr(C)]
pub struct WireNoiseKey {
    /// The emitting actor's noise stream.
    pub stream: u64,
    /// Index of the observation within that stream.
    pub obs_index: u64,
    /// Which PENE permutation was applied (0: none).
    pub permutation: u32,
    /// Padding, always written as zero.
    pub reserved: u32,
}

impl WireNoiseKey {
    /// A key from its parts.
    pub const fn new(stream: u64, obs_index: u64, permutation: u32) -> Self {
        Self { stream, obs_index, permutation, reserved: 0 }
    }
}

/// User header of a transition sample (actor -> learner). The sample's
/// `[f32]` payload holds, in order, obs original features (`original_dim`),
/// next_obs original features (`original_dim`) and the action (`action_dim`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct TransitionHeader {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// The sending actor, `0..max_actors`.
    pub actor_id: u32,
    /// Incremented each time the launcher restarts this actor.
    pub actor_generation: u32,
    /// Original (noise-free) feature count of obs and next_obs.
    pub original_dim: u32,
    /// Action dimension.
    pub action_dim: u32,
    /// Reward of the step.
    pub reward: f32,
    /// The actor's own env-step counter at this step.
    pub env_step: u64,
    /// Version of the params that chose the action.
    pub policy_version: u64,
    /// Noise of obs.
    pub obs_key: WireNoiseKey,
    /// Noise of next_obs.
    pub next_obs_key: WireNoiseKey,
    /// 1 if the episode ended in an unhealthy state (bootstrap with 0), else 0.
    pub terminated: u8,
    /// 1 if the episode hit the time limit (bootstrap with Q(next_obs)), else 0.
    pub truncated: u8,
    /// Padding, always written as zero.
    pub reserved: [u8; 6],
}

/// Describes one layer of a params snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct LayerDesc {
    /// Input width.
    pub n_in: u32,
    /// Output width.
    pub n_out: u32,
    /// [`LayerKind`] code.
    pub kind: u32,
    /// Number of connections: `n_out * n_in` for dense layers, the CSR entry
    /// count for sparse ones.
    pub nnz: u32,
}

/// User header of a params sample (learner -> actors). The sample's `[u32]`
/// payload holds every layer in order; see [`crate::ParamsSnapshot`] for the layout.
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct ParamsHeader {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// [`Head`] code.
    pub head: u32,
    /// Version of these params; transitions report it back.
    pub policy_version: u64,
    /// Input width of the policy (the noisy observation dimension).
    pub obs_dim: u32,
    /// Action dimension.
    pub action_dim: u32,
    /// Number of used entries of `layers`.
    pub n_layers: u32,
    /// Padding, always written as zero.
    pub reserved: u32,
    /// The layers; entries past `n_layers` are zero.
    pub layers: [LayerDesc; MAX_LAYERS],
    /// `action = offset + scale * tanh(...)`; entries past `action_dim` are zero.
    pub action_scale: [f32; MAX_ACTIONS],
    /// See `action_scale`.
    pub action_offset: [f32; MAX_ACTIONS],
}

impl ParamsHeader {
    /// A header of this protocol version with every other field zero.
    pub fn empty() -> Self {
        Self { protocol_version: PROTOCOL_VERSION, ..Self::default() }
    }
}

/// Learner progress (learner -> actors and launcher; the newest value wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct Progress {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// [`RunState`] code.
    pub state: u32,
    /// Gradient updates done.
    pub updates: u64,
    /// Version of the newest published params.
    pub policy_version: u64,
    /// Valid transitions taken in by the learner.
    pub transitions_received: u64,
    /// Flow control: actors together may run up to this global env-step count.
    pub env_steps_allowed: u64,
    /// Actors act uniformly at random while the global env-step count is below this.
    pub random_steps: u64,
}

impl Progress {
    /// A progress record in `state` with every counter at zero.
    pub const fn new(state: RunState) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            state: state.code(),
            updates: 0,
            policy_version: 0,
            transitions_received: 0,
            env_steps_allowed: 0,
            random_steps: 0,
        }
    }

    /// The decoded state (validated on receipt, so `Some` for received values).
    pub const fn run_state(&self) -> Option<RunState> {
        RunState::from_code(self.state)
    }

    /// The run's training steps: transitions taken in after the random phase (the clock of
    /// evaluation and of PENE's permutations, whatever the replay ratio).
    pub const fn train_steps(&self) -> u64 {
        self.transitions_received.saturating_sub(self.random_steps)
    }
}

/// A launcher command (launcher -> all; the newest value wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct Control {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// [`Command`] code.
    pub command: u32,
}

impl Control {
    /// A control record carrying `command`.
    pub const fn new(command: Command) -> Self {
        Self { protocol_version: PROTOCOL_VERSION, command: command.code() }
    }

    /// The decoded command (validated on receipt, so `Some` for received values).
    pub const fn command(&self) -> Option<Command> {
        Command::from_code(self.command)
    }
}

/// A liveness beat (every process -> launcher).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct Heartbeat {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// [`Role`] code of the sender.
    pub role: u32,
    /// Id of the sender within its role.
    pub id: u32,
    /// Restart generation of the sender.
    pub generation: u32,
    /// Operating-system process id of the sender.
    pub pid: u32,
    /// Padding, always written as zero.
    pub reserved: u32,
    /// Incremented with every beat of this sender.
    pub counter: u64,
}

impl Heartbeat {
    /// A beat of this process (its pid is filled in).
    pub fn new(role: Role, id: u32, generation: u32, counter: u64) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            role: role.code(),
            id,
            generation,
            pid: std::process::id(),
            reserved: 0,
            counter,
        }
    }

    /// The decoded role (validated on receipt, so `Some` for received values).
    pub const fn sender_role(&self) -> Option<Role> {
        Role::from_code(self.role)
    }
}

/// The environment a process was configured with, as compared in the
/// start-up handshake. Built from an [`crate::EnvSpec`].
///
/// Its layout is frozen across protocol versions (fields may only ever be
/// added in a new service), so that processes of any two versions meet on the
/// handshake and the version mismatch is reported with both numbers.
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable)]
#[repr(C)]
pub struct EnvSpecWire {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Task name, UTF-8, NUL-padded.
    pub task: [u8; TASK_NAME_LEN],
    /// Original feature count `d_og`.
    pub original_dim: u32,
    /// Noisy feature count `d_ene`.
    pub noisy_dim: u32,
    /// Action dimension.
    pub action_dim: u32,
    /// Noise fraction `n_f`.
    pub noise_fraction: f64,
    /// Mean of the noise features.
    pub noise_mean: f32,
    /// Standard deviation of the noise features.
    pub noise_std: f32,
    /// PENE permutation period in env steps (0: never).
    pub permute_every: u64,
    /// Seed of the run.
    pub run_seed: u64,
    /// Noise kind code (defined by the noise configuration, compared verbatim).
    pub noise_kind: u32,
    /// Padding, always written as zero.
    pub reserved: u32,
}

impl Record for TransitionHeader {
    const TYPE_NAME: &'static str = "anf::TransitionHeader";
}

impl Record for ParamsHeader {
    const TYPE_NAME: &'static str = "anf::ParamsHeader";
}

impl Record for Progress {
    const TYPE_NAME: &'static str = "anf::Progress";
}

impl Record for Control {
    const TYPE_NAME: &'static str = "anf::Control";
}

impl Record for Heartbeat {
    const TYPE_NAME: &'static str = "anf::Heartbeat";
}

impl Record for EnvSpecWire {
    const TYPE_NAME: &'static str = "anf::EnvSpecWire";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_no_hidden_padding() {
        assert_eq!(size_of::<WireNoiseKey>(), 24);
        assert_eq!(size_of::<TransitionHeader>(), 96);
        assert_eq!(size_of::<LayerDesc>(), 16);
        assert_eq!(size_of::<ParamsHeader>(), 32 + 16 * MAX_LAYERS + 8 * MAX_ACTIONS);
        assert_eq!(size_of::<Progress>(), 48);
        assert_eq!(size_of::<Control>(), 8);
        assert_eq!(size_of::<Heartbeat>(), 32);
        assert_eq!(size_of::<EnvSpecWire>(), 88);
    }

    #[test]
    fn codes_round_trip_and_unknown_codes_are_none() {
        for role in [Role::Learner, Role::Actor, Role::EvalActor, Role::Launcher] {
            assert_eq!(Role::from_code(role.code()), Some(role));
        }
        for command in [Command::Start, Command::Stop] {
            assert_eq!(Command::from_code(command.code()), Some(command));
        }
        assert_eq!(RunState::from_code(7), None);
        assert_eq!((Command::from_code(1), RunState::from_code(0)), (None, None), "retired codes");
        assert_eq!(Head::TanhGaussian.output_dim(17), 34);
        assert_eq!(Head::DeterministicTanh.output_dim(17), 17);
        assert_eq!(LayerKind::from_code(1), Some(LayerKind::Sparse));
    }

    #[test]
    fn version_mismatch_names_both_versions() {
        let message = check_version("progress", 99).unwrap_err().to_string();
        assert!(message.contains(&format!("version {PROTOCOL_VERSION}")), "{message}");
        assert!(message.contains("version 99"), "{message}");
    }
}
