//! Where a lockstep run keeps its actors' saved states (`actor-states/` in the run folder):
//! the actor writes them (see the actor crate), a resumed actor reads the one of the learner's
//! checkpoint count, and the learner removes the ones its newest checkpoint made useless.

use std::path::{Path, PathBuf};

/// The run's folder of actor states.
pub fn actor_states_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("actor-states")
}

/// The file of actor `actor_id`'s state after its `steps`-th step of the run.
pub fn actor_state_path(run_dir: &Path, actor_id: u32, steps: u64) -> PathBuf {
    actor_states_dir(run_dir).join(format!("actor-{actor_id}-{steps:012}.json"))
}

/// `(actor_id, steps)` of every saved state in the run (none without the folder), sorted.
pub fn saved_actor_states(run_dir: &Path) -> std::io::Result<Vec<(u32, u64)>> {
    let entries = match std::fs::read_dir(actor_states_dir(run_dir)) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut saved = Vec::new();
    for entry in entries {
        let name = entry?.file_name();
        let parsed = name.to_str().and_then(|n| n.strip_prefix("actor-")?.strip_suffix(".json")?.split_once('-'));
        if let Some((Ok(actor_id), Ok(steps))) = parsed.map(|(a, s)| (a.parse(), s.parse())) {
            saved.push((actor_id, steps));
        }
    }
    saved.sort_unstable();
    Ok(saved)
}

/// Removes every actor state below `count`, once the learner's checkpoint at `count` is
/// written: `checkpoint.bin` only moves forward, so no resume can need them. Returns how many.
pub fn remove_actor_states_below(run_dir: &Path, count: u64) -> std::io::Result<usize> {
    let old: Vec<(u32, u64)> = saved_actor_states(run_dir)?.into_iter().filter(|(_, s)| *s < count).collect();
    for (actor_id, steps) in &old {
        std::fs::remove_file(actor_state_path(run_dir, *actor_id, *steps))?;
    }
    Ok(old.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_below_a_checkpoint_count_are_removed_and_other_files_stay() {
        let dir = tempfile::tempdir().unwrap();
        assert!(saved_actor_states(dir.path()).unwrap().is_empty(), "no folder, no states");
        std::fs::create_dir_all(actor_states_dir(dir.path())).unwrap();
        for (actor_id, steps) in [(0, 500), (0, 750), (0, 751), (1, 499), (12, 1000)] {
            std::fs::write(actor_state_path(dir.path(), actor_id, steps), b"{}").unwrap();
        }
        let states = actor_states_dir(dir.path());
        for other in ["actor-0-000000000100.partial", "notes.txt", "actor-x-000000000001.json"] {
            std::fs::write(states.join(other), b"").unwrap();
        }
        assert_eq!(
            actor_state_path(dir.path(), 3, 42).file_name().unwrap(),
            "actor-3-000000000042.json",
            "twelve digits, so the names sort by count"
        );
        assert_eq!(saved_actor_states(dir.path()).unwrap(), [(0, 500), (0, 750), (0, 751), (1, 499), (12, 1000)]);
        assert_eq!(remove_actor_states_below(dir.path(), 751).unwrap(), 3);
        assert_eq!(saved_actor_states(dir.path()).unwrap(), [(0, 751), (12, 1000)]);
        let mut left: Vec<String> =
            std::fs::read_dir(&states).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        left.sort();
        assert_eq!(left.len(), 5, "{left:?}");
    }
}
