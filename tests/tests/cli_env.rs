//! `anf env ...` as a user runs it: a real process, real MuJoCo.

use serde_json::Value;
use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};
use tests::{anf_bin, recorded_episodes};

fn anf<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(anf_bin()).args(args).output().expect("run anf")
}

fn stdout(output: &Output) -> String {
    assert!(output.status.success(), "anf failed: {}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8(output.stdout.clone()).unwrap()
}

/// Runs anf expecting a clean failure whose message contains `expected`.
fn assert_fails_with<S: AsRef<OsStr> + std::fmt::Debug>(args: &[S], expected: &str) {
    let output = anf(args);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{args:?} should fail");
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    assert!(stderr.contains(expected), "{args:?}: expected {expected:?} in: {stderr}");
}

#[test]
fn info_prints_the_paper_dimensions() {
    let cases = [
        ("HalfCheetah-v3", "0.9", 17, 170, 6, 5, 0.05),
        ("Hopper-v3", "0.98", 11, 550, 3, 4, 0.008),
        ("Walker2d-v3", "0.99", 17, 1700, 6, 4, 0.008),
        ("Humanoid-v3", "0.99", 376, 37_600, 17, 5, 0.015),
    ];
    for (task, n_f, d_og, d_ene, actions, frame_skip, dt) in cases {
        let out = stdout(&anf(&["env", "info", "--task", task, "--noise-fraction", n_f]));
        let info: Value = serde_json::from_str(out.trim()).unwrap();
        assert_eq!(info["task"], task);
        assert_eq!(info["original_obs_dim"], d_og);
        assert_eq!(info["noisy_obs_dim"], d_ene);
        assert_eq!(info["action_dim"], actions);
        assert_eq!(info["frame_skip"], frame_skip);
        assert!((info["dt"].as_f64().unwrap() - dt).abs() < 1e-12);
        let bound = if task == "Humanoid-v3" { 0.4 } else { 1.0 };
        assert_eq!(info["action_low"].as_array().unwrap().len(), actions);
        assert!(info["action_high"].as_array().unwrap().iter().all(|h| h.as_f64() == Some(bound)));
    }
    let plain: Value = serde_json::from_str(stdout(&anf(&["env", "info", "--task", "Hopper-v3"])).trim()).unwrap();
    assert_eq!(plain["noisy_obs_dim"], 11);
}

#[test]
fn rollout_replays_every_recorded_gym_episode() {
    for episode in recorded_episodes() {
        let init = episode.init_path.to_str().unwrap();
        let actions = episode.actions_path.to_str().unwrap();
        let out =
            stdout(&anf(&["env", "rollout", "--task", &episode.meta.task, "--init-state", init, "--actions", actions]));
        let lines: Vec<Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(lines.len(), episode.steps.len(), "{}: steps printed", episode.name);
        for (line, gym) in lines.iter().zip(&episode.steps) {
            assert_eq!(line["step"], gym.step);
            assert_eq!(line["terminated"], gym.terminated, "{} step {}", episode.name, gym.step);
            assert_eq!(line["truncated"], gym.truncated, "{} step {}", episode.name, gym.step);
            assert!(
                (line["reward"].as_f64().unwrap() - gym.reward).abs() <= 1e-9,
                "{} step {}",
                episode.name,
                gym.step
            );
            let obs = line["obs"].as_array().unwrap();
            assert_eq!(obs.len(), gym.obs.len());
            for (i, (ours, theirs)) in obs.iter().zip(&gym.obs).enumerate() {
                let ours = ours.as_f64().unwrap();
                if episode.meta.task == "Humanoid-v3" && i >= 292 {
                    assert_eq!(ours, 0.0, "Humanoid-v3 keeps cfrc_ext zero");
                } else {
                    assert!((ours - theirs).abs() <= 1e-9, "{} step {} obs[{i}]", episode.name, gym.step);
                }
            }
        }
    }
}

#[test]
fn rollout_with_noise_prints_the_noisy_observation() {
    let episode = recorded_episodes().into_iter().find(|e| e.name == "HalfCheetah-v3-gentle").unwrap();
    let (init, actions) = (episode.init_path.to_str().unwrap(), episode.actions_path.to_str().unwrap());
    let run = |seed: &str| {
        let args = ["env", "rollout", "--task", "HalfCheetah-v3", "--init-state", init, "--actions", actions];
        stdout(&anf(&[&args[..], &["--noise-fraction", "0.9", "--seed", seed]].concat()))
    };
    let out = run("3");
    let first: Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    let obs: Vec<f64> = first["obs"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(obs.len(), 170);
    for (ours, gym) in obs[..17].iter().zip(&episode.steps[0].obs) {
        assert_eq!(*ours as f32, *gym as f32, "original features are Gym's, as f32");
    }
    assert_eq!(out.lines().count(), 1000);
    assert_eq!(out, run("3"), "same seed, same noise");
    assert_ne!(out, run("4"), "other seed, other noise");
}

#[test]
fn demo_runs_a_noisy_random_episode() {
    let report: Value = serde_json::from_str(stdout(&anf(&["env", "demo"])).trim()).unwrap();
    assert_eq!(report["task"], "HalfCheetah-v3");
    assert_eq!((report["original_obs_dim"].as_u64(), report["noisy_obs_dim"].as_u64()), (Some(17), Some(170)));
    assert_eq!(report["steps"], 1000);
    assert!(report["episode_return"].as_f64().unwrap().is_finite());
}

#[test]
fn histogram_command_writes_a_file_that_imitated_noise_loads() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("hopper.json");
    let file_arg = file.to_str().unwrap();
    let args = ["env", "histogram", "--task", "Hopper-v3", "--steps", "500", "--bins", "10", "--out", file_arg];
    stdout(&anf(&args));
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(written["features"].as_array().unwrap().len(), 11);
    assert_eq!(written["steps"], 500);
    let info = stdout(&anf(&[
        "env",
        "info",
        "--task",
        "Hopper-v3",
        "--noise-fraction",
        "0.9",
        "--noise-histograms",
        file_arg,
    ]));
    assert!(info.contains("\"noisy_obs_dim\":110"), "{info}");
    assert_fails_with(
        &["env", "info", "--task", "Walker2d-v3", "--noise-fraction", "0.9", "--noise-histograms", file_arg],
        "11 features but the task has 17",
    );
}

/// A histogram file carries its task: Walker2d's 17 features are refused for HalfCheetah's
/// 17, and absurd bin edges are refused.
#[test]
fn histograms_of_another_task_or_with_absurd_edges_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("walker.json");
    let file_arg = file.to_str().unwrap();
    stdout(&anf(&["env", "histogram", "--task", "Walker2d-v3", "--steps", "300", "--bins", "5", "--out", file_arg]));
    assert_fails_with(
        &["env", "info", "--task", "HalfCheetah-v3", "--noise-fraction", "0.9", "--noise-histograms", file_arg],
        "was recorded on Walker2d-v3, this run's task is HalfCheetah-v3",
    );
    let mut written: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    written["features"][3]["edges"][0] = serde_json::json!(-1e300);
    std::fs::write(&file, written.to_string()).unwrap();
    assert_fails_with(
        &["env", "info", "--task", "Walker2d-v3", "--noise-fraction", "0.9", "--noise-histograms", file_arg],
        "feature 3 has a bin edge -1e300 beyond",
    );
}

/// The paper's imitated noise records a trained agent: `--policy FILE` acts with a saved
/// policy, deterministically, and refuses one trained with noise features.
#[test]
fn histograms_can_be_recorded_with_a_trained_policy() {
    let dir = tempfile::tempdir().unwrap();
    let train = |run: &Path, n_f: &str| {
        let run = run.to_str().unwrap();
        let args = ["train-local", "--task", "Hopper-v3", "--noise-fraction", n_f, "--algorithm", "TD3"];
        let rest = ["--random-steps", "200", "--steps", "200", "--eval-every", "200", "--eval-episodes", "1"];
        let output = anf(&[&args[..], &rest[..], &["--run-dir", run]].concat());
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    };
    let (plain, noisy) = (dir.path().join("plain"), dir.path().join("noisy"));
    train(&plain, "0");
    train(&noisy, "0.9");
    let out = dir.path().join("trained.json");
    let record = |policy: &Path| {
        let (policy, out) = (policy.to_str().unwrap().to_owned(), out.to_str().unwrap().to_owned());
        let args = ["env", "histogram", "--task", "Hopper-v3", "--policy", &policy, "--steps", "300", "--out", &out];
        anf(&args)
    };
    stdout(&record(&plain.join("final_policy.bin")));
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(written["policy"].as_str().unwrap().starts_with("trained "), "{}", written["policy"]);
    assert_eq!((written["task"].as_str(), written["steps"].as_u64()), (Some("Hopper-v3"), Some(300)));
    // Deterministic: the same policy records the same file.
    let first = std::fs::read(&out).unwrap();
    stdout(&record(&plain.join("final_policy.bin")));
    assert_eq!(std::fs::read(&out).unwrap(), first);
    let failed = record(&noisy.join("final_policy.bin"));
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success() && stderr.contains("reads 110 features"), "{stderr}");
    assert!(stderr.contains("--policy-config"), "the message says what to give: {stderr}");

    // With the config of the run that trained it, a policy sees that run's observations: the
    // plain run's view is the plain observation (the same file), the noisy run's 110 features.
    let record_with = |run: &Path, config: &Path| {
        let (policy, config) = (run.join("final_policy.bin"), config.to_str().unwrap().to_owned());
        let (policy, out) = (policy.to_str().unwrap().to_owned(), out.to_str().unwrap().to_owned());
        let args = ["env", "histogram", "--task", "Hopper-v3", "--policy", &policy, "--policy-config", &config];
        anf(&[&args[..], &["--steps", "300", "--out", &out]].concat())
    };
    stdout(&record_with(&plain, &plain.join("config.json")));
    assert_eq!(std::fs::read(&out).unwrap(), first, "noise fraction 0: the plain view");
    stdout(&record_with(&noisy, &noisy.join("config.json")));
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let features = written["features"].as_array().unwrap();
    assert_eq!((features.len(), written["steps"].as_u64()), (11, Some(300)), "Hopper's 11 original features");
    // The config of a run on another task, or of one with other dimensions, is refused.
    let mut walker: Value = serde_json::from_str(&std::fs::read_to_string(noisy.join("config.json")).unwrap()).unwrap();
    walker["task"]["name"] = "Walker2d-v3".into();
    let walker_config = dir.path().join("walker.json");
    std::fs::write(&walker_config, walker.to_string()).unwrap();
    let failed = record_with(&noisy, &walker_config);
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success() && stderr.contains("not Hopper-v3"), "{stderr}");
    let failed = record_with(&noisy, &plain.join("config.json"));
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success() && stderr.contains("reads 110 features"), "{stderr}");
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path.to_str().unwrap().to_owned()
    };
    let hopper_init = recorded_episodes().into_iter().find(|e| e.name == "Hopper-v3-gentle").unwrap().init_path;
    let init = hopper_init.to_str().unwrap();
    let good_actions = write("good.txt", "0 0 0\n");
    let rollout = |init: &str, actions: &str| -> Vec<String> {
        ["env", "rollout", "--task", "Hopper-v3", "--init-state", init, "--actions", actions]
            .map(str::to_owned)
            .to_vec()
    };

    assert_fails_with(&["env", "info", "--task", "Ant-v3"], "unknown task \"Ant-v3\"");
    assert_fails_with(
        &["env", "info", "--task", "Hopper-v3", "--noise-fraction", "1.0"],
        "noise fraction must be in [0, 1)",
    );
    assert_fails_with(
        &["env", "info", "--task", "Hopper-v3", "--noise-fraction", "-0.5"],
        "noise fraction must be in [0, 1)",
    );
    assert_fails_with(
        &["env", "info", "--task", "Hopper-v3", "--noise-std", "0"],
        "standard deviation must be positive",
    );
    assert_fails_with(
        &["env", "info", "--task", "Hopper-v3", "--noise-std", "-1"],
        "standard deviation must be positive",
    );
    assert_fails_with(&["env", "info", "--task", "Hopper-v3", "--permute-every", "0"], "T_p must be at least 1");
    // 11 / (1 - 0.999999999) features would abort on allocation; refused with the largest allowed.
    let too_close_to_one = "use a noise fraction of at most 0.999989 for this task";
    assert_fails_with(&["env", "info", "--task", "Hopper-v3", "--noise-fraction", "0.999999999"], too_close_to_one);
    let run = dir.path().join("never").to_string_lossy().into_owned();
    let train_local = |extra: &[&str]| -> Vec<String> {
        ["train-local", "--task", "Hopper-v3", "--run-dir", &run].iter().chain(extra).map(|s| s.to_string()).collect()
    };
    assert_fails_with(&train_local(&["--noise-fraction", "0.999999999"]), too_close_to_one);
    assert_fails_with(&train_local(&["--steps", "18446744073709551615"]), "more env steps than a run can count");
    assert_fails_with(&train_local(&["--steps", "-5"]), "invalid value '-5' for '--steps <STEPS>'");
    assert_fails_with(&train_local(&["--noise-mean", "-2", "--seed", "-1"]), "invalid value '-1' for '--seed <SEED>'");
    assert!(!Path::new(&run).exists(), "a refused run leaves no folder");
    let bad_hist = write("bad.json", "{\"format\": \"anf-feature-histograms\"}");
    assert_fails_with(
        &["env", "info", "--task", "Hopper-v3", "--noise-histograms", &bad_hist],
        "is not an anf histogram file",
    );
    assert_fails_with(&["env", "info", "--task", "Hopper-v3", "--assets", "/nonexistent"], "scripts/setup.sh");

    let nan = write("nan.txt", "0 0 0\n0.1 NaN 0\n");
    assert_fails_with(&rollout(init, &nan), "line 2: value 2 is NaN");
    let short = write("short.txt", "0 0 0\n0 0\n");
    assert_fails_with(&rollout(init, &short), "line 2: expected 3 numbers");
    let word = write("word.txt", "0 zero 0\n");
    assert_fails_with(&rollout(init, &word), "line 1: value 2 (\"zero\") is not a number");
    let wrong_len = write("init.json", "{\"qpos\": [0, 1.25], \"qvel\": [0, 0, 0, 0, 0, 0]}");
    assert_fails_with(&rollout(&wrong_len, &good_actions), "needs 6 qpos values, got 2");
    // Beyond MuJoCo's mjMAXVAL it would silently reset to the default state.
    let fast = write("init3.json", "{\"qpos\": [0, 1.25, 0, 0, 0, 0], \"qvel\": [0, 0, 0, 1e11, 0, 0]}");
    assert_fails_with(&rollout(&fast, &good_actions), "qvel[3] is 1e11: beyond MuJoCo's limit of 1e10");
    let far = write("init4.json", "{\"qpos\": [0, 1e300, 0, 0, 0, 0], \"qvel\": [0, 0, 0, 0, 0, 0]}");
    assert_fails_with(&rollout(&far, &good_actions), "qpos[1] is 1e300: beyond MuJoCo's limit");
    let not_json = write("init2.json", "{\"qpos\": [0, NaN]}");
    assert_fails_with(&rollout(&not_json, &good_actions), "must be JSON");
    assert_fails_with(&rollout("/nonexistent/init.json", &good_actions), "cannot read init-state file");
    assert!(Path::new(init).exists());
}

#[test]
fn mujoco_warnings_reach_stderr_as_json_and_stay_out_of_the_output() {
    let dir = tempfile::tempdir().unwrap();
    // Within what anf accepts (|qvel| < 1e10), but the first step's accelerations overflow and
    // MuJoCo resets the state, with a warning that its default handler prints to stdout and
    // MUJOCO_LOG.TXT.
    let init = dir.path().join("init.json");
    std::fs::write(&init, r#"{"qpos": [0, 1.25, 0, 0, 0, 0], "qvel": [0, 0, 9e9, 0, 0, 0]}"#).unwrap();
    let actions = dir.path().join("actions.txt");
    std::fs::write(&actions, "0 0 0\n0 0 0\n").unwrap();
    let output = Command::new(anf_bin())
        .current_dir(dir.path())
        .args(["env", "rollout", "--task", "Hopper-v3", "--init-state"])
        .arg(&init)
        .arg("--actions")
        .arg(&actions)
        .output()
        .unwrap();
    let out = stdout(&output);
    assert_eq!(out.lines().count(), 2, "{out}");
    for line in out.lines() {
        serde_json::from_str::<Value>(line).unwrap_or_else(|e| panic!("stdout holds only step lines: {e}: {line}"));
    }
    let warnings: Vec<Value> = String::from_utf8_lossy(&output.stderr)
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v["event"] == "mujoco_warning")
        .collect();
    assert_eq!(warnings.len(), 1, "{}", String::from_utf8_lossy(&output.stderr));
    let message = warnings[0]["message"].as_str().unwrap();
    assert!(message.contains("huge value in QACC") && message.contains("unstable"), "{message}");
    assert!(!dir.path().join("MUJOCO_LOG.TXT").exists(), "nothing written into the working directory");
}
