//! The experiment file: TOML, a grid of training runs (or several stages of them) and a budget.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One value of a grid or fixed setting: what a TOML value can be.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Value {
    /// `true` passes the flag, `false` leaves it out.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A number.
    Float(f64),
    /// A string (task and algorithm names, paths, modes).
    Text(String),
}

impl Value {
    /// The value as a command-line argument (`None` for a boolean, which is a bare flag).
    pub fn argument(&self) -> Option<String> {
        match self {
            Value::Bool(_) => None,
            Value::Int(i) => Some(i.to_string()),
            Value::Float(f) => Some(f.to_string()),
            Value::Text(s) => Some(s.clone()),
        }
    }

    /// The value as written in run names, reports and `--only`.
    pub fn label(&self) -> String {
        match self {
            Value::Bool(b) => b.to_string(),
            other => other.argument().unwrap_or_default(),
        }
    }
}

/// Settings by name, in the order the file gives them.
pub type Settings = toml::Table;

/// A stage as written in the file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StageFile {
    /// Unique within the experiment; names the stage's folder.
    pub name: String,
    /// Every combination of these `anf train` options is a cell (one run per seed).
    #[serde(default)]
    pub grid: Settings,
    /// `anf train` options every run of the stage gets.
    #[serde(default)]
    pub fixed: Settings,
    /// A recording stage: records feature histograms with the final policy of every run of
    /// this (earlier) stage, acting deterministically (the paper's imitated noise).
    pub record_from: Option<String>,
    /// Env steps a recording stage records (the paper: 10,000).
    pub record_steps: Option<u64>,
    /// Who acts in a recording stage: `final` (the source run's final policy, the default) or
    /// `random` (uniform random actions, the untrained agent of the paper's Appendix E).
    pub record_policy: Option<String>,
    /// A training stage whose runs use, as imitated noise, the histograms the named
    /// recording stage made from the run of the same task and seed.
    pub noise_histograms_from: Option<String>,
    /// Seeds 0..seeds for this stage instead of the experiment's.
    pub seeds: Option<u32>,
}

/// An experiment file (see `experiments/` for the paper's).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// The experiment's name (its folder's, by default).
    pub name: String,
    /// What it reproduces, for `anf experiment list` and the report.
    #[serde(default)]
    pub description: String,
    /// Seeds 0..seeds for every cell (the paper: 5).
    pub seeds: u32,
    /// Training steps after the random phase (the paper: 1,000,000).
    pub steps: u64,
    /// Env steps with random actions first (the paper: 25,000).
    #[serde(default = "default_random_steps")]
    pub random_steps: u64,
    /// The report also plots the learning curves against the learner's wall-clock time
    /// (`anf report --wall-time`): for experiments whose runs differ in speed.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub report_wall_time: bool,
    /// A single stage: its grid.
    pub grid: Option<Settings>,
    /// A single stage: its fixed options.
    pub fixed: Option<Settings>,
    /// Several stages, run in order.
    #[serde(default, rename = "stage")]
    pub stages: Vec<StageFile>,
}

fn default_random_steps() -> u64 {
    25_000
}

/// An experiment file could not be read or is not well formed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FileError {
    /// The file could not be read.
    #[error("cannot read experiment file {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's message.
        message: String,
    },
    /// The file is not valid TOML of an experiment.
    #[error("experiment file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the field and line).
        message: String,
    },
    /// A field has a value that cannot work.
    #[error("experiment file {path}: {field} = {value}: {accepted}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `stage[2].grid.noise_fraction`.
        field: String,
        /// Its value as written.
        value: String,
        /// What is accepted instead.
        accepted: String,
    },
}

impl ExperimentFile {
    /// Reads and parses `path` (the structure only; [`crate::Plan::new`] checks the values).
    pub fn load(path: &Path) -> Result<ExperimentFile, FileError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| FileError::Io { path: path.to_owned(), message: e.to_string() })?;
        ExperimentFile::parse(&text, path)
    }

    /// Parses the text of an experiment file; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<ExperimentFile, FileError> {
        toml::from_str(text).map_err(|e| FileError::Parse { path: path.to_owned(), message: e.to_string() })
    }

    /// The stages, the single-stage form as one stage named "main".
    pub fn stage_list(&self, path: &Path) -> Result<Vec<StageFile>, FileError> {
        let field = |field: &str, value: &str, accepted: &str| FileError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            value: value.to_owned(),
            accepted: accepted.to_owned(),
        };
        let single = self.grid.is_some() || self.fixed.is_some();
        match (single, self.stages.is_empty()) {
            (true, false) => Err(field(
                "grid",
                "(given with [[stage]])",
                "give either a top-level [grid] / [fixed] or [[stage]] sections, not both",
            )),
            (false, true) => Err(field("grid", "(missing)", "give a [grid] (and [fixed]) or [[stage]] sections")),
            (true, true) => Ok(vec![StageFile {
                name: "main".to_owned(),
                grid: self.grid.clone().unwrap_or_default(),
                fixed: self.fixed.clone().unwrap_or_default(),
                record_from: None,
                record_steps: None,
                record_policy: None,
                noise_histograms_from: None,
                seeds: None,
            }]),
            (false, false) => Ok(self.stages.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn toml_values() -> impl Strategy<Value = toml::Value> {
        prop_oneof![
            any::<bool>().prop_map(toml::Value::from),
            any::<i64>().prop_map(toml::Value::from),
            prop_oneof![-1e6f64..1e6, Just(0.5), Just(-0.0)].prop_map(toml::Value::from),
            "[A-Za-z0-9 ._/-]{0,12}".prop_map(toml::Value::from),
        ]
    }

    fn settings(grid: bool) -> impl Strategy<Value = Settings> {
        let value = if grid {
            prop::collection::vec(toml_values(), 1..4).prop_map(toml::Value::from).boxed()
        } else {
            toml_values().boxed()
        };
        prop::collection::vec(("[a-z_]{1,10}", value), 0..4).prop_map(|pairs| pairs.into_iter().collect())
    }

    fn stages() -> impl Strategy<Value = StageFile> {
        let name = "[a-z_]{1,8}";
        (name, settings(true), settings(false), prop::option::of(name), prop::option::of(any::<u64>()), any::<bool>())
            .prop_map(|(name, grid, fixed, from, record_steps, recording)| StageFile {
                name,
                grid,
                fixed,
                record_from: from.clone().filter(|_| recording),
                record_steps,
                record_policy: None,
                noise_histograms_from: from.filter(|_| !recording),
                seeds: None,
            })
    }

    /// Experiment files in both forms: a single top-level grid, or stages.
    fn files() -> impl Strategy<Value = ExperimentFile> {
        let single = (settings(true), settings(false)).prop_map(|(g, f)| (Some(g), Some(f), Vec::new()));
        let staged = prop::collection::vec(stages(), 1..4).prop_map(|stages| (None, None, stages));
        ("[a-z_]{1,12}", ".{0,24}", any::<(u32, u64, u64, bool)>(), prop_oneof![single, staged]).prop_map(
            |(name, description, (seeds, steps, random_steps, report_wall_time), (grid, fixed, stages))| {
                ExperimentFile { name, description, seeds, steps, random_steps, report_wall_time, grid, fixed, stages }
            },
        )
    }

    /// `ExperimentFile` has no `PartialEq` (it holds floats from TOML): compare what it says.
    fn same(a: &ExperimentFile, b: &ExperimentFile) -> bool {
        format!("{a:?}") == format!("{b:?}")
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn written_files_parse_to_what_they_say(file in files()) {
            let text = toml::to_string(&file).unwrap();
            let parsed = ExperimentFile::parse(&text, Path::new("x.toml")).unwrap();
            prop_assert!(same(&parsed, &file), "{text}");
        }

        #[test]
        fn random_text_is_refused_naming_the_file(text in ".{0,200}") {
            match ExperimentFile::parse(&text, Path::new("random.toml")) {
                Err(FileError::Parse { path, .. }) => prop_assert_eq!(path, Path::new("random.toml")),
                other => prop_assert!(false, "{other:?}"),
            }
        }

        /// A file with characters deleted, replaced or inserted parses (to a file whose written
        /// form parses back to itself) or is refused as a parse error.
        #[test]
        fn a_changed_file_parses_or_is_refused(
            file in files(),
            edits in prop::collection::vec((any::<prop::sample::Index>(), prop::option::of(prop::char::any()), any::<bool>()), 1..4),
        ) {
            let text = crate::edit_chars(&toml::to_string(&file).unwrap(), &edits);
            match ExperimentFile::parse(&text, Path::new("x.toml")) {
                Ok(changed) => {
                    // The writer puts tables after plain values, so an edit that made a dotted
                    // key reorders the settings: compare what the two files write.
                    let written = toml::to_string(&changed).unwrap();
                    let again = ExperimentFile::parse(&written, Path::new("x.toml")).unwrap();
                    prop_assert_eq!(toml::to_string(&again).unwrap(), written);
                }
                Err(FileError::Parse { .. }) => {}
                Err(e) => prop_assert!(false, "{e}"),
            }
        }
    }

    /// Settings hold any TOML value: nesting is bounded by the parser's depth limit, not by
    /// the stack.
    #[test]
    fn deeply_nested_values_are_refused_by_the_parser() {
        let nested = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        let dotted = vec!["a"; 100_000].join(".");
        for setting in [format!("a = {nested}"), format!("{dotted} = 1")] {
            let text = format!("name = \"x\"\nseeds = 1\nsteps = 1\n[grid]\n{setting}\n");
            let error = ExperimentFile::parse(&text, Path::new("deep.toml")).unwrap_err();
            assert!(matches!(&error, FileError::Parse { message, .. } if message.contains("recursion")), "{error}");
        }
    }
}
