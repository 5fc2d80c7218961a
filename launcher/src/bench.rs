//! `anf bench ...`: throughput figures (never asserted by tests).

use crate::bench_runs::{TrainingRates, median, system_run, training_rates};
use crate::options::TaskArgs;
use anyhow::Context;
use clap::Subcommand;
use nn::compute::FloatMode;
use noise::{NoiseFraction, NoiseSpec};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tasks::{Assets, NoisyTask, Task, TaskConfig, TaskName, TaskSpec};

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Env steps per second of every task: raw MuJoCo (mj_step x frame_skip),
    /// the plain task, and the ENE at n_f 0.9 and 0.99.
    Env {
        /// Seconds to measure each figure.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Only this task.
        #[arg(long, value_parser = |s: &str| s.parse::<TaskName>().map_err(|e| e.to_string()))]
        task: Option<TaskName>,
        /// Folder with Gym's model files.
        #[arg(long, value_name = "DIR")]
        assets: Option<PathBuf>,
    },
    /// Updates per second and achieved GFLOP/s of SAC, ANF-SAC, TD3 and
    /// ANF-TD3 (batch 100, hidden 256) on HalfCheetah-sized inputs at n_f 0,
    /// 0.9, 0.98, 0.99 and Humanoid-sized inputs at n_f 0.9.
    Learner {
        /// Seconds to measure each case in each round.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Rounds over all cases; each figure is the median over rounds. On a
        /// shared machine whose speed drifts by the minute, several short
        /// rounds give steadier figures than one long one.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
        rounds: u32,
        /// Only these algorithms (comma-separated names).
        #[arg(long, value_delimiter = ',')]
        algorithms: Option<Vec<String>>,
        /// How the threads treat subnormal floats: flush (the product's mode) or ieee.
        #[arg(long, default_value = "flush")]
        float_mode: FloatMode,
    },
    /// Training speed through real runs, as users see it: the task stepped,
    /// the replay buffer filled and sampled, one update per training step,
    /// exactly as `train-local` trains. Prints updates/s over the 1000
    /// updates ending at each `--at` point, so a slowdown that builds up
    /// during a run shows, which a benchmark on fresh networks cannot see.
    Train {
        #[command(flatten)]
        task: TaskArgs,
        /// Algorithms (comma-separated names).
        #[arg(long, value_delimiter = ',', default_value = "SAC,ANF-SAC")]
        algorithms: Vec<String>,
        /// Noise fractions (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "0.9,0.98")]
        noise_fractions: Vec<f64>,
        /// Updates at which a window ends (comma-separated multiples of
        /// 1000); the run trains up to the largest.
        #[arg(long, value_delimiter = ',', default_value = "1000,10000,50000")]
        at: Vec<u64>,
        /// Env steps with uniformly random actions before training.
        #[arg(long, default_value_t = 5_000)]
        random_steps: u64,
        /// Run seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// How the threads treat subnormal floats: flush (the product's mode)
        /// or ieee (exact subnormals, to see what flushing saves).
        #[arg(long, default_value = "flush")]
        float_mode: FloatMode,
    },
    /// The dense layers' products against this CPU's measured f32 FMA peak: GFLOP/s and
    /// percent of peak, one thread, at the shapes of an update (batch 100; hidden 256 by 256,
    /// HalfCheetah's inputs, a head).
    Kernels {
        /// Seconds to measure each figure in each round.
        #[arg(long, default_value_t = 0.3)]
        seconds: f64,
        /// Rounds; each figure is the best over rounds.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=100))]
        rounds: u32,
    },
    /// The multi-process system: actor-only env steps/s with 1, 2 and 4
    /// actors, params broadcast latency, and full training at replay ratio R:
    /// env steps/s, updates/s and policy lag of `anf train` with 1, 2 and 4
    /// actors, against `anf train-local` and lockstep.
    System {
        /// Env steps of each actor-only run.
        #[arg(long, default_value_t = 200_000, value_parser = clap::value_parser!(u64).range(1000..))]
        steps: u64,
        /// Replay ratio of the training runs (updates per training env step).
        #[arg(long, value_name = "R", default_value = "1")]
        replay_ratio: String,
        /// Updates of each training run (its training steps are updates / R).
        #[arg(long, default_value_t = 4000, value_parser = clap::value_parser!(u64).range(2000..))]
        updates: u64,
        /// Instead: remote actors (zenoh on loopback, mutual TLS) against shm actors in
        /// interleaved rounds (1 and 2 actors actor-only, training with 2 actors at R 1), and
        /// the params path of remote actors (1 MB publish to installed, a late joiner).
        #[arg(long)]
        remote: bool,
        /// With --remote: only this part of the benchmark.
        #[arg(long, value_enum, requires = "remote")]
        only: Option<crate::bench_remote::Part>,
    },
}

impl BenchCommand {
    /// The float mode the process must run in.
    pub fn float_mode(&self) -> FloatMode {
        match self {
            BenchCommand::Learner { float_mode, .. } | BenchCommand::Train { float_mode, .. } => *float_mode,
            BenchCommand::Env { .. } | BenchCommand::System { .. } | BenchCommand::Kernels { .. } => FloatMode::Flush,
        }
    }
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Kernels { seconds, rounds } => {
            anyhow::ensure!(seconds.is_finite() && seconds > 0.0, "--seconds must be positive, got {seconds}");
            bench_kernels(Duration::from_secs_f64(seconds), rounds as usize)
        }
        BenchCommand::System { steps, remote: true, updates, only, .. } => {
            crate::bench_remote::bench_remote(steps, updates, only)
        }
        BenchCommand::System { steps, replay_ratio, updates, remote: false, .. } => {
            let ratio: runconfig::ReplayRatio =
                replay_ratio.parse().map_err(|e| anyhow::anyhow!("--replay-ratio: {e}"))?;
            bench_system(steps, ratio, updates)
        }
        BenchCommand::Train { task, algorithms, noise_fractions, at, random_steps, seed, float_mode } => {
            let variants = algorithms
                .iter()
                .map(|n| n.parse::<agents::Variant>().map_err(|e| anyhow::anyhow!(e)))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let fractions = noise_fractions.iter().map(|&f| NoiseFraction::new(f)).collect::<Result<Vec<_>, _>>()?;
            anyhow::ensure!(
                !at.is_empty() && at.iter().all(|&u| u >= 1000 && u.is_multiple_of(1000)),
                "--at takes update counts that are positive multiples of 1000, got {at:?}"
            );
            let setting = TrainBench { task, random_steps, seed, float_mode };
            bench_train(&setting, &variants, &fractions, &at)
        }
        BenchCommand::Learner { seconds, rounds, algorithms, float_mode: _ } => {
            anyhow::ensure!(seconds.is_finite() && seconds > 0.0, "--seconds must be positive, got {seconds}");
            let names = algorithms.unwrap_or_else(|| ["SAC", "ANF-SAC", "TD3", "ANF-TD3"].map(str::to_owned).to_vec());
            let variants = names
                .iter()
                .map(|n| n.parse::<agents::Variant>().map_err(|e| anyhow::anyhow!(e)))
                .collect::<anyhow::Result<Vec<_>>>()?;
            bench_learner(&variants, Duration::from_secs_f64(seconds), rounds as usize)
        }
        BenchCommand::Env { seconds, task, assets } => {
            anyhow::ensure!(seconds.is_finite() && seconds > 0.0, "--seconds must be positive, got {seconds}");
            let budget = Duration::from_secs_f64(seconds);
            let assets = Assets::locate(assets.as_deref());
            println!(
                "env steps per second, single thread, best of 5 interleaved rounds, {seconds} s per figure, uniform random actions"
            );
            println!(
                "{:<16} {:>12} {:>12} {:>12} {:>12} {:>14}",
                "task", "raw mujoco", "plain task", "ENE n_f 0.9", "ENE n_f 0.99", "0.99 overhead"
            );
            for name in task.map_or(TaskName::ALL.to_vec(), |t| vec![t]) {
                bench_task(name, &assets, budget)?;
            }
            Ok(())
        }
    }
}

/// 4096 pre-drawn actions, so every figure pays the same (nil) action cost.
fn actions(spec: &TaskSpec) -> Vec<Vec<f64>> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    (0..4096)
        .map(|_| spec.action_low.iter().zip(&spec.action_high).map(|(l, h)| rng.random_range(*l..*h)).collect())
        .collect()
}

/// One benchmarked way of taking an env step.
type StepVariant = Box<dyn FnMut(&[f64])>;

fn bench_task(name: TaskName, assets: &Assets, budget: Duration) -> anyhow::Result<()> {
    let config = TaskConfig::new(name);
    let make = || Task::new(config, assets).with_context(|| format!("cannot create {name}"));
    let spec = make()?.spec().clone();
    let actions = actions(&spec);

    // Episode lengths of the plain task under these actions, so raw physics
    // resets where the task would (a fallen Hopper is slower to simulate).
    let mut probe = make()?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    probe.reset(&mut rng);
    let mut episode_lengths = Vec::new();
    for action in actions.iter().cycle().take(20_000) {
        let step = probe.step(action).expect("valid action");
        if step.terminated || step.truncated {
            episode_lengths.push(probe.episode_steps());
            probe.reset(&mut rng);
        }
    }
    let episode_lengths = if episode_lengths.is_empty() { vec![tasks::EPISODE_STEPS] } else { episode_lengths };

    let mut physics = tasks::Physics::new(name, assets)?;
    let (mut episode, mut in_episode) = (0, 0);
    let raw = move |action: &[f64]| {
        physics.step(action);
        in_episode += 1;
        if in_episode == episode_lengths[episode % episode_lengths.len()] {
            physics.reset();
            (episode, in_episode) = (episode + 1, 0);
        }
    };

    let mut task = make()?;
    task.reset(&mut rng);
    let plain = move |action: &[f64]| {
        let step = task.step(action).expect("valid action");
        if step.terminated || step.truncated {
            task.reset(&mut rng);
        }
    };

    let noisy = |n_f: f64| -> anyhow::Result<StepVariant> {
        let spec = NoiseSpec { noise_fraction: NoiseFraction::new(n_f)?, ..NoiseSpec::default() };
        let mut env = NoisyTask::new(make()?, &spec, 3, 0)?;
        env.reset(0);
        Ok(Box::new(move |action: &[f64]| {
            // A policy reads every observation (the noise is generated lazily).
            std::hint::black_box(env.observation());
            let step = env.step(action).expect("valid action");
            if step.terminated || step.truncated {
                env.reset(0);
            }
        }))
    };
    let mut variants: Vec<StepVariant> = vec![Box::new(raw), Box::new(plain), noisy(0.9)?, noisy(0.99)?];

    // Interleaved rounds, best of each: another process's load then hurts
    // every variant alike instead of whichever ran during it.
    const ROUNDS: u32 = 5;
    let mut best = vec![0.0f64; variants.len()];
    let mut offset = 0;
    for _ in 0..ROUNDS {
        for (variant, best) in variants.iter_mut().zip(&mut best) {
            let (per_second, calls) = rate(budget / ROUNDS, |i| variant(&actions[(offset + i) % actions.len()]));
            offset += calls;
            *best = best.max(per_second);
        }
    }
    let (raw, plain, ene_90, ene_99) = (best[0], best[1], best[2], best[3]);
    println!(
        "{:<16} {:>12.0} {:>12.0} {:>12.0} {:>12.0} {:>13.1}%",
        name.id(),
        raw,
        plain,
        ene_90,
        ene_99,
        (plain / ene_99 - 1.0) * 100.0
    );
    Ok(())
}

/// Calls `f(i)` for i = 0, 1, ... until `budget` has passed; returns
/// (calls per second, calls).
/// The products of an update (batch 100): (what, n_in, n_out).
const KERNEL_SHAPES: [(&str, usize, usize); 4] = [
    ("hidden 256 x 256", 256, 256),
    ("input layer, HalfCheetah n_f 0.9", 170, 256),
    ("input layer, HalfCheetah", 17, 256),
    ("SAC actor head", 256, 12),
];

fn bench_kernels(budget: Duration, rounds: usize) -> anyhow::Result<()> {
    use nn::roofline::{Product, fma_peak, product_speed};
    let peak = fma_peak(budget.max(Duration::from_millis(200)))
        .context("this CPU has no AVX2 and FMA: the peak measurement needs them")?;
    println!("f32 FMA peak, one thread: {:.1} GFLOP/s ({})", peak.gflops, peak.instructions);
    println!("{:<34} {:<12} {:>8} {:>7}", "layer (batch 100)", "product", "GFLOP/s", "% peak");
    for (what, n_in, n_out) in KERNEL_SHAPES {
        for (name, product) in
            [("forward", Product::Forward), ("input grad", Product::InputGrad), ("weight grad", Product::WeightGrad)]
        {
            let gflops = product_speed(product, 100, n_in, n_out, budget, rounds);
            println!("{what:<34} {name:<12} {gflops:>8.1} {:>6.0}%", 100.0 * gflops / peak.gflops);
        }
    }
    Ok(())
}

fn rate(budget: Duration, mut f: impl FnMut(usize)) -> (f64, usize) {
    let start = Instant::now();
    let mut calls = 0usize;
    while start.elapsed() < budget {
        for _ in 0..64 {
            f(calls);
            calls += 1;
        }
    }
    (calls as f64 / start.elapsed().as_secs_f64(), calls)
}

/// The learner cases: (label, original dim, action dim, n_f).
const LEARNER_CASES: [(&str, usize, usize, f64); 5] = [
    ("HalfCheetah", 17, 6, 0.0),
    ("HalfCheetah", 17, 6, 0.9),
    ("HalfCheetah", 17, 6, 0.98),
    ("HalfCheetah", 17, 6, 0.99),
    ("Humanoid", 376, 17, 0.9),
];

/// One learner case, built once and measured in every round.
struct LearnerCase {
    variant: agents::Variant,
    label: &'static str,
    n_f: f64,
    d_ene: usize,
    agent: agents::Agent<f32>,
    replay: replay::ReplayBuffer,
    batch: replay::Batch,
    rng: Xoshiro256PlusPlus,
    /// Updates per second of each round: update only, and with replay sampling.
    update_only: Vec<f64>,
    with_replay: Vec<f64>,
}

impl LearnerCase {
    fn new(
        variant: agents::Variant,
        (label, d_og, actions, n_f): (&'static str, usize, usize, f64),
    ) -> anyhow::Result<Self> {
        let spec = NoiseSpec { noise_fraction: NoiseFraction::new(n_f)?, ..NoiseSpec::default() };
        let source = noise::NoiseSource::new(&spec, d_og, 1)?;
        let d_ene = source.noisy_dim();
        let config = agents::AgentConfig::paper(variant);
        let (low, high) = (vec![-1.0; actions], vec![1.0; actions]);
        let agent = agents::Agent::<f32>::new(config, d_ene, &low, &high, 2)?;
        let mut replay = replay::ReplayBuffer::new(replay::ReplayConfig::default(), source, actions)?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let original: Vec<f32> = (0..d_og).map(|i| (i as f32 * 0.1).sin()).collect();
        let action: Vec<f32> = vec![0.1; actions];
        let stream = noise::actor_stream(1, 0);
        for i in 0..5_000u64 {
            let key = |obs_index| noise::NoiseKey { stream, obs_index, permutation: 0 };
            replay.push(replay::TransitionRef {
                obs: &original,
                obs_key: key(2 * i),
                action: &action,
                reward: rng.random_range(-1.0..1.0),
                terminated: i % 50 == 0,
                next_obs: &original,
                next_obs_key: key(2 * i + 1),
            })?;
        }
        let mut batch = learner::new_batch(100, d_ene, actions);
        replay.sample(
            100,
            &mut rng,
            &mut batch,
            replay::Draws { obs: agents::OBS_PASSES, next_obs: agents::NEXT_OBS_PASSES },
        )?;
        let mut case = LearnerCase {
            variant,
            label,
            n_f,
            d_ene,
            agent,
            replay,
            batch,
            rng,
            update_only: Vec::new(),
            with_replay: Vec::new(),
        };
        case.update();
        Ok(case)
    }

    /// An update on the batch as sampled in the constructor, with a noise draw per pass.
    fn update(&mut self) {
        let (batch, passes) = (&self.batch, self.agent.passes());
        self.agent
            .update(agents::BatchRef {
                obs: &batch.obs[..passes.obs],
                actions: &batch.actions,
                rewards: &batch.rewards,
                terminated: &batch.terminated,
                next_obs: &batch.next_obs[..passes.next_obs],
            })
            .expect("well-formed batch");
    }

    /// One round: half the budget updating on a fixed batch, half sampling a batch first.
    fn measure(&mut self, budget: Duration) {
        let (update_only, _) = timed(budget / 2, || self.update());
        let (with_replay, _) = timed(budget / 2, || {
            learner::sample_and_update(&mut self.agent, &mut self.replay, &mut self.rng, &mut self.batch)
                .expect("non-empty buffer, well-formed batch");
        });
        self.update_only.push(update_only);
        self.with_replay.push(with_replay);
    }
}

fn bench_learner(variants: &[agents::Variant], budget: Duration, rounds: usize) -> anyhow::Result<()> {
    println!(
        "learner updates per second, batch 100, hidden 256, {budget:?} per case and round, median of {rounds} \
         round(s), {} threads (rayon's pool: every core unless RAYON_NUM_THREADS says otherwise)",
        nn::compute::pool_threads()
    );
    println!(
        "'update' excludes replay sampling; 'with replay' samples a compact batch first (a fresh noise draw for every \
         forward pass, the default semantics)"
    );
    // The roofline: this CPU's own limit, so that a figure reads the same on any machine.
    let peak = nn::roofline::fma_peak(Duration::from_millis(300));
    match peak {
        Some(p) => println!(
            "f32 FMA peak of one thread here: {:.1} GFLOP/s ({}); '% peak' is GFLOP/s over {} times that",
            p.gflops,
            p.instructions,
            nn::compute::pool_threads()
        ),
        None => println!("no f32 FMA peak: this CPU has no AVX2 and FMA"),
    }
    let mut cases = Vec::new();
    for &variant in variants {
        for case in LEARNER_CASES {
            cases.push(LearnerCase::new(variant, case)?);
        }
    }
    for round in 1..=rounds {
        eprintln!("round {round}/{rounds}");
        for case in &mut cases {
            case.measure(budget);
        }
    }
    println!(
        "{:<16} {:<12} {:>6} {:>7} {:>10} {:>12} {:>10} {:>7} {:>12}   update/s of each round",
        "algorithm", "inputs", "n_f", "d_ene", "GFLOP/upd", "update/s", "GFLOP/s", "% peak", "with replay/s"
    );
    let threads = nn::compute::pool_threads() as f64;
    for case in &cases {
        let flops = agents::update_flops(&case.agent, 100);
        let update_only = median(&case.update_only);
        let all: Vec<String> = case.update_only.iter().map(|u| format!("{u:.0}")).collect();
        let gflops = update_only * flops / 1e9;
        let percent = peak.map_or(String::new(), |p| format!("{:.0}%", 100.0 * gflops / (p.gflops * threads)));
        println!(
            "{:<16} {:<12} {:>6} {:>7} {:>10.3} {:>12.1} {:>10.1} {:>7} {:>12.1}   {}",
            case.variant.to_string(),
            case.label,
            case.n_f,
            case.d_ene,
            flops / 1e9,
            update_only,
            gflops,
            percent,
            median(&case.with_replay),
            all.join(" ")
        );
    }
    Ok(())
}

/// The setting every case of `anf bench train` shares.
struct TrainBench {
    task: TaskArgs,
    random_steps: u64,
    seed: u64,
    float_mode: FloatMode,
}

fn bench_train(
    setting: &TrainBench,
    variants: &[agents::Variant],
    fractions: &[NoiseFraction],
    at: &[u64],
) -> anyhow::Result<()> {
    let train_steps = *at.iter().max().expect("at least one window");
    println!(
        "training speed through real runs: {}, {} random steps, then one update per env step (train-local's loop), \
         seed {}, float mode {}, {} threads",
        setting.task.task,
        setting.random_steps,
        setting.seed,
        setting.float_mode.name(),
        nn::compute::pool_threads()
    );
    println!(
        "updates/s over the 1000 updates ending at each update count (wall clock, env steps included; \
         evaluations only at the start and the end, outside every window)"
    );
    let header: Vec<String> = at.iter().map(|u| format!("{}k", u / 1000)).collect();
    println!("{:<16} {:>5} {}   {:>10} {:>8}", "algorithm", "n_f", pad_all(&header), "mean upd/s", "minutes");
    for &variant in variants {
        for &noise_fraction in fractions {
            let noise = NoiseSpec { noise_fraction, ..NoiseSpec::default() };
            let config = runconfig::TrainConfig {
                random_steps: setting.random_steps,
                train_steps,
                eval_every: train_steps,
                eval_episodes: 1,
                ..runconfig::TrainConfig::paper(
                    setting.task.config(),
                    noise,
                    agents::AgentConfig::paper(variant),
                    setting.seed,
                )
            };
            let mut windows = std::collections::BTreeMap::new();
            let mut last_report = Instant::now();
            let mut on_progress = |p: &local::LocalProgress| {
                if p.updates > 0 && p.updates.is_multiple_of(1000) {
                    windows.insert(p.updates, p.updates_per_second);
                }
                if last_report.elapsed() > Duration::from_secs(30) {
                    eprintln!(
                        "  {variant} n_f {}: update {} ({:.0}/s)",
                        noise_fraction.get(),
                        p.updates,
                        p.updates_per_second
                    );
                    last_report = Instant::now();
                }
            };
            let started = Instant::now();
            local::train_local(&config, &setting.task.assets(), None, &mut on_progress)
                .with_context(|| format!("benchmark run of {variant} at n_f {} failed", noise_fraction.get()))?;
            let minutes = started.elapsed().as_secs_f64() / 60.0;
            let cells: Vec<String> =
                at.iter().map(|u| windows.get(u).map_or("-".to_owned(), |r| format!("{r:.0}"))).collect();
            let mean = windows.values().sum::<f64>() / windows.len().max(1) as f64;
            println!(
                "{:<16} {:>5} {}   {:>10.1} {:>8.1}",
                variant.to_string(),
                noise_fraction.get(),
                pad_all(&cells),
                mean,
                minutes
            );
        }
    }
    Ok(())
}

/// Right-aligned cells of width 7, one space apart.
fn pad_all(cells: &[String]) -> String {
    cells.iter().map(|c| format!("{c:>7}")).collect::<Vec<_>>().join(" ")
}

/// Calls `f` until `budget` has passed; returns (calls per second, calls).
fn timed(budget: Duration, mut f: impl FnMut()) -> (f64, usize) {
    let start = Instant::now();
    let mut calls = 0usize;
    while start.elapsed() < budget {
        f();
        calls += 1;
    }
    (calls as f64 / start.elapsed().as_secs_f64(), calls)
}

pub fn bench_system(steps: u64, ratio: runconfig::ReplayRatio, updates: u64) -> anyhow::Result<()> {
    let words = |s: &str| s.split_whitespace().map(str::to_owned).collect::<Vec<_>>();
    println!(
        "actor-only throughput: HalfCheetah-v3, n_f 0.9, uniform random actions, learner taking in without training"
    );
    println!(
        "(plain: the plain task stepped in this process for 2 s just before, as in `anf bench env`; the two vCPUs \
         of a VM may differ by several percent)"
    );
    println!("  (3 runs each, each after its own plain-task measurement; the run with the median share is shown)");
    println!("{:>7} {:>16} {:>16} {:>13}   all runs", "actors", "env steps/s", "plain task", "per actor");
    for actors in [1u32, 2, 4] {
        let args = words(&format!(
            "train --task HalfCheetah-v3 --noise-fraction 0.9 --random-steps {steps} --steps 0 --actors {actors} --max-lead 4096"
        ));
        let mut runs = Vec::new();
        for _ in 0..3 {
            let plain = plain_task_rate(Duration::from_secs(2))?;
            let env_rate = system_run(&args)?.env_steps;
            runs.push((env_rate / f64::from(actors) / plain * 100.0, env_rate, plain));
        }
        runs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let all = runs.iter().map(|r| format!("{:.0} ({:.1}%)", r.1, r.0)).collect::<Vec<_>>().join(", ");
        let (per_actor, env_rate, plain) = runs[1];
        println!("{actors:>7} {env_rate:>16.0} {plain:>16.0} {per_actor:>12.1}%   {all}");
    }
    println!();
    println!(
        "params broadcast latency (publish -> both subscribers woken by the progress event hold the decoded policy), real iceoryx2"
    );
    for (label, d_og, actions) in
        [("HalfCheetah n_f 0.9 ANF-SAC", 17usize, 6usize), ("Humanoid n_f 0.9 ANF-SAC", 376, 17)]
    {
        let latency = broadcast_latency(d_og, actions)?;
        println!("  {label}: median {:.0} us, max {:.0} us over 200 publishes", latency.0, latency.1);
    }
    println!();
    let (p, q) = ratio.fraction();
    let train_steps = (u128::from(updates) * u128::from(q)).div_ceil(u128::from(p));
    println!(
        "full training, HalfCheetah-v3 n_f 0.9 ANF-SAC, replay ratio {ratio}: 1000 random + {train_steps} training \
         steps ({updates} updates)"
    );
    let base = format!(
        "--task HalfCheetah-v3 --noise-fraction 0.9 --algorithm ANF-SAC --random-steps 1000 --steps {train_steps} \
         --replay-ratio {ratio} --eval-every {} --eval-episodes 1",
        train_steps.div_ceil(2)
    );
    println!(
        "  (env steps/s and updates/s from the end of the first metrics block to the last, on the learner's wall \
         clock; policy lag in updates, mean over those blocks; best of 2 runs by updates/s)"
    );
    let best = |command: &str| -> anyhow::Result<TrainingRates> {
        let runs = [
            training_rates(&system_run(&words(command))?.metrics)?,
            training_rates(&system_run(&words(command))?.metrics)?,
        ];
        Ok(runs.into_iter().max_by(|a, b| a.updates.total_cmp(&b.updates)).expect("two runs"))
    };
    println!("{:>30} {:>12} {:>11} {:>11}", "", "env steps/s", "updates/s", "policy lag");
    let line = |label: &str, r: &TrainingRates| {
        println!("{label:>30} {:>12.1} {:>11.1} {:>11.1}", r.env_steps, r.updates, r.policy_lag);
    };
    let local = best(&format!("train-local {base}"))?;
    line("train-local", &local);
    line("train, lockstep", &best(&format!("train {base} --lockstep"))?);
    for actors in [1, 2, 4] {
        line(&format!("train, {actors} actors, max lead 64"), &best(&format!("train {base} --actors {actors}"))?);
    }
    Ok(())
}

/// Env steps/s of the plain HalfCheetah task in this process.
fn plain_task_rate(budget: Duration) -> anyhow::Result<f64> {
    let mut task = Task::new(TaskConfig::new(TaskName::HalfCheetah), &Assets::locate(None))?;
    let actions = actions(task.spec());
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    task.reset(&mut rng);
    let (per_second, _) = rate(budget, |i| {
        let step = task.step(&actions[i % actions.len()]).expect("valid action");
        if step.terminated || step.truncated {
            task.reset(&mut rng);
        }
    });
    Ok(per_second)
}

/// (median, max) microseconds from the learner's publish until both
/// subscriber threads hold the new params as a policy they can act with.
/// The subscribers sleep on the progress event, as a waiting actor does
/// (spinning readers on a 2-core machine would measure the scheduler), then
/// take the snapshot and build the policy; they report back on a channel.
fn broadcast_latency(d_og: usize, actions: usize) -> anyhow::Result<(f64, f64)> {
    use protocol::Role;
    use std::sync::{Barrier, mpsc};
    use transport_shm::{Capacity, ParamsPublisher, ParamsSubscriber, ProcessNode, ProgressListener, ProgressNotifier};
    let run = protocol::RunId::new(&format!("bench{}", std::process::id()))?;
    let capacity = Capacity { max_actors: 2, max_eval_actors: 0 };
    let spec = NoiseSpec { noise_fraction: NoiseFraction::new(0.9)?, ..NoiseSpec::default() };
    let d_ene = noise::NoiseSource::new(&spec, d_og, 0)?.noisy_dim();
    let (low, high) = (vec![-1.0; actions], vec![1.0; actions]);
    let agent = agents::Agent::<f32>::new(
        agents::AgentConfig::paper("ANF-SAC".parse().map_err(|e| anyhow::anyhow!("{e}"))?),
        d_ene,
        &low,
        &high,
        0,
    )?;
    let mut snapshot = params::snapshot_of(agent.actor(), agent.head(), 0, &low, &high);
    let learner = ProcessNode::new(&run, Role::Learner, 0, capacity)?;
    let publisher = ParamsPublisher::open(&learner, snapshot.encoded_len())?;
    let notifier = ProgressNotifier::open(&learner)?;
    let rounds = 200u64;
    let ready = Barrier::new(3);
    let (ack, acks) = mpsc::channel::<u64>();
    let mut latencies = Vec::new();
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let subscribers: Vec<_> = (0..2u32)
            .map(|id| {
                let (run, ready, ack, low, high) = (&run, &ready, ack.clone(), &low, &high);
                scope.spawn(move || -> anyhow::Result<()> {
                    nn::compute::set_thread_float_mode(FloatMode::Flush)?;
                    let node = ProcessNode::new(run, Role::Actor, id, capacity)?;
                    let mut params = ParamsSubscriber::open(&node)?;
                    let listener = ProgressListener::open(&node)?;
                    ready.wait();
                    let mut newest = 0;
                    while newest < rounds {
                        listener.wait(Duration::from_secs(10))?;
                        if let Some(s) = params.receive_latest()?
                            && s.policy_version > newest
                        {
                            let policy = params::policy_of(&s, 0.1, low, high)?;
                            std::hint::black_box(&policy);
                            newest = s.policy_version;
                            ack.send(newest)?;
                        }
                    }
                    Ok(())
                })
            })
            .collect();
        ready.wait();
        for version in 1..=rounds {
            snapshot.policy_version = version;
            let sent = Instant::now();
            publisher.publish(&snapshot)?;
            notifier.notify()?;
            for _ in 0..2 {
                let got = acks.recv_timeout(Duration::from_secs(10)).context("a subscriber did not get the params")?;
                anyhow::ensure!(got == version, "a subscriber got version {got}, expected {version}");
            }
            latencies.push(sent.elapsed().as_secs_f64() * 1e6);
        }
        for s in subscribers {
            s.join().map_err(|_| anyhow::anyhow!("subscriber thread panicked"))??;
        }
        Ok(())
    })?;
    drop((publisher, notifier, learner));
    let _ = transport_shm::remove_run_resources(&run);
    latencies.sort_by(f64::total_cmp);
    Ok((latencies[latencies.len() / 2], *latencies.last().expect("rounds > 0")))
}
