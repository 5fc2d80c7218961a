//! An experiment expanded into its runs: every stage's cells times its seeds, each run with the
//! command that makes it, validated before anything starts.

use crate::file::{ExperimentFile, FileError, Settings, StageFile, Value};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What the command-line front knows about `anf train`, so that an experiment is checked
/// against the real options before any run starts.
pub trait TrainOptions {
    /// The long name of every `anf train` option, with underscores (`noise_fraction`).
    fn names(&self) -> Vec<String>;
    /// Parses an `anf train` argument list (options only): values of the right kind.
    fn parse(&self, args: &[String]) -> Result<(), String>;
    /// Checks a whole `anf train` argument list as a launch would (ranges, combinations,
    /// files); the error says what is wrong.
    fn check(&self, args: &[String]) -> Result<(), String>;
}

/// Scaling an experiment down from the command line.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Overrides {
    /// Seeds 0..K instead of the file's (and of every stage's).
    pub seeds: Option<u32>,
    /// Training steps instead of the file's.
    pub steps: Option<u64>,
    /// Only the cells whose grid setting `key` has value `value` (each pair must hold).
    pub only: Vec<(String, String)>,
}

/// An expanded, validated experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The experiment's name.
    pub name: String,
    /// What it reproduces.
    pub description: String,
    /// Seeds per cell.
    pub seeds: u32,
    /// Training steps per run.
    pub steps: u64,
    /// Random-action steps per run.
    pub random_steps: u64,
    /// The report also plots learning curves against wall-clock time.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub report_wall_time: bool,
    /// What was overridden from the command line.
    pub overrides: Overrides,
    /// In the order they run.
    pub stages: Vec<Stage>,
}

/// One stage: runs that may go in parallel; a stage starts when the one before has finished.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// Its name (and folder).
    pub name: String,
    /// Its runs.
    pub runs: Vec<Run>,
}

/// One run of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Run {
    /// `stage/cell,seed=N`: unique, and its folder inside the experiment folder.
    pub id: String,
    /// The grid settings of its cell, in file order.
    pub cell: Vec<(String, String)>,
    /// Its seed.
    pub seed: u32,
    /// What makes it.
    pub work: Work,
}

/// What a run does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Work {
    /// `anf train` with these options (the runner adds `--run-dir`).
    Train {
        /// The task it trains on.
        task: String,
        /// Options, paths relative to the experiment folder where marked by [`Work::Train::paths`].
        args: Vec<String>,
        /// Indices into `args` that are paths inside the experiment folder.
        paths: Vec<usize>,
    },
    /// `anf env histogram` with the final policy of another run, or with random actions.
    Record {
        /// The task.
        task: String,
        /// The run whose `final_policy.bin` acts (or whose task and seed a random policy takes).
        source: String,
        /// Env steps to record.
        steps: u64,
        /// Who acts.
        #[serde(default)]
        policy: RecordPolicy,
    },
}

/// Who acts while a recording stage records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordPolicy {
    /// The source run's final policy, deterministic, on that run's (noisy) observations.
    #[default]
    Final,
    /// Uniform random actions: the untrained agent of the paper's Appendix E.
    Random,
}

/// Options the experiment sets itself; a file may not give them in a grid or fixed section.
const RESERVED: [(&str, &str); 5] = [
    ("run_dir", "the experiment gives every run its folder"),
    ("resume", "the experiment resumes unfinished runs by itself"),
    ("seed", "set `seeds` at the top of the file (seeds 0..seeds)"),
    ("steps", "set `steps` at the top of the file"),
    ("random_steps", "set `random_steps` at the top of the file"),
];

fn scalar(value: &toml::Value) -> Option<Value> {
    match value {
        toml::Value::Boolean(b) => Some(Value::Bool(*b)),
        toml::Value::Integer(i) => Some(Value::Int(*i)),
        toml::Value::Float(f) => Some(Value::Float(*f)),
        toml::Value::String(s) => Some(Value::Text(s.clone())),
        _ => None,
    }
}

/// `--key value` (or `--key` for `true`, nothing for `false`).
fn option_args(key: &str, value: &Value) -> Vec<String> {
    let flag = format!("--{}", key.replace('_', "-"));
    match value {
        Value::Bool(true) => vec![flag],
        Value::Bool(false) => Vec::new(),
        other => vec![flag, other.argument().expect("not a boolean")],
    }
}

/// A name that is safe as a folder name and in shell scripts.
fn safe_name(name: &str) -> bool {
    !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl Plan {
    /// Expands `file` (read from `path`) with `overrides`, checking every setting against
    /// `options` first.
    pub fn new(
        file: &ExperimentFile,
        path: &Path,
        overrides: &Overrides,
        options: &dyn TrainOptions,
    ) -> Result<Plan, FileError> {
        let error = |field: String, value: String, accepted: String| FileError::Field {
            path: path.to_owned(),
            field,
            value,
            accepted,
        };
        let seeds = overrides.seeds.unwrap_or(file.seeds);
        let steps = overrides.steps.unwrap_or(file.steps);
        if seeds == 0 {
            return Err(error("seeds".into(), "0".into(), "at least 1".into()));
        }
        if steps == 0 {
            return Err(error("steps".into(), "0".into(), "at least 1 training step".into()));
        }
        if !safe_name(&file.name) {
            return Err(error("name".into(), file.name.clone(), "letters, digits, '-' and '_' only".into()));
        }
        let known = options.names();
        let stage_files = file.stage_list(path)?;
        let mut stages: Vec<Stage> = Vec::new();
        let mut only_used = vec![false; overrides.only.len()];
        for (index, stage) in stage_files.iter().enumerate() {
            let at = |part: &str| format!("stage[{index}] ({}).{part}", stage.name);
            if !safe_name(&stage.name) {
                return Err(error(at("name"), stage.name.clone(), "letters, digits, '-' and '_' only".into()));
            }
            if stages.iter().any(|s| s.name == stage.name) {
                return Err(error(at("name"), stage.name.clone(), "stage names must be unique".into()));
            }
            let runs = if let Some(source) = &stage.record_from {
                recording_stage(stage, source, &stages)
                    .map_err(|(field, value, accepted)| error(at(&field), value, accepted))?
            } else {
                let histograms = match &stage.noise_histograms_from {
                    None => None,
                    Some(name) => match stages.iter().find(|s| &s.name == name) {
                        Some(s) if s.runs.iter().all(|r| matches!(r.work, Work::Record { .. })) => Some(s),
                        _ => {
                            return Err(error(
                                at("noise_histograms_from"),
                                name.clone(),
                                "the name of an earlier recording stage (one with record_from)".into(),
                            ));
                        }
                    },
                };
                let seeds = overrides.seeds.or(stage.seeds).unwrap_or(file.seeds);
                if seeds == 0 {
                    return Err(error(at("seeds"), "0".into(), "at least 1".into()));
                }
                let ctx = TrainStage { stage, known: &known, options, seeds, steps, random_steps: file.random_steps };
                ctx.runs(&at, histograms, overrides, &mut only_used)
                    .map_err(|(field, value, accepted)| error(field, value, accepted))?
            };
            stages.push(Stage { name: stage.name.clone(), runs });
        }
        if let Some(i) = only_used.iter().position(|used| !used) {
            let (key, value) = &overrides.only[i];
            return Err(error(format!("--only {key}"), value.clone(), only_accepts(&stage_files, key)));
        }
        if stages.iter().all(|s| s.runs.is_empty()) {
            return Err(error("--only".into(), "(every cell filtered out)".into(), "keep at least one cell".into()));
        }
        Ok(Plan {
            name: file.name.clone(),
            description: file.description.clone(),
            seeds,
            steps,
            random_steps: file.random_steps,
            report_wall_time: file.report_wall_time,
            overrides: overrides.clone(),
            stages,
        })
    }

    /// Every run, stage after stage.
    pub fn runs(&self) -> impl Iterator<Item = &Run> {
        self.stages.iter().flat_map(|s| &s.runs)
    }

    /// The run with this id.
    pub fn run(&self, id: &str) -> Option<&Run> {
        self.runs().find(|r| r.id == id)
    }

    /// Checks what a plan read from a file uses as folder and file names: every run id is
    /// `<its stage>/<one name>` and unique, every recording's source is a training run of an
    /// earlier stage, and every path argument names a file inside the experiment folder. A
    /// hand-edited plan must not make a run write outside its experiment.
    pub fn check_names(&self) -> Result<(), String> {
        let mut seen = std::collections::HashSet::new();
        let mut earlier: Vec<&Run> = Vec::new();
        for stage in &self.stages {
            if !safe_name(&stage.name) {
                return Err(format!("stage name {:?} is not letters, digits, '-' and '_'", stage.name));
            }
            for run in &stage.runs {
                let name = run.id.strip_prefix(&stage.name).and_then(|rest| rest.strip_prefix('/'));
                if !name.is_some_and(plain_component) {
                    return Err(format!("run id {:?} is not {}/<a name without '/'>", run.id, stage.name));
                }
                if !seen.insert(run.id.as_str()) {
                    return Err(format!("run id {:?} appears twice", run.id));
                }
                match &run.work {
                    Work::Record { source, .. } => {
                        if !earlier.iter().any(|r| &r.id == source && matches!(r.work, Work::Train { .. })) {
                            return Err(format!(
                                "run {:?} records from {source:?}, not a training run of an earlier stage",
                                run.id
                            ));
                        }
                    }
                    Work::Train { args, paths, .. } => {
                        for &i in paths {
                            let inside = args.get(i).is_some_and(|a| {
                                Path::new(a).components().all(|c| matches!(c, std::path::Component::Normal(_)))
                            });
                            if !inside {
                                return Err(format!(
                                    "run {:?}'s argument {i} is not a path inside the experiment folder",
                                    run.id
                                ));
                            }
                        }
                    }
                }
            }
            earlier.extend(&stage.runs);
        }
        Ok(())
    }
}

/// One normal path component: not empty, `.` or `..`, without `/` or NUL.
fn plain_component(name: &str) -> bool {
    !matches!(name, "" | "." | "..") && !name.contains(['/', '\0'])
}

/// The runs of a recording stage: one per run of `source`.
fn record_runs(
    name: &str,
    source: &Stage,
    steps: u64,
    policy: RecordPolicy,
) -> Result<Vec<Run>, (String, String, String)> {
    source
        .runs
        .iter()
        .map(|run| {
            let Work::Train { task, .. } = &run.work else {
                return Err((
                    "record_from".to_owned(),
                    source.name.clone(),
                    "a training stage (recording needs its runs' final policies)".to_owned(),
                ));
            };
            let suffix = run.id.split_once('/').map_or(run.id.as_str(), |(_, rest)| rest);
            Ok(Run {
                id: format!("{name}/{suffix}"),
                cell: run.cell.clone(),
                seed: run.seed,
                work: Work::Record { task: task.clone(), source: run.id.clone(), steps, policy },
            })
        })
        .collect()
}

/// The runs of a recording stage (`record_from` = `source`): one recording per training run
/// of the source stage, checked to take nothing else.
fn recording_stage(stage: &StageFile, source: &str, earlier: &[Stage]) -> Result<Vec<Run>, (String, String, String)> {
    if !stage.grid.is_empty() || !stage.fixed.is_empty() || stage.noise_histograms_from.is_some() {
        return Err((
            "record_from".into(),
            source.to_owned(),
            "a recording stage takes only record_from and record_steps".into(),
        ));
    }
    let Some(source_stage) = earlier.iter().find(|s| s.name == source) else {
        return Err(("record_from".into(), source.to_owned(), "the name of an earlier stage".into()));
    };
    let record_steps = stage.record_steps.unwrap_or(10_000);
    if record_steps == 0 {
        return Err(("record_steps".into(), "0".into(), "at least 1 env step".into()));
    }
    let policy = match stage.record_policy.as_deref() {
        None | Some("final") => RecordPolicy::Final,
        Some("random") => RecordPolicy::Random,
        Some(other) => {
            return Err((
                "record_policy".into(),
                other.to_owned(),
                "final (the source run's final policy) or random (uniform random actions)".into(),
            ));
        }
    };
    record_runs(&stage.name, source_stage, record_steps, policy)
}

/// What `--only KEY=...` accepts when its value matched no stage's grid.
fn only_accepts(stage_files: &[StageFile], key: &str) -> String {
    let values: Vec<String> = stage_files
        .iter()
        .filter_map(|s| s.grid.get(key))
        .filter_map(|v| v.as_array())
        .flatten()
        .filter_map(scalar)
        .map(|v| v.label())
        .collect();
    if values.is_empty() {
        let keys: Vec<&str> = stage_files.iter().flat_map(|s| s.grid.keys()).map(String::as_str).collect();
        format!("--only takes a grid setting: one of {}", keys.join(", "))
    } else {
        format!("--only {key} takes one of the grid's values: {}", values.join(", "))
    }
}

/// What expanding one training stage needs.
struct TrainStage<'a> {
    stage: &'a StageFile,
    known: &'a [String],
    options: &'a dyn TrainOptions,
    seeds: u32,
    steps: u64,
    random_steps: u64,
}

impl TrainStage<'_> {
    /// Checks one setting's key and value on their own, so an error names the field.
    fn check_setting(&self, field: &str, key: &str, value: &Value) -> Result<(), (String, String, String)> {
        if let Some((_, why)) = RESERVED.iter().find(|(k, _)| *k == key) {
            return Err((field.to_owned(), value.label(), format!("not a grid or fixed setting: {why}")));
        }
        if key == "noise_histograms" && self.stage.noise_histograms_from.is_some() {
            return Err((field.to_owned(), value.label(), "noise_histograms_from gives this stage's files".into()));
        }
        if !self.known.iter().any(|k| k == key) {
            let mut names: Vec<&str> = self.known.iter().map(String::as_str).collect();
            names.retain(|n| !RESERVED.iter().any(|(r, _)| r == n));
            return Err((
                field.to_owned(),
                value.label(),
                format!("not an anf train option; one of: {}", names.join(", ")),
            ));
        }
        self.options.parse(&option_args(key, value)).map_err(|message| {
            let first = message.lines().find(|l| !l.trim().is_empty()).unwrap_or("invalid").trim();
            let first = first.strip_prefix("error: ").unwrap_or(first);
            (field.to_owned(), value.label(), first.to_owned())
        })
    }

    fn runs(
        &self,
        at: &dyn Fn(&str) -> String,
        histograms: Option<&Stage>,
        overrides: &Overrides,
        only_used: &mut [bool],
    ) -> Result<Vec<Run>, (String, String, String)> {
        let axes = self.axes(at)?;
        let fixed = fixed_settings(&self.stage.fixed, at, |field, key, value| self.check_setting(field, key, value))?;
        let cells = cells(&axes, overrides, only_used);
        let mut runs = Vec::new();
        for cell in &cells {
            for seed in 0..self.seeds {
                runs.push(self.run(at, cell, &fixed, seed, histograms)?);
            }
        }
        Ok(runs)
    }

    /// The grid's axes, each checked value by value.
    fn axes(&self, at: &dyn Fn(&str) -> String) -> Result<Vec<Axis>, (String, String, String)> {
        let mut axes = Vec::new();
        for (key, values) in &self.stage.grid {
            let field = at(&format!("grid.{key}"));
            let Some(array) = values.as_array().filter(|a| !a.is_empty()) else {
                return Err((field, values.to_string(), "a non-empty array of values".into()));
            };
            let mut axis = Vec::new();
            for v in array {
                let Some(value) = scalar(v) else {
                    return Err((field, v.to_string(), "numbers, strings or booleans".into()));
                };
                self.check_setting(&field, key, &value)?;
                axis.push(value);
            }
            axes.push((key.clone(), axis));
        }
        Ok(axes)
    }

    /// The run of one cell and seed: its `anf train` arguments, checked as a whole.
    fn run(
        &self,
        at: &dyn Fn(&str) -> String,
        cell: &[(String, Value)],
        fixed: &[(String, Value)],
        seed: u32,
        histograms: Option<&Stage>,
    ) -> Result<Run, (String, String, String)> {
        let mut args: Vec<String> = Vec::new();
        for (key, value) in cell.iter().chain(fixed) {
            args.extend(option_args(key, value));
        }
        args.extend(["--seed".into(), seed.to_string(), "--steps".into(), self.steps.to_string()]);
        args.extend(["--random-steps".into(), self.random_steps.to_string()]);
        let mut paths = Vec::new();
        let task =
            cell.iter().chain(fixed).find(|(k, _)| k == "task").map_or("HalfCheetah-v3".to_owned(), |(_, v)| v.label());
        let label: Vec<String> = cell.iter().map(|(k, v)| format!("{k}={}", v.label().replace('/', "_"))).collect();
        let cell_text = if label.is_empty() { String::new() } else { format!("{},", label.join(",")) };
        if let Some(record) = histograms {
            let matching: Vec<&Run> = record
                .runs
                .iter()
                .filter(|r| r.seed == seed && matches!(&r.work, Work::Record { task: t, .. } if *t == task))
                .collect();
            let [source] = matching[..] else {
                return Err((
                    at("noise_histograms_from"),
                    record.name.clone(),
                    format!(
                        "needs exactly one recording of {task} with seed {seed}, it has {}: give the recorded \
                         stage one run per task and seed",
                        matching.len()
                    ),
                ));
            };
            args.push("--noise-histograms".into());
            paths.push(args.len());
            args.push(format!("{}.json", source.id));
        }
        // The histogram files are made by an earlier stage: check the rest.
        let checked = if paths.is_empty() { &args[..] } else { &args[..args.len() - 2] };
        self.options.check(checked).map_err(|message| {
            let first = message.lines().find(|l| !l.trim().is_empty()).unwrap_or("invalid").trim().to_owned();
            let first = first.strip_prefix("error: ").unwrap_or(&first).to_owned();
            // Name the setting the message is about, if it names one.
            let culprit = cell
                .iter()
                .chain(fixed)
                .find(|(k, _)| first.contains(&format!("--{}", k.replace('_', "-"))) || first.contains(k.as_str()));
            match culprit {
                Some((key, value)) => {
                    let section = if cell.iter().any(|(k, _)| k == key) { "grid" } else { "fixed" };
                    let context = format!("{first} (in the cell {})", label.join(", "));
                    (at(&format!("{section}.{key}")), value.label(), context)
                }
                None => (at("grid"), format!("the cell {}", label.join(", ")), first),
            }
        })?;
        Ok(Run {
            id: format!("{}/{cell_text}seed={seed}", self.stage.name),
            cell: cell.iter().map(|(k, v)| (k.clone(), v.label())).collect(),
            seed,
            work: Work::Train { task, args, paths },
        })
    }
}

/// A stage's cells: the cartesian product of its axes, first axis outermost, filtered by
/// `--only` (marking in `only_used` each filter that matched an axis).
fn cells(axes: &[Axis], overrides: &Overrides, only_used: &mut [bool]) -> Vec<Vec<(String, Value)>> {
    let mut cells: Vec<Vec<(String, Value)>> = vec![Vec::new()];
    for (key, axis) in axes {
        cells = cells
            .into_iter()
            .flat_map(|cell| {
                axis.iter().map(move |v| {
                    let mut c = cell.clone();
                    c.push((key.clone(), v.clone()));
                    c
                })
            })
            .collect();
    }
    for (i, (key, value)) in overrides.only.iter().enumerate() {
        if axes.iter().any(|(k, axis)| k == key && axis.iter().any(|v| &v.label() == value)) {
            only_used[i] = true;
            cells.retain(|cell| cell.iter().any(|(k, v)| k == key && &v.label() == value));
        }
    }
    cells
}

/// A grid axis: a setting's key and its values.
type Axis = (String, Vec<Value>);

type SettingCheck<'a> = dyn Fn(&str, &str, &Value) -> Result<(), (String, String, String)> + 'a;

fn fixed_settings(
    fixed: &Settings,
    at: &dyn Fn(&str) -> String,
    check: impl Fn(&str, &str, &Value) -> Result<(), (String, String, String)>,
) -> Result<Vec<(String, Value)>, (String, String, String)> {
    let check: &SettingCheck<'_> = &check;
    fixed
        .iter()
        .map(|(key, v)| {
            let field = at(&format!("fixed.{key}"));
            let Some(value) = scalar(v) else {
                return Err((field, v.to_string(), "a number, string or boolean (arrays go in the grid)".into()));
            };
            check(&field, key, &value)?;
            Ok((key.clone(), value))
        })
        .collect()
}

/// The folder of `run` inside the experiment folder `dir`.
pub fn run_dir(dir: &Path, run: &Run) -> PathBuf {
    dir.join(&run.id)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ExperimentFile;

    /// A stand-in for `anf train`'s parser: these names, and `noise_fraction` must be below 1.
    struct Options;

    impl TrainOptions for Options {
        fn names(&self) -> Vec<String> {
            ["algorithm", "task", "noise_fraction", "seed", "steps", "random_steps", "eval_every"]
                .map(str::to_owned)
                .to_vec()
        }
        fn parse(&self, args: &[String]) -> Result<(), String> {
            match args {
                [flag, value] if flag == "--noise-fraction" && value.parse::<f64>().is_ok_and(|v| v >= 1.0) => {
                    Err(format!("error: {value} is not below 1\n"))
                }
                _ => Ok(()),
            }
        }
        fn check(&self, _: &[String]) -> Result<(), String> {
            Ok(())
        }
    }

    fn plan(text: &str, overrides: &Overrides) -> Result<Plan, FileError> {
        let path = Path::new("test.toml");
        Plan::new(&ExperimentFile::parse(text, path)?, path, overrides, &Options)
    }

    const GRID: &str = r#"
name = "grid"
seeds = 3
steps = 1000
grid = { algorithm = ["SAC", "ANF-SAC"], noise_fraction = [0.9, 0.98] }
fixed = { task = "Hopper-v3" }
"#;

    #[test]
    fn a_grid_is_every_cell_times_every_seed_with_readable_ids() {
        let plan = plan(GRID, &Overrides::default()).unwrap();
        let ids: Vec<&str> = plan.runs().map(|r| r.id.as_str()).collect();
        assert_eq!(ids.len(), 2 * 2 * 3);
        assert!(ids.contains(&"main/algorithm=ANF-SAC,noise_fraction=0.98,seed=2"), "{ids:?}");
        let Work::Train { args, task, .. } = &plan.run("main/algorithm=SAC,noise_fraction=0.9,seed=1").unwrap().work
        else {
            panic!("a training run")
        };
        assert_eq!(task, "Hopper-v3");
        let text = args.join(" ");
        for part in ["--algorithm SAC", "--noise-fraction 0.9", "--task Hopper-v3", "--seed 1", "--steps 1000"] {
            assert!(text.contains(part), "{part} in {text}");
        }
    }

    #[test]
    fn seeds_steps_and_only_scale_an_experiment_down() {
        let overrides = Overrides { seeds: Some(1), steps: Some(50), only: vec![("algorithm".into(), "SAC".into())] };
        let plan = plan(GRID, &overrides).unwrap();
        let ids: Vec<&str> = plan.runs().map(|r| r.id.as_str()).collect();
        assert_eq!(
            ids,
            ["main/algorithm=SAC,noise_fraction=0.9,seed=0", "main/algorithm=SAC,noise_fraction=0.98,seed=0"]
        );
        assert_eq!(plan.steps, 50);
        let unknown = Overrides { only: vec![("algorithm".into(), "PPO".into())], ..Overrides::default() };
        assert!(super::tests::plan(GRID, &unknown).is_err(), "an --only that matches nothing is refused");
    }

    #[test]
    fn a_bad_file_names_the_field_the_value_and_what_is_accepted() {
        let cases = [
            (GRID.replace("noise_fraction = [0.9, 0.98]", "noise_fraction = [0.9, 1.5]"), "grid.noise_fraction", "1.5"),
            (GRID.replace("task = \"Hopper-v3\"", "tsk = \"Hopper-v3\""), "fixed.tsk", "not an anf train option"),
            (GRID.replace("task = \"Hopper-v3\"", "seed = 4"), "fixed.seed", "set `seeds` at the top"),
            (GRID.replace("seeds = 3", "seeds = 0"), "seeds", "at least 1"),
        ];
        for (text, field, expected) in cases {
            let err = plan(&text, &Overrides::default()).unwrap_err().to_string();
            assert!(err.contains(field) && err.contains(expected), "{field}: {err}");
        }
    }

    const RECORDINGS: &str = r#"
name = "recordings"
seeds = 2
steps = 1000
[[stage]]
name = "train"
grid = { task = ["Hopper-v3", "Walker2d-v3"] }
[[stage]]
name = "trained"
record_from = "train"
[[stage]]
name = "random"
record_from = "train"
record_steps = 500
record_policy = "random"
"#;

    #[test]
    fn recording_stages_record_each_training_run_with_its_policy_or_random_actions() {
        let plan = plan(RECORDINGS, &Overrides::default()).unwrap();
        let work = |id: &str| plan.run(id).unwrap_or_else(|| panic!("{id}")).work.clone();
        let trained = work("trained/task=Walker2d-v3,seed=1");
        let random = work("random/task=Walker2d-v3,seed=1");
        let source = "train/task=Walker2d-v3,seed=1".to_owned();
        let task = "Walker2d-v3".to_owned();
        assert_eq!(
            trained,
            Work::Record { task: task.clone(), source: source.clone(), steps: 10_000, policy: RecordPolicy::Final }
        );
        assert_eq!(random, Work::Record { task, source, steps: 500, policy: RecordPolicy::Random });
        assert_eq!(plan.runs().count(), 3 * 2 * 2);
        let bad = RECORDINGS.replace("record_policy = \"random\"", "record_policy = \"untrained\"");
        let err = super::tests::plan(&bad, &Overrides::default()).unwrap_err().to_string();
        assert!(err.contains("record_policy") && err.contains("untrained") && err.contains("random"), "{err}");
    }
}
