//! Turns run folders into the paper's tables and figures: per run the headline metric,
//! per cell (settings equal, seeds apart) its mean with a 95% interval beside the paper's
//! number, learning curves (beside the paper's figure where it was read), final return
//! against n_f, and connectivity of original vs noise features; written as Markdown, CSV,
//! PNG and SVG.
//!
//! Not for running anything: it only reads `config.json`, `run_state.json`, `eval.csv`,
//! `connectivity.csv` and the clock of `metrics.csv`, so it works on folders from any
//! machine or cluster, finished or not.

mod cells;
pub mod load;
mod paper;
pub mod plots;
mod stats;

pub use cells::{Cell, settings};
pub use load::{Connectivity, Eval, LearnerClock, LoadError, RunData, find_runs, load_run};
pub use stats::{MeanCi, mean_ci};

use paper::PaperCurve;
use plots::{InputBars, LineChart, PlotError, Point, Series};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A run folder could not be read.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// An output file could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}

/// What a report holds.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    /// Runs read.
    pub runs: usize,
    /// Of which complete.
    pub complete: usize,
    /// The Markdown file.
    pub markdown: PathBuf,
}

/// The headline metric, how the interval is computed, in the report's words.
const METHOD: &str = "Return of a run: the paper's headline metric, the mean evaluation return over the last 10% \
of training (evaluations at training steps >= 0.9 x steps; each evaluation is the mean of its test episodes). \
Per cell (runs whose settings are equal but the seed): the mean over its complete runs with a 95% confidence \
interval mean +- t(0.975, n-1) s / sqrt(n), s the standard deviation over seeds (Student t; no interval for one \
seed). Learning curves: the same mean and interval at every evaluation point, over the runs that reached it. \
Actor parameters: existing weights of the actor, biases not counted, as the paper's tables count them.";

/// The x axis of learning curves and connectivity, as the paper's figures count it.
const TRAINING_STEPS: &str = "training steps (env steps after the random phase)";

/// One cell's numbers.
struct CellRow {
    algorithm: String,
    task: String,
    setting: String,
    seeds: usize,
    complete: usize,
    headline: Option<MeanCi>,
    paper: Option<paper::PaperNumber>,
    actor_params: Option<usize>,
    /// How its actors and learner took turns (`lockstep` or `lead 64`).
    loop_label: String,
}

/// What a report draws beyond the paper's figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReportOptions {
    /// Learning curves against the learner's wall-clock time too (from `metrics.csv`), for
    /// runs whose speed differs (replay ratios, actors).
    pub wall_time: bool,
}

/// Output files being written, and the text of the Markdown summary.
struct Outputs {
    out: PathBuf,
    options: ReportOptions,
    markdown: String,
    runs_csv: String,
    cells_csv: String,
    curves_csv: String,
    final_csv: String,
    connectivity_csv: String,
    histograms_csv: String,
    readings_csv: String,
}

/// Reads every run under `inputs` (each input is an experiment folder, a folder of runs, or
/// one run folder; each experiment becomes a section, the other inputs one section together)
/// and writes into `out`:
/// `report.md`, `runs.csv`, `cells.csv`, `curves.csv`, `final.csv`, `connectivity.csv`,
/// `histograms.csv`, `readings.csv` (curves at the steps where a paper figure was read)
/// and `plots/*.png|svg`. `command` is printed in the report as how it was made.
pub fn write_report(
    inputs: &[PathBuf],
    out: &Path,
    command: &str,
    options: ReportOptions,
) -> Result<ReportSummary, ReportError> {
    let write_error = |path: &Path| {
        let path = path.to_owned();
        move |source| ReportError::Write { path, source }
    };
    std::fs::create_dir_all(out.join("plots")).map_err(write_error(&out.join("plots")))?;
    let mut outputs = Outputs {
        out: out.to_owned(),
        options,
        markdown: String::new(),
        runs_csv: "section,run,algorithm,task,setting,seed,complete,train_step,last_return,return,updates,wall_seconds,updates_per_second,resumes\n"
            .to_owned(),
        cells_csv:
            "section,algorithm,task,setting,loop,seeds,complete,return,ci95_low,ci95_high,paper_return,paper_source,actor_params\n"
                .to_owned(),
        curves_csv: "section,panel,line,train_step,env_step,seeds,mean_return,ci95_low,ci95_high,wall_seconds\n"
            .to_owned(),
        final_csv: "section,panel,line,n_f,seeds,return,ci95_low,ci95_high\n".to_owned(),
        connectivity_csv: "section,cell,network,env_step,update,permutation,seeds,mean_original,mean_noise,initial\n"
            .to_owned(),
        histograms_csv: "section,task,policy,file,feature,bin,low,high,mass\n".to_owned(),
        readings_csv: "section,panel,line,train_step,seeds,mean_return,ci95_low,ci95_high,paper_return,paper_source\n"
            .to_owned(),
    };
    let sections = sections(inputs)?;
    let total: usize = sections.iter().map(|s| s.runs.len()).sum();
    let complete = sections.iter().flat_map(|s| &s.runs).filter(|r| r.complete()).count();
    let _ = writeln!(
        outputs.markdown,
        "# Report: {}\n",
        sections.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", ")
    );
    let _ = writeln!(outputs.markdown, "Made by `{command}` from {total} runs ({complete} complete).\n");
    let _ = writeln!(outputs.markdown, "{METHOD}\n");
    for part in &sections {
        section(&mut outputs, part)?;
    }
    let files = [
        ("report.md", &outputs.markdown),
        ("runs.csv", &outputs.runs_csv),
        ("cells.csv", &outputs.cells_csv),
        ("curves.csv", &outputs.curves_csv),
        ("final.csv", &outputs.final_csv),
        ("connectivity.csv", &outputs.connectivity_csv),
        ("histograms.csv", &outputs.histograms_csv),
        ("readings.csv", &outputs.readings_csv),
    ];
    for (file, text) in files {
        let path = out.join(file);
        std::fs::write(&path, text).map_err(write_error(&path))?;
    }
    Ok(ReportSummary { runs: total, complete, markdown: out.join("report.md") })
}

/// The runs of one section of the report: one experiment, or every other folder given.
struct Section {
    /// Its title: the folders' names.
    name: String,
    /// The folders, as given.
    from: Vec<PathBuf>,
    runs: Vec<RunData>,
    /// Feature histogram files (recordings) found there.
    histograms: Vec<(PathBuf, noise::FeatureHistograms)>,
}

/// An experiment folder (`anf experiment run` writes its plan there) is a section of its own;
/// every other input (run folders, folders of runs) goes into one section, so that runs
/// given side by side form one table. A run given twice counts once.
fn sections(inputs: &[PathBuf]) -> Result<Vec<Section>, ReportError> {
    let mut sections: Vec<Section> = Vec::new();
    let mut pooled: Option<usize> = None;
    let mut pooled_dirs = BTreeSet::new();
    for input in inputs {
        let dirs = match find_runs(std::slice::from_ref(input)) {
            Ok(dirs) => dirs,
            Err(LoadError::NoRuns(_)) => Vec::new(),
            Err(_) if input.is_file() => Vec::new(),
            Err(other) => return Err(other.into()),
        };
        let runs = dirs.iter().map(|dir| load_run(dir)).collect::<Result<Vec<_>, _>>()?;
        let histograms = load::find_histograms(input)?;
        if runs.is_empty() && histograms.is_empty() {
            return Err(LoadError::NoRuns(input.display().to_string()).into());
        }
        if input.join("plan.json").is_file() {
            sections.push(Section { name: section_name(input), from: vec![input.clone()], runs, histograms });
            continue;
        }
        let index = *pooled.get_or_insert_with(|| {
            sections.push(Section { name: String::new(), from: Vec::new(), runs: Vec::new(), histograms: Vec::new() });
            sections.len() - 1
        });
        let section = &mut sections[index];
        let canonical = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_owned());
        if !section.from.iter().any(|f| canonical(f) == canonical(input)) {
            section.from.push(input.clone());
        }
        let names: Vec<String> = section.from.iter().map(|p| section_name(p)).collect();
        section.name = if names.len() > 4 {
            format!("{}, {}, {} and {} more", names[0], names[1], names[2], names.len() - 3)
        } else {
            names.join(", ")
        };
        for run in runs {
            if pooled_dirs.insert(canonical(&run.dir)) {
                section.runs.push(run);
            }
        }
        for (file, histogram) in histograms {
            if pooled_dirs.insert(canonical(&file)) {
                section.histograms.push((file, histogram));
            }
        }
    }
    Ok(sections)
}

/// A section's title: the experiment's folder name (or the run folder's).
fn section_name(input: &Path) -> String {
    let canonical = input.canonicalize().unwrap_or_else(|_| input.to_owned());
    canonical.file_name().map_or_else(|| canonical.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// File-name-safe text.
fn slug(text: &str) -> String {
    let mut slug: String = text
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '.' { c.to_ascii_lowercase() } else { '-' })
        .collect();
    while slug.contains("--") {
        slug = slug.replace("--", "-");
    }
    slug.trim_matches('-').to_owned()
}

/// A CSV field, quoted when it holds a comma or a quote (run folders do: `algorithm=SAC,seed=0`).
fn quoted(text: &str) -> String {
    if text.contains([',', '"']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text.to_owned() }
}

fn fmt_number(value: f64) -> String {
    if value.is_finite() { format!("{value:.1}") } else { String::new() }
}

fn fmt_ci(ci: &MeanCi) -> String {
    match ci.half_width {
        Some(h) => format!("{:.1} ± {:.1}", ci.mean, h),
        None => format!("{:.1} (1 seed)", ci.mean),
    }
}

/// Actor parameters as the paper counts them, from the run's config.
fn actor_params(run: &RunData) -> Option<usize> {
    let (obs, actions) = run.config.task.dims();
    let noisy = noise::noisy_dim(obs, run.config.noise.noise_fraction);
    agents::actor_weight_count(&run.config.agent, noisy, actions).ok()
}

fn section(outputs: &mut Outputs, part: &Section) -> Result<(), ReportError> {
    let (name, runs) = (part.name.as_str(), &part.runs[..]);
    let (cells, varying) = cells::group(runs);
    let from: Vec<String> = part.from.iter().map(|p| format!("`{}`", p.display())).collect();
    let _ = writeln!(outputs.markdown, "## {name}\n");
    if !part.histograms.is_empty() {
        let _ = writeln!(
            outputs.markdown,
            "From {}: {} feature histogram files.\n",
            from.join(", "),
            part.histograms.len()
        );
        feature_distributions(outputs, name, &part.histograms)?;
    }
    if runs.is_empty() {
        return Ok(());
    }
    let _ = writeln!(outputs.markdown, "From {}: {} runs in {} cells.\n", from.join(", "), runs.len(), cells.len());
    common_settings(&mut outputs.markdown, &cells, &varying);
    run_rows(outputs, name, runs, &cells, &varying);
    cell_table(outputs, name, runs, &cells, &varying);
    sparse_settings(&mut outputs.markdown, runs, &cells);
    unfinished_runs(&mut outputs.markdown, runs);
    let _ = writeln!(outputs.markdown);

    learning_curves(outputs, name, runs, &cells, &varying)?;
    if varying.iter().any(|v| v == "n_f") {
        final_against_noise(outputs, name, runs, &cells, &varying)?;
    }
    connectivity(outputs, name, runs, &cells, &varying)?;
    run_table(&mut outputs.markdown, runs, &cells);
    Ok(())
}

/// "1 seed", "3 seeds".
fn seeds(n: usize) -> String {
    if n == 1 { "1 seed".to_owned() } else { format!("{n} seeds") }
}

/// The settings every cell of the section shares, named once (the table names only those that
/// differ): the paper's axes, the loop, the learner, the random phase and the actors.
fn common_settings(md: &mut String, cells: &[Cell], varying: &[String]) {
    const NAMED: [(&str, &str); 19] = [
        ("task", "task"),
        ("env", "env"),
        ("max_episode_steps", "time limit"),
        ("n_f", "n_f"),
        ("noise", "noise"),
        ("mu", "mu"),
        ("sigma", "sigma"),
        ("T_p", "T_p"),
        ("s_i", "s_i"),
        ("s", "s"),
        ("steps", "training steps"),
        ("random_steps", "random steps"),
        ("R", "replay ratio R"),
        ("loop", "loop"),
        ("replay_noise", "replay noise"),
        ("replay_permutation", "replay permutation"),
        ("system.actors", "actors"),
        ("eval_episodes", "evaluation episodes"),
        ("learner", "learner"),
    ];
    let Some(first) = cells.first() else { return };
    let shared: Vec<String> = NAMED
        .iter()
        .filter(|(key, _)| !varying.iter().any(|v| v == key))
        .filter(|(key, _)| first.settings.contains_key(*key) && cells.iter().all(|c| c.get(key) == first.get(key)))
        .map(|(key, said)| format!("{said} {}", first.get(key)))
        .collect();
    if !shared.is_empty() {
        let _ = writeln!(md, "Every run of this section: {}.\n", shared.join(", "));
    }
}

/// One `runs.csv` row per run.
fn run_rows(outputs: &mut Outputs, name: &str, runs: &[RunData], cells: &[Cell], varying: &[String]) {
    for cell in cells {
        for &i in &cell.runs {
            let run = &runs[i];
            let last = run.evals.last();
            let _ = writeln!(
                outputs.runs_csv,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                quoted(name),
                quoted(&run.dir.display().to_string()),
                cell.get("algorithm"),
                cell.get("task"),
                cells::setting_label(cell, varying, &[]).replace(',', ";"),
                run.config.seed,
                run.complete(),
                last.map_or(String::new(), |e| e.train_step.to_string()),
                last.map_or(String::new(), |e| e.mean_return.to_string()),
                if run.complete() { run.headline().map_or(String::new(), |h| h.to_string()) } else { String::new() },
                run.clock.map_or(String::new(), |c| c.updates.to_string()),
                run.clock.map_or(String::new(), |c| c.wall_seconds.to_string()),
                run.clock.and_then(|c| c.updates_per_second()).map_or(String::new(), |r| r.to_string()),
                run.resumes.map_or(String::new(), |r| r.to_string()),
            );
        }
    }
}

/// One line per run: its return, how long its learner took and how often it was resumed.
fn run_table(md: &mut String, runs: &[RunData], cells: &[Cell]) {
    let _ = writeln!(md, "### Runs\n");
    let _ = writeln!(
        md,
        "The learner's wall time and mean updates per second from `metrics.csv` (its own clock, carried across \
         resumes by its checkpoint); resumes from `run_state.json`.\n"
    );
    let _ = writeln!(md, "| run | return | learner wall time | mean updates/s | resumes |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    for &i in cells.iter().flat_map(|c| &c.runs) {
        let run = &runs[i];
        let folder =
            run.dir.file_name().map_or_else(|| run.dir.display().to_string(), |n| n.to_string_lossy().into_owned());
        let headline = match (run.complete(), run.headline()) {
            (true, Some(h)) => fmt_number(h),
            _ => "not finished".to_owned(),
        };
        let wall = run.clock.map_or(String::new(), |c| format!("{:.2} h", c.wall_seconds / 3600.0));
        let rate = run.clock.and_then(|c| c.updates_per_second()).map_or(String::new(), |r| format!("{r:.1}"));
        let resumes = run.resumes.map_or(String::new(), |r| r.to_string());
        let _ = writeln!(md, "| `{folder}` | {headline} | {wall} | {rate} | {resumes} |");
    }
    let _ = writeln!(md);
}

/// The paper's `(replay_noise, replay_permutation)`, as a cell names them.
fn paper_replay() -> (String, String) {
    let mut settings = cells::settings(&runconfig::TrainConfig::paper(
        taskspec::TaskConfig::new(taskspec::TaskName::HalfCheetah),
        noise::NoiseSpec::default(),
        agents::AgentConfig::paper("SAC".parse().expect("SAC is a variant")),
        0,
    ));
    let mut take = |key: &str| settings.remove(key).expect("every config names its replay");
    (take("replay_noise"), take("replay_permutation"))
}

/// The paper's table, one row per cell: in the summary and in `cells.csv`.
fn cell_table(outputs: &mut Outputs, name: &str, runs: &[RunData], cells: &[Cell], varying: &[String]) {
    let paper_replay = paper_replay();
    let rows = cells.iter().map(|cell| {
        let finished: Vec<f64> =
            cell.runs.iter().filter(|&&i| runs[i].complete()).filter_map(|&i| runs[i].headline()).collect();
        CellRow {
            algorithm: cell.get("algorithm").to_owned(),
            task: cell.get("task").to_owned(),
            setting: cells::setting_label(cell, varying, &[]),
            seeds: cell.runs.len(),
            complete: finished.len(),
            headline: mean_ci(&finished),
            paper: paper::paper_number(cell, (&paper_replay.0, &paper_replay.1)),
            actor_params: actor_params(&runs[cell.runs[0]]),
            loop_label: cell.get("loop").to_owned(),
        }
    });
    let md = &mut outputs.markdown;
    let _ = writeln!(
        md,
        "| algorithm | task | setting | loop | return ± 95% CI | seeds complete | actor params | paper (1M steps, 5 seeds) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    for row in rows {
        let (low, high) = row.headline.map_or((f64::NAN, f64::NAN), |c| c.bounds());
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} of {} | {} | {} |",
            row.algorithm,
            row.task,
            row.setting,
            row.loop_label,
            row.headline.as_ref().map_or("not finished".to_owned(), fmt_ci),
            row.complete,
            row.seeds,
            row.actor_params.map_or(String::new(), |p| p.to_string()),
            row.paper.map_or(String::new(), |p| p.to_string()),
        );
        let _ = writeln!(
            outputs.cells_csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            quoted(name),
            row.algorithm,
            row.task,
            row.setting.replace(',', ";"),
            row.loop_label,
            row.seeds,
            row.complete,
            row.headline.map_or(String::new(), |c| c.mean.to_string()),
            if row.headline.is_some() { low.to_string() } else { String::new() },
            if row.headline.is_some() { high.to_string() } else { String::new() },
            match row.paper {
                Some(paper::PaperNumber::Table { value, .. }) => value.to_string(),
                _ => String::new(),
            },
            row.paper.map_or(String::new(), |p| match p {
                paper::PaperNumber::Table { table, .. } => format!("Table {table}"),
                paper::PaperNumber::FigureOnly => "figure only".to_owned(),
            }),
            row.actor_params.map_or(String::new(), |p| p.to_string()),
        );
    }
}

/// Which optimizer and sparsity split the sparse cells used (DS defaults differ from ANF's).
fn sparse_settings(md: &mut String, runs: &[RunData], cells: &[Cell]) {
    let mut notes: Vec<String> = Vec::new();
    for cell in cells {
        if runs[cell.runs[0]].config.agent.topology == agents::Topology::Dense {
            continue;
        }
        let note = format!(
            "{}: Adam moments {} (`{}`), sparsity split `{}`",
            cell.get("algorithm"),
            if cell.get("agent.sparse_moments") == "existing" {
                "of existing weights only (masked)"
            } else {
                "at every position"
            },
            cell.get("agent.sparse_moments"),
            cell.get("agent.sparsity_distribution"),
        );
        if !notes.contains(&note) {
            notes.push(note);
        }
    }
    if !notes.is_empty() {
        let _ = writeln!(md, "\nSparse layers: {}.", notes.join("; "));
    }
}

/// The runs left out of the table because they did not finish, with how far each got.
fn unfinished_runs(md: &mut String, runs: &[RunData]) {
    let unfinished: Vec<&RunData> = runs.iter().filter(|r| !r.complete()).collect();
    if unfinished.is_empty() {
        return;
    }
    let _ = writeln!(md, "\nNot finished (left out of the returns above; their curves are drawn as far as they go):\n");
    for run in unfinished {
        let last = run.evals.last();
        let _ = writeln!(
            md,
            "- `{}`: last evaluation at training step {} of {} (return {})",
            run.dir.display(),
            last.map_or("none".to_owned(), |e| e.train_step.to_string()),
            run.config.train_steps,
            last.map_or(String::new(), |e| fmt_number(e.mean_return)),
        );
    }
}

/// One evaluation point of a cell's mean curve.
struct CurvePoint {
    train_step: u64,
    env_step: u64,
    ci: MeanCi,
    /// The mean wall-clock seconds at which the cell's runs reached it (`None` unless every
    /// one of them recorded its clock).
    wall_seconds: Option<f64>,
}

/// Mean curve of a cell: at every evaluation point, over the runs that reached it.
fn cell_curve(runs: &[RunData], cell: &Cell) -> Vec<CurvePoint> {
    let mut by_step: BTreeMap<u64, Vec<&Eval>> = BTreeMap::new();
    for &i in &cell.runs {
        for eval in &runs[i].evals {
            by_step.entry(eval.train_step).or_default().push(eval);
        }
    }
    by_step
        .into_iter()
        .filter_map(|(train_step, evals)| {
            let values: Vec<f64> = evals.iter().map(|e| e.mean_return).collect();
            let wall: Option<Vec<f64>> = evals.iter().map(|e| e.wall_seconds).collect();
            let wall_seconds = wall.map(|t| t.iter().sum::<f64>() / t.len() as f64);
            mean_ci(&values).map(|ci| CurvePoint { train_step, env_step: evals[0].env_step, ci, wall_seconds })
        })
        .collect()
}

fn point(x: f64, ci: &MeanCi) -> Point {
    let (low, high) = ci.bounds();
    Point { x, mean: ci.mean, low, high }
}

/// Panels keyed by (task, setting) in first-seen order.
fn panels<'a>(cells: &'a [Cell], varying: &[String], without: &[&str]) -> Vec<(String, Vec<&'a Cell>)> {
    let mut panels: Vec<(String, Vec<&Cell>)> = Vec::new();
    for cell in cells {
        let setting = cells::setting_label(cell, varying, without);
        let title =
            if setting.is_empty() { cell.get("task").to_owned() } else { format!("{}, {setting}", cell.get("task")) };
        match panels.iter_mut().find(|p| p.0 == title) {
            Some(panel) => panel.1.push(cell),
            None => panels.push((title, vec![cell])),
        }
    }
    panels
}

/// Settings of how a run ran rather than of the problem it solved (whose learner; how actors and
/// learner took turns): lines beside the algorithms in one panel, so that one chart compares them.
const LINE_SETTINGS: [&str; 2] = ["learner", "loop"];

fn learning_curves(
    outputs: &mut Outputs,
    name: &str,
    runs: &[RunData],
    cells: &[Cell],
    varying: &[String],
) -> Result<(), ReportError> {
    let _ = writeln!(outputs.markdown, "### Learning curves\n");
    let line_settings: Vec<&str> = varying.iter().map(String::as_str).filter(|v| LINE_SETTINGS.contains(v)).collect();
    let paper_replay = paper_replay();
    for (title, members) in panels(cells, varying, &LINE_SETTINGS) {
        let mut series = Vec::new();
        let mut beside_paper = Vec::new();
        // The paper's crosses once per algorithm: its lines of two loops share one published curve.
        let mut crossed = BTreeSet::new();
        for (colour, cell) in members.iter().enumerate() {
            let line = if line_settings.is_empty() {
                cell.get("algorithm").to_owned()
            } else {
                let how: Vec<String> = line_settings.iter().map(|name| format!("{name} {}", cell.get(name))).collect();
                format!("{} ({})", cell.get("algorithm"), how.join(", "))
            };
            let curve = cell_curve(runs, cell);
            for p in &curve {
                let (low, high) = p.ci.bounds();
                let _ = writeln!(
                    outputs.curves_csv,
                    "{},{},{},{},{},{},{},{low},{high},{}",
                    quoted(name),
                    title.replace(',', ";"),
                    quoted(&line),
                    p.train_step,
                    p.env_step,
                    p.ci.n,
                    p.ci.mean,
                    p.wall_seconds.map_or(String::new(), |t| t.to_string()),
                );
            }
            // A curve that reaches none of the figure's readings (a short run) is left as it is.
            let reached = curve.last().map_or(0, |p| p.train_step);
            // Readings past the runs' budget are not theirs to reach (a 100k run beside the 1M figure).
            let budget: u64 = cell.get("steps").parse().unwrap_or(u64::MAX);
            let published = paper::paper_curve(cell, (&paper_replay.0, &paper_replay.1))
                .map(|c| PaperCurve { readings: &c.readings[..c.readings.partition_point(|r| r.0 <= budget)], ..c })
                .filter(|c| c.readings.iter().any(|r| r.0 <= reached));
            let readings = published.filter(|_| crossed.insert(cell.get("algorithm"))).map(|c| {
                let label = format!("{}: the paper's Figure {}", cell.get("algorithm"), c.figure);
                let drawn = c.readings.iter().filter(|r| r.0 <= reached).map(|&(x, y)| (x as f64, y)).collect();
                (label, drawn)
            });
            series.push(Series {
                label: format!("{line} ({})", seeds(cell.runs.len())),
                points: curve.iter().map(|p| point(p.train_step as f64, &p.ci)).collect(),
                colour,
                dashed: false,
                readings,
            });
            if let Some(published) = published {
                beside_paper.push((line, published, curve));
            }
        }
        let file = format!("curves-{}-{}", slug(name), slug(&title));
        let chart = LineChart {
            title: title.clone(),
            x_label: TRAINING_STEPS.to_owned(),
            y_label: "evaluation return".to_owned(),
            series,
            reference: None,
            marks: Vec::new(),
        };
        outputs.chart(&file, &title, &chart)?;
        curves_beside_paper(outputs, name, &title, &beside_paper);
    }
    if outputs.options.wall_time {
        wall_time_curves(outputs, name, runs, cells, varying)?;
    }
    Ok(())
}

/// The evaluation return of each curve at the steps where the paper's figure was read (the
/// crosses of its chart), in the summary and in `readings.csv`.
fn curves_beside_paper(
    outputs: &mut Outputs,
    name: &str,
    title: &str,
    curves: &[(String, PaperCurve, Vec<CurvePoint>)],
) {
    if curves.is_empty() {
        return;
    }
    let md = &mut outputs.markdown;
    let _ = writeln!(md, "Beside the paper (crosses), {}.\n", paper::HOW_READ);
    let _ = writeln!(md, "| line | training steps | return ± 95% CI | seeds | paper |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    for (line, published, curve) in curves {
        for &(step, value) in published.readings {
            let ours = curve.iter().find(|p| p.train_step == step);
            let shown = ours.map_or_else(|| "not reached".to_owned(), |p| fmt_ci(&p.ci));
            let seeds = ours.map_or(String::new(), |p| p.ci.n.to_string());
            let _ = writeln!(md, "| {line} | {step} | {shown} | {seeds} | {value:.0} (Figure {}) |", published.figure);
            let (mean, low, high) = ours.map_or((String::new(), String::new(), String::new()), |p| {
                let (low, high) = p.ci.bounds();
                (p.ci.mean.to_string(), low.to_string(), high.to_string())
            });
            let _ = writeln!(
                outputs.readings_csv,
                "{},{},{},{step},{seeds},{mean},{low},{high},{value},Figure {}",
                quoted(name),
                quoted(title),
                quoted(line),
                published.figure
            );
        }
    }
    let _ = writeln!(md);
}

/// What an hour buys: per algorithm and task, one line per setting (replay ratios, actors)
/// against the learner's wall-clock hours, for the cells whose every run recorded its clock.
fn wall_time_curves(
    outputs: &mut Outputs,
    name: &str,
    runs: &[RunData],
    cells: &[Cell],
    varying: &[String],
) -> Result<(), ReportError> {
    let _ = writeln!(outputs.markdown, "### Learning curves against wall-clock time\n");
    let mut groups: Vec<(String, Vec<&Cell>)> = Vec::new();
    for cell in cells {
        let title = format!("{}, {}", cell.get("algorithm"), cell.get("task"));
        match groups.iter_mut().find(|g| g.0 == title) {
            Some(group) => group.1.push(cell),
            None => groups.push((title, vec![cell])),
        }
    }
    for (title, members) in groups {
        let series: Vec<Series> = members
            .iter()
            .enumerate()
            .filter_map(|(colour, cell)| {
                let curve = cell_curve(runs, cell);
                let points: Option<Vec<Point>> =
                    curve.iter().map(|p| p.wall_seconds.map(|t| point(t / 3600.0, &p.ci))).collect();
                let setting = cells::setting_label(cell, varying, &["algorithm"]);
                points.map(|points| Series {
                    label: format!("{setting} ({})", seeds(cell.runs.len())),
                    points,
                    colour,
                    dashed: false,
                    readings: None,
                })
            })
            .collect();
        if series.is_empty() {
            let _ = writeln!(outputs.markdown, "{title}: no run of it recorded the learner's clock.\n");
            continue;
        }
        let chart = LineChart {
            title: format!("{title}, against wall-clock time"),
            x_label: "wall-clock hours (the learner's, from metrics.csv)".to_owned(),
            y_label: "evaluation return".to_owned(),
            series,
            reference: None,
            marks: Vec::new(),
        };
        let file = format!("wall-{}-{}", slug(name), slug(&title));
        outputs.chart(&file, &chart.title.clone(), &chart)?;
    }
    Ok(())
}

fn final_against_noise(
    outputs: &mut Outputs,
    name: &str,
    runs: &[RunData],
    cells: &[Cell],
    varying: &[String],
) -> Result<(), ReportError> {
    let _ = writeln!(outputs.markdown, "### Final return against the noise fraction\n");
    for (title, members) in panels(cells, varying, &["n_f"]) {
        let mut lines: Vec<(String, Vec<Point>)> = Vec::new();
        for cell in members {
            let finished: Vec<f64> =
                cell.runs.iter().filter(|&&i| runs[i].complete()).filter_map(|&i| runs[i].headline()).collect();
            let (Some(ci), Ok(n_f)) = (mean_ci(&finished), cell.get("n_f").parse::<f64>()) else { continue };
            let (low, high) = ci.bounds();
            let algorithm = cell.get("algorithm").to_owned();
            let _ = writeln!(
                outputs.final_csv,
                "{},{},{algorithm},{n_f},{},{},{low},{high}",
                quoted(name),
                title.replace(',', ";"),
                ci.n,
                ci.mean
            );
            match lines.iter_mut().find(|l| l.0 == algorithm) {
                Some(line) => line.1.push(point(n_f, &ci)),
                None => lines.push((algorithm, vec![point(n_f, &ci)])),
            }
        }
        if lines.is_empty() {
            continue;
        }
        let series = lines
            .into_iter()
            .enumerate()
            .map(|(colour, (label, mut points))| {
                points.sort_by(|a, b| a.x.total_cmp(&b.x));
                Series { label, points, colour, dashed: false, readings: None }
            })
            .collect();
        let file = format!("final-{}-{}", slug(name), slug(&title));
        let chart = LineChart {
            title: format!("{title}: return of the last 10% of training"),
            x_label: "noise fraction n_f".to_owned(),
            y_label: "return".to_owned(),
            series,
            reference: None,
            marks: Vec::new(),
        };
        outputs.chart(&file, &title, &chart)?;
    }
    Ok(())
}

impl Outputs {
    /// Writes `chart` as `plots/<file>.png|svg` and links it in the summary under `title`.
    fn chart(&mut self, file: &str, title: &str, chart: &LineChart) -> Result<(), ReportError> {
        plots::line_chart(&self.out.join("plots").join(file), chart)?;
        let _ = writeln!(self.markdown, "![{title}](plots/{file}.png)\n");
        Ok(())
    }
}

/// The most features a task's figure shows (Humanoid has 376; the paper shows its first 45).
const MAX_FEATURE_PANELS: usize = 45;

/// Who acted in a recording, in the paper's words, and its colour (the paper: blue before
/// training, orange after).
fn recording_policy(policy: &str) -> (&'static str, usize) {
    match policy {
        "random" => ("random policy (blue)", 0),
        "zero" => ("zero actions (green)", 2),
        _ => ("trained policy (orange)", 3),
    }
}

/// Per task, every original feature's histogram under each policy that was recorded (the
/// first file of each, by path), as the paper's Appendix E draws them; all into
/// `histograms.csv`.
fn feature_distributions(
    outputs: &mut Outputs,
    name: &str,
    histograms: &[(PathBuf, noise::FeatureHistograms)],
) -> Result<(), ReportError> {
    let _ = writeln!(outputs.markdown, "### Distributions of the original features\n");
    let mut tasks: Vec<&str> = Vec::new();
    for (file, recording) in histograms {
        if !tasks.contains(&recording.task.as_str()) {
            tasks.push(&recording.task);
        }
        let (policy, _) = recording_policy(&recording.policy);
        for (feature, histogram) in recording.features.iter().enumerate() {
            for (bin, (edge, mass)) in histogram.edges.windows(2).zip(&histogram.mass).enumerate() {
                let _ = writeln!(
                    outputs.histograms_csv,
                    "{},{},{},{},{feature},{bin},{},{},{mass}",
                    quoted(name),
                    recording.task,
                    policy.split(" (").next().unwrap_or(policy),
                    quoted(&file.display().to_string()),
                    edge[0],
                    edge[1],
                );
            }
        }
    }
    for task in tasks {
        let mut drawn: Vec<&(PathBuf, noise::FeatureHistograms)> = Vec::new();
        for entry in histograms.iter().filter(|(_, r)| r.task == task) {
            let policy = recording_policy(&entry.1.policy);
            if !drawn.iter().any(|d| recording_policy(&d.1.policy) == policy) {
                drawn.push(entry);
            }
        }
        // Untrained first, so that the trained histogram is drawn over it.
        drawn.sort_by_key(|d| recording_policy(&d.1.policy).1);
        let features = drawn.iter().map(|d| d.1.features.len()).min().unwrap_or(0);
        let shown = features.min(MAX_FEATURE_PANELS);
        let panels = (0..shown)
            .map(|i| {
                let per_policy =
                    drawn.iter().map(|d| (d.1.features[i].edges.clone(), d.1.features[i].mass.clone())).collect();
                (format!("feature {i}"), per_policy)
            })
            .collect();
        let steps: Vec<String> = drawn.iter().map(|d| d.1.steps.to_string()).collect();
        let figure = plots::FeatureFigure {
            title: format!("{task}: {} steps", steps.join(" / ")),
            policies: drawn
                .iter()
                .map(|d| (recording_policy(&d.1.policy).0.to_owned(), recording_policy(&d.1.policy).1))
                .collect(),
            panels,
        };
        let file = format!("features-{}-{}", slug(name), slug(task));
        plots::feature_histograms(&outputs.out.join("plots").join(&file), &figure)?;
        let sources: Vec<String> = drawn.iter().map(|d| format!("`{}` ({})", d.0.display(), d.1.policy)).collect();
        let more = if shown < features { format!(", the first {shown} of {features} features") } else { String::new() };
        let _ = writeln!(outputs.markdown, "{task}: {}{more}.\n", sources.join(" against "));
        let _ = writeln!(outputs.markdown, "![{task}: feature distributions](plots/{file}.png)\n");
    }
    Ok(())
}

/// Mean over a cell's runs of one network's rows, by env step.
fn cell_connectivity<'a>(runs: &'a [RunData], cell: &Cell, network: &str) -> Vec<(u64, Vec<&'a Connectivity>)> {
    let mut by_step: BTreeMap<u64, Vec<&Connectivity>> = BTreeMap::new();
    for &i in &cell.runs {
        for row in runs[i].connectivity.iter().filter(|r| r.network == network) {
            by_step.entry(row.env_step).or_default().push(row);
        }
    }
    by_step.into_iter().collect()
}

fn connectivity(
    outputs: &mut Outputs,
    name: &str,
    runs: &[RunData],
    cells: &[Cell],
    varying: &[String],
) -> Result<(), ReportError> {
    let sparse: Vec<&Cell> = cells
        .iter()
        .filter(|c| {
            let run = &runs[c.runs[0]];
            run.config.agent.topology != agents::Topology::Dense && !run.connectivity.is_empty()
        })
        .collect();
    if sparse.is_empty() {
        return Ok(());
    }
    let _ = writeln!(outputs.markdown, "### Connectivity of the input layer\n");
    let _ = writeln!(
        outputs.markdown,
        "Mean connections per input neuron of the original features (solid) and of the noise features \
         (dashed), mean over seeds; the dotted line is the initial level. Vertical lines: PENE permutations. \
         The bars show each input neuron's connections in the first seed's actor, original features in red.\n"
    );
    for cell in sparse {
        let title =
            format!("{}, {}, {}", cell.get("algorithm"), cell.get("task"), cells::setting_label(cell, varying, &[]));
        connectivity_chart(outputs, name, runs, cell, &title)?;
        input_bars(outputs, name, &title, &runs[cell.runs[0]])?;
    }
    Ok(())
}

/// Connections per input neuron of the original and the noise features over a cell's runs,
/// against env steps, with PENE's permutations marked.
fn connectivity_chart(
    outputs: &mut Outputs,
    name: &str,
    runs: &[RunData],
    cell: &Cell,
    title: &str,
) -> Result<(), ReportError> {
    let mut series = Vec::new();
    let mut initial = None;
    let first_run = &runs[cell.runs[0]];
    let training_step = |env_step: u64| env_step.saturating_sub(first_run.config.random_steps) as f64;
    for (colour, network) in ["actor", "critic1"].into_iter().enumerate() {
        let rows = cell_connectivity(runs, cell, network);
        let Some(first) = rows.first().and_then(|r| r.1.first()) else { continue };
        let level = first.per_input.iter().map(|&c| c as f64).sum::<f64>() / first.per_input.len().max(1) as f64;
        initial.get_or_insert(level);
        let mut original = Vec::new();
        let mut noise = Vec::new();
        for (env_step, members) in &rows {
            let values = |f: fn(&Connectivity) -> f64| members.iter().map(|r| f(r)).collect::<Vec<f64>>();
            let (Some(o), Some(n)) = (mean_ci(&values(|r| r.mean_original)), mean_ci(&values(|r| r.mean_noise))) else {
                continue;
            };
            let _ = writeln!(
                outputs.connectivity_csv,
                "{},{},{network},{env_step},{},{},{},{},{},{level}",
                quoted(name),
                title.replace(',', ";"),
                members[0].update,
                members[0].permutation,
                members.len(),
                o.mean,
                n.mean
            );
            original.push(point(training_step(*env_step), &o));
            if n.mean.is_finite() {
                noise.push(point(training_step(*env_step), &n));
            }
        }
        series.push(Series {
            label: format!("{network}: original features"),
            points: original,
            colour,
            dashed: false,
            readings: None,
        });
        series.push(Series {
            label: format!("{network}: noise features"),
            points: noise,
            colour,
            dashed: true,
            readings: None,
        });
    }
    let actor_rows: Vec<&Connectivity> = first_run.connectivity.iter().filter(|r| r.network == "actor").collect();
    let marks: Vec<f64> = actor_rows
        .windows(2)
        .filter(|w| w[0].permutation != w[1].permutation)
        .map(|w| training_step(w[1].env_step))
        .collect();
    let file = format!("connectivity-{}-{}", slug(name), slug(title));
    let chart = LineChart {
        title: title.to_owned(),
        x_label: TRAINING_STEPS.to_owned(),
        y_label: "connections per input neuron".to_owned(),
        series,
        reference: initial.map(|level| (level, format!("initial ({level:.1})"))),
        marks,
    };
    outputs.chart(&file, title, &chart)
}

/// Each input neuron's connections in the first seed's actor at the start, middle and end,
/// original features marked.
fn input_bars(outputs: &mut Outputs, name: &str, title: &str, first_run: &RunData) -> Result<(), ReportError> {
    let actor_rows: Vec<&Connectivity> = first_run.connectivity.iter().filter(|r| r.network == "actor").collect();
    if actor_rows.is_empty() {
        return Ok(());
    }
    let picks = [0, actor_rows.len() / 2, actor_rows.len() - 1];
    let mut panels = Vec::new();
    for (k, &pick) in picks.iter().enumerate() {
        if k > 0 && pick == picks[k - 1] {
            continue;
        }
        let row = actor_rows[pick];
        panels.push((
            format!(
                "training step {} (update {}, permutation {})",
                row.env_step.saturating_sub(first_run.config.random_steps),
                row.update,
                row.permutation
            ),
            row.per_input.clone(),
            row.original_inputs.clone(),
        ));
    }
    let bars_file = format!("inputs-{}-{}", slug(name), slug(title));
    let bars = InputBars {
        title: format!("{title}: actor connections per input neuron, seed {}", first_run.config.seed),
        panels,
    };
    plots::input_bars(&outputs.out.join("plots").join(&bars_file), &bars)?;
    let _ = writeln!(outputs.markdown, "![{title}: per input](plots/{bars_file}.png)\n");
    Ok(())
}
