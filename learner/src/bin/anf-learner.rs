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
            eprintln!(
                "learner: {:.1} s, {:.0} env steps/s, {:.1} updates/s",
                report.seconds,
                report.this_process.transitions as f64 / report.seconds.max(1e-9),
                report.this_process.updates as f64 / report.seconds.max(1e-9)
            );
            eprintln!(
                "learner: {} transitions ({} rejected), {} updates, {}",
                report.transitions,
                report.rejected,
                report.updates,
                if report.completed { "run complete" } else { "stopped early" }
            );
            // For scripts and tests: the same numbers as one JSON line.
            let summary = serde_json::json!({
                "event": "learner_summary",
                "transitions": report.transitions,
                "rejected": report.rejected,
                "updates": report.updates,
                "completed": report.completed,
                "this_process": {"transitions": report.this_process.transitions, "updates": report.this_process.updates},
                "seconds": report.seconds,
            });
            runconfig::log_event(&summary);
            std::process::ExitCode::SUCCESS
        }
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
