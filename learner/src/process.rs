//! The learner process: the learner core over shared memory, with policy
//! files for the evaluation actor and checkpoints for `--resume`.

use crate::checkpoint::{self, CheckpointError, LearnerState};
use crate::core::{CoreFiles, LearnerCore, LearnerLogs, LearnerReport, fresh_state_with};
use crate::{LearnerError, Trainer};
use noise::NoiseSource;
use protocol::RunId;
use runconfig::{Streams, TrainConfig};
use std::path::Path;
use std::time::Instant;
use transport::{PolicyFiles, RunDims};

/// What a trainer is made for: the run's config, dimensions and action box (read by the
/// learner process before anything else).
#[derive(Debug, Clone)]
pub struct LearnerSetup {
    /// The run's `config.json`.
    pub config: TrainConfig,
    /// Original, noisy and action dimensions.
    pub dims: RunDims,
    /// The action box's lower bounds.
    pub low: Vec<f64>,
    /// Its upper bounds.
    pub high: Vec<f64>,
}

/// Runs the learner of the run in `run_dir` until every env step of the run has been trained
/// on, or the launcher stops it. With `resume`, it continues from the run's `checkpoint.bin`
/// (counters, agent, replay, streams), cuts the logs back to the checkpoint's env step and appends
/// to them; the launcher starts the other processes only after the first progress record, so
/// nobody reads the logs or policy files before that.
pub fn run_learner(run_dir: &Path, run_id: &RunId, resume: bool) -> Result<LearnerReport, LearnerError> {
    run_learner_with(run_dir, run_id, resume, |setup, saved| {
        let (config, obs_dim) = (&setup.config, setup.dims.noisy);
        Ok(match saved {
            None => agents::Agent::new(
                config.agent.clone(),
                obs_dim,
                &setup.low,
                &setup.high,
                Streams::of(config.seed).agent,
            )?,
            Some(bytes) => agents::Agent::restore(config.agent.clone(), obs_dim, &setup.low, &setup.high, bytes)
                .map_err(CheckpointError::from)?,
        })
    })
}

/// [`run_learner`] with another trainer: `make` builds it for the run, new (`None`) or from the
/// state it saved in the checkpoint (`Some`). Everything else (lock, config, transports, replay,
/// accounting, params, evaluation points, logs, checkpoints) is the same code.
pub fn run_learner_with<T: Trainer>(
    run_dir: &Path,
    run_id: &RunId,
    resume: bool,
    make: impl FnOnce(&LearnerSetup, Option<&[u8]>) -> Result<T, LearnerError>,
) -> Result<LearnerReport, LearnerError> {
    // Held to the end: a learner left over from a killed launch and a new one never write the
    // same logs.
    let _lock = runconfig::RunLock::acquire(run_dir, runconfig::LockKind::Learner, "anf-learner")?;
    let config: TrainConfig = runconfig::load(&run_dir.join("config.json"))?;
    // The task's dimensions and action box come from its definition: the learner needs no
    // physics (every actor checks its model against the same definition).
    let (original, action) = config.task.dims();
    let (low, high) = config.task.action_box();
    let noise = NoiseSource::new(&config.noise, original, config.seed)?;
    if let noise::NoiseDistribution::Imitated { histograms, .. } = &config.noise.distribution {
        noise.check_task(config.task.name(), histograms)?;
    }
    let dims = RunDims { original, noisy: noise.noisy_dim(), action };
    let setup = LearnerSetup { config: config.clone(), dims, low, high };
    let action_box = (setup.low.as_slice(), setup.high.as_slice());
    let positions = noise.clone();
    let state = if resume {
        resume_state(run_dir, &config, action, noise, |bytes| match make(&setup, Some(bytes)) {
            Ok(trainer) => Ok(trainer),
            Err(LearnerError::Checkpoint(e)) => Err(e),
            Err(e) => Err(CheckpointError::Trainer(e.to_string())),
        })?
    } else {
        fresh_state_with(&config, noise, action, make(&setup, None)?)?
    };
    let mut evaluations = PolicyFiles::create(run_dir)?;
    let files = CoreFiles { run_dir: run_dir.to_owned(), logs: LearnerLogs::open(run_dir, resume)?, checkpoints: true };
    let mut core = LearnerCore::new(&config, state, positions, action_box, Some(files), resume);
    let params_words = core.agent().snapshot(action_box.0, action_box.1)?.encoded_len();
    let mut link = links::open_learner(run_dir, run_id, &config, dims, params_words)?;
    core.run(link.as_mut(), &mut evaluations, &mut |_| {})
}

/// The state of the run's checkpoint; the logs and policy files written after it are removed.
fn resume_state<T: Trainer>(
    run_dir: &Path,
    config: &TrainConfig,
    action_dim: usize,
    noise: NoiseSource,
    restore: impl FnOnce(&[u8]) -> Result<T, CheckpointError>,
) -> Result<LearnerState<T>, LearnerError> {
    let started = Instant::now();
    let state = checkpoint::load_with(run_dir, config, action_dim, noise, restore)?;
    let train_step = config.schedule().train_steps_after(state.transitions_received);
    remove_policies_after(&params::policies_dir(run_dir), train_step)?;
    let cut = runconfig::truncate_logs_after(run_dir, state.transitions_received)?;
    eprintln!(
        "learner: resumed from {} at update {} ({} transitions) in {:.2} s; removed {cut} log rows written after it",
        checkpoint::CHECKPOINT_FILE,
        state.agent.updates(),
        state.transitions_received,
        started.elapsed().as_secs_f64()
    );
    Ok(state)
}

/// Removes the policy files of evaluation points after training step `train_step`: a killed
/// run wrote them after its last checkpoint, and the resumed run writes its own.
fn remove_policies_after(policies: &Path, train_step: u64) -> Result<(), LearnerError> {
    let io = |source| runconfig::RunDirError::Io { path: policies.to_owned(), source };
    let Ok(entries) = std::fs::read_dir(policies) else { return Ok(()) };
    for entry in entries {
        let path = entry.map_err(io)?.path();
        let name = path.file_name().and_then(|s| s.to_str()).unwrap_or_default();
        let point =
            name.strip_prefix("policy-").and_then(|n| n.strip_suffix(".bin")).and_then(|n| n.parse::<u64>().ok());
        if point.is_some_and(|t| t > train_step) {
            std::fs::remove_file(&path).map_err(io)?;
        }
    }
    Ok(())
}
