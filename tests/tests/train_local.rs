//! The single-process trainer end to end: real MuJoCo, real replay buffer,
//! real updates.

use agents::{AgentConfig, Variant};
use local::train_local;
use noise::{NoiseFraction, NoiseSpec};
use runconfig::TrainConfig;
use tasks::{Assets, TaskConfig, TaskName};

fn short_run(algorithm: &str, task: TaskName, n_f: f64, random_steps: u64, train_steps: u64) -> TrainConfig {
    let noise = NoiseSpec { noise_fraction: NoiseFraction::new(n_f).unwrap(), ..NoiseSpec::default() };
    let agent = AgentConfig::paper(algorithm.parse::<Variant>().unwrap());
    let mut config = TrainConfig::paper(TaskConfig::new(task), noise, agent, 1);
    config.random_steps = random_steps;
    config.train_steps = train_steps;
    config.eval_every = train_steps / 2;
    config.eval_episodes = 5;
    config.log_every = 500;
    config.replay.capacity = 20_000;
    config
}

fn mean(returns: &[f64]) -> f64 {
    returns.iter().sum::<f64>() / returns.len() as f64
}

#[test]
fn a_short_hopper_run_beats_the_untrained_policy_and_leaves_a_complete_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let config = short_run("SAC", TaskName::Hopper, 0.0, 1_000, 5_000);
    let summary = train_local(&config, &Assets::locate(None), Some(&run), &mut |_| {}).unwrap();
    assert_eq!((summary.env_steps, summary.updates), (6_000, 5_000));
    let returns: Vec<f64> = summary.evals.iter().map(|e| mean(&e.returns)).collect();
    eprintln!("Hopper SAC evaluation returns: {returns:?}");
    assert_eq!(summary.evals.len(), 3, "evaluations at training steps 0, 2500, 5000");
    let (first, last) = (returns[0], *returns.last().unwrap());
    assert!(last > 2.0 * first && last > 150.0, "no learning: {first} -> {last}");

    let saved: TrainConfig = serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(saved, config);
    let eval_rows = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    assert_eq!(eval_rows.lines().count(), 4, "header + 3 evaluations");
    assert!(eval_rows.starts_with("train_step,env_step,update,permutation,mean_return,return_0"));
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 11, "header + one row per 500 updates");
    assert!(metrics.lines().next().unwrap().contains("qf1_loss"));
    let rerun = runconfig::RunDir::create(&run, &config).err().expect("a used run folder is refused");
    assert!(rerun.to_string().contains("already holds a run"));
}

#[test]
fn anf_logs_connectivity_at_every_topology_update() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let config = short_run("ANF-TD3", TaskName::HalfCheetah, 0.9, 500, 2_000);
    let summary = train_local(&config, &Assets::locate(None), Some(&run), &mut |_| {}).unwrap();
    let text = std::fs::read_to_string(run.join("connectivity.csv")).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    // 3 networks at update 0 and at the topology updates 1000 and 2000; the
    // evaluations at 1000 and 2000 and the end fall on those and add nothing.
    let updates: Vec<&str> = rows.iter().map(|r| r.split(',').nth(1).unwrap()).collect();
    assert_eq!(updates, ["0", "0", "0", "1000", "1000", "1000", "2000", "2000", "2000"]);
    let first: Vec<&str> = rows[0].split(',').collect();
    assert_eq!(first[4], "0", "no PENE: permutation 0");
    let per_input: Vec<u32> = first[7].split(' ').map(|v| v.parse().unwrap()).collect();
    let originals: Vec<String> = (0..17).map(|i| i.to_string()).collect();
    assert_eq!(first[8], originals.join(" "), "without a permutation the 17 original features come first");
    assert_eq!(per_input.len(), 170, "the actor's input layer has d_ene inputs");
    assert_eq!(per_input.iter().sum::<u32>(), (170.0 * 256.0 * 0.2f64).round() as u32);
    for c in &summary.connectivity {
        let initial = (c.per_input.len() as f64 * 256.0 * 0.2).round() as u32;
        assert_eq!(c.per_input.iter().sum::<u32>(), initial, "{}: SET keeps the connection count", c.network);
    }
}

/// The update's work is split over rayon's threads in fixed halves, so one
/// thread and two give the same bits: the trained policy, the evaluation
/// returns and every metric but the measured speed.
#[test]
fn one_thread_and_two_train_the_same_agent() {
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: &str| {
        let run_dir = dir.path().join(format!("threads-{threads}"));
        let status = std::process::Command::new(tests::anf_bin())
            .args(["train-local", "--algorithm", "ANF-SAC", "--noise-fraction", "0.9", "--seed", "5"])
            .args(["--random-steps", "300", "--steps", "1000", "--eval-every", "500", "--eval-episodes", "1"])
            .args(["--replay-capacity", "2000", "--run-dir"])
            .arg(&run_dir)
            .env("RAYON_NUM_THREADS", threads)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .unwrap();
        assert!(status.success(), "train-local with {threads} thread(s)");
        let read = |name: &str| std::fs::read(run_dir.join(name)).unwrap();
        let metrics = String::from_utf8(read("metrics.csv")).unwrap();
        let header = metrics.lines().next().unwrap().split(',').collect::<Vec<_>>();
        // The wall clock's columns differ from run to run.
        let clock: Vec<usize> = ["updates_per_second", "wall_seconds"]
            .iter()
            .map(|name| header.iter().position(|c| c == name).unwrap())
            .collect();
        let without_speed: Vec<Vec<String>> = metrics
            .lines()
            .map(|l| l.split(',').enumerate().filter(|(i, _)| !clock.contains(i)).map(|(_, v)| v.to_owned()).collect())
            .collect();
        (read("final_policy.bin"), read("eval.csv"), without_speed)
    };
    let (one, two) = (run("1"), run("2"));
    assert!(one.2.len() > 1, "metrics rows were written");
    assert!(one.0 == two.0, "the final policies differ");
    assert_eq!(String::from_utf8_lossy(&one.1), String::from_utf8_lossy(&two.1), "evaluation returns");
    assert_eq!(one.2, two.2, "metrics");
}

/// The paper's connectivity effect (Figure "connectivity over time"): on
/// HalfCheetah with 90% noise features ANF-SAC's input layers connect more to
/// the original features than to the noise. Run with
/// `cargo test --release -p tests --test train_local -- --ignored`.
#[test]
#[ignore = "long: 125k env steps and 100k updates, 10 to 30 minutes on 2 cores"]
fn anf_sac_prefers_the_original_features_of_half_cheetah_at_nf_0_9() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = short_run("ANF-SAC", TaskName::HalfCheetah, 0.9, 25_000, 100_000);
    config.eval_every = 10_000;
    config.replay.capacity = 1_000_000;
    let summary = train_local(&config, &Assets::locate(None), Some(&dir.path().join("run")), &mut |_| {}).unwrap();
    for c in summary.connectivity.iter().filter(|c| c.layer == 0) {
        eprintln!("{}: original {:.1}, noise {:.1}", c.network, c.mean_original, c.mean_noise);
        assert!(c.mean_original > c.mean_noise + 10.0, "{}: {:.1} vs {:.1}", c.network, c.mean_original, c.mean_noise);
    }
    let returns: Vec<f64> = summary.evals.iter().map(|e| mean(&e.returns)).collect();
    eprintln!("evaluation returns: {returns:?}");
    assert!(returns.last().unwrap() > &1000.0, "HalfCheetah should run forward after 100k steps");
}

/// PENE's evaluations use the permutation the agent was trained on just before each point:
/// with T_p 500 and evaluations at training steps 0, 500 and 1000 (the run's last step), that
/// is permutation 0, 0 and 1, not 0, 1 and 2 (the permutation that starts at the point).
#[test]
fn pene_evaluates_on_the_permutation_trained_on_before_each_point() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut config = short_run("SAC", TaskName::Hopper, 0.9, 200, 1_000);
    config.noise.permute_every = Some(500);
    config.eval_episodes = 1;
    let summary = train_local(&config, &Assets::locate(None), Some(&run), &mut |_| {}).unwrap();
    let rows: Vec<(u64, u32)> = summary.evals.iter().map(|e| (e.train_step, e.permutation)).collect();
    assert_eq!(rows, [(0, 0), (500, 0), (1000, 1)]);
    let eval_rows = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    let permutations: Vec<&str> = eval_rows.lines().skip(1).map(|l| l.split(',').nth(3).unwrap()).collect();
    assert_eq!(permutations, ["0", "0", "1"], "eval.csv says which permutation each row used");
}
