//! Evaluation points as policy files in the run folder
//! (`policies/policy-<train_step>.bin`): the learner process writes one at every point, the
//! evaluation actor reads them in order, and they stay as the run's record. Files rather than a
//! channel, whatever the actors' transport: the evaluation actor runs on the learner's host, a
//! restarted one finds every point it missed, and the learner may have exited when the last
//! points are evaluated.

use crate::{EvaluationSink, TransportError};
use protocol::ParamsSnapshot;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The policy files of one run.
pub struct PolicyFiles {
    dir: PathBuf,
}

impl PolicyFiles {
    /// The learner's side: the policy files of the run in `run_dir` (the folder is created).
    pub fn create(run_dir: &Path) -> Result<PolicyFiles, TransportError> {
        let dir = params::policies_dir(run_dir);
        std::fs::create_dir_all(&dir).map_err(|source| params::PolicyFileError::Io { path: dir.clone(), source })?;
        Ok(PolicyFiles { dir })
    }

    /// The evaluation actor's side: the policy files of the run in `run_dir`, as far as they
    /// exist.
    pub fn open(run_dir: &Path) -> PolicyFiles {
        PolicyFiles { dir: params::policies_dir(run_dir) }
    }

    /// The policy of evaluation point `train_step`, once its file is there.
    pub fn at(&self, train_step: u64) -> Result<Option<Arc<ParamsSnapshot>>, TransportError> {
        let path = params::policy_path(&self.dir, train_step);
        // Policy files are renamed into place whole, so one that exists is complete.
        if !path.exists() {
            return Ok(None);
        }
        Ok(Some(Arc::new(params::load_policy(&path)?)))
    }
}

impl EvaluationSink for PolicyFiles {
    fn evaluation_point(&mut self, train_step: u64, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        Ok(params::save_policy(params, &params::policy_path(&self.dir, train_step))?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EvaluationSink;

    #[test]
    fn a_point_is_read_back_once_its_file_is_there() {
        let dir = tempfile::tempdir().unwrap();
        let mut learner = PolicyFiles::create(dir.path()).unwrap();
        let reader = PolicyFiles::open(dir.path());
        assert!(reader.at(5000).unwrap().is_none());
        let snapshot = Arc::new(protocol::testing::anf_policy(20, 8, 3, protocol::Head::TanhGaussian, 9));
        learner.evaluation_point(5000, &snapshot).unwrap();
        assert_eq!(*reader.at(5000).unwrap().unwrap(), *snapshot);
        assert!(reader.at(0).unwrap().is_none(), "another point");
    }
}
