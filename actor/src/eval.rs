//! The evaluation loop: evaluates the policy of every evaluation point of the
//! run, in order, with deterministic episodes on its own env instance, and
//! writes `eval.csv`. Training never waits for it. The same loop runs in the
//! evaluation actor process (policy files) and in `train-local` (in-process).

use crate::ActorError;
use crate::process::MAX_REFUSED_IN_A_ROW;
use params::policy_of;
use rand::rngs::Xoshiro256PlusPlus;
use runconfig::{EvalLog, EvalRow, TrainConfig};
use std::time::Duration;
use tasks::{Environment, NoisyTask, StepError};
use transport::EvaluationSource;

/// How long the loop sleeps before looking for the next point again (a new point or the end
/// of the run usually wakes it sooner).
const POLL: Duration = Duration::from_millis(200);

/// Evaluates every evaluation point of the run from `source`, skipping those in `evaluated`
/// (a resumed run's rows), until the last point or the end of the run. Rows go to `log` and to
/// `on_row`; returns the number of evaluations done.
pub fn evaluation_loop(
    config: &TrainConfig,
    env: &mut NoisyTask<impl Environment>,
    source: &mut dyn EvaluationSource,
    mut log: Option<&mut EvalLog>,
    evaluated: &[u64],
    on_row: &mut dyn FnMut(EvalRow),
) -> Result<u64, ActorError> {
    let spec = env.task_spec().clone();
    let mut next = 0u64;
    let mut done = 0u64;
    while next <= config.train_steps && config.train_steps > 0 {
        if evaluated.contains(&next) {
            next += config.eval_every;
            continue;
        }
        // Ending is read before looking for the point: a point handed over before the end is
        // then always found.
        let ending = source.run_ending()?;
        let Some(snapshot) = source.policy_at(next)? else {
            if ending {
                break;
            }
            source.wait(POLL)?;
            continue;
        };
        if snapshot.obs_dim as usize != env.obs_dim() || snapshot.action_dim as usize != spec.action_dim {
            return Err(ActorError::PolicyShape {
                train_step: next,
                found: (snapshot.obs_dim, snapshot.action_dim),
                expected: (env.obs_dim() as u32, spec.action_dim as u32),
            });
        }
        let mut policy = policy_of(&snapshot, config.agent.exploration_noise(), &spec.action_low, &spec.action_high)?;
        let mut returns = Vec::with_capacity(config.eval_episodes as usize);
        // The permutation the agent has just been trained on: the one of the training step
        // before this point. At a multiple of T_p the actors switch only at their next episode
        // end, so the new permutation is not what this policy has learned yet (the authors
        // evaluate before their switch); at the run's last step it is one the run never
        // trains on.
        let permutation = env.permutation_for(next.saturating_sub(1));
        let mut refused_in_a_row = 0;
        while returns.len() < config.eval_episodes as usize {
            env.reset(permutation);
            let mut episode_return = 0.0;
            let finished = loop {
                let action = policy.act(env.observation(), None::<&mut Xoshiro256PlusPlus>);
                let step = match env.step(&action) {
                    Ok(step) => step,
                    Err(refusal @ StepError::Refused { .. }) => break Err(refusal),
                    Err(err) => return Err(err.into()),
                };
                episode_return += step.reward;
                if step.terminated || step.truncated {
                    break Ok(episode_return);
                }
            };
            match finished {
                Ok(episode_return) => {
                    refused_in_a_row = 0;
                    returns.push(episode_return);
                    source.episode_done()?;
                }
                // An episode with a refused step has no return: it is played again, and counted.
                Err(refusal) => {
                    refused_in_a_row += 1;
                    let line = serde_json::json!({
                        "event": "refused_step", "actor": "evaluation", "train_step": next,
                        "error": refusal.to_string(),
                    });
                    runconfig::log_event(&line);
                    if refused_in_a_row >= MAX_REFUSED_IN_A_ROW {
                        return Err(ActorError::Refusing { count: refused_in_a_row, last: refusal });
                    }
                }
            }
        }
        let row = EvalRow {
            train_step: next,
            env_step: config.random_steps + next,
            update: snapshot.policy_version,
            permutation,
            returns,
        };
        if let Some(log) = log.as_deref_mut() {
            log.write(&row)?;
        }
        on_row(row);
        done += 1;
        next += config.eval_every;
    }
    Ok(done)
}
