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
use transport::{ActorEnd, Combined, EvaluationSource, LearnerEnd, RunDims, TransportError};
use transport_shm::{ShmActor, ShmEvaluation, ShmLearner};
use transport_zenoh::{HostMember, Members, RemoteLearner, ZenohActor, ZenohLearner};

pub use transport_zenoh::{RemoteActor, TlsFiles, certificate_name};

/// How a training actor reaches the learner.
#[derive(Debug, Clone)]
pub enum Link {
    /// Shared memory on the learner's host (iceoryx2), namespaced by the run id.
    Shm {
        /// The run's id.
        run_id: RunId,
    },
    /// The network, from another host (zenoh, mutual TLS).
    Zenoh(RemoteActor),
}

impl Link {
    /// The run this link belongs to.
    pub fn run_id(&self) -> &RunId {
        match self {
            Link::Shm { run_id } => run_id,
            Link::Zenoh(remote) => &remote.run_id,
        }
    }
}

/// The learner's TLS files and who it admits in which role, for a run with remote hosts and
/// `actors` actors in all: the run folder's `tls/` (made by the launcher) or the user's folder.
pub fn learner_tls(run_dir: &Path, remote: &runconfig::RemoteConfig, actors: u32) -> (TlsFiles, Members) {
    let dir = remote.tls_dir.as_ref().map_or_else(|| transport_zenoh::tls_dir(run_dir), Into::into);
    let hosts = remote
        .hosts
        .iter()
        .map(|h| HostMember {
            host: h.name.clone(),
            certificate: certificate_name("agent", Some(&h.name)),
            actors: (0..actors).filter(|&id| remote.host_of(id, actors).is_some_and(|o| o.name == h.name)).collect(),
        })
        .collect();
    let members = Members { launcher: Some(certificate_name("launcher", None)), hosts };
    (TlsFiles::in_dir(&dir, &certificate_name("learner", None)), members)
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
        Link::Zenoh(remote) => {
            transport_zenoh::signals::install();
            let remote = RemoteActor { actor_id, generation, ..remote.clone() };
            Box::new(ZenohActor::open(&remote, config, dims)?)
        }
    })
}

/// Opens the learner's end of run `run_id` (in `run_dir`): its local actors over shared memory,
/// and, when the run has remote hosts, theirs over the network at once. Params up to
/// `params_words` words fit.
pub fn open_learner(
    run_dir: &Path,
    run_id: &RunId,
    config: &TrainConfig,
    dims: RunDims,
    params_words: usize,
) -> Result<Box<dyn LearnerEnd>, TransportError> {
    let local = ShmLearner::open(run_id, config, dims, params_words)?;
    let Some(remote) = &config.system.remote else { return Ok(Box::new(local)) };
    let (tls, members) = learner_tls(run_dir, remote, config.system.actors);
    let settings = RemoteLearner {
        run_id: run_id.clone(),
        listen: remote.listen_address().map_err(TransportError::link)?,
        tls,
        members,
        every_version: config.system.sync == runconfig::SyncMode::Lockstep,
        params_interval: remote.params_interval(),
    };
    Ok(Box::new(Combined::new(local, ZenohLearner::open(&settings, config, dims)?)))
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
