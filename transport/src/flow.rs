//! Flow control: the one place that decides when the learner updates and when
//! the actors may step, and how often the learner tells them.

use protocol::Progress;
use runconfig::{Schedule, SyncMode, TrainConfig};

/// The flow control of one run, Reverb's rate limiter in anf's terms (inserts are transitions,
/// samples are updates, samples per insert is the replay ratio R):
/// - **the learner** owes floor(training transitions x R) updates once it took a transition in
///   ([`FlowControl::updates_due`]) and makes them before it takes the next one. It never
///   updates ahead of the data nor leaves an update for later (no slack below), so the count
///   is exact at every transition and a run is repeatable.
/// - **the actors** together may run up to the lead (`max_lead`, in env steps) ahead of the
///   transitions the learner has taken in and trained on (the slack above, Reverb's error
///   buffer): the learner publishes `env_steps_allowed`, actors step only below it and wait on
///   a progress event otherwise. The learner is then at most lead x R updates behind the data.
///   In lockstep the lead is one step, and each step waits for the params it needs.
///
/// However many actors run, the update-to-data ratio stays R; with R < 1 more actors add env
/// steps per second, with R > 1 each env step is trained on more.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlowControl {
    sync: SyncMode,
    actors: u32,
    total_env_steps: u64,
    schedule: Schedule,
}

impl FlowControl {
    /// The flow control of the run `config` defines.
    pub fn new(config: &TrainConfig) -> FlowControl {
        FlowControl {
            sync: config.system.sync,
            actors: config.system.actors,
            total_env_steps: config.schedule().total(),
            schedule: config.schedule(),
        }
    }

    /// The updates the learner must have made once it took in `received` transitions: none in
    /// the random phase, then floor(training transitions x R) ([`Schedule::updates_after`]).
    pub fn updates_due(&self, received: u64) -> u64 {
        self.schedule.updates_after(received)
    }

    /// The global env-step count actors may reach once the learner took in `received`.
    pub fn allowed(&self, received: u64) -> u64 {
        let allowed = match self.sync {
            SyncMode::Lockstep => received + 1,
            SyncMode::Bounded { max_lead } => received.saturating_add(max_lead),
        };
        allowed.min(self.total_env_steps)
    }

    /// Transitions between two progress announcements of the learner: a quarter of the lead (a
    /// wake-up is a syscall, and every publish moves shared cache lines between cores), which
    /// frees a blocked actor long before it would starve; every step in lockstep. The learner
    /// also announces before it sleeps.
    pub fn announce_every(&self) -> u64 {
        match self.sync {
            SyncMode::Lockstep => 1,
            SyncMode::Bounded { max_lead } => (max_lead / 4).max(1),
        }
    }

    /// Whether an actor that has sent `steps` transitions may send another under `progress`.
    /// In lockstep it waits until the learner has taken in (and trained on) all of its previous
    /// ones; bounded, the actors' equal shares stay below the allowed count.
    pub fn may_step(&self, progress: &Progress, steps: u64) -> bool {
        match self.sync {
            SyncMode::Lockstep => steps <= progress.transitions_received && progress.env_steps_allowed > steps,
            SyncMode::Bounded { .. } => steps * u64::from(self.actors) < progress.env_steps_allowed,
        }
    }

    /// Whether the learner still lacks some of the run's last transitions although it allows
    /// actors to reach the run's total (bounded flow only). Normally the actors' shares bring
    /// them; if the count of an actor that replaced a dead one came out high, they never come
    /// and an actor has to top the run up.
    pub fn in_final_window(&self, progress: &Progress) -> bool {
        !self.is_lockstep()
            && progress.env_steps_allowed >= self.total_env_steps
            && progress.transitions_received < self.total_env_steps
    }

    /// Whether this is lockstep (one actor acting with exactly the learner's newest params).
    pub fn is_lockstep(&self) -> bool {
        self.sync == SyncMode::Lockstep
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::RunState;
    use runconfig::SystemConfig;

    fn flow(sync: SyncMode, actors: u32, total: u64) -> FlowControl {
        let task = taskspec::TaskConfig::new(taskspec::TaskName::Hopper);
        let agent = agents::AgentConfig::paper("SAC".parse().unwrap());
        let mut config = TrainConfig::paper(task, noise::NoiseSpec::default(), agent, 0);
        (config.random_steps, config.train_steps) = (0, total);
        config.system = SystemConfig { actors, sync, params_every: 1, remote: None };
        FlowControl::new(&config)
    }

    #[test]
    fn bounded_actors_share_the_lead_and_lockstep_waits_for_every_step() {
        let bounded = flow(SyncMode::Bounded { max_lead: 64 }, 2, 1000);
        let mut p = Progress::new(RunState::Running);
        p.env_steps_allowed = bounded.allowed(0);
        assert_eq!(p.env_steps_allowed, 64);
        // Two actors: 31 steps each is 62 < 64, 32 each would reach 64.
        assert!(bounded.may_step(&p, 31));
        assert!(!bounded.may_step(&p, 32));
        assert_eq!(bounded.allowed(990), 1000, "never past the run's last step");
        assert_eq!(bounded.announce_every(), 16);
        let lockstep = flow(SyncMode::Lockstep, 1, 1000);
        p.transitions_received = 5;
        p.env_steps_allowed = lockstep.allowed(5);
        assert_eq!(p.env_steps_allowed, 6);
        assert!(lockstep.may_step(&p, 5));
        assert!(!lockstep.may_step(&p, 6));
        assert_eq!(lockstep.announce_every(), 1);
        let huge = flow(SyncMode::Bounded { max_lead: u64::MAX }, 1, u64::MAX);
        assert_eq!(huge.allowed(7), u64::MAX, "no overflow");
    }
}
