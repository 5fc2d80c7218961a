//! Which program runs a run's actors, by the kind of its env: `anf-actor` for anf's MuJoCo
//! tasks, `PYTHON -m anf.actor` for a gymnasium env of one's own. Both take the same arguments
//! (`actor::cli`), so `anf train` and `anf agent` start, restart and stop either alike. A new
//! kind of actor is one arm of [`actor_program`].

use anyhow::{Context, bail};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;
use taskspec::EnvConfig;

/// The variable that names the Python interpreter of envs of one's own when `--python` is not
/// given.
pub const PYTHON_ENV: &str = "ANF_PYTHON";

/// A program and the arguments it takes before those of the process it runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Program {
    /// The executable.
    pub path: PathBuf,
    /// Its first arguments (`-m anf.actor` for Python).
    pub leading: Vec<OsString>,
}

impl Program {
    /// A binary run as it is.
    pub fn binary(path: PathBuf) -> Program {
        Program { path, leading: Vec::new() }
    }

    /// The command, with its leading arguments.
    pub fn command(&self) -> Command {
        let mut command = Command::new(&self.path);
        command.args(&self.leading);
        command
    }

    /// How it reads in messages: `/usr/bin/python3 -m anf.actor`.
    pub fn describe(&self) -> String {
        let mut text = self.path.display().to_string();
        for arg in &self.leading {
            text.push(' ');
            text.push_str(&arg.to_string_lossy());
        }
        text
    }
}

/// The Python interpreter for envs of one's own: `--python`, else `$ANF_PYTHON`, else the one
/// the run's last launch used (`recorded`, for a resume), else `python3` on the PATH (a virtual
/// environment's, when it is active).
pub fn python_interpreter(given: Option<&Path>, recorded: Option<&Path>) -> PathBuf {
    given
        .map(Path::to_owned)
        .or_else(|| std::env::var_os(PYTHON_ENV).map(PathBuf::from))
        .or_else(|| recorded.map(Path::to_owned))
        .unwrap_or_else(|| "python3".into())
}

/// The actor program of a run on `env`: `anf_actor` (anf-actor, checked by the caller) for
/// one of anf's tasks, `python -m anf.actor` for an env of one's own.
pub fn actor_program(
    env: &EnvConfig,
    anf_actor: impl FnOnce() -> anyhow::Result<PathBuf>,
    given_actor_bin: bool,
    python: &Path,
) -> anyhow::Result<Program> {
    match env {
        EnvConfig::Task(_) => Ok(Program::binary(anf_actor()?)),
        EnvConfig::Python { python: own } => {
            if given_actor_bin {
                bail!(
                    "--actor-bin runs anf's tasks; the actors of {} ({}) are {} -m anf.actor (choose the interpreter with --python)",
                    own.name,
                    own.entry,
                    python.display()
                );
            }
            Ok(Program { path: python.to_owned(), leading: vec!["-m".into(), "anf.actor".into()] })
        }
    }
}

/// Checks that a Python actor program can run anf's actor end (the interpreter exists and
/// has the anf package), so that a resumed run fails here rather than in a restart loop.
pub fn check_python_actor(program: &Program) -> anyhow::Result<()> {
    let output = Command::new(&program.path)
        .args(["-c", "import anf.actor"])
        .stdin(std::process::Stdio::null())
        .output()
        .with_context(|| format!("cannot run {}: give --python PATH (or {PYTHON_ENV})", program.path.display()))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no output");
        bail!(
            "{} cannot import anf's actor ({last}): install the anf package for it, or give --python PATH (or {PYTHON_ENV})",
            program.path.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use taskspec::{PythonEnv, TaskConfig, TaskName};

    fn own() -> EnvConfig {
        EnvConfig::Python {
            python: PythonEnv {
                entry: "gym:Pendulum-v1".into(),
                kwargs: serde_json::Map::new(),
                name: "Pendulum-v1".into(),
                obs_dim: 3,
                action_low: vec![-2.0],
                action_high: vec![2.0],
                max_episode_steps: 200,
            },
        }
    }

    #[test]
    fn tasks_run_anf_actor_and_envs_of_ones_own_python_dash_m_anf_actor() {
        let python = Path::new("/opt/venv/bin/python");
        let task = EnvConfig::Task(TaskConfig::new(TaskName::Hopper));
        let program = actor_program(&task, || Ok("/x/anf-actor".into()), false, python).unwrap();
        assert_eq!(program, Program::binary("/x/anf-actor".into()));
        let program = actor_program(&own(), || bail!("not looked up"), false, python).unwrap();
        assert_eq!(program.describe(), "/opt/venv/bin/python -m anf.actor");
        let err = actor_program(&own(), || bail!("not looked up"), true, python).unwrap_err().to_string();
        assert!(err.contains("--actor-bin runs anf's tasks") && err.contains("--python"), "{err}");
    }
}
