//! `anf report` (run folders to tables and figures) and `anf params` (the paper's parameter
//! count of a setting).

use crate::run_args::TrainArgs;
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Experiment folders, folders of runs, or run folders; each experiment is a section,
    /// and the other folders form one together (their runs in one table).
    #[arg(required = true, value_name = "DIR")]
    inputs: Vec<PathBuf>,
    /// Where to write report.md, the CSV files and plots/ [default: <first input>/report].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Also plot the learning curves against the learner's wall-clock hours (from each run's
    /// metrics.csv): what an hour buys at each replay ratio or number of actors.
    #[arg(long)]
    wall_time: bool,
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let out = args.out.clone().unwrap_or_else(|| args.inputs[0].join("report"));
    let inputs: Vec<String> = args.inputs.iter().map(|p| p.display().to_string()).collect();
    let wall_time = if args.wall_time { " --wall-time" } else { "" };
    let command = format!("anf report {}{wall_time} --out {}", inputs.join(" "), out.display());
    let options = report::ReportOptions { wall_time: args.wall_time };
    let summary = report::write_report(&args.inputs, &out, &command, options).context("cannot make the report")?;
    println!(
        "{} ({} runs, {} complete; CSV files and plots/ beside it)",
        summary.markdown.display(),
        summary.runs,
        summary.complete
    );
    Ok(())
}

pub fn params(args: &TrainArgs) -> anyhow::Result<()> {
    let config = args.config()?;
    let (obs, actions) = config.task.dims();
    let inputs = noise::noisy_dim(obs, config.noise.noise_fraction);
    let weights = agents::actor_weight_count(&config.agent, inputs, actions)
        .with_context(|| format!("cannot plan the actor of {}", config.agent.variant()))?;
    println!(
        "{} on {} at n_f {}: {inputs} inputs ({obs} original), {actions} actions: {weights} actor weights \
         (existing weights, biases not counted, as the paper's tables)",
        config.agent.variant(),
        config.task.name(),
        config.noise.noise_fraction.get()
    );
    Ok(())
}
