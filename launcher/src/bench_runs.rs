//! What the benchmarks share: the median of rounds, and an `anf` run in a scratch folder with
//! its rates read back from its logs (used by `anf bench system`, local and `--remote`).

/// The median of `values` (not empty).
pub(crate) fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
}

/// What a benchmark run left: env steps/s from the learner's log (first to last transition
/// taken in) and its `metrics.csv`.
pub(crate) struct RunOutput {
    pub(crate) env_steps: f64,
    pub(crate) metrics: String,
}

/// Runs `anf` with `args` (from this binary's folder) in a scratch run folder.
pub(crate) fn system_run(args: &[String]) -> anyhow::Result<RunOutput> {
    let dir = std::env::temp_dir().join(format!("anf-bench-{}-{}", std::process::id(), rand::random::<u32>()));
    let mut all = args.to_vec();
    all.extend(["--run-dir".to_owned(), dir.to_string_lossy().into_owned()]);
    let output = std::process::Command::new(std::env::current_exe()?).args(&all).output()?;
    anyhow::ensure!(output.status.success(), "benchmark run failed: {}", String::from_utf8_lossy(&output.stderr));
    let learner_log = std::fs::read_to_string(dir.join("logs/learner.log")).unwrap_or_default();
    let env_steps = learner_log
        .lines()
        .find(|l| l.contains("env steps/s"))
        .and_then(|l| l.split([' ', ',']).filter_map(|w| w.parse::<f64>().ok()).nth(1))
        .unwrap_or(0.0);
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(RunOutput { env_steps, metrics })
}

/// A training run's figures from its `metrics.csv`, from the end of its first block (which
/// holds the start-up: thread pools, first page faults) to its last row, on the learner's wall
/// clock: env steps/s, updates/s and the blocks' mean policy lag.
pub(crate) struct TrainingRates {
    pub(crate) env_steps: f64,
    pub(crate) updates: f64,
    pub(crate) policy_lag: f64,
}

pub(crate) fn training_rates(metrics: &str) -> anyhow::Result<TrainingRates> {
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name);
    let (Some(env), Some(update), Some(wall), Some(lag)) =
        (column("env_step"), column("update"), column("wall_seconds"), column("policy_lag"))
    else {
        anyhow::bail!("the benchmark run's metrics.csv lacks a column anf writes:\n{metrics}");
    };
    let rows: Vec<Vec<f64>> =
        lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap_or(f64::NAN)).collect()).collect();
    anyhow::ensure!(rows.len() >= 2, "the benchmark run wrote fewer than two metrics blocks: give it more updates");
    let (first, last) = (&rows[0], &rows[rows.len() - 1]);
    let seconds = last[wall] - first[wall];
    let after_first = &rows[1..];
    Ok(TrainingRates {
        env_steps: (last[env] - first[env]) / seconds,
        updates: (last[update] - first[update]) / seconds,
        policy_lag: after_first.iter().map(|r| r[lag]).sum::<f64>() / after_first.len() as f64,
    })
}
