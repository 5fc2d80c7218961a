//! What `anf train` shows while a run goes on: a progress bar with the update rate, the
//! newest evaluation return and the policy lag, read from the run's growing CSV files.

use crate::run_args::progress_bar;
use indicatif::ProgressBar;
use protocol::Progress;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub struct ProgressView {
    bar: ProgressBar,
    eval_rows: LastRow,
    metric_rows: LastRow,
    last_updates: u64,
    last_time: Instant,
    updates_per_second: f64,
}

impl ProgressView {
    /// A view of the run in `run_dir`, of `total` env steps.
    pub fn new(run_dir: &Path, total: u64) -> ProgressView {
        ProgressView {
            bar: progress_bar(total),
            eval_rows: LastRow::new(run_dir.join("eval.csv")),
            metric_rows: LastRow::new(run_dir.join("metrics.csv")),
            last_updates: 0,
            last_time: Instant::now(),
            updates_per_second: 0.0,
        }
    }

    pub fn show(&mut self, p: &Progress) {
        self.bar.set_position(p.transitions_received);
        let elapsed = self.last_time.elapsed().as_secs_f64();
        if elapsed > 2.0 {
            self.updates_per_second = p.updates.saturating_sub(self.last_updates) as f64 / elapsed;
            (self.last_updates, self.last_time) = (p.updates, Instant::now());
        }
        let eval_return = self.eval_rows.field(mean_return).map_or("-".to_owned(), |r| format!("{r:.1}"));
        let lag = self.metric_rows.field(policy_lag).map_or("-".to_owned(), |l| format!("{l:.1}"));
        self.bar.set_message(format!(
            "updates {} ({:.0}/s), eval return {eval_return}, policy lag {lag}",
            p.updates, self.updates_per_second
        ));
    }

    /// Prints `line` above the bar, or on stderr when there is no bar (stderr is a file, as
    /// in a Slurm job, where indicatif would drop it).
    pub fn println(&self, line: &str) {
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }

    /// Removes the bar.
    pub fn clear(&self) {
        self.bar.finish_and_clear();
    }

    /// The newest evaluation return in `eval.csv`.
    pub fn final_return(&mut self) -> Option<f64> {
        self.eval_rows.field(mean_return)
    }
}

/// The newest complete row of a CSV file that grows while it is watched, read by what was
/// appended since the last look (a 1M-step run's `metrics.csv` is megabytes; the progress bar
/// looks five times a second).
struct LastRow {
    path: PathBuf,
    offset: u64,
    /// Bytes after the last newline (a row being written).
    partial: Vec<u8>,
    /// Complete lines so far, the header included.
    lines: u64,
    last: Option<String>,
}

impl LastRow {
    fn new(path: PathBuf) -> LastRow {
        LastRow { path, offset: 0, partial: Vec::new(), lines: 0, last: None }
    }

    /// Field `column` of the newest complete row (not the header), if it parses.
    fn field(&mut self, column: impl Fn(&str) -> Option<&str>) -> Option<f64> {
        use std::io::{Read, Seek, SeekFrom};
        if let Ok(mut file) = std::fs::File::open(&self.path) {
            if file.metadata().is_ok_and(|m| m.len() < self.offset) {
                // Truncated (a resume cuts the rows after its checkpoint): read it again.
                *self = LastRow::new(self.path.clone());
            }
            let mut appended = Vec::new();
            if file.seek(SeekFrom::Start(self.offset)).is_ok() && file.read_to_end(&mut appended).is_ok() {
                self.offset += appended.len() as u64;
                self.partial.extend_from_slice(&appended);
                if let Some(end) = self.partial.iter().rposition(|&b| b == b'\n') {
                    let complete: Vec<u8> = self.partial.drain(..=end).collect();
                    for line in String::from_utf8_lossy(&complete[..end]).split('\n') {
                        self.lines += 1;
                        if self.lines > 1 && !line.is_empty() {
                            self.last = Some(line.to_owned());
                        }
                    }
                }
            }
        }
        column(self.last.as_deref()?)?.parse().ok()
    }
}

/// Mean return of an `eval.csv` row (train_step, env_step, update, permutation, mean_return, ...).
fn mean_return(row: &str) -> Option<&str> {
    row.split(',').nth(4)
}

/// Policy lag of a `metrics.csv` row (its last field).
fn policy_lag(row: &str) -> Option<&str> {
    row.split(',').next_back()
}

#[cfg(test)]
mod tests {
    use super::{LastRow, mean_return};

    #[test]
    fn the_last_row_is_read_from_what_was_appended() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("eval.csv");
        let mut rows = LastRow::new(path.clone());
        assert_eq!(rows.field(mean_return), None, "no file yet");
        let append = |text: &str| {
            use std::io::Write;
            std::fs::OpenOptions::new().create(true).append(true).open(&path).unwrap().write_all(text.as_bytes())
        };
        append("train_step,env_step,update,permutation,mean_return\n").unwrap();
        assert_eq!(rows.field(mean_return), None, "the header is not a row");
        append("0,1000,0,0,-3.5\n1000,2000,1000,0,12").unwrap();
        assert_eq!(rows.field(mean_return), Some(-3.5), "a row being written does not count yet");
        append(".25\n").unwrap();
        assert_eq!(rows.field(mean_return), Some(12.25));
        assert_eq!(rows.offset, std::fs::metadata(&path).unwrap().len());
        // A resume truncates the file to its checkpoint and writes on.
        std::fs::write(&path, "train_step,env_step,update,permutation,mean_return\n0,1,0,0,7\n").unwrap();
        assert_eq!(rows.field(mean_return), Some(7.0));
    }
}
