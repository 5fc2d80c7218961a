//! The actor side of anf: the training actor process loop ([`run_actor`]),
//! which steps a noisy task with the newest published policy and sends every
//! transition to the learner within the allowed lead; the evaluation actor
//! ([`run_eval_actor`]); and the conversions between networks and params
//! snapshots ([`params`], [`policy_file`]).
//!
//! Not here: learning (the `learner` crate), the wire format and transport
//! (`protocol`), the task itself (`tasks`).

mod eval;
pub mod params;
pub mod policy_file;
mod process;

pub use eval::{EvalError, policies_dir, run_eval_actor};
pub use process::{
    ActorError, ActorIdentity, ActorReport, STARTUP_TIMEOUT, capacity, env_spec, random_share, run_actor,
};
