//! Running anf's processes in tests: every wait has a watchdog so a hung process fails the
//! test instead of hanging CI, and no helper asserts a duration.

use std::io::Read as _;
use std::path::Path;
use std::process::{Child, Output};
use std::time::{Duration, Instant};

/// Generous: a stuck run fails after this instead of hanging CI.
pub const WATCHDOG: Duration = Duration::from_secs(300);

/// Waits for `child` under the watchdog and returns its output.
pub fn finish(mut child: Child, what: &str) -> Output {
    let deadline = Instant::now() + WATCHDOG;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("{what} hung: killed by the watchdog after {WATCHDOG:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

/// Panics with the process's output unless it succeeded.
pub fn assert_success(output: &Output, what: &str) {
    assert!(
        output.status.success(),
        "{what} failed: {}\n{}",
        String::from_utf8_lossy(&output.stderr),
        String::from_utf8_lossy(&output.stdout)
    );
}

/// A file's text; panics naming the file.
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A file's text, or nothing when it does not exist (yet).
pub fn read_or_empty(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Every JSON line `{"event": event, ...}` of a process log, oldest first. A line that starts
/// like an event but does not parse (two writers' lines mixed) fails the test: it would hide
/// the very counts a test checks.
pub fn events(log_path: &Path, event: &str) -> Vec<serde_json::Value> {
    read_or_empty(log_path)
        .lines()
        .filter(|l| l.starts_with("{\""))
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .unwrap_or_else(|e| panic!("a broken event line in {} ({e}): {l}", log_path.display()))
        })
        .filter(|v| v["event"] == event)
        .collect()
}

/// The newest JSON line `{"event": event, ...}` of a process log (logs are appended to by
/// every launch of a run).
pub fn summary(log_path: &Path, event: &str) -> serde_json::Value {
    events(log_path, event)
        .pop()
        .unwrap_or_else(|| panic!("no {event} line in {}:\n{}", log_path.display(), read_or_empty(log_path)))
}

/// (transitions, rejected, updates) of a learner that completed its run.
pub fn learner_counts(run_dir: &Path) -> (u64, u64, u64) {
    let s = summary(&run_dir.join("logs/learner.log"), "learner_summary");
    assert_eq!(s["completed"], true, "{s}");
    let count = |field: &str| s[field].as_u64().unwrap_or_else(|| panic!("{field} in {s}"));
    (count("transitions"), count("rejected"), count("updates"))
}

/// Waits (under the watchdog) until `metrics.csv` of `run` has `rows` rows, while `launcher`
/// (the run's `anf`) runs; a run that does not get there fails the test with the ends of its
/// logs, and at once with the launcher's output if it ended first.
pub fn wait_for_metrics_rows(launcher: &mut Child, run: &Path, rows: usize) {
    let deadline = Instant::now() + WATCHDOG;
    while read_or_empty(&run.join("metrics.csv")).lines().count() < rows + 1 {
        if let Some(status) = launcher.try_wait().unwrap() {
            let (mut stderr, mut stdout) = (String::new(), String::new());
            if let Some(mut pipe) = launcher.stderr.take() {
                let _ = pipe.read_to_string(&mut stderr);
            }
            if let Some(mut pipe) = launcher.stdout.take() {
                let _ = pipe.read_to_string(&mut stdout);
            }
            panic!("the run ended ({status}) before {rows} metrics rows: {stderr}\n{stdout}\n{}", log_ends(run));
        }
        assert!(Instant::now() < deadline, "the run never got to {rows} metrics rows; {}", log_ends(run));
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The last 40 lines of every log of `run` (`logs/*.log`), to say why a wait failed.
pub fn log_ends(run: &Path) -> String {
    let mut logs: Vec<_> =
        std::fs::read_dir(run.join("logs")).into_iter().flatten().flatten().map(|e| e.path()).collect();
    logs.sort();
    let mut text = format!("the logs of {}:", run.display());
    for log in logs {
        let content = read_or_empty(&log);
        let lines: Vec<&str> = content.lines().collect();
        let tail = lines[lines.len().saturating_sub(40)..].join("\n");
        text.push_str(&format!("\n--- {} ---\n{tail}", log.display()));
    }
    text
}

/// Sends signal `name` (`9`, `STOP`, ...) to `pid`.
pub fn signal(pid: u32, name: &str) {
    let status = std::process::Command::new("kill").args([&format!("-{name}"), &pid.to_string()]).status().unwrap();
    assert!(status.success(), "kill -{name} {pid}");
}

/// The arguments of process `pid` (empty once it is gone).
pub fn cmdline(pid: u32) -> Vec<String> {
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    cmdline.split(|&b| b == 0).filter(|a| !a.is_empty()).map(|a| String::from_utf8_lossy(a).into_owned()).collect()
}

/// Pids of running processes whose program ends with `program`, that name `needle` among
/// their arguments and hold the argument run `with` (if any).
pub fn pids_with(program: &str, needle: &str, with: &[&str]) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&pid| {
            let args = cmdline(pid);
            args.first().is_some_and(|a| a.ends_with(program))
                && args.iter().any(|a| a == needle)
                && (with.is_empty() || args.windows(with.len()).any(|w| w.iter().zip(with).all(|(a, b)| a == b)))
        })
        .collect()
}

/// The training steps of `eval.csv`'s rows, in file order.
pub fn eval_rows(run: &Path) -> Vec<u64> {
    read(&run.join("eval.csv")).lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect()
}
