//! Grouping runs into cells (every setting equal but the seed) and naming what differs.

use crate::load::RunData;
use runconfig::{SyncMode, TrainConfig};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

/// A run's settings as flat `name -> value` text, without the seed. Config paths get the
/// paper's short names (`n_f`, `mu`, `sigma`, `s_i`, `s`, `T_p`, ...); the histogram file of
/// imitated noise is left out (each seed records its own; the cell is the same).
pub fn settings(config: &TrainConfig) -> BTreeMap<String, String> {
    let value = serde_json::to_value(config).expect("configs always serialise");
    let mut flat = BTreeMap::new();
    flatten("", &value, &mut flat);
    let mut named = BTreeMap::new();
    for (path, text) in flat {
        // An env of one's own: its kwargs are settings (`env_kwargs.<name>`).
        if let Some(kwarg) = path.strip_prefix("task.python.kwargs.") {
            named.insert(format!("env_kwargs.{kwarg}"), text);
            continue;
        }
        let name = match path.as_str() {
            "seed" | "noise.distribution.histograms" | "noise.distribution.sha256" => continue,
            "agent.variant.algorithm" | "agent.variant.topology.kind" => continue,
            // Said as one setting, `loop`, below.
            "system.sync.kind" | "system.sync.max_lead" => continue,
            "task.name" | "task.python.name" => "task",
            // Where an env of one's own comes from; its spec follows from it.
            "task.python.entry" => "env",
            "task.python.obs_dim" | "task.python.action_low" | "task.python.action_high" => continue,
            "task.python.max_episode_steps" => "max_episode_steps",
            "agent.variant.topology.input_sparsity" => "s_i",
            "agent.variant.topology.global_sparsity" => "s",
            "noise.noise_fraction" => "n_f",
            "noise.distribution.kind" => "noise",
            "noise.distribution.mean" => "mu",
            "noise.distribution.std" => "sigma",
            "noise.permute_every" => "T_p",
            "train_steps" => "steps",
            "replay_ratio" => "R",
            "replay.noise_replay" => "replay_noise",
            "replay.permutation_replay" => "replay_permutation",
            other => other,
        };
        named.insert(name.to_owned(), text);
    }
    named.insert("algorithm".to_owned(), config.agent.variant().to_string());
    named.insert("loop".to_owned(), loop_label(config.system.sync));
    named
}

/// How actors and learner took turns: `lockstep` (the paper's sequential loop) or the lead.
fn loop_label(sync: SyncMode) -> String {
    match sync {
        SyncMode::Lockstep => "lockstep".to_owned(),
        SyncMode::Bounded { max_lead } => format!("lead {max_lead}"),
    }
}

fn flatten(prefix: &str, value: &Value, out: &mut BTreeMap<String, String>) {
    match value {
        Value::Object(map) => {
            for (key, inner) in map {
                let path = if prefix.is_empty() { key.clone() } else { format!("{prefix}.{key}") };
                flatten(&path, inner, out);
            }
        }
        Value::Array(items) => {
            let texts: Vec<String> = items.iter().map(scalar_text).collect();
            out.insert(prefix.to_owned(), texts.join("x"));
        }
        other => {
            out.insert(prefix.to_owned(), scalar_text(other));
        }
    }
}

fn scalar_text(value: &Value) -> String {
    match value {
        Value::Null => "none".to_owned(),
        Value::String(s) => s.clone(),
        // f32 fields arrive widened (0.98f32 -> 0.9800000190734863): print the shortest
        // text that reads back to the same f32 when the f64 is one.
        Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() && (f as f32) as f64 == f => format!("{}", f as f32),
            Some(f) if n.is_f64() => format!("{f}"),
            _ => n.to_string(),
        },
        other => other.to_string(),
    }
}

/// Runs with equal settings, seeds apart.
#[derive(Debug, Clone)]
pub struct Cell {
    /// The settings every run of the cell has.
    pub settings: BTreeMap<String, String>,
    /// Indices of its runs in the section's run list, by seed.
    pub runs: Vec<usize>,
}

impl Cell {
    /// One setting's text ("" if the runs do not have it).
    pub fn get(&self, name: &str) -> &str {
        self.settings.get(name).map_or("", String::as_str)
    }
}

/// Cells of `runs` in first-seen order, and the names of the settings that differ
/// between cells (in the order of [`label_order`]); a setting that only comes with the
/// algorithm (ANF's s_i) does not count.
pub fn group(runs: &[RunData]) -> (Vec<Cell>, Vec<String>) {
    let mut cells: Vec<Cell> = Vec::new();
    for (index, run) in runs.iter().enumerate() {
        let mut settings = settings(&run.config);
        settings.insert("learner".to_owned(), run.learner.clone().unwrap_or_else(|| "anf".to_owned()));
        match cells.iter_mut().find(|c| c.settings == settings) {
            Some(cell) => cell.runs.push(index),
            None => cells.push(Cell { settings, runs: vec![index] }),
        }
    }
    for cell in &mut cells {
        cell.runs.sort_by_key(|&i| runs[i].config.seed);
    }
    let names: BTreeSet<&String> = cells.iter().flat_map(|c| c.settings.keys()).collect();
    let mut varying: Vec<String> = names
        .into_iter()
        .filter(|name| {
            // The algorithm, and any setting two cells of one algorithm differ in (so that
            // ANF's s_i, which dense SAC lacks, is not a setting of a grid over algorithms).
            *name == "algorithm" && cells.iter().map(|c| c.get(name)).collect::<BTreeSet<_>>().len() > 1
                || cells.iter().any(|a| {
                    cells.iter().any(|b| a.get("algorithm") == b.get("algorithm") && a.get(name) != b.get(name))
                })
        })
        .cloned()
        .collect();
    varying.sort_by_key(|name| label_order(name));
    (cells, varying)
}

/// Where a setting goes in a label: the paper's own axes first.
fn label_order(name: &str) -> (usize, String) {
    const FIRST: [&str; 14] = [
        "algorithm",
        "task",
        "n_f",
        "noise",
        "mu",
        "sigma",
        "T_p",
        "s_i",
        "s",
        "steps",
        "R",
        "loop",
        "replay_noise",
        "replay_permutation",
    ];
    (FIRST.iter().position(|f| *f == name).unwrap_or(FIRST.len()), name.to_owned())
}

/// A cell's setting in the paper's form: `n_f 0.98` and then each other setting in
/// `varying` but `algorithm`, `task` and those in `without`.
pub fn setting_label(cell: &Cell, varying: &[String], without: &[&str]) -> String {
    let mut parts = Vec::new();
    if !without.contains(&"n_f") {
        parts.push(format!("n_f {}", cell.get("n_f")));
    }
    for name in varying {
        if ["algorithm", "task", "n_f"].contains(&name.as_str()) || without.contains(&name.as_str()) {
            continue;
        }
        parts.push(format!("{name} {}", cell.get(name)));
    }
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_use_the_papers_names_and_leave_out_the_seed() {
        let mut config = TrainConfig::paper(
            taskspec::TaskConfig::new(taskspec::TaskName::HalfCheetah),
            noise::NoiseSpec {
                noise_fraction: noise::NoiseFraction::new(0.98).unwrap(),
                distribution: noise::NoiseDistribution::Gaussian { mean: -2.0, std: 1.0 },
                permute_every: None,
            },
            agents::AgentConfig::paper("ANF-SAC".parse().unwrap()),
            7,
        );
        let first = settings(&config);
        assert_eq!(first["algorithm"], "ANF-SAC");
        assert_eq!(first["task"], "HalfCheetah-v3");
        assert_eq!(first["n_f"], "0.98");
        assert_eq!(first["mu"], "-2");
        assert_eq!(first["s_i"], "0.8");
        assert_eq!(first["T_p"], "none");
        assert_eq!(first["loop"], "lead 64");
        assert!(!first.keys().any(|k| k.starts_with("system.sync")), "{first:?}");
        assert!(!first.contains_key("seed"));
        config.seed = 8;
        assert_eq!(settings(&config), first, "the seed is not a setting");
        config.system.sync = SyncMode::Lockstep;
        assert_eq!(settings(&config)["loop"], "lockstep");
    }

    #[test]
    fn an_env_of_ones_own_is_named_with_its_entry_and_kwargs() {
        let mut kwargs = serde_json::Map::new();
        kwargs.insert("forward_reward_weight".into(), 2.0.into());
        let python = taskspec::PythonEnv {
            entry: "gym:HalfCheetah-v5".into(),
            kwargs,
            name: "HalfCheetah-v5".into(),
            obs_dim: 17,
            action_low: vec![-1.0; 6],
            action_high: vec![1.0; 6],
            max_episode_steps: 1000,
        };
        let env = taskspec::EnvConfig::Python { python };
        let config =
            TrainConfig::paper(env, noise::NoiseSpec::default(), agents::AgentConfig::paper("SAC".parse().unwrap()), 0);
        let named = settings(&config);
        assert_eq!(named["task"], "HalfCheetah-v5");
        assert_eq!(named["env"], "gym:HalfCheetah-v5");
        assert_eq!(named["env_kwargs.forward_reward_weight"], "2");
        assert_eq!(named["max_episode_steps"], "1000");
        assert!(!named.keys().any(|k| k.starts_with("task.")), "{named:?}");
    }
}
