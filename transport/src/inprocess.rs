//! The in-process transport: the learner, one actor and the evaluation loop
//! as threads of one process (`anf train-local`), sharing one mutex-guarded
//! hub. Same semantics as the shared-memory transport (newest-wins params and
//! progress, lossless ordered transitions, evaluation points in order), so
//! the same learner core and actor loop run over either.

use crate::{
    EvaluationSink, EvaluationSource, ParamsSink, ParamsSource, ProgressSink, ProgressSource, Received, TransitionSink,
    TransitionSource, TransportError,
};
use protocol::{ParamsSnapshot, Progress, RunState, Transition, TransitionDims, TransitionHeader, TransitionView};
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

#[derive(Default)]
struct State {
    transitions: VecDeque<(TransitionHeader, Vec<f32>)>,
    params: Option<(u64, Arc<ParamsSnapshot>)>,
    progress: Option<(u64, Progress)>,
    evaluation_points: BTreeMap<u64, Arc<ParamsSnapshot>>,
    stop: bool,
}

/// Who a change concerns: each end sleeps on its own condition, so a transition or a progress
/// record (two per env step in lockstep) wakes only the thread that waits for it.
#[derive(Clone, Copy)]
enum Waiter {
    Learner,
    Actor,
    Evaluation,
}

#[derive(Default)]
struct Hub {
    state: Mutex<State>,
    learner: Condvar,
    actor: Condvar,
    evaluation: Condvar,
}

impl Hub {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A thread that panicked while holding the lock left consistent data (every update is a
        // single push or assignment), so the others go on and report their own outcome.
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn condvar(&self, waiter: Waiter) -> &Condvar {
        match waiter {
            Waiter::Learner => &self.learner,
            Waiter::Actor => &self.actor,
            Waiter::Evaluation => &self.evaluation,
        }
    }

    /// Applies `f` and wakes the ends in `wake`.
    fn update(&self, wake: &[Waiter], f: impl FnOnce(&mut State)) {
        f(&mut self.lock());
        for &waiter in wake {
            self.condvar(waiter).notify_all();
        }
    }

    /// Waits (as `waiter`) until `ready` holds, the run is stopped or `timeout` passes.
    fn wait_until(&self, waiter: Waiter, timeout: Duration, mut ready: impl FnMut(&State) -> bool) {
        let deadline = Instant::now() + timeout;
        let mut state = self.lock();
        while !ready(&state) && !state.stop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return;
            }
            state = self.condvar(waiter).wait_timeout(state, left).unwrap_or_else(|p| p.into_inner()).0;
        }
    }
}

/// A run's in-process channels: take the ends with [`Self::learner`] and
/// [`Self::evaluation_points`] (the learner's), [`Self::actor`] and [`Self::evaluation`].
#[derive(Clone, Default)]
pub struct InProcess {
    hub: Arc<Hub>,
}

impl InProcess {
    /// Channels for a run with one actor.
    pub fn new() -> InProcess {
        InProcess::default()
    }

    /// The learner's end.
    pub fn learner(&self, dims: TransitionDims) -> InProcessLearner {
        InProcessLearner { hub: self.hub.clone(), dims, current: None, params_version: 0 }
    }

    /// The actor's end (actor 0).
    pub fn actor(&self, dims: TransitionDims) -> InProcessActor {
        InProcessActor { hub: self.hub.clone(), dims, params_seen: 0, progress_seen: 0 }
    }

    /// Where the learner hands over evaluation points.
    pub fn evaluation_points(&self) -> InProcessEvaluationPoints {
        InProcessEvaluationPoints { hub: self.hub.clone() }
    }

    /// The evaluation loop's end.
    pub fn evaluation(&self) -> InProcessEvaluation {
        InProcessEvaluation { hub: self.hub.clone() }
    }

    /// Asks every end to stop (a thread failed, so the others must not wait for it).
    pub fn stop(&self) {
        self.hub.update(&[Waiter::Learner, Waiter::Actor, Waiter::Evaluation], |s| s.stop = true);
    }
}

/// The learner's in-process end.
pub struct InProcessLearner {
    hub: Arc<Hub>,
    dims: TransitionDims,
    current: Option<(TransitionHeader, Vec<f32>)>,
    params_version: u64,
}

impl InProcessLearner {
    /// Transitions sent and not yet received.
    pub fn queued(&self) -> usize {
        self.hub.lock().transitions.len()
    }
}

impl TransitionSource for InProcessLearner {
    fn receive(&mut self) -> Result<Option<Received<'_>>, TransportError> {
        self.current = self.hub.lock().transitions.pop_front();
        let Some((header, data)) = &self.current else { return Ok(None) };
        let view = TransitionView::new(header, data)?;
        view.validate(self.dims, 1)?;
        Ok(Some(Received::Transition(view)))
    }

    fn has_queued(&mut self) -> Result<bool, TransportError> {
        Ok(self.queued() > 0)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.hub.wait_until(Waiter::Learner, timeout, |s| !s.transitions.is_empty());
        Ok(())
    }

    fn rejected(&self) -> u64 {
        // The actor's end checks every transition before queueing it.
        0
    }
}

impl ParamsSink for InProcessLearner {
    fn publish_params(&mut self, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        self.params_version += 1;
        let published = (self.params_version, Arc::clone(params));
        // No wake-up: the progress record that follows wakes the actor (its waits re-check params).
        self.hub.update(&[], |s| s.params = Some(published));
        Ok(())
    }
}

impl ProgressSink for InProcessLearner {
    fn publish_progress(&mut self, progress: &Progress) -> Result<(), TransportError> {
        // The evaluation end waits only for the end of the run.
        let wake: &[Waiter] = if progress.run_state() == Some(RunState::Stopping) {
            &[Waiter::Actor, Waiter::Evaluation]
        } else {
            &[Waiter::Actor]
        };
        self.hub.update(wake, |s| {
            let generation = s.progress.map_or(0, |(g, _)| g) + 1;
            s.progress = Some((generation, *progress));
        });
        Ok(())
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        Ok(self.hub.lock().stop)
    }

    fn keep_alive(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
}

/// The learner's in-process end for evaluation points.
pub struct InProcessEvaluationPoints {
    hub: Arc<Hub>,
}

impl EvaluationSink for InProcessEvaluationPoints {
    fn evaluation_point(&mut self, train_step: u64, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        let params = Arc::clone(params);
        self.hub.update(&[Waiter::Evaluation], |s| {
            s.evaluation_points.insert(train_step, params);
        });
        Ok(())
    }
}

/// The actor's in-process end.
pub struct InProcessActor {
    hub: Arc<Hub>,
    dims: TransitionDims,
    params_seen: u64,
    progress_seen: u64,
}

impl TransitionSink for InProcessActor {
    fn send(&mut self, transition: &Transition<'_>) -> Result<(), TransportError> {
        let header = transition.header(0, 0, self.dims, 1)?;
        let data: Vec<f32> = transition.payload().collect();
        self.hub.update(&[Waiter::Learner], |s| s.transitions.push_back((header, data)));
        Ok(())
    }

    fn flush(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
}

impl ParamsSource for InProcessActor {
    fn latest_params(&mut self) -> Result<Option<Arc<ParamsSnapshot>>, TransportError> {
        let state = self.hub.lock();
        match &state.params {
            Some((version, params)) if *version != self.params_seen => {
                self.params_seen = *version;
                Ok(Some(Arc::clone(params)))
            }
            _ => Ok(None),
        }
    }

    fn wait_for_params(&mut self, timeout: Duration) -> Result<Arc<ParamsSnapshot>, TransportError> {
        self.hub.wait_until(Waiter::Actor, timeout, |s| s.params.is_some());
        let state = self.hub.lock();
        let Some((version, params)) = &state.params else {
            return Err(TransportError::Timeout { peer: "learner's params", waited: timeout });
        };
        self.params_seen = *version;
        Ok(Arc::clone(params))
    }
}

impl ProgressSource for InProcessActor {
    fn latest_progress(&mut self) -> Result<Option<Progress>, TransportError> {
        let progress = self.hub.lock().progress;
        Ok(progress.map(|(generation, p)| {
            self.progress_seen = generation;
            p
        }))
    }

    fn wait_for_progress(&mut self, timeout: Duration) -> Result<Progress, TransportError> {
        self.hub.wait_until(Waiter::Actor, timeout, |s| s.progress.is_some());
        self.latest_progress()?.ok_or(TransportError::Timeout { peer: "learner's progress", waited: timeout })
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        let seen = self.progress_seen;
        self.hub.wait_until(Waiter::Actor, timeout, |s| s.progress.is_some_and(|(g, _)| g != seen));
        Ok(())
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        Ok(self.hub.lock().stop)
    }
}

/// The evaluation loop's in-process end.
pub struct InProcessEvaluation {
    hub: Arc<Hub>,
}

impl EvaluationSource for InProcessEvaluation {
    fn policy_at(&mut self, train_step: u64) -> Result<Option<Arc<ParamsSnapshot>>, TransportError> {
        // Taken out: each point is evaluated once, and its params need not stay in memory.
        Ok(self.hub.lock().evaluation_points.remove(&train_step))
    }

    fn run_ending(&mut self) -> Result<bool, TransportError> {
        let state = self.hub.lock();
        Ok(state.stop || state.progress.is_some_and(|(_, p)| p.run_state() == Some(RunState::Stopping)))
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.hub.wait_until(Waiter::Evaluation, timeout, |s| {
            !s.evaluation_points.is_empty()
                || s.progress.is_some_and(|(_, p)| p.run_state() == Some(RunState::Stopping))
        });
        Ok(())
    }

    fn episode_done(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{Head, SnapshotLayer, WireNoiseKey};

    const DIMS: TransitionDims = TransitionDims { original_dim: 2, action_dim: 1 };

    fn transition<'a>(step: u64, obs: &'a [f32], action: &'a [f32]) -> Transition<'a> {
        Transition {
            env_step: step,
            policy_version: step / 2,
            obs_key: WireNoiseKey::new(3, step, 0),
            next_obs_key: WireNoiseKey::new(3, step + 1, 0),
            reward: step as f32,
            terminated: false,
            truncated: step == 2,
            obs,
            next_obs: obs,
            action,
        }
    }

    fn params(version: u64) -> Arc<ParamsSnapshot> {
        Arc::new(ParamsSnapshot {
            policy_version: version,
            head: Head::DeterministicTanh,
            obs_dim: 1,
            action_dim: 1,
            action_scale: vec![1.0],
            action_offset: vec![0.0],
            layers: vec![SnapshotLayer::Dense { n_in: 1, n_out: 1, weights: vec![version as f32], bias: vec![0.0] }],
        })
    }

    #[test]
    fn transitions_arrive_in_order_with_their_parts_and_bad_ones_are_refused_at_the_sender() {
        let channels = InProcess::new();
        let (mut learner, mut actor) = (channels.learner(DIMS), channels.actor(DIMS));
        for step in 0..3u64 {
            let obs = [step as f32, -(step as f32)];
            actor.send(&transition(step, &obs, &[0.5])).unwrap();
        }
        for step in 0..3u64 {
            let Some(Received::Transition(view)) = learner.receive().unwrap() else { panic!("transition {step}") };
            assert_eq!((view.env_step(), view.policy_version(), view.reward()), (step, step / 2, step as f32));
            assert_eq!(view.obs(), [step as f32, -(step as f32)]);
            assert_eq!(view.next_obs(), view.obs());
            assert_eq!(view.action(), [0.5]);
            assert_eq!(view.truncated(), step == 2);
            assert_eq!(view.next_obs_key().obs_index, step + 1);
        }
        assert!(learner.receive().unwrap().is_none());
        let err = actor.send(&transition(9, &[f32::NAN, 0.0], &[0.0])).unwrap_err();
        assert!(err.to_string().contains("obs[0] is not finite"), "{err}");
        let err = actor.send(&transition(9, &[0.0], &[0.0])).unwrap_err();
        assert!(err.to_string().contains("obs has 1 values"), "{err}");
        assert!(learner.receive().unwrap().is_none(), "refused transitions are never queued");
    }

    #[test]
    fn the_newest_params_and_progress_win_and_a_waiting_actor_wakes() {
        let channels = InProcess::new();
        let (mut learner, mut actor) = (channels.learner(DIMS), channels.actor(DIMS));
        assert!(actor.latest_params().unwrap().is_none());
        assert!(actor.latest_progress().unwrap().is_none());
        learner.publish_params(&params(1)).unwrap();
        learner.publish_params(&params(2)).unwrap();
        assert_eq!(actor.latest_params().unwrap(), Some(params(2)));
        assert_eq!(actor.latest_params().unwrap(), None, "nothing new since");
        let mut progress = Progress::new(RunState::Running);
        progress.transitions_received = 5;
        learner.publish_progress(&progress).unwrap();
        assert_eq!(actor.wait_for_progress(Duration::from_secs(1)).unwrap().transitions_received, 5);
        std::thread::scope(|s| {
            // Without the wake-up this test would sit out the minute.
            let waiter = s.spawn(|| {
                actor.wait(Duration::from_secs(60)).unwrap();
                actor.latest_progress().unwrap().unwrap().transitions_received
            });
            std::thread::sleep(Duration::from_millis(20));
            progress.transitions_received = 6;
            learner.publish_progress(&progress).unwrap();
            assert_eq!(waiter.join().unwrap(), 6);
        });
    }

    #[test]
    fn evaluation_points_come_in_order_until_the_run_ends_and_stop_frees_every_waiter() {
        let channels = InProcess::new();
        let (mut points, mut eval, mut learner) =
            (channels.evaluation_points(), channels.evaluation(), channels.learner(DIMS));
        points.evaluation_point(0, &params(0)).unwrap();
        points.evaluation_point(10, &params(10)).unwrap();
        assert_eq!(eval.policy_at(0).unwrap(), Some(params(0)));
        assert_eq!(eval.policy_at(0).unwrap(), None, "each point is handed over once");
        assert!(!eval.run_ending().unwrap());
        let mut stopping = Progress::new(RunState::Stopping);
        stopping.updates = 10;
        learner.publish_progress(&stopping).unwrap();
        assert!(eval.run_ending().unwrap());
        assert_eq!(eval.policy_at(10).unwrap(), Some(params(10)), "points before the end stay");
        std::thread::scope(|s| {
            let waiter = s.spawn(|| learner.wait(Duration::from_secs(60)));
            std::thread::sleep(Duration::from_millis(20));
            channels.stop();
            waiter.join().unwrap().unwrap();
        });
        let mut actor = channels.actor(DIMS);
        assert!(actor.stop_requested().unwrap());
        let err = actor.wait_for_params(Duration::from_millis(1)).unwrap_err();
        assert!(matches!(err, TransportError::Timeout { .. }), "{err}");
    }
}
