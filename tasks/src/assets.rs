//! Where Gym's MJCF model files live, and checking they are the pinned ones.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// `assets.sha256` at the repository root: the SHA-256 of every model file,
/// shared with `scripts/setup.sh`.
const PINNED: &str = include_str!("../../assets.sha256");

/// Environment variable that overrides the assets folder.
pub const ASSETS_ENV: &str = "ANF_ASSETS";

const SETUP: &str = "run `bash scripts/setup.sh` to fetch them (or pass --assets DIR / set ANF_ASSETS)";

/// A model file is missing or not the pinned one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AssetError {
    /// The file does not exist.
    #[error("Gym model file {path} is missing: {SETUP}")]
    Missing {
        /// The expected file.
        path: PathBuf,
    },
    /// The file exists but differs from the pinned release.
    #[error("Gym model file {path} has SHA-256 {found}, expected {expected} (gymnasium 1.4.0): {SETUP}")]
    Checksum {
        /// The file.
        path: PathBuf,
        /// Its SHA-256.
        found: String,
        /// The pinned SHA-256.
        expected: String,
    },
    /// The file could not be read.
    #[error("Gym model file {path} cannot be read: {message}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The operating system's message.
        message: String,
    },
}

/// The folder holding `half_cheetah.xml`, `hopper.xml`, `walker2d.xml` and
/// `humanoid.xml`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Assets {
    dir: PathBuf,
}

impl Assets {
    /// `explicit` if given, else `$ANF_ASSETS`, else the repository's
    /// `assets/` folder (where `scripts/setup.sh` puts them).
    pub fn locate(explicit: Option<&Path>) -> Assets {
        let dir = match (explicit, std::env::var_os(ASSETS_ENV)) {
            (Some(dir), _) => dir.to_owned(),
            (None, Some(dir)) => PathBuf::from(dir),
            (None, None) => Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("assets"),
        };
        // Absolute, so that the processes a launcher starts (and their messages) name the same
        // folder from any working directory; a path the OS cannot make absolute stays as given.
        let dir = std::path::absolute(&dir).unwrap_or(dir);
        Assets { dir }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Path of a model file after checking it exists and matches its pin.
    pub fn verified(&self, file: &str) -> Result<PathBuf, AssetError> {
        let path = self.dir.join(file);
        if !path.exists() {
            return Err(AssetError::Missing { path });
        }
        let bytes =
            std::fs::read(&path).map_err(|e| AssetError::Unreadable { path: path.clone(), message: e.to_string() })?;
        let found: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
        let expected = pinned_sha256(file).expect("every task's model file is pinned in assets.sha256");
        if found != expected {
            return Err(AssetError::Checksum { path, found, expected: expected.to_owned() });
        }
        Ok(path)
    }
}

fn pinned_sha256(file: &str) -> Option<&'static str> {
    PINNED.lines().find_map(|line| {
        let (hash, name) = line.split_once("  ")?;
        (name.trim() == file).then_some(hash.trim())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_relative_assets_folder_is_made_absolute_against_the_working_directory() {
        let assets = Assets::locate(Some(Path::new("some/assets")));
        assert_eq!(assets.dir(), std::env::current_dir().unwrap().join("some/assets"));
        let given = Path::new("/srv/anf/assets");
        assert_eq!(Assets::locate(Some(given)).dir(), given);
    }

    #[test]
    fn every_model_file_is_pinned() {
        for file in ["half_cheetah.xml", "hopper.xml", "walker2d.xml", "humanoid.xml"] {
            assert_eq!(pinned_sha256(file).map(str::len), Some(64), "{file}");
        }
    }

    #[test]
    fn missing_and_altered_files_name_the_setup_command() {
        let dir = std::env::temp_dir().join(format!("anf-assets-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let assets = Assets::locate(Some(&dir));
        let missing = assets.verified("hopper.xml").unwrap_err();
        assert!(matches!(missing, AssetError::Missing { .. }));
        assert!(missing.to_string().contains("scripts/setup.sh"));
        std::fs::write(dir.join("hopper.xml"), "<mujoco/>").unwrap();
        let altered = assets.verified("hopper.xml").unwrap_err();
        assert!(matches!(altered, AssetError::Checksum { .. }), "{altered}");
    }
}
