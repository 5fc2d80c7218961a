//! Alignment with Gym: the Rust tasks replay episodes recorded from
//! gymnasium 1.4.0 + mujoco 2.2.2 (`scripts/record_gym_fixtures.py`) and
//! must reproduce every reward, flag and observation.

use tasks::{Assets, ContactForces, Task, TaskConfig, TaskName};
use tests::{RecordedEpisode, recorded_episodes};

const TOLERANCE: f64 = 1e-9;
/// Humanoid's cfrc_ext features, which Gym's v4 computes and v3 leaves zero.
const HUMANOID_CONTACT: std::ops::Range<usize> = 292..376;

struct Mismatches {
    bit_identical: usize,
    compared: usize,
}

fn replay(episode: &RecordedEpisode, contact_forces: ContactForces) -> Mismatches {
    let name: TaskName = episode.meta.task.parse().unwrap();
    let mut task = Task::new(TaskConfig { name, contact_forces }, &Assets::locate(None)).unwrap();
    let reset_obs = task.set_state(&episode.init.qpos, &episode.init.qvel).unwrap().to_vec();
    let humanoid_v3 = name == TaskName::Humanoid && contact_forces == ContactForces::GymV3Zero;
    let mut counts = Mismatches { bit_identical: 0, compared: 0 };
    let mut compare = |what: &str, ours: &[f64], gym: &[f64]| {
        assert_eq!(ours.len(), gym.len(), "{}: {what} length", episode.name);
        for (i, (a, b)) in ours.iter().zip(gym).enumerate() {
            if humanoid_v3 && HUMANOID_CONTACT.contains(&i) {
                assert_eq!(*a, 0.0, "{}: {what}[{i}] must be zero in Humanoid-v3", episode.name);
                continue;
            }
            assert!((a - b).abs() <= TOLERANCE, "{}: {what}[{i}] = {a}, Gym {b}", episode.name);
            counts.compared += 1;
            counts.bit_identical += usize::from(a.to_bits() == b.to_bits());
        }
    };
    compare("reset obs", &reset_obs, &episode.meta.reset_obs);
    assert_eq!(episode.actions.len(), episode.steps.len());
    for (action, gym) in episode.actions.iter().zip(&episode.steps) {
        let step = task.step(action).unwrap();
        let at = format!("step {}", gym.step);
        let mut gym_reward = gym.reward;
        if name == TaskName::Humanoid && contact_forces == ContactForces::Computed {
            // Gym's v4 charges no contact cost; the corrected v3 does.
            let contact: f64 = gym.obs[HUMANOID_CONTACT].iter().map(|f| f * f).sum();
            gym_reward -= (5e-7 * contact).min(10.0);
        }
        compare(&format!("{at} reward"), &[step.reward], &[gym_reward]);
        assert_eq!(step.terminated, gym.terminated, "{}: {at} terminated", episode.name);
        assert_eq!(step.truncated, gym.truncated, "{}: {at} truncated", episode.name);
        compare(&format!("{at} obs"), task.observation(), &gym.obs);
    }
    counts
}

#[test]
fn every_recorded_episode_is_reproduced() {
    let episodes = recorded_episodes();
    assert_eq!(episodes.len(), 8, "two recorded episodes per task");
    for episode in &episodes {
        let counts = replay(episode, ContactForces::GymV3Zero);
        assert!(counts.compared > 0);
        // MuJoCo 2.2.2 is deterministic and the formulas follow numpy's
        // summation order, so not even the last bit may differ.
        assert_eq!(counts.bit_identical, counts.compared, "{}: values off in the last bits", episode.name);
    }
    let truncated = episodes.iter().filter(|e| e.steps.last().is_some_and(|s| s.truncated)).count();
    let terminated = episodes.iter().filter(|e| e.steps.last().is_some_and(|s| s.terminated)).count();
    assert!(truncated >= 2 && terminated >= 4, "fixtures cover both episode ends");
}

/// Actors step the physics with subnormals flushed (`nn::compute`), as every
/// anf process does; the recorded episodes must still be reproduced to the
/// last bit (so flushing changes nothing Gym computes on them).
#[test]
fn every_recorded_episode_is_reproduced_with_subnormals_flushed() {
    std::thread::spawn(|| {
        nn::compute::set_thread_float_mode(nn::compute::FloatMode::Flush).unwrap();
        assert!(nn::compute::thread_float().is(nn::compute::FloatMode::Flush));
        for episode in &recorded_episodes() {
            for contact_forces in [ContactForces::GymV3Zero, ContactForces::Computed] {
                if contact_forces == ContactForces::Computed && episode.meta.task != "Humanoid-v3" {
                    continue;
                }
                let counts = replay(episode, contact_forces);
                if contact_forces == ContactForces::GymV3Zero {
                    assert_eq!(counts.bit_identical, counts.compared, "{}: values off in the last bits", episode.name);
                }
            }
        }
    })
    .join()
    .unwrap();
}

#[test]
fn humanoid_with_computed_contact_forces_matches_gym_v4_observations() {
    for episode in recorded_episodes().iter().filter(|e| e.meta.task == "Humanoid-v3") {
        replay(episode, ContactForces::Computed);
    }
}
