//! `anf bench kernels` and the roofline of `anf bench learner`, run as a user runs them (tiny
//! budgets: these check what is printed, never how fast).

use std::process::{Command, Output};

fn anf(args: &[&str]) -> Output {
    Command::new(tests::anf_bin()).args(args).output().expect("run anf")
}

/// The figures of a printed row: every field that parses as a number (percentages included).
fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().filter_map(|w| w.trim_end_matches('%').parse().ok()).collect()
}

#[test]
fn kernels_print_the_peak_and_every_product_against_it() {
    let output = anf(&["bench", "kernels", "--seconds", "0.01", "--rounds", "1"]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let peak_line = stdout.lines().next().unwrap();
    assert!(peak_line.starts_with("f32 FMA peak, one thread: "), "{stdout}");
    let peak = numbers(peak_line)[0];
    assert!(peak.is_finite() && peak > 0.0, "{peak_line}");
    let rows: Vec<&str> = stdout.lines().filter(|l| l.contains("forward") || l.contains("grad")).collect();
    assert_eq!(rows.len(), 4 * 3, "three products of four layers:\n{stdout}");
    for row in rows {
        let figures = numbers(row);
        let [.., gflops, percent] = figures[..] else { panic!("{row}") };
        // The percentage is the GFLOP/s over the printed peak (rounded to whole percent).
        assert!(gflops > 0.0 && (percent - (100.0 * gflops / peak).round()).abs() <= 1.0, "{row}");
    }
    let refused = anf(&["bench", "kernels", "--seconds", "0"]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && stderr.contains("--seconds must be positive"), "{stderr}");
}

#[test]
fn the_learner_benchmark_says_how_close_it_runs_to_the_peak() {
    let output = anf(&["bench", "learner", "--seconds", "0.05", "--rounds", "1", "--algorithms", "SAC"]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("f32 FMA peak of one thread here: "), "{stdout}");
    let header = stdout.lines().find(|l| l.starts_with("algorithm")).expect("a table header");
    assert!(header.contains("% peak"), "{header}");
    let rows: Vec<&str> = stdout.lines().filter(|l| l.starts_with("SAC ")).collect();
    assert_eq!(rows.len(), 5, "five input sizes:\n{stdout}");
    assert!(rows.iter().all(|r| r.contains('%')), "{stdout}");
}
