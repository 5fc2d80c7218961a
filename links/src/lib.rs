//! Which transport each process of a run talks over, and the one place every
//! process opens its link: the learner ([`open_learner`]), a training actor
//! ([`open_actor`]) and the evaluation actor ([`open_evaluation`]).
//!
//! **For**: choosing a transport by a [`Link`] value and returning it behind
//! `transport`'s traits, so the learner core and the actor loop never name
//! one. **Not for**: the transports themselves (`transport-shm`, ...), or
//! what the processes do over them.
//!
//! Adding a transport: a crate that implements `transport`'s traits, one
//! variant of [`Link`], and one arm in [`open_actor`] (and, if the learner
//! serves it, in [`open_learner`]).

use protocol::RunId;
use runconfig::TrainConfig;
use std::path::Path;
use transport::{ActorEnd, EvaluationSource, LearnerEnd, RunDims, TransportError};
use transport_shm::{ShmActor, ShmEvaluation, ShmLearner};

/// How a training actor reaches the learner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Link {
    /// Shared memory on the learner's host (iceoryx2), namespaced by the run id.
    Shm {
        /// The run's id.
        run_id: RunId,
    },
}

impl Link {
    /// The run this link belongs to.
    pub fn run_id(&self) -> &RunId {
        match self {
            Link::Shm { run_id } => run_id,
        }
    }
}

/// Opens training actor `actor_id`'s end (its `generation`-th start) over `link`: checks its
/// env spec against the learner's and waits until the learner takes transitions.
pub fn open_actor(
    link: &Link,
    config: &TrainConfig,
    actor_id: u32,
    generation: u32,
    dims: RunDims,
) -> Result<Box<dyn ActorEnd>, TransportError> {
    Ok(match link {
        Link::Shm { run_id } => Box::new(ShmActor::open(run_id, config, actor_id, generation, dims)?),
    })
}

/// Opens the learner's end of run `run_id`: its local actors over shared memory. Params up to
/// `params_words` words fit.
pub fn open_learner(
    run_id: &RunId,
    config: &TrainConfig,
    dims: RunDims,
    params_words: usize,
) -> Result<Box<dyn LearnerEnd>, TransportError> {
    Ok(Box::new(ShmLearner::open(run_id, config, dims, params_words)?))
}

/// Opens the evaluation actor's end of the run in `run_dir`: the learner's policy files, and
/// the run's progress over shared memory (it runs on the learner's host).
pub fn open_evaluation(
    run_dir: &Path,
    run_id: &RunId,
    config: &TrainConfig,
) -> Result<Box<dyn EvaluationSource>, TransportError> {
    Ok(Box::new(ShmEvaluation::open(run_dir, run_id, config)?))
}
