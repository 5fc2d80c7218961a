//! The time an experiment has left, as `anf experiment run` shows it.
//!
//! Each run has a rate of its own (ANF-SAC's learner is faster than SAC's, a Humanoid run slower
//! than a Hopper one), and the experiment ends when its last run does: one rate for all of
//! them would say a pair ends when their summed steps do, and then grow when the faster run
//! ends. So every running run gets its own recent rate, a waiting run the mean of those, and the
//! runs left are laid out on the `jobs` slots in the order the runner starts them, stage after
//! stage. Rates count training steps only: the random phase runs far faster than training, so
//! its length is measured apart (on the runs seen from their start) and added for the runs that
//! have it ahead.

use std::collections::{HashMap, VecDeque};
use std::time::Duration;

/// How far back a run's rate looks: long enough to smooth its log blocks, short enough that a
/// change of pace (another run ending, a build beside it) soon shows.
const RATE_WINDOW: Duration = Duration::from_secs(600);

/// One run that has a process now: its training steps done and in all.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Running<'a> {
    pub id: &'a str,
    pub done: u64,
    pub total: u64,
}

/// One run still to start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Waiting {
    /// Training steps left.
    pub steps: u64,
    /// Whether it has trained before (a resume: no random phase ahead).
    pub trained: bool,
}

/// The experiment's time left, from the rates of its runs.
#[derive(Debug, Default)]
pub(crate) struct TimeLeft {
    running: HashMap<String, Track>,
    /// The last rates of the runs that ended in this invocation: the rate while every running
    /// run is in its random phase.
    ended_rates: Vec<f64>,
    /// How long the random phase took, for every run seen from its start to its first training
    /// step.
    random_phases: Vec<f64>,
}

/// What is known of one running run.
#[derive(Debug, Default)]
struct Track {
    rate: RecentRate,
    last_rate: Option<f64>,
    /// When it was first seen without a training step (its random phase had begun).
    untrained_since: Option<Duration>,
}

impl TimeLeft {
    /// Seconds until the last run ends, `now` being the time since the invocation started:
    /// `running` are the runs with a process, `waiting` the runs still to start, per stage, in
    /// start order (first the current stage's). `None` while no run has had a training rate.
    pub(crate) fn seconds(
        &mut self,
        now: Duration,
        jobs: usize,
        running: &[Running<'_>],
        waiting: &[Vec<Waiting>],
    ) -> Option<u64> {
        let ended = &mut self.ended_rates;
        self.running.retain(|id, track| {
            let still = running.iter().any(|r| r.id == id);
            if !still {
                ended.extend(track.last_rate);
            }
            still
        });
        let mut rates = Vec::with_capacity(running.len());
        for run in running {
            let track = self.running.entry(run.id.to_owned()).or_default();
            if run.done == 0 {
                track.untrained_since.get_or_insert(now);
            } else if let Some(since) = track.untrained_since.take() {
                self.random_phases.push((now - since).as_secs_f64());
            }
            let rate = track.rate.rate(now, run.done);
            track.last_rate = rate.or(track.last_rate);
            rates.push(rate);
        }
        let known: Vec<f64> = rates.iter().flatten().copied().collect();
        let rate = mean(&known).or_else(|| mean(&self.ended_rates))?;
        let random_phase = mean(&self.random_phases).unwrap_or(0.0);
        let ends: Vec<f64> = running
            .iter()
            .zip(&rates)
            .map(|(run, own)| {
                let random_left = match self.running[run.id].untrained_since {
                    Some(since) => (random_phase - (now - since).as_secs_f64()).max(0.0),
                    None => 0.0,
                };
                random_left + run.total.saturating_sub(run.done) as f64 / own.unwrap_or(rate)
            })
            .collect();
        let takes: Vec<Vec<f64>> = waiting
            .iter()
            .map(|stage| {
                stage.iter().map(|w| if w.trained { 0.0 } else { random_phase } + w.steps as f64 / rate).collect()
            })
            .collect();
        Some(makespan(jobs, &ends, &takes).round() as u64)
    }
}

fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// When the last run ends: `ends` are the running runs' seconds left (they hold slots now),
/// `takes` the seconds of each run still to start, per stage, each run taking the next free
/// slot; a stage starts when the one before has ended.
fn makespan(jobs: usize, ends: &[f64], takes: &[Vec<f64>]) -> f64 {
    let mut slots: Vec<f64> = ends.to_vec();
    slots.resize(jobs.max(ends.len()).max(1), 0.0);
    let mut stage_start = 0.0;
    for (i, stage) in takes.iter().enumerate() {
        if i > 0 {
            stage_start = slots.iter().copied().fold(stage_start, f64::max);
            slots = vec![stage_start; jobs.max(1)];
        }
        for &seconds in stage {
            let first = slots.iter_mut().min_by(|a, b| a.total_cmp(b)).expect("at least one slot");
            *first += seconds;
        }
    }
    slots.iter().copied().fold(stage_start, f64::max)
}

/// One run's rate over the last [`RATE_WINDOW`], between moments its training steps changed:
/// they grow in log blocks, so a rate from any other moment is off by up to a block, which early
/// in a run is most of what it has done.
#[derive(Debug, Default)]
struct RecentRate {
    /// (time since the invocation started, training steps done) at every change, oldest first;
    /// the first may be where the run was first seen instead (see `first_is_change`).
    samples: VecDeque<(Duration, u64)>,
    /// Whether the first sample is a change (not the first look at a run mid-block).
    first_is_change: bool,
    /// The steps at the last look.
    last_seen: Option<u64>,
}

impl RecentRate {
    /// Training steps per second; `None` before two changes in the window. A resumed run first
    /// reports the steps its last log shows, then goes back to its checkpoint: a rewind starts
    /// the window again, so it is no progress.
    fn rate(&mut self, now: Duration, done: u64) -> Option<f64> {
        if done == 0 || self.samples.back().is_some_and(|&(_, last)| done < last) {
            self.samples.clear();
        }
        if done > 0 && self.samples.back().is_none_or(|&(_, last)| done > last) {
            if self.samples.is_empty() {
                self.first_is_change = self.last_seen.is_some_and(|seen| seen != done);
            }
            self.samples.push_back((now, done));
        }
        self.last_seen = Some(done);
        while self.samples.len() > 2 && now - self.samples[1].0 >= RATE_WINDOW {
            self.samples.pop_front();
            self.first_is_change = true;
        }
        let from = usize::from(!self.first_is_change);
        let ((since, first), &(until, last)) = (*self.samples.get(from)?, self.samples.back()?);
        let seconds = (until - since).as_secs_f64();
        (last > first && seconds > 0.0).then(|| (last - first) as f64 / seconds)
    }
}

#[cfg(test)]
mod tests {
    use super::{Running, TimeLeft, Waiting, makespan};
    use std::time::Duration;

    const AT: fn(u64) -> Duration = Duration::from_secs;

    fn fresh(steps: u64) -> Waiting {
        Waiting { steps, trained: false }
    }

    #[test]
    fn a_pair_ends_when_its_slower_run_does() {
        // Seen in the full-budget pair: ANF-SAC at 86 steps/s with 820k left (9,535 s), SAC at
        // 52 with 867k left (16,673 s). One rate for both said 1.687M / 138 = 12,225 s.
        let mut left = TimeLeft::default();
        let pair = |t: u64| {
            [
                Running { id: "anf", done: 180_000 + 86 * t, total: 1_000_000 + 86 * 60 },
                Running { id: "sac", done: 133_000 + 52 * t, total: 1_000_000 + 52 * 60 },
            ]
        };
        assert_eq!(left.seconds(AT(0), 2, &pair(0), &[vec![]]), None, "no rate yet");
        assert_eq!(left.seconds(AT(30), 2, &pair(30), &[vec![]]), None, "a first look is no change: no rate yet");
        // 60 s later: each is 60 s into its run, its total set so that 820k / 867k are left.
        assert_eq!(left.seconds(AT(60), 2, &pair(60), &[vec![]]), Some(16_673));
    }

    #[test]
    fn a_waiting_run_takes_the_first_free_slot() {
        // Slots free at 100 s and 300 s; runs of 100 s go to 100 s (-> 200 s), then 200 s
        // (-> 300 s), then 300 s or 300 s (-> 400 s).
        assert_eq!(makespan(2, &[100.0, 300.0], &[vec![100.0, 100.0, 100.0]]), 400.0);
        // A free slot (one run for two jobs) starts a waiting run at once.
        assert_eq!(makespan(2, &[100.0], &[vec![50.0]]), 100.0);
        // Nothing left to start: the last running run.
        assert_eq!(makespan(2, &[100.0, 50.0], &[vec![]]), 100.0);
    }

    #[test]
    fn a_later_stage_starts_when_the_one_before_has_ended() {
        // Stage 1 ends at 300 s (its slower run); stage 2's two runs of 100 s then run side by
        // side (-> 400 s), not in the slot that freed at 100 s (-> 300 s).
        assert_eq!(makespan(2, &[100.0, 300.0], &[vec![], vec![100.0, 100.0]]), 400.0);
        // Three runs on two slots: 400 s, then the third at 400 s (-> 500 s).
        assert_eq!(makespan(2, &[100.0, 300.0], &[vec![], vec![100.0, 100.0, 100.0]]), 500.0);
    }

    #[test]
    fn a_run_without_a_rate_yet_counts_at_the_others_mean() {
        // "b" has not trained yet: it has 1,000 steps left at the mean of the known rates (a's
        // 10/s), so it ends at 100 s; a has 200 left (20 s).
        let mut left = TimeLeft::default();
        let runs = |t: u64, b: u64| {
            [Running { id: "a", done: 100 + 10 * t, total: 400 }, Running { id: "b", done: b, total: 1_000 }]
        };
        assert_eq!(left.seconds(AT(0), 2, &runs(0, 0), &[vec![]]), None);
        assert_eq!(left.seconds(AT(5), 2, &runs(5, 0), &[vec![]]), None);
        assert_eq!(left.seconds(AT(10), 2, &runs(10, 0), &[vec![]]), Some(100));
    }

    #[test]
    fn the_random_phase_seen_counts_for_the_runs_that_have_it_ahead() {
        let mut left = TimeLeft::default();
        // "a" is seen from its start: 30 s of random phase, then 10 training steps/s.
        let a = |done| [Running { id: "a", done, total: 1_000 }];
        assert_eq!(left.seconds(AT(0), 1, &a(0), &[vec![fresh(1_000)]]), None);
        assert_eq!(left.seconds(AT(30), 1, &a(1), &[vec![fresh(1_000)]]), None, "one sample: no rate yet");
        // At 40 s: a has 899 left (89.9 s); the waiting fresh run takes 30 + 100 s after it, a
        // waiting resumed one 100 s.
        assert_eq!(left.seconds(AT(40), 1, &a(101), &[vec![fresh(1_000)]]), Some(220));
        let resumed = Waiting { steps: 1_000, trained: true };
        assert_eq!(left.seconds(AT(40), 1, &a(101), &[vec![resumed]]), Some(190));
        // "b" starts at 50 s beside a: 20 s of its random phase are still ahead of it at 60 s.
        let ab = |t: u64| {
            [Running { id: "a", done: 101 + 10 * (t - 40), total: 1_000 }, Running { id: "b", done: 0, total: 1_000 }]
        };
        left.seconds(AT(50), 2, &ab(50), &[vec![]]);
        assert_eq!(left.seconds(AT(60), 2, &ab(60), &[vec![]]), Some(120));
    }

    #[test]
    fn while_every_run_is_in_its_random_phase_the_ended_runs_rate_counts() {
        // Seen in a short experiment: "time left unknown yet" each time a new pair began.
        let mut left = TimeLeft::default();
        left.seconds(AT(0), 1, &[Running { id: "a", done: 100, total: 200 }], &[vec![fresh(500)]]);
        left.seconds(AT(5), 1, &[Running { id: "a", done: 150, total: 200 }], &[vec![fresh(500)]]);
        left.seconds(AT(10), 1, &[Running { id: "a", done: 200, total: 200 }], &[vec![fresh(500)]]);
        // a ended at 10 steps/s; b has not trained yet: 500 steps at 10/s.
        assert_eq!(left.seconds(AT(11), 1, &[Running { id: "b", done: 0, total: 500 }], &[vec![]]), Some(50));
    }

    #[test]
    fn a_run_resumed_back_to_its_checkpoint_is_no_progress() {
        // Seen in a full-budget run: the log said 2,041,000, the resume went back to 2,036,000
        // (its checkpoint); a count from the first figure wrapped below zero ("about 0s left").
        let mut left = TimeLeft::default();
        let run = |done| [Running { id: "r", done, total: 2_050_000 }];
        assert_eq!(left.seconds(AT(0), 1, &run(2_041_000), &[vec![]]), None);
        assert_eq!(left.seconds(AT(60), 1, &run(2_036_000), &[vec![]]), None, "a rewind");
        // 2,000 steps in 60 s from the checkpoint on: 12,000 more take 360 s.
        assert_eq!(left.seconds(AT(120), 1, &run(2_038_000), &[vec![]]), Some(360));
    }

    #[test]
    fn a_rate_counts_from_block_to_block() {
        // 1,000 steps every 10 s (at 10, 20, 30 s), looked at every second from 5 s: at 35 s the
        // rate from the first look would be 3,000 / 30 = 100/s only by luck of where it began;
        // from 5 s to 15 s it would say 1,000 / 5 = 200/s. From change to change it is 100/s:
        // 1,000 left take 10 s, and there is no rate before the second change.
        let mut left = TimeLeft::default();
        for t in 5..=35 {
            let done = 1 + 1_000 * (t / 10);
            let eta = left.seconds(AT(t), 1, &[Running { id: "r", done, total: 4_001 }], &[vec![]]);
            let expected = (t >= 20).then(|| (4_001 - done) / 100);
            assert_eq!(eta, expected, "at {t} s");
        }
    }

    #[test]
    fn the_rate_is_the_last_ten_minutes() {
        // 20 steps/s for 600 s, then 10/s, a sample each second: after 1,200 s the window holds
        // only the 10/s part, so 60,000 left take 6,000 s (since the start it would be 4,000 s).
        let mut left = TimeLeft::default();
        let done = |t: u64| if t <= 600 { 1 + 20 * t } else { 1 + 12_000 + 10 * (t - 600) };
        let mut eta = None;
        for t in 0..=1200 {
            let run = Running { id: "r", done: done(t), total: done(1200) + 60_000 };
            eta = left.seconds(AT(t), 1, &[run], &[vec![]]);
        }
        assert_eq!(eta, Some(6_000));
        let kept = left.running["r"].rate.samples.len();
        assert!(kept <= 602, "the window keeps {kept} samples");
    }
}
