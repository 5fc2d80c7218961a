//! The extremely noisy environment on real MuJoCo tasks: regeneration from
//! the compact key, PENE timing, seeded reproducibility, imitated noise.

use noise::{FeatureHistograms, NoiseDistribution, NoiseFraction, NoiseSource, NoiseSpec};
use std::sync::Arc;
use tasks::{Assets, NoisyTask, RecordingPolicy, Task, TaskConfig, TaskName, record_histograms};

fn task(name: TaskName) -> Task {
    Task::new(TaskConfig::new(name), &Assets::locate(None)).unwrap()
}

fn spec(n_f: f64, permute_every: Option<u64>) -> NoiseSpec {
    NoiseSpec { noise_fraction: NoiseFraction::new(n_f).unwrap(), permute_every, ..NoiseSpec::default() }
}

fn bits(values: &[f32]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}

/// Steps `env` for `steps` steps with a fixed action pattern, resetting at
/// episode ends, and checks after every emitted observation that `source`
/// regenerates it from the compact form.
fn assert_regenerates(env: &mut NoisyTask, source: &mut NoiseSource, steps: usize) -> usize {
    let action_dim = env.task_spec().action_dim;
    let mut regenerated = vec![0.0f32; env.obs_dim()];
    let mut checked = 0;
    // Every step a training step: a PENE's permutation changes at the resets after each T_p.
    env.reset(0);
    for t in 0..steps {
        source.noisy_observation(env.original(), env.key(), &mut regenerated);
        assert_eq!(bits(&regenerated), bits(env.observation()), "observation {t} differs");
        checked += 1;
        let action: Vec<f64> = (0..action_dim).map(|i| ((t * 7 + i * 3) % 11) as f64 / 11.0 - 0.45).collect();
        let step = env.step(&action).unwrap();
        if step.terminated || step.truncated {
            source.noisy_observation(env.original(), env.key(), &mut regenerated);
            assert_eq!(bits(&regenerated), bits(env.observation()), "final observation of an episode differs");
            env.reset(env.permutation_for(t as u64 + 1));
        }
    }
    checked
}

#[test]
fn regenerated_observations_are_bit_identical() {
    for (name, n_f, permute) in
        [(TaskName::HalfCheetah, 0.99, None), (TaskName::Hopper, 0.9, Some(150)), (TaskName::Humanoid, 0.9, Some(40))]
    {
        let spec = spec(n_f, permute);
        let mut env = NoisyTask::new(task(name), &spec, 11, 3).unwrap();
        let mut learner_side = NoiseSource::new(&spec, env.task_spec().obs_dim, 11).unwrap();
        let checked = assert_regenerates(&mut env, &mut learner_side, 400);
        assert_eq!(checked, 400, "{name}");
    }
}

#[test]
fn original_features_come_first_unpermuted() {
    let mut env = NoisyTask::new(task(TaskName::Walker2d), &spec(0.95, None), 1, 0).unwrap();
    env.reset(0);
    env.step(&[0.1; 6]).unwrap();
    let original: Vec<f32> = env.task().observation().iter().map(|&v| v as f32).collect();
    assert_eq!(env.obs_dim(), 340);
    assert_eq!(&env.observation()[..17], &original[..]);
    assert_eq!(env.original(), &original[..]);
}

#[test]
fn pene_switches_permutation_at_the_first_reset_after_each_period() {
    let mut env = NoisyTask::new(task(TaskName::HalfCheetah), &spec(0.9, Some(1500)), 5, 0).unwrap();
    assert_eq!([env.permutation_for(1499), env.permutation_for(1500), env.permutation_for(3000)], [0, 1, 2]);
    // The trainer's clock: every step here is a training step.
    env.reset(env.permutation_for(0));
    let mut permutation_at_step = Vec::new();
    for train_step in 1..=3000 {
        let step = env.step(&[0.0; 6]).unwrap();
        permutation_at_step.push(env.key().permutation);
        if step.truncated {
            env.reset(env.permutation_for(train_step));
        }
    }
    // Episodes last 1000 steps. The first period ends at step 1500, in the
    // middle of episode 2, so permutation 1 starts with episode 3 (steps
    // 2001-3000) and the reset after step 3000 starts permutation 2.
    assert!(permutation_at_step[..2000].iter().all(|&p| p == 0), "no switch inside an episode");
    assert!(permutation_at_step[2000..].iter().all(|&p| p == 1), "permutation 1 from the episode after step 2000");
    assert_eq!(env.key().permutation, 2, "the reset at step 3000 starts permutation 2");
    // The original features moved.
    let mut source = env.noise_source().clone();
    let positions = source.original_positions(2);
    assert_ne!(positions, (0..17).collect::<Vec<_>>());
    for (feature, &position) in positions.iter().enumerate() {
        let original = env.original()[feature];
        assert_eq!(env.observation()[position], original);
    }
}

#[test]
fn same_seed_and_actor_reproduce_other_actor_differs() {
    let run = |actor: u32| {
        let mut env = NoisyTask::new(task(TaskName::Hopper), &spec(0.8, None), 42, actor).unwrap();
        let mut trace = bits(env.reset(0));
        for _ in 0..30 {
            let step = env.step(&[0.2, -0.3, 0.1]).unwrap();
            trace.extend(bits(env.observation()));
            if step.terminated {
                trace.extend(bits(env.reset(0)));
            }
        }
        trace
    };
    assert_eq!(run(0), run(0));
    assert_ne!(run(0), run(1));
}

#[test]
fn imitated_noise_stays_inside_each_imitated_feature_range() {
    let assets = Assets::locate(None);
    let config = TaskConfig::new(TaskName::Hopper);
    let histograms = Arc::new(record_histograms(config, &assets, RecordingPolicy::Random, 3000, 20, 9).unwrap());
    assert_eq!((histograms.features.len(), histograms.steps), (11, 3000));
    let spec = NoiseSpec {
        noise_fraction: NoiseFraction::new(0.9).unwrap(),
        distribution: NoiseDistribution::Imitated { histograms: "in-memory".into(), sha256: None },
        permute_every: None,
    };
    let source = NoiseSource::with_histograms(&spec, 11, 4, histograms.clone()).unwrap();
    let mut env = NoisyTask::with_source(task(TaskName::Hopper), source.clone(), 4, 0);
    let mut learner_side = source;
    assert_regenerates(&mut env, &mut learner_side, 100);
    let obs = env.observation();
    for (k, &value) in obs[11..].iter().enumerate() {
        let edges = &histograms.features[k % 11].edges;
        let (low, high) = (edges[0] as f32, *edges.last().unwrap() as f32);
        assert!(low <= value && value <= high, "noise feature {k} = {value} outside [{low}, {high}]");
    }
    let path = std::env::temp_dir().join(format!("anf-imitated-{}.json", std::process::id()));
    histograms.save(&path).unwrap();
    assert_eq!(&FeatureHistograms::load(&path).unwrap(), histograms.as_ref());
    let wrong_task = NoiseSource::new(
        &NoiseSpec { distribution: NoiseDistribution::Imitated { histograms: path, sha256: None }, ..spec },
        17,
        0,
    );
    assert!(wrong_task.unwrap_err().to_string().contains("11 features but the task has 17"));
}

/// `TaskName::dims` (used without MuJoCo, e.g. by reports) agrees with the loaded models.
#[test]
fn task_dimensions_without_the_model_match_the_loaded_task() {
    for name in tasks::TaskName::ALL {
        let spec = task(name).spec().clone();
        assert_eq!(name.dims(), (spec.obs_dim, spec.action_dim), "{name:?}");
    }
}

/// One step of a fixed action pattern; at an episode's end the next one starts. Returns the
/// bits of everything the step produced: reward, flags, the noisy observation and its key.
fn pattern_step(env: &mut NoisyTask, t: usize) -> (u64, bool, bool, Vec<u32>, (u64, u64, u32)) {
    let action_dim = env.task_spec().action_dim;
    let action: Vec<f64> = (0..action_dim).map(|i| ((t * 5 + i * 7) % 13) as f64 / 13.0 - 0.5).collect();
    let step = env.step(&action).unwrap();
    let key = env.key();
    let out = (
        step.reward.to_bits(),
        step.terminated,
        step.truncated,
        bits(env.observation()),
        (key.stream, key.obs_index, key.permutation),
    );
    if step.terminated || step.truncated {
        env.reset(1);
    }
    out
}

#[test]
fn a_saved_state_continues_every_task_bit_for_bit() {
    for name in [TaskName::HalfCheetah, TaskName::Hopper, TaskName::Walker2d, TaskName::Humanoid] {
        let noise = spec(0.9, Some(500));
        let mut env = NoisyTask::new(task(name), &noise, 11, 3).unwrap();
        env.reset(0);
        // Mid-episode, with episode ends before and after (the resets draw from the saved
        // reset-noise generator).
        for t in 0..1700 {
            pattern_step(&mut env, t);
        }
        // Through a file, as an actor's state is saved.
        let saved: tasks::NoisyState = serde_json::from_str(&serde_json::to_string(&env.state()).unwrap()).unwrap();
        let expected: Vec<_> = (1700..2600).map(|t| pattern_step(&mut env, t)).collect();
        let mut restored = NoisyTask::new(task(name), &noise, 11, 3).unwrap();
        restored.restore(&saved).unwrap();
        let got: Vec<_> = (1700..2600).map(|t| pattern_step(&mut restored, t)).collect();
        let first_difference = expected.iter().zip(&got).position(|(a, b)| a != b);
        assert_eq!(first_difference, None, "{name:?}: the restored environment differs from step 1700 + this");
        // Another actor's stream is refused.
        let mut other = NoisyTask::new(task(name), &noise, 11, 4).unwrap();
        assert!(matches!(other.restore(&saved), Err(tasks::RestoreError::Stream { .. })), "{name:?}");
    }
}

#[test]
fn a_state_saved_without_the_warm_start_would_drift() {
    // Why the warm start is part of the state: without it the restored Hopper steps differently
    // in the last bits, so a test that restores it is not vacuous.
    let noise = spec(0.5, None);
    let mut env = NoisyTask::new(task(TaskName::Hopper), &noise, 2, 0).unwrap();
    env.reset(0);
    for t in 0..40 {
        pattern_step(&mut env, t);
    }
    let mut saved = env.state();
    let expected: Vec<_> = (40..80).map(|t| pattern_step(&mut env, t)).collect();
    saved.env.qacc_warmstart.iter_mut().for_each(|a| *a = 0.0);
    let mut restored = NoisyTask::new(task(TaskName::Hopper), &noise, 2, 0).unwrap();
    restored.restore(&saved).unwrap();
    let got: Vec<_> = (40..80).map(|t| pattern_step(&mut restored, t)).collect();
    assert_ne!(expected, got);
}
