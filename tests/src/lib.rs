//! Shared helpers of anf's end-to-end tests: the recorded Gym episodes in
//! `fixtures/gym/` and the path of the built `anf` binary. The tests
//! themselves are in `tests/`, one file per concern.

pub mod netns;
pub mod process;

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// `tests/fixtures/gym/`.
pub fn gym_fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures").join("gym")
}

/// One recorded step of a Gym episode.
#[derive(Debug, Clone, Deserialize)]
pub struct RecordedStep {
    /// 1-based step number.
    pub step: u32,
    /// Gym's reward.
    pub reward: f64,
    /// Gym's terminated flag.
    pub terminated: bool,
    /// Gym's truncated flag (TimeLimit).
    pub truncated: bool,
    /// Gym's observation after the step.
    pub obs: Vec<f64>,
}

/// A state right after Gym's reset.
#[derive(Debug, Clone, Deserialize)]
pub struct InitState {
    /// Positions.
    pub qpos: Vec<f64>,
    /// Velocities.
    pub qvel: Vec<f64>,
}

/// Facts about a recorded episode.
#[derive(Debug, Clone, Deserialize)]
pub struct EpisodeMeta {
    /// anf's task name, e.g. `Hopper-v3`.
    pub task: String,
    /// Gymnasium's id that was recorded, e.g. `Hopper-v4`.
    pub gym_id: String,
    /// Steps recorded.
    pub steps: usize,
    /// Observation right after reset.
    pub reset_obs: Vec<f64>,
}

/// A recorded Gym episode: its files and their parsed contents.
#[derive(Debug, Clone)]
pub struct RecordedEpisode {
    /// File stem, e.g. `Hopper-v3-uniform`.
    pub name: String,
    /// `<name>.init.json`.
    pub init_path: PathBuf,
    /// `<name>.actions.txt`.
    pub actions_path: PathBuf,
    /// Parsed init state.
    pub init: InitState,
    /// Parsed actions.
    pub actions: Vec<Vec<f64>>,
    /// Parsed steps.
    pub steps: Vec<RecordedStep>,
    /// Parsed meta data.
    pub meta: EpisodeMeta,
}

/// Every recorded episode in the fixtures folder, sorted by name.
pub fn recorded_episodes() -> Vec<RecordedEpisode> {
    let dir = gym_fixtures();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .filter_map(|entry| entry.ok()?.file_name().to_str()?.strip_suffix(".meta.json").map(str::to_owned))
        .collect();
    names.sort();
    assert!(!names.is_empty(), "no recorded episodes in {}", dir.display());
    names.into_iter().map(|name| load_episode(&dir, name)).collect()
}

fn load_episode(dir: &Path, name: String) -> RecordedEpisode {
    let read = |suffix: &str| {
        let path = dir.join(format!("{name}{suffix}"));
        (std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())), path)
    };
    let (init_text, init_path) = read(".init.json");
    let (actions_text, actions_path) = read(".actions.txt");
    let (steps_text, _) = read(".expected.jsonl");
    let (meta_text, _) = read(".meta.json");
    let actions = actions_text
        .lines()
        .map(|line| line.split_whitespace().map(|v| v.parse().expect("recorded action")).collect())
        .collect();
    let steps = steps_text.lines().map(|line| serde_json::from_str(line).expect("recorded step")).collect();
    RecordedEpisode {
        name,
        init_path,
        actions_path,
        init: serde_json::from_str(&init_text).expect("recorded init state"),
        actions,
        steps,
        meta: serde_json::from_str(&meta_text).expect("recorded meta"),
    }
}

/// The `anf` binary of the current build profile (`target/<profile>/anf`).
/// `scripts/setup.sh` builds it; the test command runs setup first.
pub fn anf_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe.parent().and_then(Path::parent).expect("target/<profile>/deps/<test>");
    let bin = profile_dir.join("anf");
    assert!(
        bin.exists(),
        "{} not found: build it first with `cargo build --release --workspace --bins` (scripts/setup.sh does)",
        bin.display()
    );
    bin
}
