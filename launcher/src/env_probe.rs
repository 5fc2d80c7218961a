//! The spec of an env of one's own, read once before a run starts: the launcher runs the
//! package's probe (`PYTHON -m anf.envspec ENTRY --kwargs JSON`), which makes the env and reads
//! its spaces, and keeps the answer in `config.json`. A module that does not import, a
//! callable that raises, kwargs that are not a JSON object and spaces anf cannot take all end
//! here, as one line, before any process of the run starts.

use anyhow::{Context, bail};
use std::path::Path;
use taskspec::PythonEnv;

/// The answer of `python -m anf.envspec` (`anf.envspec.EnvSpec`, or an error).
#[derive(Debug, serde::Deserialize)]
#[serde(untagged)]
enum Answer {
    Spec { name: String, obs_dim: usize, action_low: Vec<f64>, action_high: Vec<f64>, max_episode_steps: Option<u32> },
    Error { error: String },
}

/// The keyword arguments of `--env-kwargs`: a JSON object.
pub fn parse_kwargs(text: &str) -> anyhow::Result<serde_json::Map<String, serde_json::Value>> {
    match serde_json::from_str::<serde_json::Value>(text) {
        Ok(serde_json::Value::Object(map)) => Ok(map),
        Ok(other) => bail!("--env-kwargs must be a JSON object of keyword arguments, got {other}"),
        Err(e) => bail!("--env-kwargs is not JSON ({e}): {text:?}"),
    }
}

/// Makes the env `entry` names once with `python` and returns its checked spec, with the run's
/// time limit: `max_episode_steps` if given, else the env's own.
pub fn probe(
    python: &Path,
    entry: &str,
    kwargs: serde_json::Map<String, serde_json::Value>,
    max_episode_steps: Option<u32>,
) -> anyhow::Result<PythonEnv> {
    PythonEnv::check_entry(entry)?;
    let kwargs_text = serde_json::Value::Object(kwargs.clone()).to_string();
    let output = std::process::Command::new(python)
        .args(["-m", "anf.envspec", entry, "--kwargs", &kwargs_text])
        .stdin(std::process::Stdio::null())
        .output()
        .with_context(|| {
            format!("cannot run {} to read the env's spec: give --python PATH (or ANF_PYTHON) of an interpreter with the anf package", python.display())
        })?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let answer = stdout.lines().rev().find_map(|line| serde_json::from_str::<Answer>(line).ok());
    let spec = match answer {
        Some(Answer::Spec { name, obs_dim, action_low, action_high, max_episode_steps: own }) => PythonEnv {
            entry: entry.to_owned(),
            kwargs,
            name,
            obs_dim,
            action_low,
            action_high,
            max_episode_steps: max_episode_steps.or(own).unwrap_or(0),
        },
        Some(Answer::Error { error }) => bail!("{error}"),
        None => {
            let stderr = String::from_utf8_lossy(&output.stderr);
            let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no output");
            bail!(
                "{} -m anf.envspec {entry} gave no spec ({}): {last}; is the anf package installed for that interpreter (--python)?",
                python.display(),
                output.status
            );
        }
    };
    spec.validate()?;
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kwargs_must_be_a_json_object() {
        assert_eq!(parse_kwargs(r#"{"g": 9.81}"#).unwrap()["g"], 9.81);
        let err = parse_kwargs("[1, 2]").unwrap_err().to_string();
        assert!(err.contains("must be a JSON object"), "{err}");
        let err = parse_kwargs("{g: 1}").unwrap_err().to_string();
        assert!(err.contains("is not JSON"), "{err}");
    }

    #[test]
    fn an_interpreter_that_is_not_there_is_named() {
        let err = probe(Path::new("/nonexistent/python"), "gym:Pendulum-v1", serde_json::Map::new(), None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/python") && err.contains("--python"), "{err}");
        let err = probe(Path::new("/nonexistent/python"), "Pendulum-v1", serde_json::Map::new(), None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("python:MODULE:CALLABLE or gym:ID"), "{err}");
    }
}
