//! The environment specification compared in the start-up handshake.
//!
//! The learner publishes its [`EnvSpec`]; every actor and evaluation actor
//! compares it with its own before sending or acting (see
//! [`crate::EnvSpecSubscriber::handshake`]). Any difference is refused with
//! every differing field and both values.

use crate::wire::{EnvSpecWire, PROTOCOL_VERSION, PayloadError, Role, TASK_NAME_LEN, check_version};

/// What a process believes the environment is.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// Task name, e.g. `"Humanoid-v3"` (at most 32 bytes of UTF-8, no NUL).
    pub task: String,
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
    /// Noise kind code, compared verbatim.
    pub noise_kind: u32,
    /// PENE permutation period in env steps (0: never).
    pub permute_every: u64,
    /// Seed of the run.
    pub run_seed: u64,
}

/// An [`EnvSpec`] that cannot be put on the wire.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    /// The task name is empty, too long or contains NUL.
    #[error("task name {name:?} cannot be sent: it must be 1..={TASK_NAME_LEN} bytes of UTF-8 without NUL")]
    TaskName {
        /// The offending name.
        name: String,
    },
    /// The received task name is not UTF-8.
    #[error("the received task name is not UTF-8: the sender is corrupt")]
    TaskEncoding,
    /// The received record is from another protocol version.
    #[error(transparent)]
    Payload(#[from] PayloadError),
}

/// One field on which two specs differ.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpecDifference {
    /// Field name.
    pub field: &'static str,
    /// The learner's value.
    pub learner: String,
    /// This process's value.
    pub ours: String,
}

impl SpecDifference {
    /// `"noisy_dim: learner 170, actor 340"` for `ours` = [`Role::Actor`].
    pub fn describe(&self, ours: Role) -> String {
        format!("{}: learner {}, {ours} {}", self.field, self.learner, self.ours)
    }
}

impl EnvSpec {
    /// The wire form.
    pub fn to_wire(&self) -> Result<EnvSpecWire, SpecError> {
        let bytes = self.task.as_bytes();
        if bytes.is_empty() || bytes.len() > TASK_NAME_LEN || bytes.contains(&0) {
            return Err(SpecError::TaskName { name: self.task.clone() });
        }
        let mut task = [0u8; TASK_NAME_LEN];
        task[..bytes.len()].copy_from_slice(bytes);
        Ok(EnvSpecWire {
            protocol_version: PROTOCOL_VERSION,
            task,
            original_dim: self.original_dim,
            noisy_dim: self.noisy_dim,
            action_dim: self.action_dim,
            noise_fraction: self.noise_fraction,
            noise_mean: self.noise_mean,
            noise_std: self.noise_std,
            permute_every: self.permute_every,
            run_seed: self.run_seed,
            noise_kind: self.noise_kind,
            reserved: 0,
        })
    }

    /// Decodes a received record, checking its protocol version first.
    pub fn from_wire(wire: &EnvSpecWire) -> Result<Self, SpecError> {
        check_version("env spec", wire.protocol_version)?;
        let len = wire.task.iter().position(|&b| b == 0).unwrap_or(TASK_NAME_LEN);
        let task = core::str::from_utf8(&wire.task[..len]).map_err(|_| SpecError::TaskEncoding)?;
        Ok(Self {
            task: task.to_owned(),
            original_dim: wire.original_dim,
            noisy_dim: wire.noisy_dim,
            action_dim: wire.action_dim,
            noise_fraction: wire.noise_fraction,
            noise_mean: wire.noise_mean,
            noise_std: wire.noise_std,
            noise_kind: wire.noise_kind,
            permute_every: wire.permute_every,
            run_seed: wire.run_seed,
        })
    }

    /// Every field on which `self` (this process) differs from `learner`.
    /// Floats are compared bit for bit: both sides must be configured alike.
    pub fn differences(&self, learner: &EnvSpec) -> Vec<SpecDifference> {
        let mut out = Vec::new();
        let mut check = |field: &'static str, same: bool, learner: String, ours: String| {
            if !same {
                out.push(SpecDifference { field, learner, ours });
            }
        };
        check("task", self.task == learner.task, format!("{:?}", learner.task), format!("{:?}", self.task));
        check(
            "original_dim",
            self.original_dim == learner.original_dim,
            learner.original_dim.to_string(),
            self.original_dim.to_string(),
        );
        check(
            "noisy_dim",
            self.noisy_dim == learner.noisy_dim,
            learner.noisy_dim.to_string(),
            self.noisy_dim.to_string(),
        );
        check(
            "action_dim",
            self.action_dim == learner.action_dim,
            learner.action_dim.to_string(),
            self.action_dim.to_string(),
        );
        check(
            "noise_fraction",
            self.noise_fraction.to_bits() == learner.noise_fraction.to_bits(),
            learner.noise_fraction.to_string(),
            self.noise_fraction.to_string(),
        );
        check(
            "noise_mean",
            self.noise_mean.to_bits() == learner.noise_mean.to_bits(),
            learner.noise_mean.to_string(),
            self.noise_mean.to_string(),
        );
        check(
            "noise_std",
            self.noise_std.to_bits() == learner.noise_std.to_bits(),
            learner.noise_std.to_string(),
            self.noise_std.to_string(),
        );
        check(
            "noise_kind",
            self.noise_kind == learner.noise_kind,
            learner.noise_kind.to_string(),
            self.noise_kind.to_string(),
        );
        check(
            "permute_every",
            self.permute_every == learner.permute_every,
            learner.permute_every.to_string(),
            self.permute_every.to_string(),
        );
        check("run_seed", self.run_seed == learner.run_seed, learner.run_seed.to_string(), self.run_seed.to_string());
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::halfcheetah;
    use proptest::prelude::*;

    #[test]
    fn wire_round_trip() {
        let spec = halfcheetah();
        assert_eq!(EnvSpec::from_wire(&spec.to_wire().unwrap()).unwrap(), spec);
    }

    #[test]
    fn bad_task_names_are_refused() {
        for name in ["", "x".repeat(33).as_str(), "a\0b"] {
            let spec = EnvSpec { task: name.into(), ..halfcheetah() };
            assert_eq!(spec.to_wire(), Err(SpecError::TaskName { name: name.into() }));
        }
        let spec = EnvSpec { task: "x".repeat(32), ..halfcheetah() };
        assert_eq!(EnvSpec::from_wire(&spec.to_wire().unwrap()).unwrap().task, "x".repeat(32));
    }

    #[test]
    fn differences_list_every_field_with_both_values() {
        let learner = halfcheetah();
        let ours = EnvSpec { noisy_dim: 340, noise_fraction: 0.95, run_seed: 8, ..halfcheetah() };
        let text: Vec<String> = ours.differences(&learner).iter().map(|d| d.describe(Role::Actor)).collect();
        assert_eq!(
            text,
            [
                "noisy_dim: learner 170, actor 340",
                "noise_fraction: learner 0.9, actor 0.95",
                "run_seed: learner 7, actor 8"
            ]
        );
        assert!(learner.differences(&halfcheetah()).is_empty());
    }

    fn wires() -> impl Strategy<Value = EnvSpecWire> {
        let task = prop_oneof![
            "[A-Za-z0-9-]{0,32}".prop_map(|name| {
                let mut task = [0u8; TASK_NAME_LEN];
                task[..name.len()].copy_from_slice(name.as_bytes());
                task
            }),
            any::<[u8; TASK_NAME_LEN]>(),
        ];
        let version = prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()];
        let dims = any::<(u32, u32, u32, u32)>();
        (version, task, dims, any::<(u64, u32, u32, u64, u64, u32)>()).prop_map(
            |(protocol_version, task, (original_dim, noisy_dim, action_dim, reserved), floats_and_more)| {
                let (fraction, mean, std, permute_every, run_seed, noise_kind) = floats_and_more;
                EnvSpecWire {
                    protocol_version,
                    task,
                    original_dim,
                    noisy_dim,
                    action_dim,
                    noise_fraction: f64::from_bits(fraction),
                    noise_mean: f32::from_bits(mean),
                    noise_std: f32::from_bits(std),
                    permute_every,
                    run_seed,
                    noise_kind,
                    reserved,
                }
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn valid_specs_round_trip_bit_for_bit(
            task in "[A-Za-z0-9é😀_-]{1,8}",
            dims in any::<(u32, u32, u32, u32)>(),
            floats in any::<(u64, u32, u32)>(),
            steps in any::<(u64, u64)>(),
        ) {
            let spec = EnvSpec {
                task,
                original_dim: dims.0,
                noisy_dim: dims.1,
                action_dim: dims.2,
                noise_fraction: f64::from_bits(floats.0),
                noise_mean: f32::from_bits(floats.1),
                noise_std: f32::from_bits(floats.2),
                noise_kind: dims.3,
                permute_every: steps.0,
                run_seed: steps.1,
            };
            let back = EnvSpec::from_wire(&spec.to_wire().unwrap()).unwrap();
            prop_assert_eq!(&back.task, &spec.task);
            prop_assert!(back.differences(&spec).is_empty(), "{:?}", back.differences(&spec));
        }

        /// A received record is refused for its version first, then for a task name that is
        /// not UTF-8; anything else decodes to what it says, the name ending at the first NUL.
        #[test]
        fn any_received_record_decodes_or_is_refused_with_its_reason(wire in wires()) {
            let name_len = wire.task.iter().position(|&b| b == 0).unwrap_or(TASK_NAME_LEN);
            let name = core::str::from_utf8(&wire.task[..name_len]);
            match EnvSpec::from_wire(&wire) {
                Err(SpecError::Payload(PayloadError::ProtocolVersion { what, ours, theirs })) => {
                    prop_assert_eq!((what, ours, theirs), ("env spec", PROTOCOL_VERSION, wire.protocol_version));
                    prop_assert_ne!(theirs, PROTOCOL_VERSION);
                }
                Err(SpecError::TaskEncoding) => {
                    prop_assert_eq!(wire.protocol_version, PROTOCOL_VERSION);
                    prop_assert!(name.is_err());
                }
                Err(e) => prop_assert!(false, "unexpected error {e}"),
                Ok(spec) => {
                    prop_assert_eq!(wire.protocol_version, PROTOCOL_VERSION);
                    prop_assert_eq!(Ok(spec.task.as_str()), name);
                    if !spec.task.is_empty() {
                        let again = spec.to_wire().unwrap();
                        let mut task = wire.task;
                        task[name_len..].fill(0);
                        prop_assert_eq!(again.task, task);
                        prop_assert_eq!(
                            (again.original_dim, again.noisy_dim, again.action_dim, again.noise_kind),
                            (wire.original_dim, wire.noisy_dim, wire.action_dim, wire.noise_kind)
                        );
                        prop_assert_eq!(
                            (again.noise_fraction.to_bits(), again.noise_mean.to_bits(), again.noise_std.to_bits()),
                            (wire.noise_fraction.to_bits(), wire.noise_mean.to_bits(), wire.noise_std.to_bits())
                        );
                        prop_assert_eq!((again.permute_every, again.run_seed), (wire.permute_every, wire.run_seed));
                    }
                }
            }
        }
    }
}
