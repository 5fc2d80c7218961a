//! `anf bench ...`: throughput figures (never asserted by tests).

use anyhow::Context;
use clap::Subcommand;
use noise::{NoiseFraction, NoiseSpec};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use std::path::PathBuf;
use std::sync::Arc;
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
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Env { seconds, task, assets } => {
            anyhow::ensure!(seconds.is_finite() && seconds > 0.0, "--seconds must be positive, got {seconds}");
            let budget = Duration::from_secs_f64(seconds);
            let assets = Assets::locate(assets.as_deref());
            println!("env steps per second, single thread, {seconds} s per figure, uniform random actions");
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

fn bench_task(name: TaskName, assets: &Assets, budget: Duration) -> anyhow::Result<()> {
    let config = TaskConfig::new(name);
    let make = || Task::new(config, assets).with_context(|| format!("cannot create {name}"));
    let spec = make()?.spec().clone();
    let actions = actions(&spec);

    let model = Arc::new(mujoco::Model::from_xml(&assets.verified(name.model_file())?)?);
    let mut data = mujoco::Data::new(model)?;
    let raw = rate(budget, |i| {
        data.ctrl_mut().copy_from_slice(&actions[i % actions.len()]);
        for _ in 0..spec.frame_skip {
            data.step();
        }
    });

    let mut task = make()?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    task.reset(&mut rng);
    let plain = rate(budget, |i| {
        let step = task.step(&actions[i % actions.len()]).expect("valid action");
        if step.terminated || step.truncated {
            task.reset(&mut rng);
        }
    });

    let noisy_rate = |n_f: f64| -> anyhow::Result<f64> {
        let spec = NoiseSpec { noise_fraction: NoiseFraction::new(n_f)?, ..NoiseSpec::default() };
        let mut env = NoisyTask::new(make()?, &spec, 3, 0)?;
        env.reset();
        Ok(rate(budget, |i| {
            let step = env.step(&actions[i % actions.len()]).expect("valid action");
            if step.terminated || step.truncated {
                env.reset();
            }
        }))
    };
    let ene_90 = noisy_rate(0.9)?;
    let ene_99 = noisy_rate(0.99)?;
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

/// Calls `f(i)` for i = 0, 1, ... until `budget` has passed; returns calls/s.
fn rate(budget: Duration, mut f: impl FnMut(usize)) -> f64 {
    let start = Instant::now();
    let mut calls = 0usize;
    while start.elapsed() < budget {
        for _ in 0..64 {
            f(calls);
            calls += 1;
        }
    }
    calls as f64 / start.elapsed().as_secs_f64()
}
