//! The learner side of anf: the training loop that turns transitions into
//! updates, evaluations and logs, and the run folder those logs live in.
//!
//! It holds the single-process trainer ([`train_local`]), which steps the
//! noisy task itself, and the learner process ([`run_learner`]), which takes
//! transitions from actor processes instead and must reproduce it. The algorithms are in `agents`, the replay buffer in `replay`,
//! the tasks in `tasks`; this crate only wires them together and writes
//! files.

mod checkpoint;
mod local;
mod logs;
mod process;
mod update;

pub use checkpoint::{
    CHECKPOINT_FILE, CheckpointError, FORMAT_VERSION, LearnerState, load as load_checkpoint, save as save_checkpoint,
};
pub use local::{Progress, RunSummary, TrainError, evaluate, train_local};
pub use process::{LearnerError, LearnerReport, policies_dir, run_learner};
pub use runconfig::TrainConfig;
pub use runconfig::{ActorStreams, EVAL_ACTOR_ID, Streams};
pub use runconfig::{ConnectivityRow, EvalRow, MetricsRow, RunDir, RunDirError};
pub use update::{new_batch, sample_and_update};
