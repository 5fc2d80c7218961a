//! Experiments end to end with real processes: a small grid run here (and then again, which
//! must redo nothing), one submitted to a real single-node Slurm, and their reports, whose
//! numbers are checked against the runs' own eval.csv files read here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tests::anf_bin;

fn anf(args: &[&str]) -> Output {
    Command::new(anf_bin()).args(args).output().expect("run anf")
}

fn check(output: &Output, what: &str) {
    assert!(
        output.status.success(),
        "{what} failed:\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

/// Two algorithms x two seeds of a few hundred Hopper steps.
fn write_experiment(dir: &Path, name: &str) -> PathBuf {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(
        &file,
        format!(
            r#"name = "{name}"
description = "a test grid"
seeds = 2
steps = 400
random_steps = 200
grid = {{ algorithm = ["ANF-SAC", "SAC"] }}
fixed = {{ task = "Hopper-v3", noise_fraction = 0.9, eval_every = 200, eval_episodes = 2 }}
"#
        ),
    )
    .unwrap();
    file
}

/// (train_step, mean_return) rows of a run's eval.csv, read here.
fn evals(run: &Path) -> Vec<(u64, f64)> {
    let text = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let step = header.iter().position(|h| *h == "train_step").unwrap();
    let mean = header.iter().position(|h| *h == "mean_return").unwrap();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[step].parse().unwrap(), f[mean].parse().unwrap())
        })
        .collect()
}

/// Rows of a report CSV as maps by column.
fn csv_rows(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_owned).collect();
    lines.map(|l| header.iter().cloned().zip(l.split(',').map(str::to_owned)).collect()).collect()
}

/// The report of a finished experiment states each cell's return as the mean over seeds of
/// the mean of the evaluations at training steps >= 90% of 400 (here: the one at 400).
fn check_report(experiment: &Path) {
    let report = experiment.join("report");
    let markdown = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(markdown.contains("| ANF-SAC | Hopper-v3 |"), "{markdown}");
    for algorithm in ["ANF-SAC", "SAC"] {
        let finals: Vec<f64> = (0..2)
            .map(|seed| {
                let run = experiment.join("main").join(format!("algorithm={algorithm},seed={seed}"));
                let rows = evals(&run);
                assert_eq!(rows.iter().map(|r| r.0).collect::<Vec<_>>(), [0, 200, 400], "{}", run.display());
                rows[2].1
            })
            .collect();
        let expected = (finals[0] + finals[1]) / 2.0;
        let cells = csv_rows(&report.join("cells.csv"));
        let cell = cells.iter().find(|c| c["algorithm"] == algorithm).expect("a row per cell");
        let got: f64 = cell["return"].parse().unwrap();
        assert!((got - expected).abs() < 1e-9 * expected.abs().max(1.0), "{algorithm}: {got} vs {expected}");
        assert_eq!(cell["complete"], "2");
        let png = report.join("plots").join("curves-".to_owned() + &slug(experiment) + "-hopper-v3-n-f-0.9.png");
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
        let info = decoder.read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height), (900, 560), "{}", png.display());
    }
}

fn slug(experiment: &Path) -> String {
    experiment.file_name().unwrap().to_string_lossy().to_lowercase()
}

#[test]
fn a_small_experiment_runs_here_once_and_reports_its_cells() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path(), "grid");
    let out = dir.path().join("grid-runs");
    let run = |what| {
        let output = anf(&["experiment", "run", file.to_str().unwrap(), "--jobs", "2", "--out", out.to_str().unwrap()]);
        check(&output, what);
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    run("the first run");
    check_report(&out);
    let before = std::fs::read_to_string(out.join("main/algorithm=SAC,seed=1/eval.csv")).unwrap();
    let again = run("the second run");
    assert!(again.contains("4 runs (4 done already)"), "{again}");
    let after = std::fs::read_to_string(out.join("main/algorithm=SAC,seed=1/eval.csv")).unwrap();
    assert_eq!(before, after, "a finished run is not run again");

    let status = anf(&["experiment", "status", out.to_str().unwrap()]);
    check(&status, "status");
    assert!(String::from_utf8_lossy(&status.stdout).contains("4 done"), "{}", String::from_utf8_lossy(&status.stdout));
}

/// Needs a running Slurm: `scripts/slurm-local.sh` starts a single-node one on localhost (the
/// test command runs it through `scripts/setup.sh --slurm`).
#[test]
fn an_experiment_submitted_to_a_real_slurm_finishes_with_its_report() {
    let sinfo = Command::new("sinfo").arg("--noheader").output();
    assert!(
        sinfo.as_ref().is_ok_and(|o| o.status.success() && !o.stdout.is_empty()),
        "no Slurm here: run scripts/slurm-local.sh (scripts/setup.sh --slurm does) ({sinfo:?})"
    );
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path(), "slurm-grid");
    let out = dir.path().join("slurm-grid-runs");
    let output = anf(&[
        "experiment",
        "run",
        file.to_str().unwrap(),
        "--slurm",
        "--cpus-per-run",
        "1",
        "--time",
        "00:30:00",
        "--out",
        out.to_str().unwrap(),
    ]);
    check(&output, "submission");
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(stdout.contains("submitted 4 runs"), "{stdout}");
    // Wait for the report job (the last one submitted) to leave the queue; a generous limit
    // only so that a broken cluster fails the test instead of hanging it.
    let report = out.join("report").join("report.md");
    let started = std::time::Instant::now();
    loop {
        let queue = Command::new("squeue").args(["--noheader", "--name", "anf-slurm-grid-report"]).output().unwrap();
        if queue.stdout.is_empty() && report.exists() {
            break;
        }
        let logs: Vec<String> = std::fs::read_dir(out.join("slurm"))
            .map(|d| d.flatten().map(|e| e.path().display().to_string()).collect())
            .unwrap_or_default();
        assert!(
            started.elapsed() < std::time::Duration::from_secs(900),
            "the Slurm jobs did not finish in 15 minutes; queue: {}; logs: {logs:?}",
            String::from_utf8_lossy(&queue.stdout)
        );
        std::thread::sleep(std::time::Duration::from_secs(2));
    }
    check_report(&out);
    let logs = std::fs::read_dir(out.join("slurm"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".out"));
    assert_eq!(logs.count(), 5, "one log per array task and one of the report job");
}

#[test]
fn params_counts_the_actor_as_the_papers_tables() {
    // Table 2 of the paper: HalfCheetah n_f 0.9 ANF 75,776 and dense 110,592; Humanoid ANF-TD3 262,400.
    for (args, expected) in [
        (["--task", "HalfCheetah-v3", "--noise-fraction", "0.9", "--algorithm", "ANF-TD3"], "75776 actor weights"),
        (["--task", "HalfCheetah-v3", "--noise-fraction", "0.9", "--algorithm", "TD3"], "110592 actor weights"),
        (["--task", "Humanoid-v3", "--noise-fraction", "0.9", "--algorithm", "ANF-TD3"], "262400 actor weights"),
    ] {
        let output = anf(&[&["params"], &args[..]].concat());
        check(&output, "params");
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(stdout.contains(expected), "{args:?}: {stdout}");
    }
    let bad = anf(&["params", "--algorithm", "ANF-PPO"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown algorithm"));
}

/// Processes whose arguments name `path`.
fn processes_naming(path: &Path) -> Vec<u32> {
    let needle = path.to_string_lossy().into_owned();
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            cmdline.split(|&b| b == 0).any(|a| String::from_utf8_lossy(a).contains(&needle))
        })
        .collect()
}

#[test]
fn a_killed_runner_takes_its_runs_down_and_the_next_run_finishes_them() {
    use std::time::{Duration, Instant};
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("one.toml");
    std::fs::write(
        &file,
        r#"name = "one"
description = "one run"
seeds = 1
steps = 3000
random_steps = 500
grid = { algorithm = ["SAC"] }
fixed = { task = "Hopper-v3", noise_fraction = 0.9, eval_every = 1500, eval_episodes = 1 }
"#,
    )
    .unwrap();
    let out = dir.path().join("one-runs");
    let args = ["experiment", "run", file.to_str().unwrap(), "--jobs", "1", "--out", out.to_str().unwrap()];
    let mut runner = Command::new(anf_bin()).args(args).stdout(std::process::Stdio::null()).spawn().unwrap();
    let run = out.join("main/algorithm=SAC,seed=0");
    let deadline = Instant::now() + Duration::from_secs(300);
    while std::fs::read_to_string(run.join("metrics.csv")).map_or(0, |m| m.lines().count()) < 2 {
        assert!(Instant::now() < deadline, "the run never got to training");
        std::thread::sleep(Duration::from_millis(50));
    }
    runner.kill().unwrap();
    runner.wait().unwrap();
    // Its `anf train` gets SIGTERM from the kernel, and stops its run (checkpointed).
    let deadline = Instant::now() + Duration::from_secs(30);
    while !processes_naming(&run).is_empty() {
        assert!(Instant::now() < deadline, "the killed runner's run goes on: {:?}", processes_naming(&run));
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(run.join("checkpoint.bin").is_file(), "the run stopped with a checkpoint");
    let output = anf(&args);
    check(&output, "the next experiment run");
    let points: Vec<u64> = evals(&run).iter().map(|(step, _)| *step).collect();
    assert_eq!(points, [0, 1500, 3000], "resumed to its end, each evaluation once");
}

/// The folder of the shipped experiment files.
fn shipped_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments")
}

/// The shipped experiments' names, sorted.
fn shipped_names() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(shipped_dir())
        .unwrap()
        .filter_map(|e| e.ok()?.path().file_stem()?.to_str().map(str::to_owned))
        .collect();
    names.sort();
    names
}

/// Every shipped experiment writes a plan that reads back (the checks on its run names and
/// paths included), and a hand-edited plan whose run would write outside the experiment
/// folder is refused, naming the run.
#[test]
fn every_shipped_plan_reads_back_and_an_escaping_run_id_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let names = shipped_names();
    assert!(names.len() >= 12, "{names:?}");
    // An experiment on an env of one's own reads its spec through the anf package's probe; these
    // tests need no Python, so an interpreter stand-in answers with the specs of gymnasium 1.4.0's
    // v5 envs (the real probe is tested in python/tests).
    let python = dir.path().join("python-stand-in");
    let specs = [("HalfCheetah-v5", 17, 6), ("Hopper-v5", 11, 3)].map(|(id, obs, actions)| {
        let bounds = |b: i32| vec![b.to_string(); actions].join(",");
        format!(
            "  gym:{id}) echo '{{\"entry\":\"gym:{id}\",\"name\":\"{id}\",\"obs_dim\":{obs},\"action_low\":[{}],\"action_high\":[{}],\"max_episode_steps\":1000}}';;\n",
            bounds(-1),
            bounds(1)
        )
    });
    let script = format!(
        "#!/bin/sh\n# -m anf.envspec ENTRY --kwargs JSON\ncase \"$3\" in\n{}  *) echo '{{\"error\":\"not a shipped env\"}}'; exit 2;;\nesac\n",
        specs.concat()
    );
    std::fs::write(&python, script).unwrap();
    std::fs::set_permissions(&python, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let anf_with_python =
        |args: &[&str]| Command::new(anf_bin()).args(args).env("ANF_PYTHON", &python).output().expect("run anf");
    for name in &names {
        let out = dir.path().join(name);
        let out = out.to_str().unwrap();
        check(
            &anf_with_python(&["experiment", "commands", name, "--out", out]),
            &format!("experiment commands {name}"),
        );
        check(&anf_with_python(&["experiment", "status", out]), &format!("experiment status {name}"));
    }
    let out = dir.path().join("imitated-noise");
    let plan = std::fs::read_to_string(out.join("plan.json")).unwrap();
    let first_id = plan.split("\"id\": \"").nth(1).unwrap().split('"').next().unwrap().to_owned();
    let stage = first_id.split('/').next().unwrap();
    let escaping = plan.replacen(&format!("\"id\": \"{first_id}\""), &format!("\"id\": \"{stage}/../../x\""), 1);
    std::fs::write(out.join("plan.json"), escaping).unwrap();
    let output = anf(&["experiment", "status", out.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    let named = format!(r#"run id "{stage}/../../x" is not {stage}/<a name without '/'>"#);
    assert!(stderr.contains(&named) && stderr.contains("plan.json"), "{stderr}");
}

/// Every shipped experiment cites the paper where it comes from by the paper's own numbers.
/// The expected citations were read off the paper's source (sections 1-10 and appendices A-E,
/// figures and tables numbered in the order they appear, figure* sharing the figure counter):
/// a number the paper does not have, or one that moved, fails here.
#[test]
fn shipped_experiments_cite_the_papers_sections_figures_and_tables() {
    let expected: &[(&str, &[&str])] = &[
        ("evidence-hc098", &["Figure 5"]),
        ("evidence-td3-hc098", &["Figure 5", "Figure 15"]),
        ("lockstep-vs-lead", &["Appendix A"]),
        ("sparser-walker-hopper", &["Appendix D.6", "Table 6", "Table 2"]),
        ("humanoid-nf09", &["Section 4", "Figure 6", "Table 2"]),
        ("full-budget-hc098", &["Section 4", "Figure 5", "Appendix D.7", "Table 7"]),
        ("feature-distributions", &["Appendix E", "Figures 27-30"]),
        ("imitated-noise", &["Section 7", "Figure 11", "Figure 24", "Appendix E", "Figures 27-30"]),
        ("learning-curves-nf098", &["Section 4", "Figure 5"]),
        ("louder-noise", &["Section 6", "Figure 10", "Figure 23"]),
        ("matching-sparsity", &["Appendix D.8", "Table 8"]),
        ("noise-sweep", &["Section 4", "Figure 4", "Figure 15"]),
        ("noise-semantics", &[]),
        ("nonzero-mean", &["Appendix D.7", "Table 7"]),
        ("own-env-halfcheetah-v5", &["Figure 5"]),
        ("pene-transfer", &["Section 5", "Figure 8", "Figures 18-20"]),
        ("replay-ratio", &[]),
        ("sparser-anf", &["Section 9", "Figure 13", "Figure 26", "Table 2"]),
        ("static-vs-dynamic", &["Section 8", "Figure 12", "Figure 25"]),
    ];
    let shipped = shipped_dir();
    let files = shipped_names();
    let mut listed: Vec<String> = expected.iter().map(|e| e.0.to_owned()).collect();
    listed.sort();
    assert_eq!(files, listed, "every shipped experiment is listed here (those not from the paper cite nothing)");
    let number_after = |text: &str, word: &str| -> Vec<u32> {
        text.match_indices(word)
            .filter_map(|(at, _)| {
                let digits: String = text[at + word.len()..].chars().take_while(char::is_ascii_digit).collect();
                digits.parse().ok()
            })
            .collect()
    };
    for (name, citations) in expected {
        let path = shipped.join(format!("{name}.toml"));
        // The description as TOML reads it: a backslash at a line's end joins the lines.
        let text = std::fs::read_to_string(&path).unwrap().replace("\\\n", "");
        for citation in *citations {
            assert!(text.contains(citation), "{} does not cite {citation}:\n{text}", path.display());
        }
        // Nothing beyond what the paper has: 10 sections, 30 figures, 8 tables.
        for (word, last) in [("Section ", 10), ("Figure ", 30), ("Figures ", 30), ("Table ", 8)] {
            for n in number_after(&text, word) {
                assert!((1..=last).contains(&n), "{} cites {word}{n}; the paper has {last}", path.display());
            }
        }
    }
}
