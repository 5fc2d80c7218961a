//! The distributed system with real processes and real iceoryx2: `anf train`
//! spawning `anf-learner`, `anf-actor`s and the evaluation actor. Every wait
//! has a watchdog so a hung process fails the test instead of hanging CI;
//! no test asserts a duration.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tests::anf_bin;
use tests::process::{
    WATCHDOG, assert_success, eval_rows, finish, learner_counts, read, read_or_empty, signal, summary,
    wait_for_metrics_rows,
};

fn bin(name: &str) -> PathBuf {
    anf_bin().with_file_name(name)
}

/// A short Hopper run: `random` random steps, then `train` training steps.
fn train_args(run_dir: &Path, random: u64, train: u64, seed: u64) -> Vec<String> {
    let args = format!(
        "--task Hopper-v3 --noise-fraction 0.9 --algorithm ANF-SAC --random-steps {random} --steps {train} \
         --eval-every {} --eval-episodes 2 --seed {seed} --replay-capacity 20000 --run-dir",
        train / 2
    );
    args.split_whitespace().map(str::to_owned).chain([run_dir.to_string_lossy().into_owned()]).collect()
}

fn spawn_anf(args: &[String]) -> Child {
    Command::new(anf_bin()).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

/// The launcher's record of the run.
fn run_state(run_dir: &Path) -> runconfig::RunState {
    runconfig::RunState::load(run_dir).unwrap().unwrap_or_else(|| panic!("no run_state.json in {}", run_dir.display()))
}

#[test]
fn a_short_run_with_two_actors_completes_and_leaves_a_complete_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned(), "--actors".to_owned(), "2".to_owned()];
    args.extend(train_args(&run, 1000, 2000, 1));
    let output = finish(spawn_anf(&args), "anf train");
    assert_success(&output, "anf train");
    for file in ["config.json", "metrics.csv", "eval.csv", "connectivity.csv", "final_policy.bin"] {
        assert!(run.join(file).is_file(), "{file} missing");
    }
    for log in ["learner", "actor-0", "actor-1", "eval-actor", "launcher"] {
        assert!(run.join(format!("logs/{log}.log")).is_file(), "{log}.log missing");
    }
    let policies: Vec<_> = std::fs::read_dir(run.join("policies")).unwrap().collect();
    assert_eq!(policies.len(), 3, "policies saved at training steps 0, 1000, 2000");
    assert_eq!(read(&run.join("eval.csv")).lines().count(), 4, "header + 3 evaluations");
    assert_eq!(learner_counts(&run), (3000, 0, 2000), "every env step taken in once, one update per training step");
    let actor_steps: u64 = ["actor-0", "actor-1"]
        .iter()
        .map(|a| summary(&run.join(format!("logs/{a}.log")), "actor_summary")["steps"].as_u64().unwrap())
        .sum();
    assert_eq!(actor_steps, 3000, "the actors sent exactly the run's env steps");
    // Per actor generation, the learner took in what each actor says it sent, from its first
    // env step on, and each acted with the learner's params (not only the initial ones).
    let learner = summary(&run.join("logs/learner.log"), "learner_summary");
    for (i, stream) in learner["streams"].as_array().unwrap().iter().enumerate() {
        let actor = summary(&run.join(format!("logs/actor-{i}.log")), "actor_summary");
        assert_eq!((&stream["actor_id"], &stream["generation"]), (&actor["actor"], &actor["generation"]));
        assert_eq!((&stream["transitions"], stream["first_env_step"].as_u64()), (&actor["steps"], Some(0)), "{stream}");
        assert!(stream["newest_policy_version"].as_u64().unwrap() > 1000, "{stream}");
    }
    assert_eq!(learner["streams"].as_array().unwrap().len(), 2, "{learner}");
    let state = run_state(&run);
    assert_eq!(state.phase, runconfig::RunPhase::Finished);
    assert_eq!((state.launches.len(), state.actor_generations.clone(), state.actor_restarts), (1, vec![0, 0], 0));
    assert_eq!(summary(&run.join("logs/eval-actor.log"), "evaluation_summary")["evaluations"], 3);

    // Resuming a finished run says so and changes nothing.
    let metrics = read(&run.join("metrics.csv"));
    let resume = vec!["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()];
    let again = finish(spawn_anf(&resume), "anf train --resume of a finished run");
    assert_success(&again, "anf train --resume of a finished run");
    assert!(String::from_utf8_lossy(&again.stderr).contains("is already complete: nothing to resume"));
    assert_eq!(read(&run.join("metrics.csv")), metrics);
    // A learner that fails at start: the launcher prints the learner's own error.
    let state = read(&run.join("run_state.json")).replace("\"finished\"", "\"failed\"");
    std::fs::write(run.join("run_state.json"), state).unwrap();
    let checkpoint = run.join("checkpoint.bin");
    let mut bytes = std::fs::read(&checkpoint).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 1;
    std::fs::write(&checkpoint, bytes).unwrap();
    let failed = finish(spawn_anf(&resume), "anf train --resume of a corrupted checkpoint");
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success());
    assert!(stderr.contains("before starting the run: error:") && stderr.contains("is corrupted"), "{stderr}");
}

/// In every noise mode, with PENE switching permutations on the training clock.
#[test]
fn lockstep_with_one_actor_equals_the_single_process_trainer_bit_for_bit() {
    let modes = [
        "--replay-noise fresh-per-forward --replay-permutation current",
        "--replay-noise stored --replay-permutation as-collected",
    ];
    for mode in modes {
        let dir = tempfile::tempdir().unwrap();
        let (local, distributed) = (dir.path().join("local"), dir.path().join("distributed"));
        let extra = format!("{mode} --permute-every 700");
        let with = |mut args: Vec<String>, run: &Path| {
            args.extend(train_args(run, 500, 2000, 7));
            args.extend(extra.split_whitespace().map(str::to_owned));
            args
        };
        let local_args = with(vec!["train-local".to_owned()], &local);
        assert_success(&finish(spawn_anf(&local_args), "anf train-local"), "anf train-local");
        let system_args = with(vec!["train".to_owned(), "--lockstep".to_owned()], &distributed);
        assert_success(&finish(spawn_anf(&system_args), "anf train --lockstep"), "anf train --lockstep");
        let eval = read(&local.join("eval.csv"));
        assert_eq!(eval, read(&distributed.join("eval.csv")), "{mode}: evaluation returns differ");
        let (a, b) = (
            std::fs::read(local.join("final_policy.bin")).unwrap(),
            std::fs::read(distributed.join("final_policy.bin")).unwrap(),
        );
        assert!(a == b, "{mode}: final params differ");
        // Evaluations at training steps 0, 1000, 2000: permutations 0, 1 and 2 (T_p 700, the
        // permutation of the step before each).
        let permutations: Vec<&str> = eval.lines().skip(1).map(|l| l.split(',').nth(3).unwrap()).collect();
        assert_eq!(permutations, ["0", "1", "2"], "{mode}");
    }
}

/// Below 1 the learner updates only where floor(N x R) grows, above 1 several times per step;
/// either way lockstep repeats train-local, and evaluation and PENE keep the training clock.
#[test]
fn lockstep_equals_the_single_process_trainer_at_replay_ratios_other_than_one() {
    for (ratio, train, updates) in [("0.25", 2000u64, 500u64), ("2", 1000, 2000)] {
        let dir = tempfile::tempdir().unwrap();
        let (local, distributed) = (dir.path().join("local"), dir.path().join("distributed"));
        let with = |mut args: Vec<String>, run: &Path| {
            args.extend(train_args(run, 500, train, 7));
            args.extend(["--permute-every", "700", "--replay-ratio", ratio].map(str::to_owned));
            args
        };
        assert_success(&finish(spawn_anf(&with(vec!["train-local".to_owned()], &local)), "train-local"), "train-local");
        let system_args = with(vec!["train".to_owned(), "--lockstep".to_owned()], &distributed);
        assert_success(&finish(spawn_anf(&system_args), "anf train --lockstep"), "anf train --lockstep");
        let eval = read(&local.join("eval.csv"));
        assert_eq!(eval, read(&distributed.join("eval.csv")), "R {ratio}: evaluation returns differ");
        assert!(
            std::fs::read(local.join("final_policy.bin")).unwrap()
                == std::fs::read(distributed.join("final_policy.bin")).unwrap(),
            "R {ratio}: final params differ"
        );
        assert_eq!(learner_counts(&distributed), (500 + train, 0, updates), "R {ratio}");
        // Evaluations at training steps 0, train/2, train, each with floor(step x R) updates.
        let rows: Vec<(u64, u64, u64)> = eval
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<u64> = l.split(',').take(4).map(|v| v.parse().unwrap()).collect();
                (f[0], f[2], f[3])
            })
            .collect();
        let half = train / 2;
        let permutation = |t: u64| t.saturating_sub(1) / 700;
        let expected = [0, half, train].map(|t| (t, updates * t / train, permutation(t)));
        assert_eq!(rows, expected, "R {ratio}: (train_step, update, permutation)");
    }
}

/// `{"event":"permutation",...}` lines of an actor's log: (permutation, train_step).
fn permutation_events(log: &str) -> Vec<(u64, u64)> {
    log.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["event"] == "permutation")
        .map(|v| (v["permutation"].as_u64().unwrap(), v["train_step"].as_u64().unwrap()))
        .collect()
}

/// PENE on the run's clock: both actors switch after T_p training steps of the run (not each
/// after T_p of its own steps, random ones included), a killed actor comes back on the
/// current permutation, and every evaluation uses the permutation trained on before its step.
#[test]
fn pene_switches_on_the_runs_training_clock_for_every_actor_and_the_evaluation() {
    const T_P: u64 = 1000;
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned(), "--actors".to_owned(), "2".to_owned()];
    args.extend(train_args(&run, 1000, 3000, 4));
    args.extend(["--permute-every".to_owned(), T_P.to_string()]);
    let child = spawn_anf(&args);
    // Kill actor 1 once the run is past its first switch (the evaluation of training step
    // 1500 is written then: header, step 0, step 1500).
    let deadline = Instant::now() + WATCHDOG;
    loop {
        assert!(Instant::now() < deadline, "the run never got past training step 1500");
        if read_or_empty(&run.join("eval.csv")).lines().count() >= 3
            && let Some(&pid) = actor_pids(&run, 1).first()
        {
            assert!(Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap().success());
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_success(&finish(child, "anf train"), "anf train with PENE");
    // An episode lasts at most 1000 steps, so a switch comes within that of its period's end.
    for actor in ["actor-0", "actor-1"] {
        let log = read(&run.join(format!("logs/{actor}.log")));
        let events = permutation_events(&log);
        assert_eq!(events.first(), Some(&(0, 0)), "{actor} starts on permutation 0:\n{log}");
        for &(permutation, train_step) in &events {
            let period_start = permutation * T_P;
            assert!(
                train_step >= period_start && train_step < period_start + T_P,
                "{actor}: permutation {permutation} at training step {train_step}:\n{log}"
            );
        }
        assert!(events.iter().any(|&(p, _)| p == 2), "{actor} reached permutation 2: {events:?}");
    }
    // The restarted actor 1 (its second generation's first line) starts on the run's current one.
    let log = read(&run.join("logs/actor-1.log"));
    let generations: Vec<Vec<(u64, u64)>> =
        log.split(r#"{"event":"compute_threads""#).skip(1).map(permutation_events).collect();
    assert!(generations.len() >= 2, "actor 1 was restarted:\n{log}");
    let (permutation, train_step) = generations[1][0];
    assert!(train_step >= 1500 && permutation == train_step / T_P, "restarted on {permutation} at {train_step}");
    let eval = read(&run.join("eval.csv"));
    for line in eval.lines().skip(1) {
        let fields: Vec<u64> = line.split(',').take(4).map(|v| v.parse().unwrap()).collect();
        let trained_on = fields[0].saturating_sub(1) / T_P;
        assert_eq!(fields[3], trained_on, "evaluation row {line}: the permutation of the training step before it");
    }
    // The learner saw permutation 2 by the end: both actors switched after 2 * T_p of the
    // run's training steps (each actor's own 1,500 steps would have reached only 1).
    let connectivity = read(&run.join("connectivity.csv"));
    let last = connectivity.lines().last().unwrap();
    assert_eq!(last.split(',').nth(4), Some("2"), "permutation column of {last}");
    let learner = learner_counts(&run);
    assert_eq!(learner, (4000, 0, 3000), "every transition once");
}

/// The `compute_threads` line a process printed at start: every thread's
/// float flags and whether it flushed subnormals when tried.
fn compute_threads(log: &str, what: &str) -> serde_json::Value {
    let line = log
        .lines()
        .find(|l| l.starts_with(r#"{"event":"compute_threads""#))
        .unwrap_or_else(|| panic!("{what} printed no compute_threads line:\n{log}"));
    serde_json::from_str::<serde_json::Value>(line).unwrap()["threads"].clone()
}

/// Asserts that the main thread and `pool` pool threads all flush subnormals.
fn assert_all_threads_flush(threads: &serde_json::Value, pool: usize, what: &str) {
    assert_eq!(threads["float_mode"], "flush", "{what}: {threads}");
    let pool_threads = threads["pool"].as_array().unwrap_or_else(|| panic!("{what}: {threads}"));
    assert_eq!(pool_threads.len(), pool, "{what}: pool threads in {threads}");
    for thread in std::iter::once(&threads["main"]).chain(pool_threads) {
        for flag in ["ftz", "daz", "flushes"] {
            assert_eq!(thread[flag], true, "{what}: {flag} is not set in a thread: {threads}");
        }
    }
}

/// Denormal floats once slowed training down 5x within 10k updates: every
/// thread that computes, in every process of a run, must flush them.
#[test]
fn every_compute_thread_of_every_process_flushes_subnormals() {
    let dir = tempfile::tempdir().unwrap();
    let (local, distributed) = (dir.path().join("local"), dir.path().join("distributed"));
    let run = |args: Vec<String>, what: &str| {
        let child = Command::new(anf_bin())
            .args(&args)
            .env("RAYON_NUM_THREADS", "2")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let output = finish(child, what);
        assert_success(&output, what);
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    let mut local_args = vec!["train-local".to_owned()];
    local_args.extend(train_args(&local, 300, 200, 3));
    let stderr = run(local_args, "anf train-local");
    assert_all_threads_flush(&compute_threads(&stderr, "train-local"), 2, "train-local");
    let mut system_args = vec!["train".to_owned()];
    system_args.extend(train_args(&distributed, 300, 200, 3));
    let stderr = run(system_args, "anf train");
    assert_all_threads_flush(&compute_threads(&stderr, "the launcher"), 2, "the launcher");
    for (log, pool) in [("learner", 2), ("actor-0", 1), ("eval-actor", 1)] {
        let text = read(&distributed.join(format!("logs/{log}.log")));
        assert_all_threads_flush(&compute_threads(&text, log), pool, log);
    }
}

/// Pids of running processes of `program` for `run_dir` whose arguments include `with` (e.g.
/// `["--actor-id", "1"]`; empty: any).
fn pids_of(run_dir: &Path, program: &str, with: &[&str]) -> Vec<u32> {
    tests::process::pids_with(program, &run_dir.to_string_lossy(), with)
}

/// Pids of running `anf-actor` processes of `run_dir` with `--actor-id id`.
fn actor_pids(run_dir: &Path, id: u32) -> Vec<u32> {
    pids_of(run_dir, "anf-actor", &["--actor-id", &id.to_string()])
}

#[test]
fn a_killed_actor_is_restarted_and_no_transition_is_counted_twice() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned(), "--actors".to_owned(), "2".to_owned()];
    args.extend(train_args(&run, 1000, 4000, 2));
    let child = spawn_anf(&args);
    // Kill actor 1 with SIGKILL once training is under way.
    let deadline = Instant::now() + WATCHDOG;
    let killed = loop {
        assert!(Instant::now() < deadline, "the run never got going");
        if read_or_empty(&run.join("metrics.csv")).lines().count() >= 2 {
            let pids = actor_pids(&run, 1);
            if let Some(&pid) = pids.first() {
                let status = Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap();
                assert!(status.success());
                break pid;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let output = finish(child, "anf train");
    assert_success(&output, "anf train after killing an actor");
    let launcher = read(&run.join("logs/launcher.log"));
    assert!(launcher.contains("actor 1 stopped with signal 9; restarting it as generation 1"), "{launcher}");
    let state = run_state(&run);
    // Exactly the one restart: actors wait for room in a full learner queue instead of dying
    // (before, a restarted actor's burst killed actors again, 7 to 12 restarts in a row).
    assert_eq!((state.actor_generations.clone(), state.actor_restarts), (vec![0, 1], 1), "{state:?}");
    assert!(!actor_pids(&run, 1).contains(&killed));
    assert_eq!(learner_counts(&run), (5000, 0, 4000), "each transition counted once, one update per training step");
}

/// Whether a process of process group `group` still runs (zombies aside).
/// Every thread counts: a killed process's main thread can be a zombie
/// while its other threads still tear down (and hold its locks).
fn group_alive(group: u32) -> bool {
    let numbered = |dir: String| -> Vec<u32> {
        std::fs::read_dir(dir)
            .map(|d| d.filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok()).collect())
            .unwrap_or_default()
    };
    let stat_fields = |path: String| -> Vec<String> {
        let stat = std::fs::read_to_string(path).unwrap_or_default();
        stat.rsplit_once(')').map_or("", |(_, rest)| rest).split_whitespace().map(str::to_owned).collect()
    };
    numbered("/proc".to_owned()).into_iter().any(|pid| {
        let fields = stat_fields(format!("/proc/{pid}/stat"));
        fields.len() > 2
            && fields[2] == group.to_string()
            && numbered(format!("/proc/{pid}/task")).into_iter().any(|task| {
                let state = stat_fields(format!("/proc/{pid}/task/{task}/stat"));
                state.first().is_some_and(|s| s != "Z" && s != "X")
            })
    })
}

#[test]
fn a_run_killed_with_sigkill_resumes_from_its_checkpoint_to_the_full_count() {
    use std::os::unix::process::CommandExt;
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned(), "--checkpoint-every".to_owned(), "700".to_owned()];
    args.extend(train_args(&run, 1000, 3000, 3));
    // Its own process group, so one signal kills the launcher and every child.
    let mut child = Command::new(anf_bin())
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap();
    // Killed once the metrics row of update 1000 is written: the newest
    // checkpoint is then usually the one at update 700, so the killed run
    // leaves log rows after it that the resumed run must not repeat.
    let deadline = Instant::now() + WATCHDOG;
    while !read_or_empty(&run.join("metrics.csv")).contains("\n2000,1000,") {
        assert!(Instant::now() < deadline, "no metrics row for update 1000 was written");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it was killed");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(run.join("checkpoint.bin").is_file(), "checkpoints at the end of the random phase and at update 700");
    let group = format!("-{}", child.id());
    assert!(Command::new("kill").args(["-9", "--", &group]).status().unwrap().success());
    child.wait().unwrap();
    while group_alive(child.id()) {
        assert!(Instant::now() < deadline, "the killed processes never exited");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!read_or_empty(&run.join("logs/learner.log")).contains("run complete"), "killed before its end");
    let killed_id = run_state(&run).launches[0].run_id.clone();
    let leftovers = || {
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(&killed_id))
            .count()
    };
    assert!(leftovers() > 0, "the killed launch leaves shared memory behind");

    let resume = ["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()];
    assert_success(&finish(spawn_anf(&resume), "anf train --resume"), "anf train --resume");
    assert!(read(&run.join("logs/launcher.log")).contains("resumed from checkpoint.bin"));
    let launcher = read(&run.join("logs/launcher.log"));
    let state = run_state(&run);
    assert_eq!(state.launches.len(), 2, "{state:?}");
    assert!(state.launches[1].resumed && state.phase == runconfig::RunPhase::Finished, "{state:?}");
    assert_eq!(leftovers(), 0, "the resumed launch removes the killed launch's shared memory:\n{launcher}");
    let learner_log = read(&run.join("logs/learner.log"));
    assert_eq!(learner_counts(&run), (4000, 0, 3000), "the full count, one update per training step:\n{learner_log}");
    let eval = read(&run.join("eval.csv"));
    let points: Vec<&str> = eval.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(points, ["0", "1500", "3000"], "one row per evaluation point:\n{eval}\n{learner_log}");
    let metrics = read(&run.join("metrics.csv"));
    let updates: Vec<&str> = metrics.lines().skip(1).map(|l| l.split(',').nth(1).unwrap()).collect();
    assert_eq!(updates, ["1000", "2000", "3000"], "one metrics row per block:\n{metrics}\n{learner_log}");
    let connectivity = read(&run.join("connectivity.csv"));
    let rows: Vec<(u64, &str)> = connectivity
        .lines()
        .skip(1)
        .map(|l| {
            let fields: Vec<&str> = l.split(',').collect();
            (fields[1].parse().unwrap(), fields[2])
        })
        .collect();
    let mut unique = rows.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(rows.len(), unique.len(), "connectivity rows repeat after the resume:\n{connectivity}");
    assert!(rows.windows(2).all(|w| w[0].0 <= w[1].0), "connectivity rows out of order:\n{connectivity}");
    assert!(
        launcher.contains("actor 0 starts here as generation 1"),
        "a resumed actor takes a new stream:\n{launcher}"
    );
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    let dir = tempfile::tempdir().unwrap();
    let runs = [dir.path().join("a"), dir.path().join("b")];
    let children: Vec<Child> = runs
        .iter()
        .enumerate()
        .map(|(i, run)| {
            let mut args = vec!["train".to_owned()];
            args.extend(train_args(run, 500, 1000, 10 + i as u64));
            spawn_anf(&args)
        })
        .collect();
    for (child, run) in children.into_iter().zip(&runs) {
        assert_success(&finish(child, "concurrent anf train"), "concurrent anf train");
        assert_eq!(learner_counts(run), (1500, 0, 1000));
    }
    assert_ne!(read(&runs[0].join("eval.csv")), read(&runs[1].join("eval.csv")), "different seeds, different runs");
}

#[test]
fn an_actor_with_another_environment_is_refused_naming_both_values() {
    let dir = tempfile::tempdir().unwrap();
    let (learner_dir, actor_dir) = (dir.path().join("learner"), dir.path().join("actor"));
    // Two run folders that differ in the noise fraction only.
    for (run, n_f) in [(&learner_dir, "0.9"), (&actor_dir, "0.8")] {
        let mut args = vec!["train-local".to_owned()];
        args.extend(train_args(run, 0, 2, 1));
        let noise = args.iter().position(|a| a == "0.9").unwrap();
        args[noise] = n_f.to_owned();
        assert_success(&finish(spawn_anf(&args), "setting up a run folder"), "setting up a run folder");
    }
    let run_id = format!("mismatch{}", std::process::id());
    let learner = Command::new(bin("anf-learner"))
        .args(["--run-dir", learner_dir.to_str().unwrap(), "--run-id", &run_id])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let actor = Command::new(bin("anf-actor"))
        .args(["--run-dir", actor_dir.to_str().unwrap(), "--run-id", &run_id, "--actor-id", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let output = finish(actor, "mismatched actor");
    stop_and_clean(learner, &run_id);
    assert!(!output.status.success(), "a mismatched actor must not run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("noisy_dim: learner 110, actor 55"), "{stderr}");
    assert!(stderr.contains("noise_fraction: learner 0.9, actor 0.8"), "{stderr}");
}

#[test]
fn bad_system_options_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let cases: [(&[&str], &str); 4] = [
        (&["train", "--lockstep", "--actors", "2"], "lockstep needs exactly 1 actor"),
        (&["train", "--learner-bin", "/nonexistent/learner"], "/nonexistent/learner does not exist"),
        (&["train", "--actors", "0"], "--actors 0 needs actors elsewhere: give --remote HOST:N"),
        (&["train", "--resume", "/nonexistent/run"], "cannot resume /nonexistent/run: no such run folder"),
    ];
    for (args, expected) in cases {
        let mut all: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        all.extend(["--run-dir".to_owned(), run.to_string_lossy().into_owned()]);
        let output = finish(spawn_anf(&all), "anf train with bad options");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success() && stderr.contains(expected), "{args:?}: {stderr}");
    }
}

/// Kills a hand-started process and removes its run's shared memory.
fn stop_and_clean(mut child: Child, run_id: &str) {
    let _ = child.kill();
    let _ = child.wait();
    transport_shm::remove_run_resources(&protocol::RunId::new(run_id).unwrap()).unwrap();
}

/// The run id `anf train` chose, from its run state.
fn wait_for_run_id(run_dir: &Path) -> String {
    let deadline = Instant::now() + WATCHDOG;
    loop {
        if let Ok(Some(state)) = runconfig::RunState::load(run_dir) {
            return state.launches.last().expect("a launch").run_id.clone();
        }
        assert!(Instant::now() < deadline, "no run_state.json after {WATCHDOG:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn garbage_sent_to_a_running_learner_is_rejected_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned()];
    args.extend(train_args(&run, 2000, 3000, 9));
    let train = spawn_anf(&args);
    let run_id = wait_for_run_id(&run);
    let fault = Command::new(bin("anf-fault"))
        .args(["--run-id", &run_id, "garbage", "--original-dim", "11", "--action-dim", "3"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // The learner logs each rejection; the fault process stays until then,
    // so that its queued samples are still there to be read.
    let learner_log = run.join("logs/learner.log");
    let deadline = Instant::now() + WATCHDOG;
    while read_or_empty(&learner_log).matches("rejected a transition").count() < 5 {
        assert!(Instant::now() < deadline, "the learner did not report 5 rejections: {}", read_or_empty(&learner_log));
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut fault = fault;
    let _ = fault.kill();
    let _ = fault.wait();
    assert_success(&finish(train, "anf train with garbage on its channel"), "anf train");
    assert_eq!(learner_counts(&run), (5000, 5, 3000), "(transitions, rejected, updates)");
    let log = read(&learner_log);
    let version = protocol::PROTOCOL_VERSION;
    for expected in [
        "transition payload has 24 values but its header dims need 25".to_owned(),
        "transition reward[0] is not finite".to_owned(),
        "transition from actor 99 but the run has max_actors 1".to_owned(),
        format!("transition from protocol version {}, this process speaks version {version}", version + 1),
        "transition obs[0] is not finite".to_owned(),
    ] {
        assert!(log.contains(&expected), "no {expected:?} rejection in {log}");
    }
}

#[test]
fn an_actor_refuses_a_learner_of_another_protocol_version_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train-local".to_owned()];
    args.extend(train_args(&run, 0, 2, 1));
    assert_success(&finish(spawn_anf(&args), "setting up a run folder"), "setting up a run folder");
    let run_id = format!("version{}", std::process::id());
    let theirs = protocol::PROTOCOL_VERSION + 1;
    let learner = Command::new(bin("anf-fault"))
        .args(["--run-id", &run_id, "learner", "--protocol-version", &theirs.to_string()])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let actor = Command::new(bin("anf-actor"))
        .args(["--run-dir", run.to_str().unwrap(), "--run-id", &run_id, "--actor-id", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let output = finish(actor, "actor facing another protocol version");
    stop_and_clean(learner, &run_id);
    assert!(!output.status.success(), "an actor must not run with a learner of another protocol version");
    let stderr = String::from_utf8_lossy(&output.stderr);
    let expected = format!("the learner speaks version {theirs}, this actor version {}", protocol::PROTOCOL_VERSION);
    assert!(stderr.contains(&expected), "{stderr}");
}

/// Imitated noise is part of the run: `config.json` holds the histogram file's SHA-256, and a
/// resume refuses a file whose content changed since (any process loading it would).
#[test]
fn a_resume_refuses_a_histogram_file_that_changed_since_the_run_started() {
    let dir = tempfile::tempdir().unwrap();
    let (histograms, run) = (dir.path().join("hopper.json"), dir.path().join("run"));
    let record = ["env", "histogram", "--task", "Hopper-v3", "--steps", "300", "--bins", "8", "--out"];
    let mut args: Vec<String> = record.iter().map(|s| s.to_string()).collect();
    args.push(histograms.to_string_lossy().into_owned());
    assert_success(&finish(spawn_anf(&args), "anf env histogram"), "anf env histogram");
    let mut args = vec!["train".to_owned()];
    args.extend(train_args(&run, 300, 200, 5));
    args.extend(["--noise-histograms".to_owned(), histograms.to_string_lossy().into_owned()]);
    assert_success(&finish(spawn_anf(&args), "anf train"), "anf train with imitated noise");
    let config: serde_json::Value = serde_json::from_str(&read(&run.join("config.json"))).unwrap();
    let stored = config["noise"]["distribution"]["sha256"].as_str().unwrap().to_owned();
    assert_eq!(stored.len(), 64, "a SHA-256 in hex: {stored}");
    // Same features, other bins: the content changed.
    let mut file: serde_json::Value = serde_json::from_str(&read(&histograms)).unwrap();
    file["steps"] = serde_json::json!(301);
    std::fs::write(&histograms, file.to_string()).unwrap();
    // As if the run had been interrupted (a finished run's resume has nothing to do).
    let state = read(&run.join("run_state.json")).replace("\"finished\"", "\"interrupted\"");
    std::fs::write(run.join("run_state.json"), state).unwrap();
    let resume = ["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()];
    let output = finish(spawn_anf(&resume), "anf train --resume");
    let all = format!("{}{}", String::from_utf8_lossy(&output.stderr), read_or_empty(&run.join("logs/learner.log")));
    assert!(!output.status.success(), "the resume must fail:\n{all}");
    assert!(all.contains("changed since the run was configured"), "{all}");
}

#[test]
fn a_second_launch_of_a_folder_in_use_is_refused_naming_the_first() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned()];
    args.extend(train_args(&run, 500, 3000, 6));
    let mut first = spawn_anf(&args);
    wait_for_metrics_rows(&mut first, &run, 1);
    let pid = first.id();
    for second in [vec!["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()], {
        let mut local = vec!["train-local".to_owned()];
        local.extend(train_args(&run, 500, 3000, 6));
        local
    }] {
        let output = finish(spawn_anf(&second), "the second launch");
        assert!(!output.status.success(), "{second:?} ran beside the first launch");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(&format!("is in use by anf train (pid {pid}")), "{second:?}: {stderr}");
    }
    assert_success(&finish(first, "the first launch"), "the first launch");
    let metrics = read(&run.join("metrics.csv"));
    let updates: Vec<&str> = metrics.lines().skip(1).map(|l| l.split(',').nth(1).unwrap()).collect();
    let mut unique = updates.clone();
    unique.dedup();
    assert_eq!(updates, unique, "every metrics row once");
    assert_eq!(updates.len(), 3, "rows at updates 1000, 2000, 3000");
    assert_eq!(learner_counts(&run), (3500, 0, 3000));
}

#[test]
fn stopping_and_continuing_processes_of_a_run_is_harmless() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned(), "--actors".to_owned(), "2".to_owned()];
    args.extend(train_args(&run, 500, 4000, 7));
    let mut child = spawn_anf(&args);
    wait_for_metrics_rows(&mut child, &run, 1);
    // The learner stopped for 2 s: both actors fill its queue and must wait, not die. Then an
    // actor and the evaluation actor, as Ctrl-Z and `fg` or a debugger would.
    for (program, with, pause) in [
        ("anf-learner", &[][..], 2000),
        ("anf-actor", &["--actor-id", "0"][..], 1000),
        ("anf-actor", &["--eval"][..], 1000),
    ] {
        let pids = pids_of(&run, program, with);
        assert_eq!(pids.len(), 1, "{program} {with:?}: {pids:?}");
        signal(pids[0], "STOP");
        std::thread::sleep(Duration::from_millis(pause));
        signal(pids[0], "CONT");
        std::thread::sleep(Duration::from_millis(300));
    }
    let output = finish(child, "anf train");
    assert_success(&output, "anf train with stopped processes");
    let state = run_state(&run);
    assert_eq!((state.actor_generations.clone(), state.actor_restarts), (vec![0, 0], 0), "{state:?}");
    assert_eq!(learner_counts(&run), (4500, 0, 4000));
    assert_eq!(read(&run.join("eval.csv")).lines().count(), 4, "header + evaluations at 0, 2000, 4000");
}

#[test]
fn hung_processes_are_replaced_and_a_stopped_launcher_harms_no_one() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args: Vec<String> = "train --actors 2 --hang-timeout 5".split_whitespace().map(str::to_owned).collect();
    args.extend(train_args(&run, 500, 6000, 9));
    // Its own process group, to stop the launcher with all its processes.
    let mut child = spawn_group(&args);
    wait_for_metrics_rows(&mut child, &run, 1);
    // The whole run stopped for longer than the hang timeout (Ctrl-Z of the launcher and
    // `fg`): the launcher did not watch that silence, so nobody is replaced for it.
    let group = format!("-{}", child.id());
    assert!(Command::new("kill").args(["-STOP", "--", &group]).status().unwrap().success());
    std::thread::sleep(Duration::from_secs(7));
    assert!(Command::new("kill").args(["-CONT", "--", &group]).status().unwrap().success());
    // Actor 1 and the evaluation actor stop and stay stopped: hung, they are replaced.
    let stopped: Vec<u32> = [&["--actor-id", "1"][..], &["--eval"][..]]
        .iter()
        .map(|with| {
            let pids = pids_of(&run, "anf-actor", with);
            assert_eq!(pids.len(), 1, "{with:?}: {pids:?}");
            signal(pids[0], "STOP");
            pids[0]
        })
        .collect();
    let output = finish(child, "anf train");
    assert_success(&output, "anf train with hung processes");
    let launcher = read(&run.join("logs/launcher.log"));
    assert!(launcher.contains("the launcher itself did not run for"), "{launcher}");
    for hung in ["actor 1", "the evaluation actor"] {
        let line = launcher
            .lines()
            .find(|l| l.contains(&format!("{hung} has sent no heartbeat for")) && l.ends_with("hung, killing it"));
        assert!(line.is_some(), "{hung} is killed as hung:\n{launcher}");
    }
    let state = run_state(&run);
    assert_eq!(
        (state.actor_generations.clone(), state.actor_restarts, state.eval_restarts),
        (vec![0, 1], 1, 1),
        "one replacement each, none for the stop of the whole run:\n{launcher}"
    );
    let alive: Vec<u32> = pids_of(&run, "anf-actor", &[]);
    assert!(stopped.iter().all(|pid| !alive.contains(pid)), "the hung processes were killed: {alive:?}");
    assert_eq!(learner_counts(&run), (6500, 0, 6000), "no transition lost or counted twice");
    assert_eq!(eval_rows(&run), [0, 3000, 6000], "every evaluation point once");
}

#[test]
fn actors_that_finish_at_the_end_of_a_run_are_not_restarted() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned(), "--actors".to_owned(), "6".to_owned()];
    args.extend(train_args(&run, 600, 600, 8));
    let output = finish(spawn_anf(&args), "anf train");
    assert_success(&output, "anf train with 6 actors");
    let state = run_state(&run);
    assert_eq!((state.actor_generations.clone(), state.actor_restarts), (vec![0; 6], 0), "{state:?}");
    let launcher = read(&run.join("logs/launcher.log"));
    assert!(!launcher.contains("restarting"), "{launcher}");
    assert!(!launcher.contains("did not stop in time"), "{launcher}");
    assert_eq!(learner_counts(&run), (1200, 0, 600));
}

#[test]
fn a_killed_evaluation_actor_is_restarted_and_every_evaluation_point_gets_one_row() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned()];
    args.extend(train_args(&run, 1000, 4000, 9));
    // Five evaluation points (0, 1000, …, 4000) instead of three.
    let every = args.iter().position(|a| a == "--eval-every").unwrap() + 1;
    args[every] = "1000".to_owned();
    let child = spawn_anf(&args);
    let deadline = Instant::now() + WATCHDOG;
    let killed = loop {
        assert!(Instant::now() < deadline, "the run never got going");
        if read_or_empty(&run.join("metrics.csv")).lines().count() >= 2
            && let Some(&pid) = pids_of(&run, "anf-actor", &["--eval"]).first()
        {
            signal(pid, "KILL");
            break pid;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let output = finish(child, "anf train");
    assert_success(&output, "anf train after killing its evaluation actor");
    let launcher = read(&run.join("logs/launcher.log"));
    assert!(launcher.contains("the evaluation actor stopped with signal 9"), "{launcher}");
    let state = run_state(&run);
    assert_eq!((state.eval_restarts, state.actor_restarts), (1, 0), "{state:?}");
    assert!(!pids_of(&run, "anf-actor", &["--eval"]).contains(&killed));
    let mut rows = eval_rows(&run);
    rows.sort_unstable();
    assert_eq!(rows, vec![0, 1000, 2000, 3000, 4000], "every point once, none lost, none twice");

    // A finished run that lacks an evaluation row is not complete: --resume evaluates the point
    // again from its saved policy, and only that point.
    let text = read(&run.join("eval.csv"));
    let without: String = text.lines().filter(|l| !l.starts_with("2000,")).map(|l| format!("{l}\n")).collect();
    std::fs::write(run.join("eval.csv"), without).unwrap();
    let resume = ["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()];
    let output = finish(spawn_anf(&resume), "anf train --resume");
    assert_success(&output, "anf train --resume of a run lacking an evaluation");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(!stdout.contains("already_complete"), "{stdout}");
    let mut rows = eval_rows(&run);
    assert_eq!(rows.last(), Some(&2000), "the missing point is evaluated and appended: {rows:?}");
    rows.sort_unstable();
    assert_eq!(rows, vec![0, 1000, 2000, 3000, 4000]);
    assert_eq!(learner_counts(&run), (5000, 0, 4000), "resuming a trained run trains no more");
}

/// Training has ended and the launcher waits for evaluations that do not come (the evaluation
/// actor is stopped, and silence is never hung here): SIGTERM, as `timeout` or Slurm's time
/// limit sends it, ends the wait, and the run is recorded as interrupted, to be resumed, not as
/// failed. (iceoryx2 reports a termination request once: the builds before issue 33 read it in
/// the wait and again for the record, saw nothing the second time, and recorded a failure.)
#[test]
fn sigterm_while_the_launcher_waits_for_the_last_evaluations_records_an_interruption() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args: Vec<String> = "train --hang-timeout 0".split_whitespace().map(str::to_owned).collect();
    args.extend(train_args(&run, 500, 2000, 12));
    let mut child = spawn_anf(&args);
    let deadline = Instant::now() + WATCHDOG;
    let eval = loop {
        assert!(Instant::now() < deadline, "the evaluation actor never started");
        if let Some(&pid) = pids_of(&run, "anf-actor", &["--eval"]).first() {
            break pid;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    signal(eval, "STOP");
    // The learner ends when training does; the launcher then waits for the evaluations.
    while !pids_of(&run, "anf-learner", &[]).is_empty() || !run.join("final_policy.bin").exists() {
        assert!(Instant::now() < deadline, "training never ended");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(1));
    assert!(child.try_wait().unwrap().is_none(), "the launcher still waits for the evaluations");
    signal(child.id(), "TERM");
    let output = finish(child, "anf train after SIGTERM in its evaluation wait");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    let state = run_state(&run);
    assert_eq!(state.phase, runconfig::RunPhase::Interrupted, "{stderr}\n{state:?}");
    assert!(stderr.contains("`anf train --resume"), "the message says how to get the evaluations: {stderr}");
    assert!(!pids_of(&run, "anf-actor", &[]).contains(&eval), "the stopped evaluation actor was ended");
}

#[test]
fn a_run_whose_start_failed_can_be_started_again_in_the_same_folder() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned()];
    args.extend(train_args(&run, 200, 200, 10));
    // A learner that fails before the run starts (as a full disk or a bad binary would).
    let failing: Vec<String> =
        args.iter().cloned().chain(["--learner-bin".to_owned(), "/bin/false".to_owned()]).collect();
    let output = finish(spawn_anf(&failing), "anf train with a failing learner");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("the learner stopped with exit code 1 before starting the run"), "{stderr}");
    assert!(run.join("config.json").exists(), "the failed start left its config");
    let failed_id = run_state(&run).launches[0].run_id.clone();
    let leftovers: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| name.contains(&failed_id))
        .collect();
    assert_eq!(leftovers, Vec::<String>::new(), "the failed start removed its shared memory");
    // The same command again starts afresh: the failed start left no results to keep.
    let output = finish(spawn_anf(&args), "anf train after a failed start");
    assert_success(&output, "anf train after a failed start");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("held a run that never produced results (a failed start)"), "{stderr}");
    assert_eq!(learner_counts(&run), (400, 0, 200));
    // A run with results is refused as before.
    let output = finish(spawn_anf(&args), "anf train into a finished run");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("already holds a run with results"), "{stderr}");
}

#[test]
fn the_processes_of_a_run_end_with_their_launcher_and_the_run_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned(), "--actors".to_owned(), "2".to_owned()];
    args.extend(train_args(&run, 1000, 4000, 11));
    let mut launcher = spawn_anf(&args);
    wait_for_metrics_rows(&mut launcher, &run, 2);
    let run_processes = || [pids_of(&run, "anf-learner", &[]), pids_of(&run, "anf-actor", &[])].concat();
    assert_eq!(run_processes().len(), 4, "learner, two actors and the evaluation actor");
    signal(launcher.id(), "KILL");
    launcher.wait().unwrap();
    // Each gets SIGTERM from the kernel when the launcher dies, and shuts down.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !run_processes().is_empty() {
        assert!(Instant::now() < deadline, "orphans of a killed launcher still run: {:?}", run_processes());
        std::thread::sleep(Duration::from_millis(100));
    }
    let resume = ["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()];
    let output = finish(spawn_anf(&resume), "anf train --resume after its launcher was killed");
    assert_success(&output, "anf train --resume after its launcher was killed");
    assert_eq!(learner_counts(&run).0, 5000);
    let mut rows = eval_rows(&run);
    rows.sort_unstable();
    assert_eq!(rows, vec![0, 2000, 4000]);
}

#[test]
fn a_run_killed_before_its_first_checkpoint_starts_over_on_resume() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args = vec!["train".to_owned()];
    args.extend(train_args(&run, 3000, 1000, 14));
    let launch = spawn_group(&args);
    // The step-0 evaluation is written early in the random phase; the first checkpoint comes
    // at its end.
    let deadline = Instant::now() + WATCHDOG;
    while eval_rows_or_none(&run).is_none_or(|rows| rows.is_empty()) {
        assert!(Instant::now() < deadline, "no step-0 evaluation");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!run.join("checkpoint.bin").exists(), "killed before the first checkpoint");
    let _ = Command::new("kill").args(["-9", "--", &format!("-{}", launch.id())]).status();
    let _ = finish(launch, "the killed launch");
    let resume = ["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()];
    let output = finish(spawn_anf(&resume), "anf train --resume");
    assert_success(&output, "anf train --resume of a run without a checkpoint");
    assert!(String::from_utf8_lossy(&output.stderr).contains("it starts over"), "{output:?}");
    assert_eq!(learner_counts(&run), (4000, 0, 1000));
    assert_eq!(eval_rows(&run), [0, 500, 1000], "the killed start's row is gone, each point once");
}

/// `eval.csv`'s training steps, if the file is there.
fn eval_rows_or_none(run: &Path) -> Option<Vec<u64>> {
    let text = std::fs::read_to_string(run.join("eval.csv")).ok()?;
    Some(text.lines().skip(1).filter_map(|l| l.split(',').next()?.parse().ok()).collect())
}

/// What a soak test kills with SIGKILL.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Victim {
    Learner,
    /// The learner while it writes a checkpoint.
    LearnerInCheckpoint,
    Actor,
    EvalActor,
    Launcher,
    /// The launcher's whole process group.
    Everyone,
}

/// Starts `anf train` with `args` in its own process group.
fn spawn_group(args: &[String]) -> Child {
    use std::os::unix::process::CommandExt;
    Command::new(anf_bin()).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).process_group(0).spawn().unwrap()
}

/// Runs `args` (a fresh `anf train` into `run`) and kills `kills` processes of it at random
/// moments after its first checkpoint, each a random one of `victims`, resuming whenever the
/// kill ended the launch, until the run completes. Returns what was killed, in order.
fn soak(run: &Path, args: &[String], kills: usize, victims: &[Victim], rng: &mut impl rand::Rng) -> Vec<Victim> {
    use rand::RngExt;
    let resume = ["train".to_owned(), "--resume".to_owned(), run.to_string_lossy().into_owned()];
    let run_processes = || [pids_of(run, "anf-learner", &[]), pids_of(run, "anf-actor", &[])].concat();
    let deadline = Instant::now() + WATCHDOG * 3;
    let mut launch = spawn_group(args);
    let mut killed = Vec::new();
    while killed.len() < kills {
        // Killed before its first checkpoint, a run has nothing to resume from.
        while !run.join("checkpoint.bin").is_file() && launch.try_wait().unwrap().is_none() {
            assert!(Instant::now() < deadline, "no first checkpoint");
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(rng.random_range(100..2500)));
        if launch.try_wait().unwrap().is_some() {
            break;
        }
        let victim = victims[rng.random_range(0..victims.len())];
        let pids = match victim {
            Victim::Learner => pids_of(run, "anf-learner", &[]),
            Victim::LearnerInCheckpoint => {
                // The checkpoint is written to checkpoint.partial, then renamed.
                let watch = Instant::now();
                while !run.join("checkpoint.partial").exists() && watch.elapsed() < Duration::from_secs(10) {
                    std::thread::sleep(Duration::from_micros(500));
                }
                pids_of(run, "anf-learner", &[])
            }
            Victim::Actor => pids_of(run, "anf-actor", &["--actor-id"]),
            Victim::EvalActor => pids_of(run, "anf-actor", &["--eval"]),
            Victim::Launcher => vec![launch.id()],
            Victim::Everyone => vec![],
        };
        if victim == Victim::Everyone {
            let _ = Command::new("kill").args(["-9", "--", &format!("-{}", launch.id())]).status();
        } else if let Some(pid) = pids.get(rng.random_range(0..pids.len().max(1))) {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
        } else {
            continue;
        }
        println!("kill {} of the soak: {victim:?}", killed.len() + 1);
        killed.push(victim);
        if matches!(victim, Victim::Actor | Victim::EvalActor) {
            // The launcher replaces it; the run goes on.
            continue;
        }
        // Learner, launcher or everyone: the launch ends; resume once all of it is gone.
        while launch.try_wait().unwrap().is_none() || !run_processes().is_empty() {
            assert!(Instant::now() < deadline, "the killed launch never ended: {:?}", run_processes());
            std::thread::sleep(Duration::from_millis(50));
        }
        launch = spawn_group(&resume);
    }
    // The last launch may have been ended by a kill of its final moments: resume until done.
    for _ in 0..3 {
        let output = finish(launch, "the soak's last launch");
        if output.status.success() {
            return killed;
        }
        println!("the last launch failed, resuming: {}", String::from_utf8_lossy(&output.stderr));
        while !run_processes().is_empty() {
            assert!(Instant::now() < deadline, "a failed launch left processes: {:?}", run_processes());
            std::thread::sleep(Duration::from_millis(50));
        }
        launch = spawn_group(&resume);
    }
    panic!("the soaked run did not complete after three more resumes");
}

/// Every log of a completed run of `train` training steps at replay ratio `ratio` has each of
/// its rows exactly once.
fn assert_every_row_once(run: &Path, random: u64, train: u64, ratio: &str) {
    let updates = ratio.parse::<runconfig::ReplayRatio>().unwrap().updates_after(train);
    let learner_log = read(&run.join("logs/learner.log"));
    assert_eq!(learner_counts(run), (random + train, 0, updates), "the full count:\n{learner_log}");
    let mut points = eval_rows(run);
    points.sort_unstable();
    let expected: Vec<u64> = (0..=train).step_by((train / 2) as usize).collect();
    assert_eq!(points, expected, "one row per evaluation point");
    let metrics = read(&run.join("metrics.csv"));
    let logged: Vec<u64> = metrics.lines().skip(1).map(|l| l.split(',').nth(1).unwrap().parse().unwrap()).collect();
    let expected: Vec<u64> = (1..=updates / 1000).map(|k| k * 1000).collect();
    assert_eq!(logged, expected, "one metrics row per block:\n{metrics}");
    let connectivity = read(&run.join("connectivity.csv"));
    let rows: Vec<(u64, String)> = connectivity
        .lines()
        .skip(1)
        .map(|l| {
            let fields: Vec<&str> = l.split(',').collect();
            (fields[1].parse().unwrap(), fields[2].to_owned())
        })
        .collect();
    let mut unique = rows.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(rows.len(), unique.len(), "connectivity rows repeat:\n{connectivity}");
    assert!(rows.windows(2).all(|w| w[0].0 <= w[1].0), "connectivity rows out of order:\n{connectivity}");
}

/// A lockstep soak at replay ratio `ratio`: `kills` random kills (never of the training actor
/// alone, whose replacement takes a new stream), then the run's params must equal an
/// uninterrupted run's.
fn lockstep_soak(kills: usize, train: u64, ratio: &str) {
    use rand::SeedableRng;
    let seed: u64 = rand::random();
    println!("soak seed {seed}");
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let dir = tempfile::tempdir().unwrap();
    let (reference, run) = (dir.path().join("reference"), dir.path().join("run"));
    let args = |run: &Path| {
        let mut args: Vec<String> = format!("train --lockstep --checkpoint-every 250 --replay-ratio {ratio}")
            .split_whitespace()
            .map(str::to_owned)
            .collect();
        args.extend(train_args(run, 500, train, 12));
        args
    };
    let uninterrupted = spawn_anf(&args(&reference));
    let victims = [Victim::Learner, Victim::LearnerInCheckpoint, Victim::EvalActor, Victim::Launcher, Victim::Everyone];
    let killed = soak(&run, &args(&run), kills, &victims, &mut rng);
    assert_success(&finish(uninterrupted, "the uninterrupted run"), "the uninterrupted run");
    assert_eq!(killed.len(), kills, "the run ended before every kill: {killed:?}");
    assert_every_row_once(&run, 500, train, ratio);
    let actor_log = read(&run.join("logs/actor-0.log"));
    // A launch may be killed before its actor gets that far; none may start a new stream.
    assert!(
        actor_log.contains(r#""restored":true"#) && !actor_log.contains(r#""restored":false"#),
        "every resume continued the actor's saved state:\n{actor_log}"
    );
    assert_eq!(
        std::fs::read(run.join("final_policy.bin")).unwrap(),
        std::fs::read(reference.join("final_policy.bin")).unwrap(),
        "after {killed:?} the run's final params differ from the uninterrupted run's"
    );
    // The last checkpoint (after the last transition) retired every older state; the actor's
    // stop then wrote its last two.
    let end = 500 + train;
    assert_eq!(runconfig::saved_actor_states(&run).unwrap(), [(0, end - 1), (0, end)]);
}

/// At a replay ratio of 1/4: checkpoints fall every 1000 training steps, several transitions
/// share an update count, and the logs are cut back by env step.
#[test]
fn a_lockstep_run_killed_at_random_moments_resumes_to_the_params_of_an_uninterrupted_one() {
    lockstep_soak(4, 8000, "1/4");
}

#[test]
#[ignore = "a long soak (about 15 minutes here): run by hand before a release"]
fn long_soak_of_random_kills() {
    lockstep_soak(15, 10_000, "1");
    use rand::SeedableRng;
    let seed: u64 = rand::random();
    println!("soak seed {seed}");
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let mut args: Vec<String> =
        "train --actors 2 --checkpoint-every 400".split_whitespace().map(str::to_owned).collect();
    args.extend(train_args(&run, 1000, 10_000, 13));
    let victims = [
        Victim::Learner,
        Victim::LearnerInCheckpoint,
        Victim::Actor,
        Victim::EvalActor,
        Victim::Launcher,
        Victim::Everyone,
    ];
    let killed = soak(&run, &args, 15, &victims, &mut rng);
    println!("killed {killed:?}");
    assert_every_row_once(&run, 1000, 10_000, "1");
}
