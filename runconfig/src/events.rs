//! The JSON event lines every process writes to stderr for the launcher, reports and tests.

use std::io::Write;

/// Writes `event` and its newline to stderr in one `write`, so that the lines of processes
/// sharing one stderr (an agent's actors) never interleave: `eprintln!` writes a value in
/// pieces, and two actors' pieces mixed into one line that no reader could parse.
pub fn log_event(event: &serde_json::Value) {
    let mut line = event.to_string();
    line.push('\n');
    // A closed stderr leaves nobody to tell.
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    /// Two processes writing event lines to one file as fast as they can: every line the file
    /// holds is whole. The child is this test binary re-run with a marker variable.
    #[test]
    fn lines_of_two_processes_sharing_a_stderr_never_interleave() {
        const LINES: usize = 2000;
        if let Ok(who) = std::env::var("ANF_EVENTS_WRITER") {
            for i in 0..LINES {
                log_event(&serde_json::json!({"event": "probe", "who": who, "i": i, "pad": "x".repeat(200)}));
            }
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("shared.log");
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&path).unwrap();
        let me = std::env::current_exe().unwrap();
        let children: Vec<_> = ["a", "b"]
            .iter()
            .map(|who| {
                Command::new(&me)
                    .args(["--exact", "events::tests::lines_of_two_processes_sharing_a_stderr_never_interleave"])
                    .env("ANF_EVENTS_WRITER", who)
                    .stdout(std::process::Stdio::null())
                    .stderr(file.try_clone().unwrap())
                    .spawn()
                    .unwrap()
            })
            .collect();
        for mut child in children {
            assert!(child.wait().unwrap().success());
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let mut seen = [0usize; 2];
        for line in text.lines().filter(|l| l.starts_with('{')) {
            let v: serde_json::Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line:?}"));
            seen[usize::from(v["who"] == "b")] += 1;
        }
        assert_eq!(seen, [LINES, LINES], "every line of both writers, whole");
    }
}
