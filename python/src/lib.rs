//! `anf._anf`, the native module of the `anf` Python package: anf's tasks and noisy
//! environments ([`env::Env`], [`vector::VectorEnv`]), its noise over another library's
//! observations ([`noise::NoiseStreams`]) and its policy files ([`policy::Policy`]), for the
//! package's gymnasium classes in `python/anf/`.
//!
//! It only converts and delegates: every task, noise feature and action comes from the crates
//! anf's own processes use (`tasks`, `noise`, `params`, `agents`), so the Python side gets
//! their bits. A learner written in Python runs inside anf's own learner process
//! ([`learner_end::run_learner`]: `learner::run_learner_with` around the user's object), so the
//! protocol is held by the same code as anf's learner. Likewise an actor of an env of one's own
//! is anf's actor process with the user's gymnasium env behind it ([`actor_end::run_actor`]).
//! Not here: the gradient math of anf's
//! agents, the actor loop, the launcher; nor anything gymnasium-specific (spaces, seeding,
//! registration), which is the Python package's.

mod actor_end;
mod convert;
mod core;
mod env;
mod errors;
mod histogram;
mod learner_end;
mod noise;
mod options;
mod policy;
mod vector;

use pyo3::prelude::*;

#[pymodule]
fn _anf(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::Env>()?;
    m.add_class::<vector::VectorEnv>()?;
    m.add_class::<noise::NoiseStreams>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<learner_end::SampleBatch>()?;
    m.add_function(wrap_pyfunction!(learner_end::run_learner, m)?)?;
    m.add_function(wrap_pyfunction!(actor_end::run_actor, m)?)?;
    m.add_function(wrap_pyfunction!(histogram::record_histograms, m)?)?;
    m.add_function(wrap_pyfunction!(learner_end::log_scalars, m)?)?;
    m.add("EVAL_ACTOR_ID", runconfig::EVAL_ACTOR_ID)?;
    m.add("TASKS", taskspec::TaskName::ALL.map(|t| t.id()).to_vec())?;
    m.add("EPISODE_STEPS", taskspec::EPISODE_STEPS)?;
    m.add("PROTOCOL_VERSION", protocol::PROTOCOL_VERSION)?;
    Ok(())
}
