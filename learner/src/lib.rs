//! The learner side of anf: the training loop that turns transitions into
//! updates, evaluations and logs, and the run folder those logs live in.
//!
//! Today it holds the single-process trainer ([`train_local`]), which steps
//! the noisy task itself; it is the reference the distributed learner must
//! reproduce. The algorithms are in `agents`, the replay buffer in `replay`,
//! the tasks in `tasks`; this crate only wires them together and writes
//! files.

mod config;
mod local;
mod run_dir;

pub use config::TrainConfig;
pub use local::{ActorStreams, EVAL_ACTOR_ID, Progress, RunSummary, Streams, TrainError, evaluate, train_local};
pub use run_dir::{ConnectivityRow, EvalRow, MetricsRow, RunDir, RunDirError};
