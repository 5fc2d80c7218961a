//! `anf`: the command-line front of the project: inspecting and replaying
//! the (noisy) tasks, recording feature histograms, training in one
//! process, and benchmarks.

mod actor_kind;
mod agent_cmd;
mod bench;
mod bench_remote;
mod bench_runs;
mod env_cmd;
mod env_probe;
mod experiment_cmd;
mod heartbeats;
mod launcher_log;
mod options;
mod progress_view;
mod remote;
mod report_cmd;
mod run_args;
mod supervisor;
mod time_left;
mod train_cmd;
mod train_local_cmd;

use anyhow::Context;
use clap::{Parser, Subcommand};
use nn::compute::{FloatMode, PoolThreads};
use std::io::IsTerminal;

/// Reinforcement learning agents that learn to ignore noise (ANF, AAMAS 2023): training on one
/// host or many, the paper's experiments and their reports, the noisy tasks, benchmarks.
#[derive(Debug, Parser)]
#[command(name = "anf", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect, replay and record the (extremely noisy) tasks.
    #[command(subcommand)]
    Env(env_cmd::EnvCommand),
    /// Print throughput figures.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Train with a learner process and actor processes over shared memory
    /// (defaults: ANF-SAC on HalfCheetah-v3 at n_f 0.9, the paper's settings).
    // Negative numbers are values (refused by each option's own check), not unknown flags.
    #[command(allow_negative_numbers = true)]
    Train(Box<train_cmd::SystemArgs>),
    /// Train an agent in one process (the task is stepped in the learner).
    #[command(allow_negative_numbers = true)]
    TrainLocal(run_args::TrainArgs),
    /// The paper's experiments (experiments/*.toml): run them here or on Slurm, see where
    /// they stand.
    #[command(subcommand)]
    Experiment(experiment_cmd::ExperimentCommand),
    /// Tables and figures from experiment or run folders: Markdown, CSV, PNG and SVG.
    Report(report_cmd::ReportArgs),
    /// The actor's parameter count of a setting, as the paper's tables count it (existing
    /// weights, biases not counted); takes train-local's options.
    #[command(allow_negative_numbers = true)]
    Params(run_args::TrainArgs),
    /// One remote host's agent of a run: started by `anf train --remote` through ssh, srun or
    /// the site's launch command, with the run's bundle on stdin; starts and stops that
    /// host's actors.
    Agent(agent_cmd::AgentArgs),
}

/// What a person at a terminal should know about the compute threads, in words: nothing
/// when all is well (logs and pipes get the `compute_threads` JSON line instead).
fn compute_threads_problem(threads: &nn::compute::ComputeThreads, cores: usize) -> Option<String> {
    if threads.float_mode != FloatMode::Flush {
        return Some(format!(
            "the compute threads run in float mode {} (subnormals computed exactly): a long run's \
             updates can take up to 5x longer than in the default flush mode",
            threads.float_mode.name()
        ));
    }
    (threads.pool.len() > cores).then(|| {
        format!(
            "{} compute threads on {cores} cores (RAYON_NUM_THREADS): they take turns, and updates run slower \
             than with {cores}",
            threads.pool.len()
        )
    })
}

fn main() -> std::process::ExitCode {
    let command = Cli::parse().command;
    let float_mode = match &command {
        Command::Bench(bench) => bench.float_mode(),
        _ => FloatMode::Flush,
    };
    let result = nn::compute::init(float_mode, PoolThreads::FromEnvironment)
        .context("cannot set up the compute threads")
        .and_then(|threads| {
            // The long-running commands say how their threads compute (tests read this line);
            // the `env` tools keep stderr for errors.
            if !matches!(
                command,
                Command::Env(_) | Command::Experiment(_) | Command::Report(_) | Command::Params(_) | Command::Agent(_)
            ) {
                let cores = std::thread::available_parallelism().map_or(1, usize::from);
                if std::io::stderr().is_terminal() {
                    if let Some(problem) = compute_threads_problem(&threads, cores) {
                        eprintln!("warning: {problem}");
                    }
                } else {
                    runconfig::log_event(
                        &serde_json::json!({"event": "compute_threads", "process": "anf", "threads": threads}),
                    );
                }
            }
            match command {
                Command::Env(command) => env_cmd::run(command),
                Command::Bench(command) => bench::run(command),
                Command::Train(args) => train_cmd::run(*args),
                Command::TrainLocal(args) => train_local_cmd::run(args),
                Command::Experiment(command) => experiment_cmd::run(command),
                Command::Report(args) => report_cmd::run(args),
                Command::Params(args) => report_cmd::params(&args),
                Command::Agent(args) => agent_cmd::run(args),
            }
        });
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            // One line with the whole context chain, whatever RUST_BACKTRACE says.
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nn::compute::ComputeThreads;

    #[test]
    fn a_terminal_hears_of_the_compute_threads_only_when_something_is_wrong() {
        let thread = nn::compute::ThreadFloat { ftz: true, daz: true, flushes: true };
        let flushing = ComputeThreads { float_mode: FloatMode::Flush, main: thread, pool: vec![thread; 2] };
        assert_eq!(compute_threads_problem(&flushing, 2), None, "flush mode, two threads on two cores");
        let crowded = compute_threads_problem(&flushing, 1).unwrap();
        assert!(crowded.contains("2 compute threads on 1 cores"), "{crowded}");
        let exact = ComputeThreads { float_mode: FloatMode::Ieee, ..flushing };
        let slow = compute_threads_problem(&exact, 2).unwrap();
        assert!(slow.contains("float mode ieee") && slow.contains("5x"), "{slow}");
    }
}
