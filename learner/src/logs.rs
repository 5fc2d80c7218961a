//! Logging shared by the single-process trainer and the learner process:
//! connectivity rows and averaged update metrics.

use crate::Trainer;
use agents::UpdateMetrics;
use noise::NoiseSource;
use runconfig::{ConnectivityLog, ConnectivityRow, MetricsRow, RunDirError};
use std::time::Instant;

/// Writes the connectivity of every sparse layer (input layer: with the
/// original features located through the current permutation), at most once
/// per update count: evaluation points, topology updates and the run's end
/// often fall on one update. Dense and static topologies are logged once, at
/// update 0.
pub(crate) struct ConnectivityRecorder {
    positions: NoiseSource,
    last_update: Option<u64>,
}

impl ConnectivityRecorder {
    /// `last_update`: the newest update already in the log (a resumed run).
    pub(crate) fn new(positions: NoiseSource, last_update: Option<u64>) -> ConnectivityRecorder {
        ConnectivityRecorder { positions, last_update }
    }

    /// Where the original features are under `permutation`.
    pub(crate) fn original_positions(&mut self, permutation: u32) -> Vec<usize> {
        self.positions.original_positions(permutation)
    }

    pub(crate) fn record(
        &mut self,
        agent: &impl Trainer,
        permutation: u32,
        env_step: u64,
        log: Option<&mut ConnectivityLog>,
    ) -> Result<(), RunDirError> {
        let Some(log) = log else { return Ok(()) };
        let update = agent.updates();
        if self.last_update == Some(update) || (!agent.dynamic_topology() && update > 0) {
            return Ok(());
        }
        let positions = self.positions.original_positions(permutation);
        let stats = agent.connectivity(&positions);
        let joined = |values: &mut dyn Iterator<Item = String>| values.collect::<Vec<_>>().join(" ");
        let original_inputs = joined(&mut positions.iter().map(usize::to_string));
        let rows: Vec<ConnectivityRow<'_>> = stats
            .iter()
            .map(|c| ConnectivityRow {
                env_step,
                update,
                network: c.network,
                layer: c.layer,
                permutation,
                mean_original: c.mean_original,
                mean_noise: c.mean_noise,
                per_input: joined(&mut c.per_input.iter().map(u32::to_string)),
                original_inputs: if c.layer == 0 { original_inputs.clone() } else { String::new() },
            })
            .collect();
        log.write(&rows)?;
        self.last_update = Some(update);
        Ok(())
    }
}

/// Sums of update metrics over a logging block.
pub(crate) struct MetricsBlock {
    /// Whether an update of the block changed the topology (cleared by the reader).
    pub(crate) topology_updated: bool,
    started: Instant,
    updates: u64,
    actor_updates: u64,
    sums: UpdateMetrics,
    actor_loss: f64,
}

impl MetricsBlock {
    pub(crate) fn new() -> MetricsBlock {
        MetricsBlock {
            topology_updated: false,
            started: Instant::now(),
            updates: 0,
            actor_updates: 0,
            sums: UpdateMetrics::default(),
            actor_loss: 0.0,
        }
    }

    pub(crate) fn add(&mut self, m: &UpdateMetrics) {
        self.updates += 1;
        self.topology_updated |= m.topology_updated;
        self.sums.qf1_loss += m.qf1_loss;
        self.sums.qf2_loss += m.qf2_loss;
        self.sums.qf1_mean += m.qf1_mean;
        self.sums.qf2_mean += m.qf2_mean;
        if let Some(loss) = m.actor_loss {
            self.actor_loss += loss;
            self.actor_updates += 1;
        }
        self.sums.alpha = m.alpha;
        self.sums.log_prob_mean = m.log_prob_mean;
    }

    pub(crate) fn finish(&mut self, env_step: u64, update: u64) -> MetricsRow {
        let n = self.updates.max(1) as f64;
        let row = MetricsRow {
            env_step,
            update,
            qf1_loss: self.sums.qf1_loss / n,
            qf2_loss: self.sums.qf2_loss / n,
            qf1_mean: self.sums.qf1_mean / n,
            qf2_mean: self.sums.qf2_mean / n,
            actor_loss: self.actor_loss / self.actor_updates.max(1) as f64,
            alpha: self.sums.alpha,
            log_prob: self.sums.log_prob_mean,
            updates_per_second: self.updates as f64 / self.started.elapsed().as_secs_f64(),
            wall_seconds: 0.0,
            policy_lag: 0.0,
            ..MetricsRow::default()
        };
        let topology_updated = self.topology_updated;
        *self = MetricsBlock::new();
        self.topology_updated = topology_updated;
        row
    }
}
