//! `anf-learner`: the learner process of a run (started by `anf train`).

use anyhow::Context;
use clap::Parser;
use nn::compute::{FloatMode, PoolThreads};
use protocol::RunId;
use std::path::PathBuf;

/// The learner of an anf run: trains on the actors' transitions and
/// publishes params. Started by `anf train`; any binary that speaks the
/// protocol can take its place (`anf train --learner-bin`).
#[derive(Debug, Parser)]
#[command(name = "anf-learner", version)]
struct Args {
    /// The run folder (holds config.json).
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's id (its shared-memory namespace).
    #[arg(long, value_parser = |s: &str| RunId::new(s).map_err(|e| e.to_string()))]
    run_id: RunId,
    /// Continue from the run folder's checkpoint.bin instead of starting anew.
    #[arg(long)]
    resume: bool,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let result = nn::compute::init(FloatMode::Flush, PoolThreads::FromEnvironment)
        .context("cannot set up the compute threads")
        .and_then(|threads| {
            runconfig::log_event(
                &serde_json::json!({"event": "compute_threads", "process": "learner", "threads": threads}),
            );
            learner::run_learner(&args.run_dir, &args.run_id, args.resume).context("learner failed")
        });
    match result {
        Ok(report) => {
            report.log();
            std::process::ExitCode::SUCCESS
        }
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
