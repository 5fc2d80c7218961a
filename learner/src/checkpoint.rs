//! `checkpoint.bin`: what the learner needs to continue a killed run. The
//! file is `MAGIC | format version (u32 LE) | body length (u64 LE) | body |
//! SHA-256 of the body`; the body (bincode) holds the run config as JSON, the
//! counters, the sampling stream, the agent state and the replay contents, then (from version
//! 2) the remote delivery counts and the trainer's kind. Version 1 files (anf's agent, no
//! counts) still load.
//! It is written to `checkpoint.partial`, synced and renamed, so a kill at
//! any moment leaves the previous checkpoint or the new one, never a mix.

use crate::Trainer;
use agents::Agent;
use noise::NoiseSource;
use rand::rngs::Xoshiro256PlusPlus;
use replay::ReplayBuffer;
use runconfig::TrainConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The checkpoint's file name in the run folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";
const PARTIAL_FILE: &str = "checkpoint.partial";
const MAGIC: &[u8; 8] = b"ANFCKPT\n";
/// The layout this build writes.
pub const FORMAT_VERSION: u32 = 2;
/// The layout before the remote delivery counts, still read (its counts start at 0).
const FORMAT_VERSION_1: u32 = 1;
const HEADER: usize = MAGIC.len() + 4 + 8;
const DIGEST: usize = 32;

/// A checkpoint could not be written or is refused.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file does not start with the checkpoint magic.
    #[error("{0} is not an anf checkpoint")]
    Magic(PathBuf),
    /// Another layout.
    #[error("{path} has format version {found}, this build reads versions {FORMAT_VERSION_1} and {FORMAT_VERSION}")]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u32,
    },
    /// Shorter or longer than its header announces.
    #[error(
        "{path} {}: {found} bytes, its header announces {expected}",
        if found < expected { "is truncated" } else { "has bytes past its end" }
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes present.
        found: u64,
        /// Bytes announced.
        expected: u64,
    },
    /// The contents do not match the checksum.
    #[error("{0} is corrupted: its checksum does not match its contents")]
    Checksum(PathBuf),
    /// The body does not decode.
    #[error("{path} cannot be decoded: {message}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// The checkpoint belongs to another config.
    #[error(
        "checkpoint.bin is from another run config: {field} is {stored} in the checkpoint and {ours} in this run{}",
        if more.is_empty() { String::new() } else { format!(" (other fields that differ: {})", more.join(", ")) }
    )]
    OtherConfig {
        /// The difference that matters most (task, then algorithm, noise, seed, the rest).
        field: String,
        /// Its value in the checkpoint (JSON).
        stored: String,
        /// Its value in this run's config (JSON).
        ours: String,
        /// The other fields that differ.
        more: Vec<String>,
    },
    /// The agent state is refused.
    #[error("checkpoint.bin: {0}")]
    Agent(#[from] agents::CheckpointError),
    /// Another trainer's state could not be saved or restored.
    #[error("checkpoint.bin: the trainer's state: {0}")]
    Trainer(String),
    /// The replay contents are refused.
    #[error("checkpoint.bin: {0}")]
    Replay(#[from] replay::RestoreError),
    /// Counters that must agree do not.
    #[error("checkpoint.bin: {0}")]
    Counters(String),
}

/// The learner's state, as saved and restored.
pub struct LearnerState<T: Trainer = Agent<f32>> {
    /// The trainer (anf's agent: networks, optimizers, update count; or a user's).
    pub agent: T,
    /// The stored transitions.
    pub replay: ReplayBuffer,
    /// The stream replay batches are drawn with.
    pub sample_rng: Xoshiro256PlusPlus,
    /// Transitions taken in.
    pub transitions_received: u64,
    /// The newest PENE permutation index seen.
    pub permutation: u32,
    /// What the learner did with remote actors' transitions up to `transitions_received`.
    pub delivery: runconfig::Delivery,
}

#[derive(Serialize)]
struct BodyRef<'a> {
    config: &'a str,
    transitions_received: u64,
    permutation: u32,
    sample_rng: &'a Xoshiro256PlusPlus,
    agent: &'a [u8],
    replay: &'a [u8],
}

/// Borrowed from the file's bytes: bincode allocates an owned string's claimed length before
/// reading it (a corrupt length would abort the process), and the parts are not copied.
#[derive(Deserialize)]
struct Body<'a> {
    config: &'a str,
    transitions_received: u64,
    permutation: u32,
    sample_rng: Xoshiro256PlusPlus,
    agent: &'a [u8],
    replay: &'a [u8],
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io { path: path.to_owned(), source }
}

/// Writes `state` as `run_dir/checkpoint.bin`, atomically; returns its size
/// in bytes.
pub fn save<T: Trainer>(run_dir: &Path, config: &TrainConfig, state: &LearnerState<T>) -> Result<u64, CheckpointError> {
    save_with(run_dir, &serde_json::to_string(config).expect("configs always serialise"), state)
}

/// [`save`] with the run config as JSON text.
fn save_with<T: Trainer>(run_dir: &Path, config: &str, state: &LearnerState<T>) -> Result<u64, CheckpointError> {
    let agent = state.agent.checkpoint().map_err(|e| CheckpointError::Trainer(e.to_string()))?;
    let replay = state.replay.checkpoint();
    let body = BodyRef {
        config,
        transitions_received: state.transitions_received,
        permutation: state.permutation,
        sample_rng: &state.sample_rng,
        agent: &agent,
        replay: &replay,
    };
    let mut body = bincode::serde::encode_to_vec(body, bincode::config::standard()).expect("checkpoints always encode");
    bincode::serde::encode_into_std_write((state.delivery, T::KIND), &mut body, bincode::config::standard())
        .expect("a Vec takes every byte");
    let partial = run_dir.join(PARTIAL_FILE);
    let written = std::fs::File::create(&partial).and_then(|mut file| {
        file.write_all(MAGIC)
            .and_then(|()| file.write_all(&FORMAT_VERSION.to_le_bytes()))
            .and_then(|()| file.write_all(&(body.len() as u64).to_le_bytes()))
            .and_then(|()| file.write_all(&body))
            .and_then(|()| file.write_all(&Sha256::digest(&body)))
            .and_then(|()| file.sync_all())
    });
    if let Err(e) = written {
        // A full disk: the half-written file would hold the space the run needs to go on.
        let _ = std::fs::remove_file(&partial);
        return Err(io(&partial)(e));
    }
    let path = run_dir.join(CHECKPOINT_FILE);
    std::fs::rename(&partial, &path).map_err(io(&path))?;
    std::fs::File::open(run_dir).and_then(|dir| dir.sync_all()).map_err(io(run_dir))?;
    Ok((HEADER + body.len() + DIGEST) as u64)
}

/// Reads `run_dir/checkpoint.bin`, checking it belongs to `config` and that
/// every part fits the task (`obs_dim` noisy features, the action box,
/// `noise` for the replay buffer).
pub fn load(
    run_dir: &Path,
    config: &TrainConfig,
    obs_dim: usize,
    action_box: (&[f64], &[f64]),
    noise: NoiseSource,
) -> Result<LearnerState, CheckpointError> {
    let (low, high) = action_box;
    load_with(run_dir, config, low.len(), noise, |bytes| {
        Ok(Agent::restore(config.agent.clone(), obs_dim, low, high, bytes)?)
    })
}

/// [`load`] for any trainer: `restore` makes it from the state it saved.
pub fn load_with<T: Trainer>(
    run_dir: &Path,
    config: &TrainConfig,
    action_dim: usize,
    noise: NoiseSource,
    restore: impl FnOnce(&[u8]) -> Result<T, CheckpointError>,
) -> Result<LearnerState<T>, CheckpointError> {
    let partial = run_dir.join(PARTIAL_FILE);
    if partial.exists() {
        // Left by a write that was killed: checkpoint.bin is the newest whole checkpoint.
        std::fs::remove_file(&partial).map_err(io(&partial))?;
        runconfig::log_event(&serde_json::json!({"event": "note", "message": format!(
            "removed {}, left by a checkpoint write that did not finish; resuming from {CHECKPOINT_FILE}",
            partial.display()
        )}));
    }
    let path = run_dir.join(CHECKPOINT_FILE);
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    let (version, body_bytes) = body_of(&path, &bytes)?;
    let decode_error =
        |e: bincode::error::DecodeError| CheckpointError::Decode { path: path.clone(), message: e.to_string() };
    let (body, mut read): (Body, usize) =
        bincode::serde::borrow_decode_from_slice(body_bytes, bincode::config::standard()).map_err(decode_error)?;
    let (delivery, kind) = if version == FORMAT_VERSION_1 {
        (runconfig::Delivery::default(), Agent::<f32>::KIND)
    } else {
        let ((delivery, kind), more): ((runconfig::Delivery, &str), usize) =
            bincode::serde::borrow_decode_from_slice(&body_bytes[read..], bincode::config::standard())
                .map_err(decode_error)?;
        read += more;
        (delivery, kind)
    };
    if read != body_len(&bytes) {
        return Err(CheckpointError::Decode { path, message: "trailing bytes in the body".to_owned() });
    }
    if kind != T::KIND {
        return Err(CheckpointError::Trainer(format!(
            "it was written by the {kind:?} learner, and this is the {:?} learner: resume with the learner binary \
             that wrote it (anf train --resume runs the run's own unless --learner-bin is given)",
            T::KIND
        )));
    }
    let stored: serde_json::Value = serde_json::from_str(body.config)
        .map_err(|e| CheckpointError::Decode { path: path.clone(), message: e.to_string() })?;
    // Through the config type first, so that a checkpoint written by an older layout of the
    // same settings (see agents' ConfigFile) compares equal.
    let stored = match serde_json::from_value::<TrainConfig>(stored.clone()) {
        Ok(parsed) => serde_json::to_value(parsed).expect("configs always serialise"),
        Err(_) => stored,
    };
    let ours = serde_json::to_value(config).expect("configs always serialise");
    let mut differences = Vec::new();
    differences_of(&stored, &ours, "", &mut differences);
    // What a user mixed up first: a checkpoint of another task or algorithm is reported as such,
    // not by the first field in alphabetical order.
    let rank = |field: &str| {
        let order = ["task", "agent.variant", "noise", "seed"];
        order.iter().position(|p| field == *p || field.starts_with(&format!("{p}."))).unwrap_or(order.len())
    };
    differences.sort_by_key(|(field, _, _)| rank(field));
    if let Some(((field, stored, ours), rest)) = differences.split_first() {
        return Err(CheckpointError::OtherConfig {
            field: field.clone(),
            stored: stored.to_string(),
            ours: ours.to_string(),
            more: rest.iter().map(|(f, _, _)| f.clone()).collect(),
        });
    }
    let agent = restore(body.agent)?;
    let replay = ReplayBuffer::restore(config.replay, noise, action_dim, body.replay)?;
    let received = body.transitions_received;
    let schedule = config.schedule();
    let total = schedule.total();
    if received > total || agent.updates() != schedule.updates_after(received) {
        return Err(CheckpointError::Counters(format!(
            "{received} transitions and {} updates do not fit a run of {total} env steps after {} random ones at \
             replay ratio {}",
            agent.updates(),
            config.random_steps,
            config.replay_ratio
        )));
    }
    if replay.len() as u64 != received.min(replay.capacity() as u64) {
        return Err(CheckpointError::Counters(format!(
            "{} stored transitions after {received} received",
            replay.len()
        )));
    }
    Ok(LearnerState {
        agent,
        replay,
        sample_rng: body.sample_rng,
        transitions_received: received,
        permutation: body.permutation,
        delivery,
    })
}

fn body_len(bytes: &[u8]) -> usize {
    u64::from_le_bytes(bytes[MAGIC.len() + 4..HEADER].try_into().expect("8 bytes")) as usize
}

/// The format version and checked body of a checkpoint file's bytes.
fn body_of<'a>(path: &Path, bytes: &'a [u8]) -> Result<(u32, &'a [u8]), CheckpointError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(CheckpointError::Magic(path.to_owned()));
    }
    let truncated =
        |expected: u64| CheckpointError::Truncated { path: path.to_owned(), found: bytes.len() as u64, expected };
    if bytes.len() < HEADER {
        return Err(truncated(HEADER as u64));
    }
    let found = u32::from_le_bytes(bytes[MAGIC.len()..MAGIC.len() + 4].try_into().expect("4 bytes"));
    if found != FORMAT_VERSION && found != FORMAT_VERSION_1 {
        return Err(CheckpointError::Version { path: path.to_owned(), found });
    }
    // Saturating: a corrupt length near 2^64 must not wrap to the file's size.
    let expected = ((HEADER + DIGEST) as u64).saturating_add(body_len(bytes) as u64);
    if bytes.len() as u64 != expected {
        return Err(truncated(expected));
    }
    let (body, digest) = bytes[HEADER..].split_at(body_len(bytes));
    if Sha256::digest(body).as_slice() != digest {
        return Err(CheckpointError::Checksum(path.to_owned()));
    }
    Ok((found, body))
}

/// Every leaf where two configs differ, as (dotted field, value in `a`, value in `b`); a field
/// one side lacks counts with `null`.
fn differences_of(
    a: &serde_json::Value,
    b: &serde_json::Value,
    at: &str,
    out: &mut Vec<(String, serde_json::Value, serde_json::Value)>,
) {
    use serde_json::Value::{Null, Object};
    let name = |key: &str| if at.is_empty() { key.to_owned() } else { format!("{at}.{key}") };
    match (a, b) {
        (Object(a), Object(b)) => {
            for k in a.keys().chain(b.keys().filter(|k| !a.contains_key(*k))) {
                differences_of(a.get(k).unwrap_or(&Null), b.get(k).unwrap_or(&Null), &name(k), out);
            }
        }
        _ if a == b => {}
        _ => out.push((if at.is_empty() { "(whole config)".to_owned() } else { at.to_owned() }, a.clone(), b.clone())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use agents::{AgentConfig, Variant};
    use noise::{NoiseFraction, NoiseKey, NoiseSpec};
    use proptest::prelude::*;
    use rand::SeedableRng;
    use replay::TransitionRef;
    use runconfig::test_support::Tmpfs;
    use std::sync::OnceLock;
    use taskspec::{TaskConfig, TaskName};

    const D_OG: usize = 5;
    const LOW: [f64; 2] = [-1.0; 2];
    const HIGH: [f64; 2] = [1.0; 2];

    fn config() -> TrainConfig {
        let noise = NoiseSpec { noise_fraction: NoiseFraction::new(0.5).unwrap(), ..NoiseSpec::default() };
        let mut agent = AgentConfig::paper("ANF-SAC".parse::<Variant>().unwrap());
        (agent.hidden, agent.batch_size) = (vec![8, 8], 4);
        let mut config = TrainConfig::paper(TaskConfig::new(TaskName::Hopper), noise, agent, 1);
        (config.random_steps, config.train_steps, config.replay.capacity) = (10, 20, 100);
        config
    }

    /// A learner state after 12 transitions and 2 updates.
    fn state(config: &TrainConfig) -> (LearnerState, NoiseSource) {
        let noise = NoiseSource::new(&config.noise, D_OG, config.seed).unwrap();
        let d_ene = noise.noisy_dim();
        let mut state = LearnerState {
            agent: Agent::new(config.agent.clone(), d_ene, &LOW, &HIGH, 3).unwrap(),
            replay: ReplayBuffer::new(config.replay, noise.clone(), LOW.len()).unwrap(),
            sample_rng: Xoshiro256PlusPlus::seed_from_u64(4),
            transitions_received: 12,
            permutation: 0,
            delivery: runconfig::Delivery { accepted: 12, duplicates: 3, out_of_order: 2, rejected: 1, queue_full: 4 },
        };
        for i in 0..12u64 {
            let obs: Vec<f32> = (0..D_OG).map(|k| (i as f32 + k as f32 * 0.3).sin()).collect();
            let key = |obs_index| NoiseKey { stream: 9, obs_index, permutation: 0 };
            let t = TransitionRef {
                obs: &obs,
                obs_key: key(i),
                action: &[0.1, -0.2],
                reward: i as f32,
                terminated: false,
                next_obs: &obs,
                next_obs_key: key(i + 1),
            };
            state.replay.push(t).unwrap();
        }
        let mut batch = crate::update::new_batch(4, d_ene, LOW.len());
        for _ in 0..2 {
            let LearnerState { agent, replay, sample_rng, .. } = &mut state;
            crate::update::sample_and_update(agent, replay, sample_rng, &mut batch).unwrap();
        }
        (state, noise)
    }

    fn load_from(dir: &Path, config: &TrainConfig, noise: &NoiseSource) -> Result<LearnerState, CheckpointError> {
        load(dir, config, noise.noisy_dim(), (&LOW, &HIGH), noise.clone())
    }

    #[test]
    fn a_partial_file_left_by_a_killed_write_is_removed_at_resume() {
        let dir = tempfile::tempdir().unwrap();
        let config = config();
        let (state, noise) = state(&config);
        save(dir.path(), &config, &state).unwrap();
        std::fs::write(dir.path().join(PARTIAL_FILE), b"ANFCKPT half of a checkpoint").unwrap();
        let loaded = load_from(dir.path(), &config, &noise).unwrap();
        assert_eq!(loaded.transitions_received, 12, "resumed from checkpoint.bin");
        assert!(!dir.path().join(PARTIAL_FILE).exists());
    }

    /// A real full disk (a tmpfs smaller than the checkpoint; mounting needs root, as CI has).
    #[test]
    fn a_checkpoint_that_does_not_fit_the_disk_keeps_the_previous_one_and_frees_its_space() {
        let dir = tempfile::tempdir().unwrap();
        let config = config();
        let (state, noise) = state(&config);
        save(dir.path(), &config, &state).unwrap();
        let size = std::fs::metadata(dir.path().join(CHECKPOINT_FILE)).unwrap().len();
        let Some(_mounted) = Tmpfs::mount(dir.path(), &format!("size={}", size + size / 2)) else {
            println!("skipped: mounting a tmpfs needs root");
            return;
        };
        save(dir.path(), &config, &state).unwrap();
        // The second one cannot fit beside the first.
        let error = save(dir.path(), &config, &state).unwrap_err().to_string();
        assert!(error.contains(PARTIAL_FILE) && error.contains("No space"), "{error}");
        assert!(!dir.path().join(PARTIAL_FILE).exists(), "the half-written file is gone");
        let loaded = load_from(dir.path(), &config, &noise).unwrap();
        assert_eq!(loaded.transitions_received, 12, "the previous checkpoint is whole");
    }

    #[test]
    fn a_checkpoint_round_trips_and_leaves_no_partial_file() {
        let dir = tempfile::tempdir().unwrap();
        let config = config();
        let (state, noise) = state(&config);
        save(dir.path(), &config, &state).unwrap();
        assert!(!dir.path().join(PARTIAL_FILE).exists());
        let loaded = load_from(dir.path(), &config, &noise).unwrap();
        assert_eq!((loaded.transitions_received, loaded.agent.updates(), loaded.replay.len()), (12, 2, 12));
        let weights = |s: &LearnerState| {
            let layers = s.agent.actor().layers();
            layers.iter().flat_map(|l| l.weights_flat().iter().map(|v| v.to_bits())).collect::<Vec<_>>()
        };
        assert!(weights(&loaded) == weights(&state), "same actor weights");
        assert!(loaded.replay.checkpoint() == state.replay.checkpoint(), "same replay contents");
        assert_eq!(loaded.sample_rng, state.sample_rng);
        assert_eq!(loaded.delivery, state.delivery);
    }

    #[test]
    fn a_checkpoint_of_another_kind_of_trainer_is_refused_naming_both() {
        let dir = tempfile::tempdir().unwrap();
        let config = config();
        let (state, noise) = state(&config);
        save(dir.path(), &config, &state).unwrap();
        let path = dir.path().join(CHECKPOINT_FILE);
        let file = std::fs::read(&path).unwrap();
        let ours = bincode::serde::encode_to_vec((state.delivery, "anf"), bincode::config::standard()).unwrap();
        let theirs = bincode::serde::encode_to_vec((state.delivery, "python"), bincode::config::standard()).unwrap();
        let body = &file[HEADER..file.len() - DIGEST];
        let body = [&body[..body.len() - ours.len()], &theirs[..]].concat();
        std::fs::write(&path, signed(&header_of(body.len() as u64), &body)).unwrap();
        let message = load_from(dir.path(), &config, &noise).err().expect("refused").to_string();
        assert!(message.contains("written by the \"python\" learner, and this is the \"anf\" learner"), "{message}");
    }

    #[test]
    fn a_version_1_checkpoint_without_delivery_counts_loads_with_counts_from_zero() {
        let dir = tempfile::tempdir().unwrap();
        let config = config();
        let (state, noise) = state(&config);
        save(dir.path(), &config, &state).unwrap();
        let path = dir.path().join(CHECKPOINT_FILE);
        let v2 = std::fs::read(&path).unwrap();
        // Version 1's body is version 2's without the counts and the kind at its end.
        let tail = (state.delivery, Agent::<f32>::KIND);
        let counts = bincode::serde::encode_to_vec(tail, bincode::config::standard()).unwrap().len();
        let body = &v2[HEADER..v2.len() - DIGEST];
        let body = &body[..body.len() - counts];
        let header = [&MAGIC[..], &FORMAT_VERSION_1.to_le_bytes(), &(body.len() as u64).to_le_bytes()].concat();
        std::fs::write(&path, signed(&header, body)).unwrap();
        let loaded = load_from(dir.path(), &config, &noise).unwrap();
        assert_eq!((loaded.transitions_received, loaded.agent.updates()), (12, 2));
        assert_eq!(loaded.delivery, runconfig::Delivery::default());
        // Version 2's header on it: the counts are missing, and that is said.
        let header = header_of(body.len() as u64);
        std::fs::write(&path, signed(&header, body)).unwrap();
        let message = load_from(dir.path(), &config, &noise).err().expect("refused").to_string();
        assert!(message.contains("cannot be decoded"), "{message}");
    }

    #[test]
    fn damaged_or_foreign_checkpoints_are_refused_with_their_reason() {
        let dir = tempfile::tempdir().unwrap();
        let config = config();
        let (state, noise) = state(&config);
        save(dir.path(), &config, &state).unwrap();
        let path = dir.path().join(CHECKPOINT_FILE);
        let good = std::fs::read(&path).unwrap();
        let refused = |bytes: &[u8], config: &TrainConfig| {
            std::fs::write(&path, bytes).unwrap();
            load_from(dir.path(), config, &noise).err().expect("refused").to_string()
        };
        let message = refused(&good[..good.len() - 100], &config);
        assert!(message.contains("is truncated"), "{message}");
        let mut flipped = good.clone();
        flipped[HEADER + 40] ^= 1;
        assert!(refused(&flipped, &config).contains("is corrupted"));
        assert!(refused(b"not a checkpoint", &config).contains("is not an anf checkpoint"));
        let mut newer = good.clone();
        newer[MAGIC.len()] = 3;
        assert!(refused(&newer, &config).contains("format version 3, this build reads versions 1 and 2"));
        let mut other = config.clone();
        other.agent.lr = 3e-4;
        assert_eq!(
            refused(&good, &other),
            "checkpoint.bin is from another run config: agent.lr is 0.001 in the checkpoint and 0.0003 in this run"
        );
        other = config.clone();
        other.seed = 2;
        assert_eq!(
            refused(&good, &other),
            format!(
                "checkpoint.bin is from another run config: seed is {} in the checkpoint and 2 in this run",
                config.seed
            )
        );
        // Another task (and so other defaults) is named as such, before fields that sort first.
        other = config.clone();
        other.task = TaskConfig::new(TaskName::Walker2d).into();
        other.checkpoint_every += 1;
        other.agent.lr = 3e-4;
        assert_eq!(
            refused(&good, &other),
            "checkpoint.bin is from another run config: task.name is \"Hopper-v3\" in the checkpoint and \
             \"Walker2d-v3\" in this run (other fields that differ: agent.lr, checkpoint_every)"
        );
        std::fs::write(&path, &good).unwrap();
        assert!(load_from(dir.path(), &config, &noise).is_ok());
    }

    #[test]
    fn a_checkpoint_whose_config_has_the_layout_before_the_algorithm_split_loads() {
        let dir = tempfile::tempdir().unwrap();
        let config = config();
        let (state, noise) = state(&config);
        // Every version before the split wrote TD3's settings into a SAC run's config too.
        let mut legacy = serde_json::to_value(&config).unwrap();
        let agent = legacy["agent"].as_object_mut().unwrap();
        agent.insert("policy_delay".to_owned(), serde_json::json!(2));
        for (field, value) in [("exploration_noise", 0.1), ("target_noise", 0.2), ("target_noise_clip", 0.5)] {
            agent.insert(field.to_owned(), serde_json::json!(value));
        }
        save_with(dir.path(), &legacy.to_string(), &state).unwrap();
        let loaded = load_from(dir.path(), &config, &noise).unwrap();
        assert_eq!(loaded.agent.updates(), 2);
        // A setting that the split would drop silently still counts as a difference.
        legacy["agent"]["policy_delay"] = serde_json::json!(3);
        save_with(dir.path(), &legacy.to_string(), &state).unwrap();
        let message = load_from(dir.path(), &config, &noise).err().expect("refused").to_string();
        assert!(
            message.starts_with("checkpoint.bin is from another run config: agent.")
                && message.contains("policy_delay"),
            "{message}"
        );
    }

    /// A valid checkpoint file's bytes, with the config and noise it loads with (made once:
    /// the properties below load thousands of variants of it).
    fn good() -> &'static (Vec<u8>, TrainConfig, NoiseSource) {
        static GOOD: OnceLock<(Vec<u8>, TrainConfig, NoiseSource)> = OnceLock::new();
        GOOD.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let config = config();
            let (state, noise) = state(&config);
            save(dir.path(), &config, &state).unwrap();
            (std::fs::read(dir.path().join(CHECKPOINT_FILE)).unwrap(), config, noise)
        })
    }

    fn load_bytes(bytes: &[u8]) -> Result<LearnerState, CheckpointError> {
        let (_, config, noise) = good();
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(CHECKPOINT_FILE), bytes).unwrap();
        load_from(dir.path(), config, noise)
    }

    /// A file of `header` and `body` with the body's correct checksum.
    fn signed(header: &[u8], body: &[u8]) -> Vec<u8> {
        [header, body, Sha256::digest(body).as_slice()].concat()
    }

    fn header_of(body_len: u64) -> Vec<u8> {
        [&MAGIC[..], &FORMAT_VERSION.to_le_bytes(), &body_len.to_le_bytes()].concat()
    }

    /// What the framing alone (magic, version, length, checksum) says of `bytes`.
    fn framing_error(bytes: &[u8]) -> Option<&'static str> {
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            Some("magic")
        } else if bytes.len() < HEADER {
            Some("truncated")
        } else if ![FORMAT_VERSION, FORMAT_VERSION_1]
            .map(u32::to_le_bytes)
            .contains(&bytes[MAGIC.len()..MAGIC.len() + 4].try_into().expect("4 bytes"))
        {
            Some("version")
        } else if bytes.len() as u128 != (HEADER + DIGEST) as u128 + body_len(bytes) as u128 {
            Some("truncated")
        } else if Sha256::digest(&bytes[HEADER..bytes.len() - DIGEST]).as_slice() != &bytes[bytes.len() - DIGEST..] {
            Some("checksum")
        } else {
            None
        }
    }

    fn kind(error: &CheckpointError) -> &'static str {
        match error {
            CheckpointError::Io { .. } => "io",
            CheckpointError::Magic(_) => "magic",
            CheckpointError::Version { .. } => "version",
            CheckpointError::Truncated { .. } => "truncated",
            CheckpointError::Checksum(_) => "checksum",
            CheckpointError::Decode { .. } => "decode",
            CheckpointError::OtherConfig { .. } => "other config",
            CheckpointError::Agent(_) => "agent",
            CheckpointError::Trainer(_) => "trainer",
            CheckpointError::Replay(_) => "replay",
            CheckpointError::Counters(_) => "counters",
        }
    }

    /// Random bytes, some behind a real magic and version, some with a consistent length.
    fn junk() -> impl Strategy<Value = Vec<u8>> {
        let tail = prop::collection::vec(any::<u8>(), 0..160);
        (0..4usize, tail).prop_map(|(framing, tail)| match framing {
            0 => tail,
            1 => [&MAGIC[..], &tail].concat(),
            2 => [&MAGIC[..], &FORMAT_VERSION.to_le_bytes(), &tail].concat(),
            _ => [header_of(tail.len().saturating_sub(DIGEST) as u64), tail].concat(),
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn random_bytes_are_refused_by_their_framing(bytes in junk()) {
            let error = load_bytes(&bytes).err().expect("refused");
            prop_assert_eq!(Some(kind(&error)), framing_error(&bytes), "{}", error);
        }

        /// Every byte counts: the header's fields, then the checksummed body and the checksum.
        #[test]
        fn a_changed_byte_is_refused_by_the_part_it_hits(at in any::<prop::sample::Index>(), flip in 1..=255u8) {
            let mut bytes = good().0.clone();
            let at = at.index(bytes.len());
            bytes[at] ^= flip;
            let expected = match at {
                _ if at < MAGIC.len() => "magic",
                // Version 2's body read as version 1's has the counts left over.
                _ if at < MAGIC.len() + 4 && bytes[MAGIC.len()..MAGIC.len() + 4] == FORMAT_VERSION_1.to_le_bytes() => {
                    "decode"
                }
                _ if at < MAGIC.len() + 4 => "version",
                _ if at < HEADER => "truncated",
                _ => "checksum",
            };
            let error = load_bytes(&bytes).err().expect("refused");
            prop_assert_eq!(kind(&error), expected, "{}", error);
        }

        #[test]
        fn a_truncated_checkpoint_is_refused_as_truncated(cut in any::<prop::sample::Index>()) {
            let file = &good().0;
            let len = cut.index(file.len());
            let error = load_bytes(&file[..len]).err().expect("refused");
            match error {
                CheckpointError::Magic(_) => prop_assert!(len < MAGIC.len()),
                CheckpointError::Truncated { found, expected, .. } => {
                    prop_assert_eq!(found, len as u64);
                    prop_assert_eq!(expected, (if len < HEADER { HEADER } else { file.len() }) as u64);
                }
                other => prop_assert!(false, "{}", other),
            }
        }

        #[test]
        fn bytes_after_a_checkpoint_are_refused(extra in prop::collection::vec(any::<u8>(), 1..100)) {
            let file = &good().0;
            let error = load_bytes(&[file, &extra[..]].concat()).err().expect("refused");
            prop_assert!(
                matches!(error, CheckpointError::Truncated { found, expected, .. }
                    if found == (file.len() + extra.len()) as u64 && expected == file.len() as u64),
                "{}", error
            );
            prop_assert!(error.to_string().contains("has bytes past its end"), "{}", error);
        }
    }

    proptest! {
        // Each case restores an agent and a buffer.
        #![proptest_config(ProptestConfig::with_cases(128))]

        /// A body changed and signed again (a bug of the writer, or a file made by hand) gets
        /// past the checksum: the decoders behind it refuse it with a typed error or load it.
        #[test]
        fn a_changed_body_with_a_valid_checksum_loads_or_is_refused(
            changes in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..4),
            cut in prop::option::weighted(0.2, any::<prop::sample::Index>()),
        ) {
            let file = &good().0;
            let mut body = file[HEADER..file.len() - DIGEST].to_vec();
            let len = body.len();
            for (at, value) in changes {
                body[at.index(len)] = value;
            }
            if let Some(cut) = cut {
                body.truncate(cut.index(len));
            }
            if let Err(error) = load_bytes(&signed(&header_of(body.len() as u64), &body)) {
                let kind = kind(&error);
                prop_assert!(
                    ["decode", "other config", "agent", "trainer", "replay", "counters"].contains(&kind),
                    "{}: {}", kind, error
                );
            }
        }
    }

    /// Lengths a header or a bincode prefix claims are checked against the bytes present, before
    /// anything of that length is allocated (else these abort, out of memory) or sliced.
    #[test]
    fn huge_claimed_lengths_are_refused_before_allocating() {
        let file = &good().0;
        let body = &file[HEADER..file.len() - DIGEST];
        for claimed in [1u64 << 60, u64::MAX] {
            let bytes = [&header_of(claimed)[..], &file[HEADER..]].concat();
            let error = load_bytes(&bytes).err().expect("refused");
            assert!(
                matches!(error, CheckpointError::Truncated { found, .. } if found == file.len() as u64),
                "body length {claimed}: {error}"
            );
        }
        // Header, body and checksum add up to 2^64 + 20 bytes: 20 if the sum wraps.
        let error = load_bytes(&header_of(0u64.wrapping_sub(DIGEST as u64))).err().expect("refused");
        assert!(matches!(error, CheckpointError::Truncated { found: 20, .. }), "{error}");
        // The config string, then the agent's bytes, claim 2^60 bytes (bincode's 0xfd prefix:
        // a u64 length follows) in a body that is signed.
        let huge = [&[0xfd][..], &(1u64 << 60).to_le_bytes()].concat();
        let standard = bincode::config::standard();
        let (_, config_end): (&str, usize) = bincode::serde::borrow_decode_from_slice(body, standard).unwrap();
        let (_, counters_and_rng): ((u64, u32, Xoshiro256PlusPlus), usize) =
            bincode::serde::decode_from_slice(&body[config_end..], standard).unwrap();
        let agent_at = config_end + counters_and_rng;
        for body in [[&huge[..], &body[config_end..]].concat(), [&body[..agent_at], &huge[..]].concat()] {
            let error = load_bytes(&signed(&header_of(body.len() as u64), &body)).err().expect("refused");
            assert!(
                matches!(&error, CheckpointError::Decode { message, .. } if message.contains("UnexpectedEnd")),
                "{error}"
            );
        }
    }
}
