//! `anf train-local`: one process steps the task and trains the agent.

use crate::run_args::{TrainArgs, progress_bar, run_dir};
use anyhow::Context;
use local::{LocalProgress, train_local};
use runconfig::{LockKind, RunLock};

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let config = args.config()?;
    let run_dir = run_dir(&args, &config);
    // This process is the run's owner and its learner: both locks, to the end of the run.
    let _locks = (
        RunLock::acquire(&run_dir, LockKind::Run, "anf train-local")?,
        RunLock::acquire(&run_dir, LockKind::Learner, "anf train-local")?,
    );
    let bar = progress_bar(config.random_steps + config.train_steps);
    let mut on_progress = |p: &LocalProgress| {
        bar.set_position(p.env_step);
        let eval = p.last_eval.map_or("-".to_owned(), |r| format!("{r:.1}"));
        bar.set_message(format!("updates {} ({:.0}/s), eval return {eval}", p.updates, p.updates_per_second));
    };
    let summary = train_local(&config, &args.task.assets(), Some(&run_dir), &mut on_progress)
        .with_context(|| format!("training run in {} failed", run_dir.display()))?;
    bar.finish();
    let last = summary.evals.last().map(|e| e.returns.iter().sum::<f64>() / e.returns.len() as f64);
    let report = serde_json::json!({
        "run_dir": run_dir,
        "env_steps": summary.env_steps,
        "updates": summary.updates,
        "final_eval_return": last,
        "connectivity": summary.connectivity.iter().filter(|c| c.layer == 0).map(|c| serde_json::json!({
            "network": c.network, "mean_original": c.mean_original, "mean_noise": c.mean_noise
        })).collect::<Vec<_>>(),
    });
    println!("{report}");
    Ok(())
}
