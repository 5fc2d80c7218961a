//! Learning checks that can fail and stay fast: a contextual bandit where only
//! a few of many inputs matter.

use agents::{Agent, AgentConfig, BatchRef, Topology, Variant};
use nalgebra::{DMatrix, DVector};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

const RELEVANT: usize = 4;
const OBS: usize = 60;
const ACTIONS: usize = 2;

/// One-step episodes: reward -(a - target(obs))^2 summed over actions,
/// where the target depends on the first RELEVANT features only.
fn target(obs: &DMatrix<f32>, i: usize) -> [f32; ACTIONS] {
    [(obs[(i, 0)] + obs[(i, 1)]).tanh() * 0.8, (obs[(i, 2)] - obs[(i, 3)]).tanh() * 0.8]
}

fn random_batch(n: usize, rng: &mut Xoshiro256PlusPlus) -> (DMatrix<f32>, DMatrix<f32>, DVector<f32>) {
    let obs = DMatrix::from_fn(n, OBS, |_, j| {
        if j < RELEVANT { rng.random_range(-1.0..1.0) } else { rng.sample::<f32, _>(StandardNormal) }
    });
    let actions = DMatrix::from_fn(n, ACTIONS, |_, _| rng.random_range(-1.0..1.0));
    let rewards = DVector::from_fn(n, |i, _| {
        let t = target(&obs, i);
        -(0..ACTIONS).map(|j| (actions[(i, j)] - t[j]).powi(2)).sum::<f32>()
    });
    (obs, actions, rewards)
}

fn train(name: &str, updates: u64) -> Agent<f32> {
    let mut config = AgentConfig::paper(name.parse::<Variant>().unwrap());
    config.topology_period = 100;
    let mut agent = Agent::<f32>::new(config, OBS, &[-1.0; ACTIONS], &[1.0; ACTIONS], 5).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(6);
    let terminated = DVector::from_element(100, 1.0f32);
    for _ in 0..updates {
        let (obs, actions, rewards) = random_batch(100, &mut rng);
        let obs = std::slice::from_ref(&obs);
        let batch = BatchRef { obs, actions: &actions, rewards: &rewards, terminated: &terminated, next_obs: obs };
        agent.update(batch).unwrap();
    }
    agent
}

fn policy_error(agent: &mut Agent<f32>) -> f32 {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    let (obs, _, _) = random_batch(200, &mut rng);
    let mut total = 0.0;
    for i in 0..200 {
        let row: Vec<f32> = (0..OBS).map(|j| obs[(i, j)]).collect();
        let action = agent.act(&row, None::<&mut Xoshiro256PlusPlus>).unwrap();
        let t = target(&obs, i);
        total += (0..ACTIONS).map(|j| (action[j] as f32 - t[j]).powi(2)).sum::<f32>();
    }
    total / 200.0
}

#[test]
fn anf_moves_connections_onto_the_relevant_inputs() {
    let mut agent = train("ANF-SAC", 2000);
    let initial = 256.0 * (1.0 - 0.8);
    let relevant: Vec<usize> = (0..RELEVANT).collect();
    let stats = agent.connectivity(&relevant);
    for c in &stats {
        eprintln!("{}: relevant {:.1}, noise {:.1} (initially {initial:.1})", c.network, c.mean_original, c.mean_noise);
    }
    for c in &stats {
        assert!(
            c.mean_original > initial * 1.25,
            "{}: relevant inputs have {:.1} connections",
            c.network,
            c.mean_original
        );
        assert!(c.mean_noise < initial, "{}: noise inputs have {:.1} connections", c.network, c.mean_noise);
    }
    let Topology::Anf { .. } = agent.config().topology else { panic!("ANF expected") };
    let error = policy_error(&mut agent);
    // Acting at random scores about 0.9; zero actions about 0.35.
    assert!(error < 0.1, "the policy did not learn the bandit: squared error {error}");
}

#[test]
fn static_anf_keeps_its_mask() {
    let agent = train("Static-ANF-SAC", 300);
    let before = Agent::<f32>::new(agent.config().clone(), OBS, &[-1.0; ACTIONS], &[1.0; ACTIONS], 5).unwrap();
    let relevant: Vec<usize> = (0..RELEVANT).collect();
    let per_input = |a: &Agent<f32>| a.connectivity(&relevant).into_iter().map(|c| c.per_input).collect::<Vec<_>>();
    assert_eq!(per_input(&agent), per_input(&before));
}
