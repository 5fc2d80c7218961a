//! The learner core at replay ratios other than 1: after every transition it takes in, its
//! update count is floor(training transitions x R), checked against an independent integer
//! count; evaluation points and params follow the training-step and update clocks.

use learner::{LearnerCore, fresh_state};
use noise::{NoiseSource, NoiseSpec};
use protocol::{Progress, Transition, TransitionDims, WireNoiseKey};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use runconfig::{ReplayRatio, SyncMode, SystemConfig, TrainConfig};
use std::sync::Arc;
use std::time::Duration;
use taskspec::{TaskConfig, TaskName};
use transport::inprocess::{InProcess, InProcessActor, InProcessLearner};
use transport::{
    EvaluationSink, ParamsSink, ParamsSnapshot, ProgressSink, Received, TransitionSink, TransitionSource,
    TransportError,
};

/// A learner end that sends one made-up transition whenever the learner finds its queue empty,
/// and records every progress and every params version the learner publishes.
struct Feeder {
    learner: InProcessLearner,
    actor: InProcessActor,
    rng: Xoshiro256PlusPlus,
    dims: TransitionDims,
    sent: u64,
    progress: Vec<Progress>,
    params: Vec<u64>,
}

impl TransitionSource for Feeder {
    fn receive(&mut self) -> Result<Option<Received<'_>>, TransportError> {
        if self.learner.queued() == 0 {
            let obs: Vec<f32> = (0..self.dims.original_dim).map(|_| self.rng.random_range(-1.0..1.0)).collect();
            let next_obs: Vec<f32> = (0..self.dims.original_dim).map(|_| self.rng.random_range(-1.0..1.0)).collect();
            let action: Vec<f32> = (0..self.dims.action_dim).map(|_| self.rng.random_range(-1.0..1.0)).collect();
            let step = self.sent;
            self.actor.send(&Transition {
                env_step: step,
                policy_version: 0,
                obs_key: WireNoiseKey::new(0, step, 0),
                next_obs_key: WireNoiseKey::new(0, step + 1, 0),
                reward: self.rng.random_range(-1.0..1.0),
                terminated: false,
                truncated: false,
                obs: &obs,
                next_obs: &next_obs,
                action: &action,
            })?;
            self.sent += 1;
        }
        self.learner.receive()
    }

    fn has_queued(&mut self) -> Result<bool, TransportError> {
        // It makes one up whenever asked.
        Ok(true)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.learner.wait(timeout)
    }

    fn rejected(&self) -> u64 {
        self.learner.rejected()
    }
}

impl ParamsSink for Feeder {
    fn publish_params(&mut self, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        self.params.push(params.policy_version);
        self.learner.publish_params(params)
    }
}

impl ProgressSink for Feeder {
    fn publish_progress(&mut self, progress: &Progress) -> Result<(), TransportError> {
        self.progress.push(*progress);
        self.learner.publish_progress(progress)
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        self.learner.stop_requested()
    }

    fn keep_alive(&mut self) -> Result<(), TransportError> {
        self.learner.keep_alive()
    }
}

/// Evaluation points handed over: (train step, policy version).
#[derive(Default)]
struct Points(Vec<(u64, u64)>);

impl EvaluationSink for Points {
    fn evaluation_point(&mut self, train_step: u64, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        self.0.push((train_step, params.policy_version));
        Ok(())
    }
}

/// The updates a learner owes after each of `steps` training transitions at p/q, counted in
/// whole updates and a remainder (not by multiplying).
fn owed(p: u64, q: u64, steps: u64) -> Vec<u64> {
    let (mut whole, mut remainder) = (0, 0);
    let mut counts = vec![0];
    for _ in 0..steps {
        remainder += p;
        while remainder >= q {
            remainder -= q;
            whole += 1;
        }
        counts.push(whole);
    }
    counts
}

#[test]
fn after_every_transition_the_learner_has_made_floor_of_training_steps_times_r_updates() {
    let seed: u64 = rand::random();
    println!("seed {seed}");
    let (random, train) = (120u64, 36u64);
    for (text, p, q) in [("1/4", 1, 4), ("1/3", 1, 3), ("1", 1, 1), ("2", 2, 1), ("4", 4, 1)] {
        let agent = agents::AgentConfig::paper("SAC".parse().unwrap());
        let mut config = TrainConfig::paper(TaskConfig::new(TaskName::Hopper), NoiseSpec::default(), agent, seed);
        (config.random_steps, config.train_steps, config.eval_every) = (random, train, 9);
        config.replay_ratio = text.parse::<ReplayRatio>().unwrap();
        config.system = SystemConfig { actors: 1, sync: SyncMode::Lockstep, params_every: 1, remote: None };
        config.validate().unwrap();
        let (d_og, actions) = TaskName::Hopper.dims();
        let (low, high) = TaskName::Hopper.action_box();
        let noise = NoiseSource::new(&config.noise, d_og, seed).unwrap();
        let state = fresh_state(&config, noise.clone(), (&low, &high)).unwrap();
        let mut core = LearnerCore::new(&config, state, noise, (&low, &high), None, false);
        let dims = TransitionDims { original_dim: d_og as u32, action_dim: actions as u32 };
        let channels = InProcess::new();
        let mut feeder = Feeder {
            learner: channels.learner(dims),
            actor: channels.actor(dims),
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            dims,
            sent: 0,
            progress: Vec::new(),
            params: Vec::new(),
        };
        let mut points = Points::default();
        let report = core.run(&mut feeder, &mut points, &mut |_| {}).unwrap();
        let expected = owed(p, q, train);
        assert!(report.completed);
        assert_eq!(report.updates, expected[train as usize], "R {text}");
        // Lockstep announces every transition: one progress per count (and the first and last).
        let mut seen = vec![None; (random + train + 1) as usize];
        for progress in &feeder.progress {
            let n = progress.transitions_received;
            let due = expected[n.saturating_sub(random) as usize];
            assert_eq!(progress.updates, due, "R {text}: {} updates after transition {n}", progress.updates);
            assert_eq!(progress.train_steps(), n.saturating_sub(random));
            seen[n as usize] = Some(progress.updates);
        }
        assert!(seen.iter().all(Option::is_some), "R {text}: a transition count without progress");
        // Params after every transition that brought updates, stamped with the update count.
        let mut versions: Vec<u64> = expected.clone();
        versions.dedup();
        assert_eq!(feeder.params, versions, "R {text}: one publication per new update count");
        // Evaluation points on the training clock (every 9 training steps), each with the
        // update count of its step.
        let expected_points: Vec<(u64, u64)> = (0..=train).step_by(9).map(|t| (t, expected[t as usize])).collect();
        assert_eq!(points.0, expected_points, "R {text}");
    }
}
