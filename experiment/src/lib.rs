//! The paper's experiments as files (`experiments/*.toml`): a grid of `anf train` runs (or
//! several stages of them, e.g. train, record histograms, train with imitated noise) and a
//! budget, expanded into runs, each with its own folder inside the experiment's folder.
//!
//! It runs them `jobs` at a time on this machine or as Slurm job arrays, and tells where each
//! stands from its files alone, so an interrupted experiment resumes where it stopped. It does
//! not train (each run is an `anf train` process) and does not report (see `report`).
//!
//! An experiment folder holds `plan.json` (the expanded runs), `experiment.toml` (the file
//! it came from), one folder per training run (`<stage>/<cell>,seed=<s>/`), one `.json` per
//! recording, `logs/` (each run's output) and, with Slurm, `slurm/`.

mod exec;
mod file;
mod plan;
mod slurm;
mod status;

pub use exec::{RunError, Runner, Started, Tick, end_with_parent};
pub use file::{ExperimentFile, FileError, Settings, StageFile, Value};
pub use plan::{Overrides, Plan, RecordPolicy, Run, Stage, TrainOptions, Work, run_dir};
pub use slurm::{SlurmError, SlurmOptions, array_script, check_time, shell_quote, submit};
pub use status::{RunState, last_env_step, run_state, train_state};

use std::path::Path;

/// `plan.json` could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum PlanFileError {
    /// A file operation failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What failed.
        message: String,
    },
    /// The file is not an experiment plan.
    #[error(
        "{path} is not an experiment plan ({message}); `anf experiment run` writes it again from the experiment file"
    )]
    Parse {
        /// The file.
        path: std::path::PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The folder holds another experiment's plan.
    #[error(
        "{path} holds another plan (experiment {found}, or runs that differ from this one's): choose another --out folder, or run the experiment it holds"
    )]
    Other {
        /// The plan file.
        path: std::path::PathBuf,
        /// The name in it.
        found: String,
    },
}

/// Writes `plan` (and the experiment file's text) into experiment folder `dir`. A folder that
/// already holds a plan takes this one only if every run it had is unchanged in this one (so
/// more seeds or cells extend an experiment, and nothing it holds is reinterpreted).
pub fn save_plan(dir: &Path, plan: &Plan, file_text: &str) -> Result<(), PlanFileError> {
    let path = dir.join("plan.json");
    let io = |path: &Path, e: std::io::Error| PlanFileError::Io { path: path.to_owned(), message: e.to_string() };
    if let Ok(old) = load_plan(dir) {
        let kept = old.runs().all(|r| plan.run(&r.id) == Some(r));
        if old.name != plan.name || !kept {
            return Err(PlanFileError::Other { path, found: old.name });
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let text = serde_json::to_string_pretty(plan).expect("plans serialise") + "\n";
    let partial = dir.join("plan.json.partial");
    std::fs::write(&partial, text).map_err(|e| io(&partial, e))?;
    std::fs::rename(&partial, &path).map_err(|e| io(&path, e))?;
    std::fs::write(dir.join("experiment.toml"), file_text).map_err(|e| io(&dir.join("experiment.toml"), e))
}

/// Reads the plan of experiment folder `dir`.
pub fn load_plan(dir: &Path) -> Result<Plan, PlanFileError> {
    let path = dir.join("plan.json");
    // Bytes, not text: a file that is not UTF-8 is no plan, rather than unreadable.
    let bytes = std::fs::read(&path).map_err(|e| PlanFileError::Io { path: path.clone(), message: e.to_string() })?;
    let plan: Plan = serde_json::from_slice(&bytes)
        .map_err(|e| PlanFileError::Parse { path: path.clone(), message: e.to_string() })?;
    plan.check_names().map_err(|message| PlanFileError::Parse { path, message })?;
    Ok(plan)
}

/// `text` with each edit applied in turn at its position: a character inserted (`true`) or
/// replaced (`false`), or deleted (`None`). For property tests of the file decoders.
#[cfg(test)]
fn edit_chars(text: &str, edits: &[(proptest::sample::Index, Option<char>, bool)]) -> String {
    let mut text: Vec<char> = text.chars().collect();
    for (at, new, insert) in edits {
        let at = at.index(text.len());
        match (new, insert) {
            (Some(c), true) => text.insert(at, *c),
            (Some(c), false) => text[at] = *c,
            (None, _) => drop(text.remove(at)),
        }
    }
    text.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn runs() -> impl Strategy<Value = Run> {
        let train = (prop::collection::vec("[a-z0-9=.-]{1,8}", 0..6), prop::collection::vec(0usize..6, 0..2))
            .prop_map(|(args, paths)| Work::Train { task: "Hopper-v3".to_owned(), args, paths });
        let policy = prop_oneof![Just(RecordPolicy::Final), Just(RecordPolicy::Random)];
        let record = ("[a-z/=,0-9]{1,16}", any::<u64>(), policy).prop_map(|(source, steps, policy)| Work::Record {
            task: "Hopper-v3".to_owned(),
            source,
            steps,
            policy,
        });
        let cell = prop::collection::vec(("[a-z_]{1,8}", "[A-Za-z0-9.-]{1,8}"), 0..3);
        ("[a-z/=,0-9]{1,24}", cell, any::<u32>(), prop_oneof![train, record]).prop_map(|(id, cell, seed, work)| Run {
            id,
            cell,
            seed,
            work,
        })
    }

    /// `plan` with the names [`Plan::check_names`] asks for: ids made `<stage>/<n>,<id>`,
    /// recordings of an earlier training run (or training runs, without one), path arguments
    /// made file names.
    fn with_valid_names(mut plan: Plan) -> Plan {
        let mut trained: Vec<String> = Vec::new();
        let mut n = 0;
        for stage in &mut plan.stages {
            for run in &mut stage.runs {
                run.id = format!("{}/{n},{}", stage.name, run.id.replace('/', "_"));
                n += 1;
                match &mut run.work {
                    Work::Record { source, .. } => match trained.get(n % trained.len().max(1)) {
                        Some(id) => source.clone_from(id),
                        None => run.work = Work::Train { task: "Hopper-v3".to_owned(), args: vec![], paths: vec![] },
                    },
                    Work::Train { args, paths, .. } => {
                        paths.retain(|i| *i < args.len());
                        for &i in paths.iter() {
                            args[i] = format!("{}.json", args[i].replace('.', "_"));
                        }
                    }
                }
            }
            trained.extend(stage.runs.iter().filter(|r| matches!(r.work, Work::Train { .. })).map(|r| r.id.clone()));
        }
        plan
    }

    fn plans() -> impl Strategy<Value = Plan> {
        let stage = ("[a-z_]{1,8}", prop::collection::vec(runs(), 0..4)).prop_map(|(name, runs)| Stage { name, runs });
        let overrides = (prop::option::of(any::<u32>()), prop::option::of(any::<u64>()))
            .prop_map(|(seeds, steps)| Overrides { seeds, steps, only: vec![("algorithm".into(), "SAC".into())] });
        ("[a-z_]{1,8}", ".{0,16}", any::<(u32, u64, u64)>(), overrides, prop::collection::vec(stage, 0..3)).prop_map(
            |(name, description, (seeds, steps, random_steps), overrides, stages)| {
                with_valid_names(Plan {
                    name,
                    description,
                    seeds,
                    steps,
                    random_steps,
                    report_wall_time: false,
                    overrides,
                    stages,
                })
            },
        )
    }

    fn load_bytes(bytes: &[u8]) -> Result<Plan, PlanFileError> {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("plan.json"), bytes).unwrap();
        load_plan(dir.path())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn saved_plans_load_equal(plan in plans()) {
            let dir = tempfile::tempdir().unwrap();
            save_plan(dir.path(), &plan, "name = \"x\"\n").unwrap();
            prop_assert_eq!(load_plan(dir.path()).unwrap(), plan);
        }

        #[test]
        fn random_bytes_are_not_a_plan(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            let error = load_bytes(&bytes).unwrap_err();
            prop_assert!(matches!(error, PlanFileError::Parse { .. }), "{error}");
        }

        /// A saved plan with characters deleted, replaced or inserted is a plan (one that
        /// saves back to itself) or is refused as no plan.
        #[test]
        fn a_changed_plan_loads_or_is_refused_as_no_plan(
            plan in plans(),
            edits in prop::collection::vec((any::<prop::sample::Index>(), prop::option::of(prop::char::any()), any::<bool>()), 1..4),
        ) {
            let text = crate::edit_chars(&serde_json::to_string_pretty(&plan).unwrap(), &edits);
            match load_bytes(text.as_bytes()) {
                Ok(changed) => prop_assert_eq!(load_bytes(serde_json::to_string(&changed).unwrap().as_bytes()).unwrap(), changed),
                Err(PlanFileError::Parse { .. }) => {}
                Err(e) => prop_assert!(false, "{e}"),
            }
        }
    }

    /// `Work` is internally tagged, so serde buffers whatever a run's `work` holds: nesting is
    /// bounded by the parser's recursion limit, not by the stack.
    #[test]
    fn deeply_nested_values_are_refused_by_the_parser() {
        let nested = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        let text = format!(
            r#"{{"name":"x","description":"","seeds":1,"steps":1,"random_steps":0,"overrides":{{"seeds":null,"steps":null,"only":[]}},"stages":[{{"name":"main","runs":[{{"id":"a","cell":[],"seed":0,"work":{{"deep":{nested},"kind":"train"}}}}]}}]}}"#
        );
        let error = load_bytes(text.as_bytes()).unwrap_err();
        assert!(
            matches!(&error, PlanFileError::Parse { message, .. } if message.contains("recursion limit exceeded")),
            "{error}"
        );
    }
}
