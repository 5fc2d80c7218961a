//! `anf`: the command-line front of the project: inspecting and replaying
//! the (noisy) tasks, recording feature histograms, training in one
//! process, and benchmarks.

mod agent_cmd;
mod bench;
mod bench_remote;
mod env_cmd;
mod experiment_cmd;
mod heartbeats;
mod options;
mod progress_view;
mod remote;
mod report_cmd;
mod run_args;
mod supervisor;
mod train_cmd;
mod train_local_cmd;

use anyhow::Context;
use clap::{Parser, Subcommand};
use nn::compute::{FloatMode, PoolThreads};

/// Reinforcement learning agents that learn to ignore noise (ANF, AAMAS 2023).
#[derive(Debug, Parser)]
#[command(name = "anf", version, about)]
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
                runconfig::log_event(
                    &serde_json::json!({"event": "compute_threads", "process": "anf", "threads": threads}),
                );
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
